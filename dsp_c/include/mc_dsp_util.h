/*
 * mc_dsp_util.h -- small pieces shared by the DSP blocks (mc_rcsmc, mc_csmc,
 * mc_vel_pi, mc_pos_pi): sgn(), the conditional integration of
 * docs/algorithms.md, the mode constants.  Python twin:
 * firmware_model/dsp/_common.py.
 *
 * Portability as mc_fix.h: fixed-width types only, no float, no malloc, no
 * globals, nothing that depends on the width of `int`.
 */
#ifndef MC_DSP_UTIL_H
#define MC_DSP_UTIL_H

#include <stdint.h>

#include "mc_fix.h"
#include "mc_params.h"

#ifdef __cplusplus
extern "C" {
#endif

#define MC_FLOOR MC_FIX_RND_FLOOR
#define MC_HALF_UP MC_FIX_RND_HALF_UP
#define MC_SAT MC_FIX_OVF_SAT
#define MC_WRAP MC_FIX_OVF_WRAP

/** Sign codes (-1, 0, +1) as a fixed-point value: (1,1,0) holds -2..1. */
#define MC_SGN_FMT ((mc_fix_fmt_t){ 1, 1, 0 })
/** The integer 1 as a format (for "1.0 in format X" via mc_fix_resize). */
#define MC_ONE_FMT ((mc_fix_fmt_t){ 0, 1, 0 })

/** sgn(x) in {-1, 0, +1}, sgn(0) = 0. */
static inline int64_t mc_dsp_sgn(int64_t x)
{
    return x > 0 ? (int64_t)1 : (x < 0 ? (int64_t)-1 : (int64_t)0);
}

/** Conditional integration (docs/algorithms.md): base = every term but the
 * integrator, *s1 the integrator, inc this step's increment (s1_fmt), lim the
 * limit's code in u_fmt.  Writes the new *s1, the realised unlimited output
 * *u (u_fmt) and *sat in {-1, 0, +1}. */
static inline void mc_dsp_cond_integrate(int64_t base, mc_fix_fmt_t base_fmt, int64_t *s1, int64_t inc,
                                         mc_fix_fmt_t s1_fmt, int64_t lim, mc_fix_fmt_t u_fmt,
                                         int64_t *u, int64_t *sat)
{
    int64_t s1_try = mc_fix_add(*s1, s1_fmt, inc, s1_fmt, s1_fmt, MC_FLOOR, MC_SAT);
    int64_t u_try = mc_fix_add(base, base_fmt, s1_try, s1_fmt, u_fmt, MC_FLOOR, MC_SAT);
    if ((u_try > lim && inc > 0) || (u_try < -lim && inc < 0)) {
        *u = mc_fix_add(base, base_fmt, *s1, s1_fmt, u_fmt, MC_FLOOR, MC_SAT); /* increment dropped */
    } else {
        *s1 = s1_try;
        *u = u_try;
    }
    *sat = *u > lim ? (int64_t)1 : (*u < -lim ? (int64_t)-1 : (int64_t)0);
}

/** x limited to [-lim, lim]. */
static inline int64_t mc_dsp_clamp(int64_t x, int64_t lim)
{
    return x > lim ? lim : (x < -lim ? -lim : x);
}

/* --- the velocity controllers' common prologue and epilogue ---------------- */

/** Exact format of delta omega_ref (difference of two omega codes). */
#define MC_DSP_DWR_FMT (mc_fix_sub_fmt(MC_FMT_OMEGA, MC_FMT_OMEGA))

/** e = w_ref - w (omega_err, SAT) and dwr = w_ref - w_ref_prev (0 at the
 * first step after reset); updates the reference history. */
static inline void mc_dsp_vel_prologue(int64_t w_ref, int64_t w, int64_t *w_ref_prev, int64_t *w_ref_primed,
                                       int64_t *e, int64_t *dwr)
{
    *e = mc_fix_sub(w_ref, MC_FMT_OMEGA, w, MC_FMT_OMEGA, MC_FMT_OMEGA_ERR, MC_FLOOR, MC_SAT);
    *dwr = *w_ref_primed != 0
               ? mc_fix_sub(w_ref, MC_FMT_OMEGA, *w_ref_prev, MC_FMT_OMEGA, MC_DSP_DWR_FMT, MC_FLOOR, MC_SAT)
               : (int64_t)0;
    *w_ref_prev = w_ref;
    *w_ref_primed = 1;
}

/** Conditional integration of s1 with inc, limit +-cur_limit (the run-time code, in
 * MC_CUR_LIMIT_FMT: converted to iq_sum every step, so a written limit acts at once),
 * iq_ref = u rounded HALF_UP to iq_ref. */
static inline void mc_dsp_vel_epilogue(int64_t base, int64_t *s1, int64_t inc, int64_t cur_limit, int64_t *iq_ref,
                                       int64_t *sat)
{
    const int64_t lim = mc_fix_resize(cur_limit, MC_CUR_LIMIT_FMT, MC_FMT_IQ_SUM, MC_FLOOR, MC_SAT);
    int64_t u;
    mc_dsp_cond_integrate(base, MC_FMT_IQ_SUM, s1, inc, MC_FMT_INTEGRATOR, lim, MC_FMT_IQ_SUM, &u, sat);
    *iq_ref = mc_fix_resize(mc_dsp_clamp(u, lim), MC_FMT_IQ_SUM, MC_FMT_IQ_REF, MC_HALF_UP, MC_SAT);
}

#ifdef __cplusplus
}
#endif

#endif /* MC_DSP_UTIL_H */
