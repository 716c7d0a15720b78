/*
 * mc_plant_ideal.c -- see mc_plant_ideal.h.  Each expression keeps the Python plant's
 * operand order (IdealCurrentPlant.advance / codes): a reordered sum rounds differently.
 */
#include "mc_plant_ideal.h"

#include "mc_fix.h"
#include "mc_params.h"
#include "mc_plant_ideal_params.h"

void mc_plant_ideal_init(mc_plant_ideal_t *p)
{
    p->w = 0.0;
    p->theta = 0.0;
    p->iq = 0;
}

void mc_plant_ideal_power_cut(mc_plant_ideal_t *p)
{
    p->iq = 0;
}

/* Python's round() of a double (half to even), x already within +-lim (< 2**53): exact */
static int64_t mc_plant_round(double x, int64_t lim)
{
    int64_t t;
    double f;
    if (x >= (double)lim) {
        return lim;
    }
    if (x <= -(double)lim) {
        return -lim;
    }
    t = (int64_t)x; /* toward zero */
    f = x - (double)t;
    if (f > 0.5 || (f == 0.5 && (t & 1) != 0)) {
        t++;
    } else if (f < -0.5 || (f == -0.5 && (t & 1) != 0)) {
        t--;
    }
    return t;
}

void mc_plant_ideal_codes(const mc_plant_ideal_t *p, int64_t *theta, int64_t *omega, int64_t *i_q)
{
    *i_q = mc_fix_resize(p->iq, MC_FMT_IQ_REF, MC_FMT_I_DQ, MC_FIX_RND_HALF_UP, MC_FIX_OVF_SAT);
    *theta = mc_plant_round(p->theta * MC_PLANT_THETA_SCALE, MC_PLANT_THETA_LIM);
    *omega = mc_plant_round(p->w * MC_PLANT_W_SCALE, MC_PLANT_W_LIM);
}

void mc_plant_ideal_step(mc_plant_ideal_t *p, int64_t iq_ref)
{
    const double dt = MC_PLANT_DT;
    double iq_a = (double)iq_ref * MC_PLANT_IQ_SCALE;
    double a = (MC_PLANT_KT * iq_a - MC_PLANT_LOAD_NM) / MC_PLANT_J;
    double w1;
#if MC_PLANT_FRICTIONLESS
    w1 = p->w + a * dt;
    p->theta += p->w * dt + 0.5 * a * dt * dt;
#else
    const double e = MC_PLANT_EXP_KDT, k = MC_PLANT_K;
    double w_inf = a / k;
    w1 = w_inf + (p->w - w_inf) * e;
    p->theta += w_inf * dt + (p->w - w_inf) * (1.0 - e) / k;
#endif
    p->w = w1;
    p->iq = iq_ref; /* held over this period: what the next sample measures */
}
