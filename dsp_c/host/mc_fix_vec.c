/*
 * mc_fix_vec.c -- arrays-in/arrays-out entry point over the mc_fix primitives,
 * for the cross-checks against the Python model (one call per array, not per
 * vector: ctypes costs ~0.5 us a call, this loop a few ns a vector).
 *
 * The arrays are exactly those of firmware_model.verify.mc_fix_vectors.VectorSet:
 * a, b, n of n_vec int64 codes/counts, and a_fmt, b_fmt, r_fmt of n_vec x 3
 * int64 (s, i, f) row-major.  `op` is the id from mc_fix_vectors.OPS.
 *
 * This is a checking harness, not firmware: unlike the primitives it checks
 * every vector before computing it (formats well formed and within the 63-bit
 * budget the model enforces, codes valid for their formats), so that no input
 * file can drive the primitives into undefined behaviour under the
 * sanitizers.  Formats are re-checked only when they change from one vector
 * to the next (the vector sets hold runs of equal formats).
 */
#include <stddef.h>
#include <stdint.h>

#include "mc_fix.h"

/* Operation ids: firmware_model.verify.mc_fix_vectors.OPS. */
#define MC_FIX_OP_RESIZE 0
#define MC_FIX_OP_ROUND 1
#define MC_FIX_OP_SATURATE 2
#define MC_FIX_OP_ADD 3
#define MC_FIX_OP_SUB 4
#define MC_FIX_OP_MULT 5
#define MC_FIX_OP_NEG 6
#define MC_FIX_OP_ABS 7
#define MC_FIX_OP_SHIFT 8

/* Return codes of mc_fix_vec_run (k >= 1: vector k - 1 was refused). */
#define MC_FIX_VEC_OK 0
#define MC_FIX_VEC_BAD_OP (-1)
#define MC_FIX_VEC_BAD_MODE (-2)
#define MC_FIX_VEC_BAD_ARGS (-3)

/* Fields are kept within +-2**14 so that every derived full-precision format
 * field (at most a sum of two fields plus one) fits int16_t. */
#define MC_FIX_VEC_FIELD_MAX 16383

int32_t mc_fix_vec_run(int32_t op, mc_fix_rnd_t rnd, mc_fix_ovf_t ovf, int64_t n_vec,
                       const int64_t *a, const int64_t *b, const int64_t *n,
                       const int64_t *a_fmt, const int64_t *b_fmt, const int64_t *r_fmt,
                       int64_t *out);

static int mc_fix_vec_field_ok(int64_t v)
{
    return v >= -MC_FIX_VEC_FIELD_MAX && v <= MC_FIX_VEC_FIELD_MAX;
}

/* Row k of an n x 3 format array as a format; 0 if it is not well formed. */
static int mc_fix_vec_load_fmt(const int64_t *row, mc_fix_fmt_t *fmt)
{
    if ((row[0] != 0 && row[0] != 1) || !mc_fix_vec_field_ok(row[1]) || !mc_fix_vec_field_ok(row[2])) {
        return 0;
    }
    *fmt = mc_fix_fmt((int32_t)row[0], (int32_t)row[1], (int32_t)row[2]);
    return mc_fix_width(*fmt) >= 1;
}

static int mc_fix_vec_code_ok(int64_t c, mc_fix_fmt_t fmt)
{
    return c >= mc_fix_min_code(fmt) && c <= mc_fix_max_code(fmt);
}

/* The model's budget check of a resize from x_fmt to r_fmt (_resize). */
static int mc_fix_vec_budget_ok(mc_fix_fmt_t x_fmt, mc_fix_fmt_t r_fmt)
{
    if (mc_fix_width(x_fmt) > MC_FIX_BUDGET_BITS || mc_fix_width(r_fmt) > MC_FIX_BUDGET_BITS) {
        return 0;
    }
    if (r_fmt.f > x_fmt.f && (int32_t)x_fmt.s + (int32_t)x_fmt.i + (int32_t)r_fmt.f > MC_FIX_BUDGET_BITS) {
        return 0;
    }
    return 1;
}

static int mc_fix_vec_same_row(const int64_t *x, const int64_t *y)
{
    return x[0] == y[0] && x[1] == y[1] && x[2] == y[2];
}

int32_t mc_fix_vec_run(int32_t op, mc_fix_rnd_t rnd, mc_fix_ovf_t ovf, int64_t n_vec,
                       const int64_t *a, const int64_t *b, const int64_t *n,
                       const int64_t *a_fmt, const int64_t *b_fmt, const int64_t *r_fmt,
                       int64_t *out)
{
    int64_t k;
    int binary = (op == MC_FIX_OP_ADD || op == MC_FIX_OP_SUB || op == MC_FIX_OP_MULT);
    mc_fix_fmt_t af = {0, 0, 0};
    mc_fix_fmt_t bf = {0, 0, 0};
    mc_fix_fmt_t rf = {0, 0, 0};
    int32_t nn = 0;
    int have = 0; /* formats of the previous vector were checked */

    if (op < MC_FIX_OP_RESIZE || op > MC_FIX_OP_SHIFT) {
        return MC_FIX_VEC_BAD_OP;
    }
    if (rnd > MC_FIX_RND_HALF_EVEN || ovf > MC_FIX_OVF_SAT) {
        return MC_FIX_VEC_BAD_MODE;
    }
    if (n_vec < 0 || n_vec > (int64_t)INT32_MAX - 1) {
        return MC_FIX_VEC_BAD_ARGS;
    }
    if (n_vec > 0 && (a == NULL || b == NULL || n == NULL || a_fmt == NULL || b_fmt == NULL ||
                      r_fmt == NULL || out == NULL)) {
        return MC_FIX_VEC_BAD_ARGS;
    }

    for (k = 0; k < n_vec; ++k) {
        const int64_t *ar = a_fmt + 3 * k;
        const int64_t *br = b_fmt + 3 * k;
        const int64_t *rr = r_fmt + 3 * k;
        int32_t refused = (int32_t)(k + 1);
        if (!have || !mc_fix_vec_same_row(ar, ar - 3) || (binary && !mc_fix_vec_same_row(br, br - 3)) ||
            !mc_fix_vec_same_row(rr, rr - 3) || n[k] != n[k - 1]) {
            mc_fix_fmt_t full;
            have = 0;
            /* b_fmt is read for the binary primitives only */
            if (!mc_fix_vec_load_fmt(ar, &af) || (binary && !mc_fix_vec_load_fmt(br, &bf)) ||
                !mc_fix_vec_load_fmt(rr, &rf) || !mc_fix_vec_field_ok(n[k])) {
                return refused;
            }
            nn = (int32_t)n[k];
            switch (op) {
            case MC_FIX_OP_ADD: full = mc_fix_add_fmt(af, bf); break;
            case MC_FIX_OP_SUB: full = mc_fix_sub_fmt(af, bf); break;
            case MC_FIX_OP_MULT: full = mc_fix_mult_fmt(af, bf); break;
            case MC_FIX_OP_NEG: full = mc_fix_neg_fmt(af); break;
            case MC_FIX_OP_ABS: full = mc_fix_abs_fmt(af); break;
            case MC_FIX_OP_SHIFT: full = mc_fix_shift_fmt(af, nn); break;
            default: full = af; break;
            }
            /* the inputs, too, must be codes the primitives can hold */
            if (mc_fix_width(af) > MC_FIX_BUDGET_BITS || (binary && mc_fix_width(bf) > MC_FIX_BUDGET_BITS) ||
                mc_fix_width(full) < 1 || !mc_fix_vec_budget_ok(full, rf)) {
                return refused;
            }
            have = 1;
        }
        if (!mc_fix_vec_code_ok(a[k], af) || (binary && !mc_fix_vec_code_ok(b[k], bf))) {
            return refused;
        }
        switch (op) {
        case MC_FIX_OP_RESIZE: out[k] = mc_fix_resize(a[k], af, rf, rnd, ovf); break;
        case MC_FIX_OP_ROUND: out[k] = mc_fix_round(a[k], af, rf, rnd); break;
        case MC_FIX_OP_SATURATE: out[k] = mc_fix_saturate(a[k], af, rf, ovf); break;
        case MC_FIX_OP_ADD: out[k] = mc_fix_add(a[k], af, b[k], bf, rf, rnd, ovf); break;
        case MC_FIX_OP_SUB: out[k] = mc_fix_sub(a[k], af, b[k], bf, rf, rnd, ovf); break;
        case MC_FIX_OP_MULT: out[k] = mc_fix_mult(a[k], af, b[k], bf, rf, rnd, ovf); break;
        case MC_FIX_OP_NEG: out[k] = mc_fix_neg(a[k], af, rf, rnd, ovf); break;
        case MC_FIX_OP_ABS: out[k] = mc_fix_abs(a[k], af, rf, rnd, ovf); break;
        default: out[k] = mc_fix_shift(a[k], af, nn, rf, rnd, ovf); break;
        }
    }
    return MC_FIX_VEC_OK;
}
