/* mc_vel_pi.c -- see mc_vel_pi.h. */
#include "mc_vel_pi.h"

#include "mc_dsp_util.h"
#include "mc_params.h"

void mc_vel_pi_reset(mc_vel_pi_t *state)
{
    state->w_ref_prev = 0;
    state->w_ref_primed = 0;
    state->s1 = 0;
}

void mc_vel_pi_step(mc_vel_pi_t *state, const mc_dsp_coefs_t *coefs, int64_t w_ref, int64_t w,
                    int64_t *iq_ref, int64_t *sat)
{
    const mc_fix_fmt_t e_fmt = MC_FMT_OMEGA_ERR;
    const mc_fix_fmt_t u_fmt = MC_FMT_IQ_SUM;
    int64_t e, dwr, inc, ff, pt, base;
    mc_dsp_vel_prologue(w_ref, w, &state->w_ref_prev, &state->w_ref_primed, &e, &dwr);
    inc = mc_fix_mult(coefs->pi_c5_ts, MC_PI_C5_TS_FMT, e, e_fmt, MC_FMT_INTEGRATOR, MC_HALF_UP, MC_SAT);
    ff = mc_fix_mult(coefs->inv_g_ts, MC_INV_G_TS_FMT, dwr, MC_DSP_DWR_FMT, u_fmt, MC_HALF_UP, MC_SAT);
    pt = mc_fix_mult(coefs->pi_c4, MC_PI_C4_FMT, e, e_fmt, u_fmt, MC_HALF_UP, MC_SAT);
    base = mc_fix_add(ff, u_fmt, pt, u_fmt, u_fmt, MC_FLOOR, MC_SAT);
    mc_dsp_vel_epilogue(base, &state->s1, inc, coefs->cur_limit, iq_ref, sat);
}
