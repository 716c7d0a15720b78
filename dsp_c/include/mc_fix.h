/*
 * mc_fix.h -- fixed-point primitives on integer codes: the C third of mc_fix.
 *
 * The same functions, with the same names, argument order and integer
 * encodings of the modes, exist in Python (firmware_model/mc_fix.py, the
 * reference semantics) and in VHDL (fpga_vhdl/mc_fix_pkg.vhd); the
 * cross-check tests (tests/test_c_mc_fix.py) prove C and Python equal.
 *
 * A format (S, I, F) has S sign bits (0 or 1), I integer bits and F
 * fractional bits; its width is S + I + F and code c means the value
 * c * 2**-F.  What 1.0 means physically (a per-unit base) is said where the
 * format is declared, in the spec.
 *
 * Scaling and overflow (identical paragraph in all three languages):
 *     Every primitive first computes its exact result in a full-precision
 *     format (``mc_fix_*_fmt``), then resizes it to ``r_fmt``: the dropped
 *     fractional bits are rounded by ``rnd`` (FLOOR toward -inf, ZERO toward
 *     zero, HALF_UP ties toward +inf, HALF_EVEN ties to even), then values
 *     outside ``r_fmt`` are saturated (SAT) or wrapped to its width (WRAP).
 *     Rounding and overflow are always passed explicitly, never defaulted.
 *     The full-precision intermediate of every call, and ``r_fmt``, must fit
 *     63 bits (sign included); this is checked from the formats alone, so a call that
 *     passes the check never overflows int64, for any input codes.  Input
 *     codes must be valid codes of their formats.
 *
 * In C the 63-bit budget is guaranteed by the generator/model checks on the
 * formats (C does not re-check at run time).  Format fields must also lie in
 * the int16_t range (any format within the budget that the spec can declare
 * does).
 *
 * Portability (TI C28x as well as the host): fixed-width types only, no
 * float, no malloc, no globals, nothing that depends on the width of `int`
 * (16 bits on the C28x).  Codes are int64_t.  Signed overflow is never
 * relied on: wrapping is done on uint64_t with a mask of width <= 63 (so the
 * masked value fits int64_t), saturation by comparison, left shifts of codes
 * as multiplications by a power of two that the budget keeps in range, and
 * products are formed in int64_t (the budget keeps them in range).  Right
 * shift of a negative value must be arithmetic (floor), as in Python and in
 * VHDL shift_right(signed); this is checked at compile time below.
 *
 * Formats are passed by value: with constant formats every shift count,
 * bound and branch folds at -O2 and a primitive costs a few instructions.
 */
#ifndef MC_FIX_H
#define MC_FIX_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Right shift of a negative int64_t must be floor (arithmetic): -3 >> 1 == -2.
 * C99 leaves it implementation-defined, so refuse to compile otherwise. */
typedef char mc_fix_asr_is_floor_check[((((int64_t)-3) >> 1) == (int64_t)-2) ? 1 : -1];
/* Two's complement int64_t (C99 7.18.1.1 guarantees it for exact-width types). */
typedef char mc_fix_int64_twos_check[(INT64_MIN + INT64_MAX == -1) ? 1 : -1];

/** Fixed-point format (S, I, F); fields as in Python FixFmt. */
typedef struct {
    int16_t s; /**< sign bits: 0 (unsigned) or 1 (signed) */
    int16_t i; /**< integer bits (may be negative) */
    int16_t f; /**< fractional bits (may be negative) */
} mc_fix_fmt_t;

/* Mode codes, identical to Python's Rnd / Ovf IntEnums and the VHDL package.
 * uint_least8_t, not uint8_t: the C28x has 16-bit chars and no exact 8-bit
 * type; on hosts with 8-bit chars uint_least8_t is uint8_t. */
typedef uint_least8_t mc_fix_rnd_t;
typedef uint_least8_t mc_fix_ovf_t;

#define MC_FIX_RND_FLOOR ((mc_fix_rnd_t)0)     /* toward -inf */
#define MC_FIX_RND_ZERO ((mc_fix_rnd_t)1)      /* toward zero */
#define MC_FIX_RND_HALF_UP ((mc_fix_rnd_t)2)   /* nearest, ties toward +inf */
#define MC_FIX_RND_HALF_EVEN ((mc_fix_rnd_t)3) /* nearest, ties to even */

#define MC_FIX_OVF_WRAP ((mc_fix_ovf_t)0) /* wrap to the width of r_fmt */
#define MC_FIX_OVF_SAT ((mc_fix_ovf_t)1)  /* saturate to r_fmt's range */
/* Only these codes are defined (Python raises ValueError on others; here an
 * unknown rnd acts as HALF_EVEN and an unknown ovf as WRAP -- don't pass one). */

/** The widest intermediate any primitive may form, sign bit included. */
#define MC_FIX_BUDGET_BITS 63

/* --- formats ---------------------------------------------------------------- */

/** The format (s, i, f). */
static inline mc_fix_fmt_t mc_fix_fmt(int32_t s, int32_t i, int32_t f)
{
    mc_fix_fmt_t r;
    r.s = (int16_t)s;
    r.i = (int16_t)i;
    r.f = (int16_t)f;
    return r;
}

/** Width S + I + F of a format. */
static inline int32_t mc_fix_width(mc_fix_fmt_t a)
{
    return (int32_t)a.s + (int32_t)a.i + (int32_t)a.f;
}

/** Smallest code of a format (width <= 63). */
static inline int64_t mc_fix_min_code(mc_fix_fmt_t a)
{
    return a.s != 0 ? -((int64_t)1 << ((int32_t)a.i + (int32_t)a.f)) : (int64_t)0;
}

/** Largest code of a format (width <= 63). */
static inline int64_t mc_fix_max_code(mc_fix_fmt_t a)
{
    return (int64_t)(((uint64_t)1 << ((int32_t)a.i + (int32_t)a.f)) - 1u);
}

static inline int32_t mc_fix_impl_max32(int32_t a, int32_t b)
{
    return a > b ? a : b;
}

/* --- full-precision formats (exact results) --------------------------------- */

/** Format that holds a + b exactly. */
static inline mc_fix_fmt_t mc_fix_add_fmt(mc_fix_fmt_t a_fmt, mc_fix_fmt_t b_fmt)
{
    return mc_fix_fmt(mc_fix_impl_max32(a_fmt.s, b_fmt.s), mc_fix_impl_max32(a_fmt.i, b_fmt.i) + 1,
                      mc_fix_impl_max32(a_fmt.f, b_fmt.f));
}

/** Format that holds a - b exactly (always signed). */
static inline mc_fix_fmt_t mc_fix_sub_fmt(mc_fix_fmt_t a_fmt, mc_fix_fmt_t b_fmt)
{
    return mc_fix_fmt(1, mc_fix_impl_max32(a_fmt.i, b_fmt.i) + 1, mc_fix_impl_max32(a_fmt.f, b_fmt.f));
}

/** Format that holds a * b exactly (the extra bit: min * min > 0). */
static inline mc_fix_fmt_t mc_fix_mult_fmt(mc_fix_fmt_t a_fmt, mc_fix_fmt_t b_fmt)
{
    return mc_fix_fmt(mc_fix_impl_max32(a_fmt.s, b_fmt.s),
                      (int32_t)a_fmt.i + (int32_t)b_fmt.i + ((int32_t)a_fmt.s & (int32_t)b_fmt.s),
                      (int32_t)a_fmt.f + (int32_t)b_fmt.f);
}

/** Format that holds -a exactly. */
static inline mc_fix_fmt_t mc_fix_neg_fmt(mc_fix_fmt_t a_fmt)
{
    return mc_fix_fmt(1, (int32_t)a_fmt.i + (int32_t)a_fmt.s, a_fmt.f);
}

/** Format that holds |a| exactly (|min| needs one more bit). */
static inline mc_fix_fmt_t mc_fix_abs_fmt(mc_fix_fmt_t a_fmt)
{
    return mc_fix_fmt(a_fmt.s, (int32_t)a_fmt.i + (int32_t)a_fmt.s, a_fmt.f);
}

/** Format in which the code of a means a * 2**n. */
static inline mc_fix_fmt_t mc_fix_shift_fmt(mc_fix_fmt_t a_fmt, int32_t n)
{
    return mc_fix_fmt(a_fmt.s, (int32_t)a_fmt.i + n, (int32_t)a_fmt.f - n);
}

/* --- helpers ---------------------------------------------------------------- */

/* x * 2**-sh rounded to an integer by rnd (sh >= 1).  |x| < 2**63, so for
 * sh >= 64 the exact quotient lies in (-1/2, 1/2): floor gives 0 or -1 and
 * every other mode gives 0.  HALF_UP is floor + (remainder >= half), which is
 * (x + half) >> sh without forming x + half. */
static inline int64_t mc_fix_impl_round_shift(int64_t x, int32_t sh, mc_fix_rnd_t rnd)
{
    int64_t fl;
    uint64_t rem;
    uint64_t half;
    if (sh > 63) {
        return (rnd == MC_FIX_RND_FLOOR && x < 0) ? (int64_t)-1 : (int64_t)0;
    }
    fl = x >> sh;
    if (rnd == MC_FIX_RND_FLOOR) {
        return fl;
    }
    rem = (uint64_t)x & (((uint64_t)1 << sh) - 1u); /* non-negative remainder */
    if (rnd == MC_FIX_RND_ZERO) {
        return (x < 0 && rem != 0u) ? fl + 1 : fl;
    }
    half = (uint64_t)1 << (sh - 1);
    if (rnd == MC_FIX_RND_HALF_UP) {
        return rem >= half ? fl + 1 : fl;
    }
    /* MC_FIX_RND_HALF_EVEN */
    return (rem > half || (rem == half && ((uint64_t)fl & 1u) != 0u)) ? fl + 1 : fl;
}

/* x limited (SAT) or wrapped (WRAP) to r_fmt (width <= 63). */
static inline int64_t mc_fix_impl_overflow(int64_t x, mc_fix_fmt_t r_fmt, mc_fix_ovf_t ovf)
{
    int64_t lo = mc_fix_min_code(r_fmt);
    if (ovf == MC_FIX_OVF_SAT) {
        int64_t hi = mc_fix_max_code(r_fmt);
        return x < lo ? lo : (x > hi ? hi : x);
    } else {
        /* (x - lo) mod 2**width + lo, computed on uint64_t; the masked value
         * is below 2**63 so it converts back to int64_t exactly. */
        uint64_t mask = ((uint64_t)1 << mc_fix_width(r_fmt)) - 1u;
        uint64_t u = ((uint64_t)x - (uint64_t)lo) & mask;
        return (int64_t)u + lo;
    }
}

/* x (in x_fmt) rounded to r_fmt.f fractional bits, then overflow-handled. */
static inline int64_t mc_fix_impl_resize(int64_t x, mc_fix_fmt_t x_fmt, mc_fix_fmt_t r_fmt,
                                         mc_fix_rnd_t rnd, mc_fix_ovf_t ovf)
{
    int32_t sh = (int32_t)x_fmt.f - (int32_t)r_fmt.f;
    if (sh > 0) {
        x = mc_fix_impl_round_shift(x, sh, rnd);
    } else if (sh < 0) {
        /* (x_fmt.s, x_fmt.i, r_fmt.f) fits 63 bits: -sh <= 62, no overflow */
        x = x * ((int64_t)1 << -sh);
    }
    return mc_fix_impl_overflow(x, r_fmt, ovf);
}

/* Exact code of x with f fractional bits (f >= x_fmt.f). */
static inline int64_t mc_fix_impl_align(int64_t x, mc_fix_fmt_t x_fmt, int32_t f)
{
    int32_t sh = f - (int32_t)x_fmt.f;
    return sh > 0 ? x * ((int64_t)1 << sh) : x;
}

/* --- the primitives ----------------------------------------------------------- */

/** a converted to r_fmt: rounded by rnd, then ovf. */
static inline int64_t mc_fix_resize(int64_t a, mc_fix_fmt_t a_fmt, mc_fix_fmt_t r_fmt,
                                    mc_fix_rnd_t rnd, mc_fix_ovf_t ovf)
{
    return mc_fix_impl_resize(a, a_fmt, r_fmt, rnd, ovf);
}

/** a rounded to r_fmt.f fractional bits; the integer part wraps to r_fmt (use
 * an r_fmt one integer bit wider than a_fmt when a carry out of the rounding
 * must be kept). */
static inline int64_t mc_fix_round(int64_t a, mc_fix_fmt_t a_fmt, mc_fix_fmt_t r_fmt,
                                   mc_fix_rnd_t rnd)
{
    return mc_fix_impl_resize(a, a_fmt, r_fmt, rnd, MC_FIX_OVF_WRAP);
}

/** a limited (SAT) or wrapped (WRAP) to r_fmt; fractional bits that r_fmt
 * drops are floored. */
static inline int64_t mc_fix_saturate(int64_t a, mc_fix_fmt_t a_fmt, mc_fix_fmt_t r_fmt,
                                      mc_fix_ovf_t ovf)
{
    return mc_fix_impl_resize(a, a_fmt, r_fmt, MC_FIX_RND_FLOOR, ovf);
}

/** a + b in r_fmt. */
static inline int64_t mc_fix_add(int64_t a, mc_fix_fmt_t a_fmt, int64_t b, mc_fix_fmt_t b_fmt,
                                 mc_fix_fmt_t r_fmt, mc_fix_rnd_t rnd, mc_fix_ovf_t ovf)
{
    mc_fix_fmt_t full = mc_fix_add_fmt(a_fmt, b_fmt);
    int64_t x = mc_fix_impl_align(a, a_fmt, full.f) + mc_fix_impl_align(b, b_fmt, full.f);
    return mc_fix_impl_resize(x, full, r_fmt, rnd, ovf);
}

/** a - b in r_fmt. */
static inline int64_t mc_fix_sub(int64_t a, mc_fix_fmt_t a_fmt, int64_t b, mc_fix_fmt_t b_fmt,
                                 mc_fix_fmt_t r_fmt, mc_fix_rnd_t rnd, mc_fix_ovf_t ovf)
{
    mc_fix_fmt_t full = mc_fix_sub_fmt(a_fmt, b_fmt);
    int64_t x = mc_fix_impl_align(a, a_fmt, full.f) - mc_fix_impl_align(b, b_fmt, full.f);
    return mc_fix_impl_resize(x, full, r_fmt, rnd, ovf);
}

/** a * b in r_fmt. */
static inline int64_t mc_fix_mult(int64_t a, mc_fix_fmt_t a_fmt, int64_t b, mc_fix_fmt_t b_fmt,
                                  mc_fix_fmt_t r_fmt, mc_fix_rnd_t rnd, mc_fix_ovf_t ovf)
{
    return mc_fix_impl_resize(a * b, mc_fix_mult_fmt(a_fmt, b_fmt), r_fmt, rnd, ovf);
}

/** -a in r_fmt. */
static inline int64_t mc_fix_neg(int64_t a, mc_fix_fmt_t a_fmt, mc_fix_fmt_t r_fmt,
                                 mc_fix_rnd_t rnd, mc_fix_ovf_t ovf)
{
    return mc_fix_impl_resize(-a, mc_fix_neg_fmt(a_fmt), r_fmt, rnd, ovf);
}

/** |a| in r_fmt. */
static inline int64_t mc_fix_abs(int64_t a, mc_fix_fmt_t a_fmt, mc_fix_fmt_t r_fmt,
                                 mc_fix_rnd_t rnd, mc_fix_ovf_t ovf)
{
    return mc_fix_impl_resize(a < 0 ? -a : a, mc_fix_abs_fmt(a_fmt), r_fmt, rnd, ovf);
}

/** a * 2**n in r_fmt (n may be negative). */
static inline int64_t mc_fix_shift(int64_t a, mc_fix_fmt_t a_fmt, int32_t n, mc_fix_fmt_t r_fmt,
                                   mc_fix_rnd_t rnd, mc_fix_ovf_t ovf)
{
    return mc_fix_impl_resize(a, mc_fix_shift_fmt(a_fmt, n), r_fmt, rnd, ovf);
}

#ifdef __cplusplus
}
#endif

#endif /* MC_FIX_H */
