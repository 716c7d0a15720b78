/*
 * mc_pos_pi.h -- the position PI of the outer loop.  Python twin (the reference semantics):
 * firmware_model/dsp/mc_pos_pi.py; algorithm: docs/algorithms.md.
 *
 * Inputs theta_ref, theta (MC_FMT_POSITION); outputs w_ref (MC_FMT_OMEGA,
 * limited to +-1.0) and sat (-1 / 0 / +1: clamped low / not / high).
 *
 * Scaling and overflow:
 *     e_theta is the exact difference of position codes.  The increment
 *     pos_ki_ts*e_theta is formed exactly and rounded HALF_UP to
 *     omega_integrator (SAT); pos_kp*e_theta is formed exactly and rounded
 *     HALF_UP (SAT) to its own integer range with the fractional bits of
 *     omega_integrator; s saturates (SAT) to omega_integrator and u = p + s is
 *     exact.  The limit +-1.0 acts on u, then w_ref is u rounded HALF_UP to
 *     omega.  No intermediate exceeds 63 bits (checked from the formats when
 *     the block is built).
 */
#ifndef MC_POS_PI_H
#define MC_POS_PI_H

#include <stdint.h>

#include "mc_fix.h"
#include "mc_params.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    int64_t s; /**< integrator, MC_FMT_OMEGA_INTEGRATOR */
} mc_pos_pi_t;

/** Zero state (the first step after reset has no reference delta). */
void mc_pos_pi_reset(mc_pos_pi_t *state);
/** One step with the coefficient codes *coefs (their formats are MC_<NAME>_FMT): *w_ref, *sat. */
void mc_pos_pi_step(mc_pos_pi_t *state, const mc_dsp_coefs_t *coefs, int64_t theta_ref, int64_t theta,
                    int64_t *w_ref, int64_t *sat);

#ifdef __cplusplus
}
#endif

#endif /* MC_POS_PI_H */
