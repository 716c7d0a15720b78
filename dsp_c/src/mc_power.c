/* mc_power.c -- see mc_power.h. */
#include "mc_power.h"

#include "mc_dsp_util.h"
#include "mc_params.h"

int64_t mc_power(int64_t e)
{
    const mc_fix_fmt_t e_fmt = MC_FMT_OMEGA_ERR;
    const mc_fix_fmt_t t_fmt = MC_FMT_POWER_TERM;
    const mc_fix_fmt_t tab_fmt = MC_POWER_TABLE_FMT;
    const mc_fix_fmt_t a_fmt = mc_fix_abs_fmt(e_fmt);
    const mc_fix_fmt_t k_fmt = mc_fix_fmt(1, (int32_t)a_fmt.i + MC_POWER_BITS, 0);
    const mc_fix_fmt_t r_fmt = mc_fix_fmt(0, 0, (int32_t)a_fmt.f - MC_POWER_BITS);
    const mc_fix_fmt_t d_fmt = mc_fix_sub_fmt(tab_fmt, tab_fmt);
    const mc_fix_fmt_t dr_fmt = mc_fix_mult_fmt(d_fmt, r_fmt);
    const mc_fix_fmt_t abs_t_fmt = mc_fix_fmt(0, t_fmt.i, t_fmt.f);
    int64_t a = mc_fix_abs(e, e_fmt, a_fmt, MC_FLOOR, MC_WRAP);
    int64_t m;
    if (a >= mc_fix_resize(1, MC_ONE_FMT, a_fmt, MC_FLOOR, MC_SAT)) {
        m = mc_fix_resize(mc_power_table[MC_POWER_TABLE_LEN - 1], tab_fmt, abs_t_fmt, MC_HALF_UP, MC_SAT);
    } else {
        int64_t k = mc_fix_shift(a, a_fmt, MC_POWER_BITS, k_fmt, MC_FLOOR, MC_WRAP);
        int64_t r = mc_fix_shift(a, a_fmt, MC_POWER_BITS, r_fmt, MC_FLOOR, MC_WRAP);
        int64_t t0 = mc_power_table[k];
        int64_t d = mc_fix_sub(mc_power_table[k + 1], tab_fmt, t0, tab_fmt, d_fmt, MC_FLOOR, MC_WRAP);
        int64_t dr = mc_fix_mult(d, d_fmt, r, r_fmt, dr_fmt, MC_FLOOR, MC_WRAP);
        m = mc_fix_add(t0, tab_fmt, dr, dr_fmt, abs_t_fmt, MC_HALF_UP, MC_SAT);
    }
    return e < 0 ? mc_fix_neg(m, abs_t_fmt, t_fmt, MC_FLOOR, MC_SAT)
                 : mc_fix_resize(m, abs_t_fmt, t_fmt, MC_FLOOR, MC_SAT);
}
