/*
 * mc_ma_deriv.h -- moving-average derivative of the speed error (Note 4):
 * de[k] = (e[k] - e[k-N]) / N, N = MC_MOVING_AVERAGE_LEN (a power of two).
 * Python twin (the reference semantics): firmware_model/dsp/mc_ma_deriv.py;
 * algorithm: docs/algorithms.md.
 *
 * Input e (MC_FMT_OMEGA_ERR), output de (MC_FMT_OMEGA_DELTA).  State e_hist:
 * e[k-1] .. e[k-N], e_hist[0] the newest, zero after reset.
 *
 * Scaling and overflow:
 *     e[k] - e[k-N] is exact (one more integer bit than omega_err); the
 *     division by N = 2**n is a shift by -n, rounded HALF_UP to the fractional
 *     bits of omega_delta and saturated (SAT) to its range.  With the paper's
 *     formats (omega_err (1,2,30), N = 8, omega_delta (1,1,40)) it is exact and
 *     never saturates.  No intermediate exceeds 63 bits (checked from the
 *     formats when the block is built).
 */
#ifndef MC_MA_DERIV_H
#define MC_MA_DERIV_H

#include <stdint.h>

#include "mc_fix.h"
#include "mc_params.h"

#ifdef __cplusplus
extern "C" {
#endif

/** log2(MC_MOVING_AVERAGE_LEN), or -1 when it is not a power of two <= 256. */
#define MC_MA_DERIV_SHIFT                                                                         \
    (MC_MOVING_AVERAGE_LEN == 1 ? 0 : MC_MOVING_AVERAGE_LEN == 2 ? 1 : MC_MOVING_AVERAGE_LEN == 4 ? 2 \
     : MC_MOVING_AVERAGE_LEN == 8 ? 3 : MC_MOVING_AVERAGE_LEN == 16 ? 4 : MC_MOVING_AVERAGE_LEN == 32 ? 5 \
     : MC_MOVING_AVERAGE_LEN == 64 ? 6 : MC_MOVING_AVERAGE_LEN == 128 ? 7 : MC_MOVING_AVERAGE_LEN == 256 ? 8 : -1)
typedef char mc_ma_deriv_len_pow2_check[(MC_MA_DERIV_SHIFT >= 0) ? 1 : -1];

typedef struct {
    int64_t e_hist[MC_MOVING_AVERAGE_LEN]; /**< omega_err codes, e_hist[0] = e[k-1] */
} mc_ma_deriv_t;

/** Zero history. */
void mc_ma_deriv_reset(mc_ma_deriv_t *state);
/** One step: *de = (e - e[k-N]) / N, then e enters the history. */
void mc_ma_deriv_step(mc_ma_deriv_t *state, int64_t e, int64_t *de);

#ifdef __cplusplus
}
#endif

#endif /* MC_MA_DERIV_H */
