/* mc_dsp_check.c -- see mc_dsp_check.h.  One batch loop for every block: a table gives a
 * block's shape and an adapter from this step's inputs x[] / outputs y[] to its _step. */
#include "mc_dsp_check.h"

#include "mc_csmc.h"
#include "mc_eso.h"
#include "mc_ma_deriv.h"
#include "mc_pos_pi.h"
#include "mc_power.h"
#include "mc_rcsmc.h"
#include "mc_vel_pi.h"

#define MAX_IN 3
#define MAX_OUT 2
#define WORDS(type) ((int64_t)(sizeof(type) / sizeof(int64_t)))

typedef void mc_dsp_step_fn(int64_t *state, const mc_dsp_coefs_t *coefs, const int64_t *x, int64_t *y);

static void step_mc_power(int64_t *state, const mc_dsp_coefs_t *coefs, const int64_t *x, int64_t *y)
{
    (void)state;
    (void)coefs;
    y[0] = mc_power(x[0]);
}

static void step_mc_ma_deriv(int64_t *state, const mc_dsp_coefs_t *coefs, const int64_t *x, int64_t *y)
{
    (void)coefs;
    mc_ma_deriv_step((mc_ma_deriv_t *)(void *)state, x[0], &y[0]);
}

static void step_mc_eso(int64_t *state, const mc_dsp_coefs_t *coefs, const int64_t *x, int64_t *y)
{
    (void)y;
    mc_eso_step((mc_eso_t *)(void *)state, coefs, x[0], x[1], x[2]);
}

static void step_mc_rcsmc(int64_t *state, const mc_dsp_coefs_t *coefs, const int64_t *x, int64_t *y)
{
    mc_rcsmc_step((mc_rcsmc_t *)(void *)state, coefs, x[0], x[1], x[2], &y[0], &y[1]);
}

static void step_mc_csmc(int64_t *state, const mc_dsp_coefs_t *coefs, const int64_t *x, int64_t *y)
{
    mc_csmc_step((mc_csmc_t *)(void *)state, coefs, x[0], x[1], &y[0], &y[1]);
}

static void step_mc_vel_pi(int64_t *state, const mc_dsp_coefs_t *coefs, const int64_t *x, int64_t *y)
{
    mc_vel_pi_step((mc_vel_pi_t *)(void *)state, coefs, x[0], x[1], &y[0], &y[1]);
}

static void step_mc_pos_pi(int64_t *state, const mc_dsp_coefs_t *coefs, const int64_t *x, int64_t *y)
{
    mc_pos_pi_step((mc_pos_pi_t *)(void *)state, coefs, x[0], x[1], &y[0], &y[1]);
}

static const struct {
    mc_dsp_step_fn *step;
    int64_t words, n_in, n_out, coefs; /* coefs: 1 when the block reads an mc_dsp_coefs_t */
} BLOCK[MC_DSP_N_BLOCKS] = {
    [MC_POWER_ID] = {step_mc_power, 0, 1, 1, 0},
    [MC_MA_DERIV_ID] = {step_mc_ma_deriv, WORDS(mc_ma_deriv_t), 1, 1, 0},
    [MC_ESO_ID] = {step_mc_eso, WORDS(mc_eso_t), 3, 0, 1},
    [MC_RCSMC_ID] = {step_mc_rcsmc, WORDS(mc_rcsmc_t), 3, 2, 1},
    [MC_CSMC_ID] = {step_mc_csmc, WORDS(mc_csmc_t), 2, 2, 1},
    [MC_VEL_PI_ID] = {step_mc_vel_pi, WORDS(mc_vel_pi_t), 2, 2, 1},
    [MC_POS_PI_ID] = {step_mc_pos_pi, WORDS(mc_pos_pi_t), 2, 2, 1},
};

int32_t mc_dsp_run(int32_t block, int64_t *state, const mc_dsp_coefs_t *coefs, int64_t n_batch,
                   int64_t n_steps, const int64_t *in, int64_t *out, int64_t *trace)
{
    const mc_dsp_coefs_t dflt = MC_DSP_COEFS_DEFAULT;
    int64_t x[MAX_IN] = {0}, y[MAX_OUT] = {0};
    int64_t t, b, i, m, w, n_in, n_out;
    if (block < 0 || block >= MC_DSP_N_BLOCKS) {
        return -1;
    }
    w = BLOCK[block].words;
    n_in = BLOCK[block].n_in;
    n_out = BLOCK[block].n_out;
    if (n_batch < 0 || n_steps < 0 || (w > 0 && state == 0) || in == 0 || (n_out > 0 && out == 0)) {
        return -3;
    }
    if (coefs == 0) {
        coefs = &dflt; /* the spec's set */
    }
    m = n_batch * n_steps;
    for (t = 0; t < n_steps; t++) {
        for (b = 0; b < n_batch; b++) {
            const int64_t k = t * n_batch + b;
            int64_t *s = w > 0 ? state + b * w : 0; /* no offset on the null state of mc_power */
            for (i = 0; i < n_in; i++) {
                x[i] = in[i * m + k];
            }
            BLOCK[block].step(s, coefs, x, y);
            for (i = 0; i < n_out; i++) {
                out[i * m + k] = y[i];
            }
            if (trace != 0) {
                for (i = 0; i < w; i++) {
                    trace[k * w + i] = s[i];
                }
            }
        }
    }
    return 0;
}

int32_t mc_dsp_shape(int32_t block, int64_t *shape)
{
    if (block < 0 || block >= MC_DSP_N_BLOCKS || shape == 0) {
        return -1;
    }
    shape[0] = BLOCK[block].words;
    shape[1] = BLOCK[block].n_in;
    shape[2] = BLOCK[block].n_out;
    shape[3] = BLOCK[block].coefs;
    return 0;
}
