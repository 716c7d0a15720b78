/*
 * mc_rcsmc.h -- the RCSMC velocity controller, eqs. (33)-(34).  Python twin (the reference semantics):
 * firmware_model/dsp/mc_rcsmc.py; algorithm: docs/algorithms.md.
 *
 * Inputs w_ref, w (MC_FMT_OMEGA), z2 (MC_FMT_ESO_Z2: the ESO's z2[k], read
 * before the ESO step of this period); outputs iq_ref (MC_FMT_IQ_REF) and
 * sat (-1 / 0 / +1: clamped low / not / high).
 *
 * Scaling and overflow:
 *     e and dwr are exact differences of omega codes (e saturated, SAT, to
 *     omega_err).  sigma is formed exactly (at most 59 bits) and only its sign
 *     is used.  dwr - z2 is rounded HALF_UP to omega_ff (SAT); each term of u
 *     (inv_g_ts*(dwr - z2), rcsmc_c0*T) is formed exactly and rounded HALF_UP
 *     to iq_sum (SAT); the increment is exact in integrator (SAT), s1 saturates
 *     (SAT) to integrator and u to iq_sum.  The limit acts on u in iq_sum
 *     (cur_limit is exact there), then iq_ref is u rounded HALF_UP to iq_ref.
 *     No intermediate exceeds 63 bits (checked from the formats when the
 *     block is built).
 */
#ifndef MC_RCSMC_H
#define MC_RCSMC_H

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
} mc_rcsmc_t;

/** Zero state (the first step after reset has no reference delta). */
void mc_rcsmc_reset(mc_rcsmc_t *state);
/** One step with the coefficient codes *coefs (their formats are MC_<NAME>_FMT): *iq_ref, *sat. */
void mc_rcsmc_step(mc_rcsmc_t *state, const mc_dsp_coefs_t *coefs, int64_t w_ref, int64_t w, int64_t z2,
                   int64_t *iq_ref, int64_t *sat);

#ifdef __cplusplus
}
#endif

#endif /* MC_RCSMC_H */
