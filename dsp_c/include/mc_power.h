/*
 * mc_power.h -- the terminal term T(e) = sgn(e)|e|**alpha of the TCSMC/RCSMC
 * from the generated power_table (mc_params.h) with linear interpolation.
 * Stateless.  Python twin (the reference semantics):
 * firmware_model/dsp/mc_power.py; algorithm: docs/algorithms.md.
 *
 * Input e (MC_FMT_OMEGA_ERR), result T (MC_FMT_POWER_TERM).
 *
 * Scaling and overflow:
 *     |e| is exact (one more integer bit); the index k and the interval
 *     fraction r are the integer and fractional bits of a*2**power_bits
 *     (FLOOR, exact).  The interpolation tab[k] + (tab[k+1]-tab[k])*r is
 *     formed exactly (at most 40 bits) and rounded once, HALF_UP, to the
 *     fractional bits of power_term, then saturated (SAT) to its unsigned
 *     range; the sign is applied last (exact), so T is odd.  No intermediate
 *     exceeds 63 bits (checked from the formats when the block is built).
 */
#ifndef MC_POWER_H
#define MC_POWER_H

#include <stdint.h>

#include "mc_fix.h"

#ifdef __cplusplus
extern "C" {
#endif

/** T(e) code (power_term) of the omega_err code e. */
int64_t mc_power(int64_t e);

#ifdef __cplusplus
}
#endif

#endif /* MC_POWER_H */
