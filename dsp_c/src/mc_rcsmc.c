/* mc_rcsmc.c -- see mc_rcsmc.h. */
#include "mc_rcsmc.h"

#include "mc_dsp_util.h"
#include "mc_params.h"
#include "mc_power.h"

void mc_rcsmc_reset(mc_rcsmc_t *state)
{
    mc_ma_deriv_reset(&state->ma);
    state->w_ref_prev = 0;
    state->w_ref_primed = 0;
    state->s1 = 0;
}

void mc_rcsmc_step(mc_rcsmc_t *state, const mc_dsp_coefs_t *coefs, int64_t w_ref, int64_t w, int64_t z2,
                   int64_t *iq_ref, int64_t *sat)
{
    const mc_fix_fmt_t t_fmt = MC_FMT_POWER_TERM;
    const mc_fix_fmt_t u_fmt = MC_FMT_IQ_SUM;
    const mc_fix_fmt_t sp_fmt = mc_fix_mult_fmt(MC_RCSMC_C0_TS_FMT, t_fmt);
    const mc_fix_fmt_t sigma_fmt = mc_fix_add_fmt(sp_fmt, MC_FMT_OMEGA_DELTA);
    int64_t e, dwr, de, t, sp, sigma, inc, ffd, ff, pt, base;
    mc_dsp_vel_prologue(w_ref, w, &state->w_ref_prev, &state->w_ref_primed, &e, &dwr);
    mc_ma_deriv_step(&state->ma, e, &de);
    t = mc_power(e);
    sp = mc_fix_mult(coefs->rcsmc_c0_ts, MC_RCSMC_C0_TS_FMT, t, t_fmt, sp_fmt, MC_FLOOR, MC_WRAP);
    sigma = mc_fix_add(sp, sp_fmt, de, MC_FMT_OMEGA_DELTA, sigma_fmt, MC_FLOOR, MC_WRAP);
    inc = mc_fix_mult(mc_dsp_sgn(sigma), MC_SGN_FMT, coefs->rcsmc_c1_ts, MC_RCSMC_C1_TS_FMT, MC_FMT_INTEGRATOR,
                      MC_HALF_UP, MC_SAT);
    ffd = mc_fix_sub(dwr, MC_DSP_DWR_FMT, z2, MC_FMT_ESO_Z2, MC_FMT_OMEGA_FF, MC_HALF_UP, MC_SAT);
    ff = mc_fix_mult(coefs->inv_g_ts, MC_INV_G_TS_FMT, ffd, MC_FMT_OMEGA_FF, u_fmt, MC_HALF_UP, MC_SAT);
    pt = mc_fix_mult(coefs->rcsmc_c0, MC_RCSMC_C0_FMT, t, t_fmt, u_fmt, MC_HALF_UP, MC_SAT);
    base = mc_fix_add(ff, u_fmt, pt, u_fmt, u_fmt, MC_FLOOR, MC_SAT);
    mc_dsp_vel_epilogue(base, &state->s1, inc, coefs->cur_limit, iq_ref, sat);
}
