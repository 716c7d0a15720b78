/*
 * mc_csmc.h -- the CSMC velocity controller, eq. (48).  Python twin (the reference semantics):
 * firmware_model/dsp/mc_csmc.py; algorithm: docs/algorithms.md.
 *
 * Inputs w_ref, w (MC_FMT_OMEGA); outputs iq_ref (MC_FMT_IQ_REF) and sat
 * (-1 / 0 / +1: clamped low / not / high).
 *
 * Scaling and overflow:
 *     e and dwr are exact differences of omega codes (e saturated, SAT, to
 *     omega_err).  sigma is formed exactly (at most 63 bits) and only its sign
 *     is used.  Each term of u (inv_g_ts*dwr, csmc_c2*e) is formed exactly and
 *     rounded HALF_UP to iq_sum (SAT); the increment is exact in integrator
 *     (SAT), s1 saturates (SAT) to integrator and u to iq_sum.  The limit acts
 *     on u in iq_sum (cur_limit is exact there), then iq_ref is u rounded
 *     HALF_UP to iq_ref.  No intermediate exceeds 63 bits (checked from the
 *     formats when the block is built).
 */
#ifndef MC_CSMC_H
#define MC_CSMC_H

#include <stdint.h>

#include "mc_fix.h"
#include "mc_params.h"
#include "mc_ma_deriv.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    mc_ma_deriv_t ma;     /**< moving-average derivative of e */
    int64_t w_ref_prev;   /**< omega_ref[k-1], omega */
    int64_t w_ref_primed; /**< 0 after reset, 1 once w_ref_prev holds a sample */
    int64_t s1;           /**< integrator, MC_FMT_INTEGRATOR */
} mc_csmc_t;

/** Zero state (the first step after reset has no reference delta). */
void mc_csmc_reset(mc_csmc_t *state);
/** One step with the coefficient codes *coefs (their formats are MC_<NAME>_FMT): *iq_ref, *sat. */
void mc_csmc_step(mc_csmc_t *state, const mc_dsp_coefs_t *coefs, int64_t w_ref, int64_t w, int64_t *iq_ref,
                  int64_t *sat);

#ifdef __cplusplus
}
#endif

#endif /* MC_CSMC_H */
