/*
 * mc_dsp_check.h -- the one check entry point of the DSP blocks, host-only: n_batch
 * independent states of a block, each stepped n_steps times, arrays in and arrays out.
 * Called through ctypes by firmware_model/verify/cbridge.py and by mc_dsp_runner.c (the
 * sanitizer builds); the firmware calls the blocks' _step functions itself.
 */
#ifndef MC_DSP_CHECK_H
#define MC_DSP_CHECK_H

#include <stdint.h>

#include "mc_params.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Block ids: the order of firmware_model.dsp.BLOCKS. */
#define MC_POWER_ID 0
#define MC_MA_DERIV_ID 1
#define MC_ESO_ID 2
#define MC_RCSMC_ID 3
#define MC_CSMC_ID 4
#define MC_VEL_PI_ID 5
#define MC_POS_PI_ID 6
#define MC_DSP_N_BLOCKS 7

/** Steps block `block` with the coefficient set *coefs (null: the spec's,
 * MC_DSP_COEFS_DEFAULT; mc_power and mc_ma_deriv read none).
 * state: n_batch structs of the block as int64 words (mc_power has none: may be null);
 * in[(i*n_steps + t)*n_batch + b] for input i, out[(j*n_steps + t)*n_batch + b] for
 * output j, in the order of the block's header (mc_eso has no outputs: out may be null);
 * trace (may be null) [t*n_batch + b] = state b after step t.
 * Returns 0, -1 on an unknown block, -3 on bad arguments (a negative count, or null
 * state / in / out where the block has any). */
int32_t mc_dsp_run(int32_t block, int64_t *state, const mc_dsp_coefs_t *coefs, int64_t n_batch,
                   int64_t n_steps, const int64_t *in, int64_t *out, int64_t *trace);

/** shape[0..3] = state words, inputs, outputs, 1 when the block reads coefficients.
 * Returns 0, -1 on an unknown block. */
int32_t mc_dsp_shape(int32_t block, int64_t *shape);

#ifdef __cplusplus
}
#endif

#endif /* MC_DSP_CHECK_H */
