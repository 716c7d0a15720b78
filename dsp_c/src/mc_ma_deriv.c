/* mc_ma_deriv.c -- see mc_ma_deriv.h. */
#include "mc_ma_deriv.h"

#include "mc_dsp_util.h"

void mc_ma_deriv_reset(mc_ma_deriv_t *state)
{
    int32_t j;
    for (j = 0; j < MC_MOVING_AVERAGE_LEN; j++) {
        state->e_hist[j] = 0;
    }
}

void mc_ma_deriv_step(mc_ma_deriv_t *state, int64_t e, int64_t *de)
{
    const mc_fix_fmt_t e_fmt = MC_FMT_OMEGA_ERR;
    const mc_fix_fmt_t diff_fmt = mc_fix_sub_fmt(e_fmt, e_fmt);
    int32_t j;
    int64_t diff = mc_fix_sub(e, e_fmt, state->e_hist[MC_MOVING_AVERAGE_LEN - 1], e_fmt, diff_fmt,
                              MC_FLOOR, MC_WRAP);
    *de = mc_fix_shift(diff, diff_fmt, -MC_MA_DERIV_SHIFT, MC_FMT_OMEGA_DELTA, MC_HALF_UP, MC_SAT);
    for (j = MC_MOVING_AVERAGE_LEN - 1; j > 0; j--) {
        state->e_hist[j] = state->e_hist[j - 1];
    }
    state->e_hist[0] = e;
}
