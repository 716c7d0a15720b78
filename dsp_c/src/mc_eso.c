/* mc_eso.c -- see mc_eso.h. */
#include "mc_eso.h"

#include "mc_dsp_util.h"
#include "mc_params.h"

void mc_eso_reset(mc_eso_t *state)
{
    state->z1 = 0;
    state->z2 = 0;
    state->u = 0;
}

void mc_eso_step(mc_eso_t *state, const mc_dsp_coefs_t *coefs, int64_t omega, int64_t iq_ref, int64_t i_q)
{
    const mc_fix_fmt_t w_fmt = MC_FMT_OMEGA;
    const mc_fix_fmt_t iq_fmt = MC_FMT_IQ_REF;
    const mc_fix_fmt_t z1_fmt = MC_FMT_ESO_Z1;
    const mc_fix_fmt_t z2_fmt = MC_FMT_ESO_Z2;
    const mc_fix_fmt_t u_fmt = MC_FMT_ESO_U;
    /* the input coefficient eso_input chooses, in iq_ref's format */
    const int64_t x = coefs->eso_input == 2
                          ? mc_fix_resize(i_q, MC_FMT_I_DQ, iq_fmt, MC_HALF_UP, MC_SAT)
                          : (coefs->eso_input == 1 ? state->u : iq_ref);
    const mc_fix_fmt_t eps_fmt = mc_fix_sub_fmt(z1_fmt, w_fmt);
    const mc_fix_fmt_t a_fmt = mc_fix_fmt(1, mc_fix_mult_fmt(MC_ESO_L2_TS_FMT, eps_fmt).i, z1_fmt.f);
    const mc_fix_fmt_t b_fmt = mc_fix_fmt(1, mc_fix_mult_fmt(MC_ESO_G_TS_FMT, iq_fmt).i, z1_fmt.f);
    const mc_fix_fmt_t c_fmt = mc_fix_fmt(1, mc_fix_mult_fmt(MC_ESO_L1_TS2_FMT, eps_fmt).i, z2_fmt.f);
    const mc_fix_fmt_t s1_fmt = mc_fix_add_fmt(z1_fmt, z2_fmt);
    const mc_fix_fmt_t s2_fmt = mc_fix_sub_fmt(s1_fmt, a_fmt);
    const mc_fix_fmt_t du_fmt = mc_fix_sub_fmt(iq_fmt, u_fmt);
    const mc_fix_fmt_t d_fmt = mc_fix_fmt(1, mc_fix_mult_fmt(MC_ESO_ALIGN_FMT, du_fmt).i, u_fmt.f);
    int64_t eps = mc_fix_sub(state->z1, z1_fmt, omega, w_fmt, eps_fmt, MC_FLOOR, MC_WRAP);
    int64_t a = mc_fix_mult(coefs->eso_l2_ts, MC_ESO_L2_TS_FMT, eps, eps_fmt, a_fmt, MC_HALF_UP, MC_SAT);
    int64_t b = mc_fix_mult(coefs->eso_g_ts, MC_ESO_G_TS_FMT, x, iq_fmt, b_fmt, MC_HALF_UP, MC_SAT);
    int64_t c = mc_fix_mult(coefs->eso_l1_ts2, MC_ESO_L1_TS2_FMT, eps, eps_fmt, c_fmt, MC_HALF_UP, MC_SAT);
    int64_t s1 = mc_fix_add(state->z1, z1_fmt, state->z2, z2_fmt, s1_fmt, MC_FLOOR, MC_WRAP);
    int64_t s2 = mc_fix_sub(s1, s1_fmt, a, a_fmt, s2_fmt, MC_FLOOR, MC_WRAP);
    state->z1 = mc_fix_add(s2, s2_fmt, b, b_fmt, z1_fmt, MC_FLOOR, MC_SAT);
    int64_t du = mc_fix_sub(iq_ref, iq_fmt, state->u, u_fmt, du_fmt, MC_FLOOR, MC_WRAP);
    int64_t d = mc_fix_mult(coefs->eso_align, MC_ESO_ALIGN_FMT, du, du_fmt, d_fmt, MC_HALF_UP, MC_SAT);
    state->z2 = mc_fix_sub(state->z2, z2_fmt, c, c_fmt, z2_fmt, MC_FLOOR, MC_SAT);
    state->u = mc_fix_add(state->u, u_fmt, d, d_fmt, u_fmt, MC_FLOOR, MC_SAT);
}
