/* mc_csmc.c -- see mc_csmc.h. */
#include "mc_csmc.h"

#include "mc_dsp_util.h"
#include "mc_params.h"

void mc_csmc_reset(mc_csmc_t *state)
{
    mc_ma_deriv_reset(&state->ma);
    state->w_ref_prev = 0;
    state->w_ref_primed = 0;
    state->s1 = 0;
}

void mc_csmc_step(mc_csmc_t *state, const mc_dsp_coefs_t *coefs, int64_t w_ref, int64_t w, int64_t *iq_ref,
                  int64_t *sat)
{
    const mc_fix_fmt_t e_fmt = MC_FMT_OMEGA_ERR;
    const mc_fix_fmt_t u_fmt = MC_FMT_IQ_SUM;
    const mc_fix_fmt_t sp_fmt = mc_fix_mult_fmt(MC_CSMC_C2_TS_FMT, e_fmt);
    const mc_fix_fmt_t sigma_fmt = mc_fix_add_fmt(sp_fmt, MC_FMT_OMEGA_DELTA);
    int64_t e, dwr, de, sp, sigma, inc, ff, pt, base;
    mc_dsp_vel_prologue(w_ref, w, &state->w_ref_prev, &state->w_ref_primed, &e, &dwr);
    mc_ma_deriv_step(&state->ma, e, &de);
    sp = mc_fix_mult(coefs->csmc_c2_ts, MC_CSMC_C2_TS_FMT, e, e_fmt, sp_fmt, MC_FLOOR, MC_WRAP);
    sigma = mc_fix_add(sp, sp_fmt, de, MC_FMT_OMEGA_DELTA, sigma_fmt, MC_FLOOR, MC_WRAP);
    inc = mc_fix_mult(mc_dsp_sgn(sigma), MC_SGN_FMT, coefs->csmc_c3_ts, MC_CSMC_C3_TS_FMT, MC_FMT_INTEGRATOR,
                      MC_HALF_UP, MC_SAT);
    ff = mc_fix_mult(coefs->inv_g_ts, MC_INV_G_TS_FMT, dwr, MC_DSP_DWR_FMT, u_fmt, MC_HALF_UP, MC_SAT);
    pt = mc_fix_mult(coefs->csmc_c2, MC_CSMC_C2_FMT, e, e_fmt, u_fmt, MC_HALF_UP, MC_SAT);
    base = mc_fix_add(ff, u_fmt, pt, u_fmt, u_fmt, MC_FLOOR, MC_SAT);
    mc_dsp_vel_epilogue(base, &state->s1, inc, coefs->cur_limit, iq_ref, sat);
}
