/*
 * mc_eso.h -- the extended state observer of eq. (15), forward Euler, z2
 * held per period.  Python twin (the reference semantics):
 * firmware_model/dsp/mc_eso.py; algorithm: docs/algorithms.md.
 *
 * Inputs omega (MC_FMT_OMEGA), iq_ref (MC_FMT_IQ_REF, the realised output of
 * this step), i_q (MC_FMT_I_DQ, the FPGA's measured i_q of the period omega came
 * from: its Park output of the currents sampled as omega's window closes); state z1 (MC_FMT_ESO_Z1), z2 (MC_FMT_ESO_Z2), u (MC_FMT_ESO_U:
 * iq_ref one period late through the closed current loop's first-order
 * model, u += eso_align (iq_ref - u), in iq_ref's format).  The model is
 * driven with iq_ref itself (coefficient eso_input 0, and the unused 3), with u (1,
 * "aligned") or with i_q resized HALF_UP, SAT to iq_ref's format (2,
 * "measured"; exact for the paper's formats).  Call after the controller of the same step, which reads z2[k].
 *
 * Scaling and overflow:
 *     eps = z1 - omega is exact; i_q is resized HALF_UP, SAT to iq_ref's
 *     format.  Each product (eso_l2_ts*eps, eso_g_ts*x,
 *     eso_l1_ts2*eps, eso_align*(iq_ref - u)) is formed exactly and rounded
 *     HALF_UP to the fractional bits of its state (saturating, SAT, at the
 *     product's own integer range); the sums are exact and saturated (SAT)
 *     once to eso_z1, eso_z2 and eso_u.  No intermediate exceeds 63 bits
 *     (checked from the formats when the block is built).
 */
#ifndef MC_ESO_H
#define MC_ESO_H

#include <stdint.h>

#include "mc_fix.h"
#include "mc_params.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    int64_t z1; /**< estimated speed, eso_z1 */
    int64_t z2; /**< estimated disturbance per period, eso_z2 */
    int64_t u;  /**< iq_ref aligned to the current loop, eso_u */
} mc_eso_t;

void mc_eso_reset(mc_eso_t *state);
/** One step with the coefficient codes *coefs (their formats are MC_<NAME>_FMT). */
void mc_eso_step(mc_eso_t *state, const mc_dsp_coefs_t *coefs, int64_t omega, int64_t iq_ref, int64_t i_q);

#ifdef __cplusplus
}
#endif

#endif /* MC_ESO_H */
