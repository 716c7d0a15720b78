/* mc_pos_pi.c -- see mc_pos_pi.h. */
#include "mc_pos_pi.h"

#include "mc_dsp_util.h"
#include "mc_params.h"

void mc_pos_pi_reset(mc_pos_pi_t *state)
{
    state->s = 0;
}

void mc_pos_pi_step(mc_pos_pi_t *state, const mc_dsp_coefs_t *coefs, int64_t theta_ref, int64_t theta,
                    int64_t *w_ref, int64_t *sat)
{
    const mc_fix_fmt_t th_fmt = MC_FMT_POSITION;
    const mc_fix_fmt_t s_fmt = MC_FMT_OMEGA_INTEGRATOR;
    const mc_fix_fmt_t e_fmt = mc_fix_sub_fmt(th_fmt, th_fmt);
    const mc_fix_fmt_t p_fmt = mc_fix_fmt(1, mc_fix_mult_fmt(MC_POS_KP_FMT, e_fmt).i, s_fmt.f);
    const mc_fix_fmt_t u_fmt = mc_fix_add_fmt(p_fmt, s_fmt);
    const int64_t lim = mc_fix_resize(1, MC_ONE_FMT, u_fmt, MC_FLOOR, MC_SAT); /* 1.0 */
    int64_t e, inc, pt, u;
    e = mc_fix_sub(theta_ref, th_fmt, theta, th_fmt, e_fmt, MC_FLOOR, MC_WRAP);
    inc = mc_fix_mult(coefs->pos_ki_ts, MC_POS_KI_TS_FMT, e, e_fmt, s_fmt, MC_HALF_UP, MC_SAT);
    pt = mc_fix_mult(coefs->pos_kp, MC_POS_KP_FMT, e, e_fmt, p_fmt, MC_HALF_UP, MC_SAT);
    mc_dsp_cond_integrate(pt, p_fmt, &state->s, inc, s_fmt, lim, u_fmt, &u, sat);
    *w_ref = mc_fix_resize(mc_dsp_clamp(u, lim), u_fmt, MC_FMT_OMEGA, MC_HALF_UP, MC_SAT);
}
