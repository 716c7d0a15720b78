"""Bit-exact tests of ``firmware_model.mc_fix`` against independent oracles.

Oracles
-------
1. ``o_*`` below: written from the definitions with Python ints and
   ``fractions.Fraction`` only (no mc_fix helper is used): the exact real value
   of each code, the exact real result of the operation, rounding of that
   rational to the result LSB by the mode's definition, then a saturation
   clamp or a two's-complement wrap to the result width.
2. apytypes (exact at any width), mode mapping established in
   ``test_apytypes_mode_mapping``:
       FLOOR -> TRN (= TO_NEG)       ZERO      -> TRN_ZERO (= TO_ZERO)
       HALF_UP -> RND (= TIES_POS)   HALF_EVEN -> RND_CONV (= TIES_EVEN)
       WRAP -> OverflowMode.WRAP     SAT       -> OverflowMode.SAT
   apytypes has no unsigned format: unsigned inputs are held exactly in a
   signed format one bit wider; unsigned results are not compared with it.
3. fxpmath, mapping established in ``test_fxpmath_mode_mapping``:
       FLOOR -> 'floor'   ZERO -> 'trunc' (also 'fix')   HALF_EVEN -> 'around'
       HALF_UP -> (none: fxpmath has no ties-toward-+inf mode)
       WRAP -> 'wrap'     SAT -> 'saturate'
   Only used where every format involved is <= 53 bits; above that fxpmath
   re-quantises through float64 (``test_fxpmath_float64_trap_...``).

Tests named ``test_model_bug_*`` pin defects once found in the model (wide
rounding past int64, scalar wrap warnings, quantise without a budget check):
regression tests, each with the case that failed.
"""

from __future__ import annotations

import math
import operator
import random
import warnings
import zlib
from fractions import Fraction

import numpy as np
import pytest
from apytypes import APyFixedArray, OverflowMode, QuantizationMode
from fxpmath import Fxp

from firmware_model import mc_fix
from firmware_model.mc_fix import BUDGET_BITS, FixBudgetError, FixFmt, Ovf, Rnd

F = FixFmt
RNDS = list(Rnd)
OVFS = list(Ovf)
MODES = [(r, o) for r in RNDS for o in OVFS]
MODE_IDS = [f"{r.name}-{o.name}" for r, o in MODES]


# =============================================================================
# Oracle 1: Fraction / int, from the definitions
# =============================================================================


def o_width(fmt: FixFmt) -> int:
    return fmt.s + fmt.i + fmt.f


def o_range(fmt: FixFmt) -> tuple[int, int]:
    """Smallest and largest code of a two's-complement / unsigned word."""
    w = o_width(fmt)
    if fmt.s:
        return -(2 ** (w - 1)), 2 ** (w - 1) - 1
    return 0, 2**w - 1


def o_codes(fmt: FixFmt) -> list[int]:
    lo, hi = o_range(fmt)
    return list(range(lo, hi + 1))


def o_value(code: int, fmt: FixFmt) -> Fraction:
    """Exact real value of ``code``: code * 2**-F."""
    return Fraction(int(code)) * Fraction(2) ** (-fmt.f)


def o_round(v: Fraction, f: int, rnd: Rnd) -> int:
    """The integer ``q`` with ``q * 2**-f`` the rounding of ``v`` by ``rnd``.

    ``v * 2**f = n / d`` exactly (d > 0); ``down = floor(n / d)`` and the
    exact remainder ``rem / d`` in [0, 1) decide the mode."""
    n, d = v.numerator, v.denominator
    if f >= 0:
        n *= 2**f
    else:
        d *= 2 ** (-f)
    down, rem = divmod(n, d)  # Python floor division: rem in [0, d)
    if rem == 0:
        return down
    up = down + 1
    if rnd is Rnd.FLOOR:
        return down
    if rnd is Rnd.ZERO:
        return down if n > 0 else up
    if 2 * rem < d:  # nearer to down
        return down
    if 2 * rem > d:  # nearer to up
        return up
    if rnd is Rnd.HALF_UP:  # exact tie
        return up
    if rnd is Rnd.HALF_EVEN:
        return down if down % 2 == 0 else up
    raise AssertionError(rnd)


def o_fit(q: int, fmt: FixFmt, ovf: Ovf) -> int:
    """Clamp (SAT) or keep the low ``width`` bits, reinterpreted (WRAP)."""
    lo, hi = o_range(fmt)
    if ovf is Ovf.SAT:
        return min(max(q, lo), hi)
    w = o_width(fmt)
    low = q % (2**w)  # Python %: the low w bits, non-negative
    if fmt.s and low >= 2 ** (w - 1):
        low -= 2**w
    return low


def o_result(v: Fraction, r: FixFmt, rnd: Rnd, ovf: Ovf) -> int:
    return o_fit(o_round(v, r.f, rnd), r, ovf)


EXACT_BIN = {"add": operator.add, "sub": operator.sub, "mult": operator.mul}
EXACT_UN = {"resize": lambda x: x, "neg": operator.neg, "abs": abs}


def o_shift(x: Fraction, n: int) -> Fraction:
    return x * Fraction(2) ** n


# Model entry points by name (binary and unary, full rnd/ovf signature).
MODEL_BIN = {"add": mc_fix.mc_fix_add, "sub": mc_fix.mc_fix_sub, "mult": mc_fix.mc_fix_mult}
MODEL_UN = {"resize": mc_fix.mc_fix_resize, "neg": mc_fix.mc_fix_neg, "abs": mc_fix.mc_fix_abs}


def assert_codes(got, exp, what: str, inputs=None) -> None:
    """Exact equality of two code arrays, with the first mismatches listed."""
    got = np.asarray(got)
    exp = np.asarray(exp)
    assert got.shape == exp.shape, f"{what}: shape {got.shape} != {exp.shape}"
    bad = np.flatnonzero(got.astype(object).ravel() != exp.astype(object).ravel())
    if bad.size:
        lines = []
        for k in bad[:6]:
            idx = np.unravel_index(k, got.shape)
            ins = "" if inputs is None else " inputs " + str(tuple(int(np.asarray(x)[idx]) for x in inputs))
            lines.append(f"  at {idx}{ins}: model {int(got[idx])} oracle {int(exp[idx])}")
        raise AssertionError(f"{what}: {bad.size} of {got.size} differ\n" + "\n".join(lines))


def assert_array_out(got, shape) -> None:
    assert isinstance(got, np.ndarray), type(got)
    assert got.dtype == np.int64, got.dtype
    assert got.shape == shape, (got.shape, shape)


def assert_scalar_out(got) -> None:
    assert type(got) is int, type(got)


def corner_codes(fmt: FixFmt) -> list[int]:
    lo, hi = o_range(fmt)
    return sorted({lo, hi, min(max(1, lo), hi), min(max(-1, lo), hi)})


# =============================================================================
# Exhaustive checks over small formats
# =============================================================================

#: Input formats, widths 1..5, signed and unsigned, negative I and negative F.
IN_FMTS = [
    F(1, 0, 0),  # 1 bit signed: codes -1, 0
    F(0, 1, 0),  # 1 bit unsigned
    F(1, 3, -2),  # negative F, signed (codes step 4)
    F(0, -1, 3),  # negative I, unsigned (values < 1/4)
    F(1, -2, 4),  # negative I, signed
    F(0, 4, -1),  # negative F, unsigned
    F(1, 2, 1),
    F(0, 3, 1),
    F(1, 1, 3),
    F(0, 2, 3),
]

#: Result formats: narrower and wider than the full-precision formats of all
#: the input combinations (those have I in -3..9, F in -2..8) in both I and F.
R_FMTS = [
    F(1, 0, 0),
    F(0, 1, 0),
    F(1, 1, 1),
    F(0, 2, 1),
    F(1, -1, 3),
    F(0, -2, 4),
    F(1, 3, -1),
    F(0, 4, -2),
    F(1, 2, 2),
    F(1, 4, 4),
    F(1, 9, 9),
    F(0, 9, 9),
]

SHIFTS = list(range(-4, 5))

_exact_cache: dict = {}
_round_cache: dict = {}


def _bin_exact(op, af, bf):
    """Meshgrid of input codes and the exact results (flat list of Fractions)."""
    key = (op, af, bf)
    if key not in _exact_cache:
        A, B = np.meshgrid(np.array(o_codes(af), dtype=np.int64), np.array(o_codes(bf), dtype=np.int64), indexing="ij")
        va = [o_value(c, af) for c in o_codes(af)]
        vb = [o_value(c, bf) for c in o_codes(bf)]
        fn = EXACT_BIN[op]
        vals = [fn(x, y) for x in va for y in vb]
        _exact_cache[key] = (A, B, vals)
    return _exact_cache[key]


def _rounded(key, vals, f, rnd):
    k = (key, f, rnd)
    if k not in _round_cache:
        _round_cache[k] = [o_round(v, f, rnd) for v in vals]
    return _round_cache[k]


@pytest.mark.parametrize("rnd,ovf", MODES, ids=MODE_IDS)
@pytest.mark.parametrize("op", ["add", "sub", "mult"])
def test_binary_exhaustive(op, rnd, ovf):
    fn = MODEL_BIN[op]
    n_checked = 0
    for af in IN_FMTS:
        for bf in IN_FMTS:
            A, B, vals = _bin_exact(op, af, bf)
            for r in R_FMTS:
                q = _rounded((op, af, bf), vals, r.f, rnd)
                exp = np.array([o_fit(x, r, ovf) for x in q], dtype=np.int64).reshape(A.shape)
                what = f"mc_fix_{op} a{af} b{bf} -> r{r} {rnd.name} {ovf.name}"
                A0, B0 = A.copy(), B.copy()
                got = fn(A, af, B, bf, r, rnd, ovf)
                assert_array_out(got, A.shape)
                assert np.array_equal(A, A0) and np.array_equal(B, B0), what + ": inputs modified"
                assert_codes(got, exp, what, (A, B))
                n_checked += A.size
                # scalar path: Python ints in -> Python int out, same value
                for a in corner_codes(af):
                    for b in corner_codes(bf):
                        s = fn(a, af, b, bf, r, rnd, ovf)
                        assert_scalar_out(s)
                        assert s == o_result(EXACT_BIN[op](o_value(a, af), o_value(b, bf)), r, rnd, ovf), (what, a, b)
    assert n_checked == len(R_FMTS) * sum(len(o_codes(x)) for x in IN_FMTS) ** 2


@pytest.mark.parametrize("rnd,ovf", MODES, ids=MODE_IDS)
@pytest.mark.parametrize("op", ["resize", "neg", "abs"])
def test_unary_exhaustive(op, rnd, ovf):
    fn = MODEL_UN[op]
    for af in IN_FMTS:
        A = np.array(o_codes(af), dtype=np.int64)
        vals = [EXACT_UN[op](o_value(c, af)) for c in o_codes(af)]
        for r in R_FMTS:
            exp = np.array([o_result(v, r, rnd, ovf) for v in vals], dtype=np.int64)
            what = f"mc_fix_{op} a{af} -> r{r} {rnd.name} {ovf.name}"
            got = fn(A, af, r, rnd, ovf)
            assert_array_out(got, A.shape)
            assert np.array_equal(A, o_codes(af)), what + ": input modified"
            assert_codes(got, exp, what, (A,))
            for k, a in enumerate(o_codes(af)):
                s = fn(a, af, r, rnd, ovf)
                assert_scalar_out(s)
                assert s == exp[k], (what, a)


@pytest.mark.parametrize("rnd,ovf", MODES, ids=MODE_IDS)
def test_shift_exhaustive(rnd, ovf):
    for af in IN_FMTS:
        A = np.array(o_codes(af), dtype=np.int64)
        for n in SHIFTS:
            vals = [o_shift(o_value(c, af), n) for c in o_codes(af)]
            for r in R_FMTS:
                exp = np.array([o_result(v, r, rnd, ovf) for v in vals], dtype=np.int64)
                what = f"mc_fix_shift a{af} n={n} -> r{r} {rnd.name} {ovf.name}"
                got = mc_fix.mc_fix_shift(A, af, n, r, rnd, ovf)
                assert_array_out(got, A.shape)
                assert np.array_equal(A, o_codes(af)), what + ": input modified"
                assert_codes(got, exp, what, (A,))
                for a in corner_codes(af):
                    s = mc_fix.mc_fix_shift(a, af, n, r, rnd, ovf)
                    assert_scalar_out(s)
                    assert s == o_result(o_shift(o_value(a, af), n), r, rnd, ovf), (what, a)


@pytest.mark.parametrize("rnd", RNDS, ids=[r.name for r in RNDS])
def test_round_exhaustive(rnd):
    """mc_fix_round = rounding by ``rnd``, then the integer part wraps."""
    for af in IN_FMTS:
        A = np.array(o_codes(af), dtype=np.int64)
        for r in R_FMTS:
            exp = np.array([o_result(o_value(c, af), r, rnd, Ovf.WRAP) for c in o_codes(af)], dtype=np.int64)
            got = mc_fix.mc_fix_round(A, af, r, rnd)
            assert_array_out(got, A.shape)
            assert_codes(got, exp, f"mc_fix_round a{af} -> r{r} {rnd.name}", (A,))
            for k, a in enumerate(o_codes(af)):
                s = mc_fix.mc_fix_round(a, af, r, rnd)
                assert_scalar_out(s)
                assert s == exp[k]


@pytest.mark.parametrize("ovf", OVFS, ids=[o.name for o in OVFS])
def test_saturate_exhaustive(ovf):
    """mc_fix_saturate = dropped fractional bits floored, then SAT / WRAP."""
    for af in IN_FMTS:
        A = np.array(o_codes(af), dtype=np.int64)
        for r in R_FMTS:
            exp = np.array([o_result(o_value(c, af), r, Rnd.FLOOR, ovf) for c in o_codes(af)], dtype=np.int64)
            got = mc_fix.mc_fix_saturate(A, af, r, ovf)
            assert_array_out(got, A.shape)
            assert_codes(got, exp, f"mc_fix_saturate a{af} -> r{r} {ovf.name}", (A,))
            for k, a in enumerate(o_codes(af)):
                s = mc_fix.mc_fix_saturate(a, af, r, ovf)
                assert_scalar_out(s)
                assert s == exp[k]


def test_full_precision_formats_hold_every_exact_result():
    """``mc_fix_*_fmt`` really are exact: every exact result is one of their codes."""

    def holds(v: Fraction, fmt: FixFmt) -> bool:
        x = v * Fraction(2) ** fmt.f
        lo, hi = o_range(fmt)
        return x.denominator == 1 and lo <= x.numerator <= hi

    fmt_fns = {"add": mc_fix.mc_fix_add_fmt, "sub": mc_fix.mc_fix_sub_fmt, "mult": mc_fix.mc_fix_mult_fmt}
    for op, fmt_fn in fmt_fns.items():
        for af in IN_FMTS:
            for bf in IN_FMTS:
                full = fmt_fn(af, bf)
                _, _, vals = _bin_exact(op, af, bf)
                assert all(holds(v, full) for v in vals), (op, af, bf, full)
    for af in IN_FMTS:
        vals = [o_value(c, af) for c in o_codes(af)]
        assert all(holds(-v, mc_fix.mc_fix_neg_fmt(af)) for v in vals), af
        assert all(holds(abs(v), mc_fix.mc_fix_abs_fmt(af)) for v in vals), af
        for n in SHIFTS:
            assert all(holds(o_shift(v, n), mc_fix.mc_fix_shift_fmt(af, n)) for v in vals), (af, n)
    # the extra bit of signed x signed is needed: min * min
    a = F(1, 2, 1)
    lo, _ = o_range(a)
    assert holds(o_value(lo, a) ** 2, mc_fix.mc_fix_mult_fmt(a, a))
    assert not holds(o_value(lo, a) ** 2, F(1, 4, 2))


def test_mixed_scalar_and_array_arguments():
    a_fmt, b_fmt, r = F(1, 2, 1), F(0, 3, 1), F(1, 2, 0)
    B = np.array(o_codes(b_fmt), dtype=np.int64).reshape(4, 4)
    for rnd, ovf in MODES:
        got = mc_fix.mc_fix_mult(-5, a_fmt, B, b_fmt, r, rnd, ovf)
        assert_array_out(got, B.shape)
        exp = [[o_result(o_value(-5, a_fmt) * o_value(b, b_fmt), r, rnd, ovf) for b in row] for row in B.tolist()]
        assert_codes(got, np.array(exp), "mult scalar*array")
        # numpy int64 scalars count as scalars
        s = mc_fix.mc_fix_add(np.int64(-5), a_fmt, np.int64(7), b_fmt, r, rnd, ovf)
        assert_scalar_out(s)
        assert s == o_result(o_value(-5, a_fmt) + o_value(7, b_fmt), r, rnd, ovf)


def test_inputs_never_modified_nor_aliased_by_the_result():
    """Array arguments are left alone and the result is a fresh array, for every
    primitive and mode, also when nothing needs rounding or shifting."""
    a_fmt = F(1, 3, 2)
    A = np.array(o_codes(a_fmt), dtype=np.int64)
    B = A[::-1].copy()
    calls = []
    for rnd, ovf in MODES:
        for r in (a_fmt, F(1, 3, 0), F(1, 5, 4), F(1, 1, 2)):
            calls += [
                ("resize", lambda r=r, rnd=rnd, ovf=ovf: mc_fix.mc_fix_resize(A, a_fmt, r, rnd, ovf)),
                ("round", lambda r=r, rnd=rnd: mc_fix.mc_fix_round(A, a_fmt, r, rnd)),
                ("saturate", lambda r=r, ovf=ovf: mc_fix.mc_fix_saturate(A, a_fmt, r, ovf)),
                ("neg", lambda r=r, rnd=rnd, ovf=ovf: mc_fix.mc_fix_neg(A, a_fmt, r, rnd, ovf)),
                ("abs", lambda r=r, rnd=rnd, ovf=ovf: mc_fix.mc_fix_abs(A, a_fmt, r, rnd, ovf)),
                ("shift0", lambda r=r, rnd=rnd, ovf=ovf: mc_fix.mc_fix_shift(A, a_fmt, 0, r, rnd, ovf)),
                ("shift", lambda r=r, rnd=rnd, ovf=ovf: mc_fix.mc_fix_shift(A, a_fmt, -1, r, rnd, ovf)),
                ("add", lambda r=r, rnd=rnd, ovf=ovf: mc_fix.mc_fix_add(A, a_fmt, B, a_fmt, r, rnd, ovf)),
                ("sub", lambda r=r, rnd=rnd, ovf=ovf: mc_fix.mc_fix_sub(A, a_fmt, B, a_fmt, r, rnd, ovf)),
                ("mult", lambda r=r, rnd=rnd, ovf=ovf: mc_fix.mc_fix_mult(A, a_fmt, B, a_fmt, r, rnd, ovf)),
            ]
    A0, B0 = A.copy(), B.copy()
    for name, call in calls:
        got = call()
        assert np.array_equal(A, A0) and np.array_equal(B, B0), name
        assert not np.shares_memory(got, A) and not np.shares_memory(got, B), name
        got[...] = 12345  # writing to the result leaves the inputs alone
        assert np.array_equal(A, A0) and np.array_equal(B, B0), name


def test_to_real_exact_on_small_and_q31_formats():
    for fmt in IN_FMTS + R_FMTS:
        codes = o_codes(fmt)[:4096]
        got = mc_fix.mc_fix_to_real(np.array(codes, dtype=np.int64), fmt)
        assert got.dtype == np.float64
        assert [Fraction(float(x)) for x in got] == [o_value(c, fmt) for c in codes]
    rng = random.Random(7)
    q31 = F(1, 0, 31)
    codes = [rng.randrange(-(2**31), 2**31) for _ in range(500)] + [-(2**31), 2**31 - 1]
    got = mc_fix.mc_fix_to_real(np.array(codes, dtype=np.int64), q31)
    assert [Fraction(float(x)) for x in got] == [o_value(c, q31) for c in codes]


# =============================================================================
# Wide formats: apytypes as a second exact oracle (and the Fraction oracle)
# =============================================================================

APY_Q = {
    Rnd.FLOOR: QuantizationMode.TRN,
    Rnd.ZERO: QuantizationMode.TRN_ZERO,
    Rnd.HALF_UP: QuantizationMode.RND,
    Rnd.HALF_EVEN: QuantizationMode.RND_CONV,
}
APY_O = {Ovf.WRAP: OverflowMode.WRAP, Ovf.SAT: OverflowMode.SAT}

#: (value in LSBs of the result, FLOOR, ZERO, HALF_UP, HALF_EVEN), worked by hand.
TIE_TABLE = [
    (Fraction(1, 2), 0, 0, 1, 0),
    (Fraction(-1, 2), -1, 0, 0, 0),
    (Fraction(3, 2), 1, 1, 2, 2),
    (Fraction(-3, 2), -2, -1, -1, -2),
    (Fraction(5, 2), 2, 2, 3, 2),
    (Fraction(-5, 2), -3, -2, -2, -2),
    (Fraction(9, 4), 2, 2, 2, 2),
    (Fraction(-9, 4), -3, -2, -2, -2),
    (Fraction(11, 4), 2, 2, 3, 3),
    (Fraction(-11, 4), -3, -2, -3, -3),
    (Fraction(3), 3, 3, 3, 3),
    (Fraction(-3), -3, -3, -3, -3),
]


def test_fraction_oracle_rounding_table():
    """The oracle itself against hand-worked values."""
    for v, *exp in TIE_TABLE:
        assert [o_round(v, 0, r) for r in RNDS] == exp, v
    # wrap / saturate by hand
    assert o_fit(8, F(1, 3, 0), Ovf.WRAP) == -8
    assert o_fit(-9, F(1, 3, 0), Ovf.WRAP) == 7
    assert o_fit(16, F(0, 4, 0), Ovf.WRAP) == 0
    assert o_fit(-1, F(0, 4, 0), Ovf.WRAP) == 15
    assert o_fit(40000, F(1, 15, 0), Ovf.WRAP) == 40000 - 65536
    assert o_fit(40000, F(1, 15, 0), Ovf.SAT) == 32767
    assert o_fit(-1, F(0, 4, 0), Ovf.SAT) == 0


def apy_array(codes, fmt: FixFmt) -> APyFixedArray:
    """Codes of ``fmt`` as apytypes (signed; int_bits counts the sign bit, so an
    unsigned (0,I,F) is held exactly in the signed (I+1, F))."""
    return APyFixedArray([int(c) for c in codes], int_bits=fmt.i + 1, frac_bits=fmt.f)


def apy_codes(x: APyFixedArray, r: FixFmt) -> list[int]:
    assert r.s == 1 and x.int_bits == r.i + 1 and x.frac_bits == r.f
    w = o_width(r)
    return [b - 2**w if b >= 2 ** (w - 1) else b for b in x.to_bits()]


def apy_cast(x, r: FixFmt, rnd: Rnd, ovf: Ovf):
    return x.cast(int_bits=r.i + 1, frac_bits=r.f, quantization=APY_Q[rnd], overflow=APY_O[ovf])


def test_apytypes_mode_mapping():
    """Which apytypes quantisation modes are FLOOR / ZERO / HALF_UP / HALF_EVEN."""
    # documented aliases (same value; the nanobind enum does not compare them equal)
    assert QuantizationMode.TRN.value == QuantizationMode.TO_NEG.value
    assert QuantizationMode.TRN_ZERO.value == QuantizationMode.TO_ZERO.value
    assert QuantizationMode.RND.value == QuantizationMode.TIES_POS.value
    assert QuantizationMode.RND_CONV.value == QuantizationMode.TIES_EVEN.value
    fmt = F(1, 6, 2)  # values in quarter LSBs of the (1,6,0) result
    r = F(1, 6, 0)
    for v, *exp in TIE_TABLE:
        x = apy_array([int(v * 4)], fmt)
        got = [apy_codes(apy_cast(x, r, rnd, Ovf.SAT), r)[0] for rnd in RNDS]
        assert got == exp, (v, got)
        assert [mc_fix.mc_fix_resize(int(v * 4), fmt, r, rnd, Ovf.SAT) for rnd in RNDS] == exp
    # these differ: TRN is not toward zero, RND is not away from zero / not even
    x = apy_array([-10], fmt)  # -2.5
    assert apy_codes(apy_cast(x, r, Rnd.FLOOR, Ovf.SAT), r) == [-3]
    assert apy_codes(x.cast(int_bits=7, frac_bits=0, quantization=QuantizationMode.RND_INF), r) == [-3]
    # overflow: WRAP is two's complement, SAT clamps, quantisation happens first
    x = apy_array([255], F(1, 7, 1))  # 127.5 -> HALF_UP 128 -> wraps to -128 / clamps to 127
    r8 = F(1, 7, 0)
    assert apy_codes(apy_cast(x, r8, Rnd.HALF_UP, Ovf.WRAP), r8) == [-128]
    assert apy_codes(apy_cast(x, r8, Rnd.HALF_UP, Ovf.SAT), r8) == [127]
    assert apy_codes(apy_cast(x, r8, Rnd.FLOOR, Ovf.WRAP), r8) == [127]


def sample_codes(fmt: FixFmt, n: int, rng: random.Random, sh: int | None = None) -> list[int]:
    """Extremes, uniform codes and (when ``sh`` is given) codes whose low ``sh``
    bits sit at or next to one half."""
    lo, hi = o_range(fmt)
    out = [c for c in (lo, lo + 1, -1, 0, 1, hi - 1, hi) if lo <= c <= hi]
    while len(out) < n:
        if sh is not None and sh >= 1 and rng.random() < 0.5:
            c = (rng.randrange(lo, hi + 1) >> sh << sh) + 2 ** (sh - 1) + rng.choice((-1, 0, 0, 1))
            if lo <= c <= hi:
                out.append(c)
        else:
            out.append(rng.randrange(lo, hi + 1))
    return out


def sample_pairs(op, af, bf, sh, n, rng):
    """Code pairs: extremes x extremes, uniform, and pairs whose exact result has
    its ``sh`` dropped bits at or next to one half (the hard cases)."""
    ea = sample_codes(af, 0, rng)
    eb = sample_codes(bf, 0, rng)
    A = [a for a in ea for _ in eb]
    B = [b for _ in ea for b in eb]
    alo, ahi = o_range(af)
    blo, bhi = o_range(bf)
    full_f = max(af.f, bf.f) if op in ("add", "sub") else af.f + bf.f
    while len(A) < n:
        a = rng.randrange(alo, ahi + 1)
        b = rng.randrange(blo, bhi + 1)
        if sh >= 1 and rng.random() < 0.6:
            m = 2**sh
            t = (2 ** (sh - 1) + rng.choice((-1, 0, 0, 1))) % m  # target dropped bits
            if op == "mult":
                a |= 1
                if a > ahi:
                    a -= 2
                low = t * pow(a, -1, m) % m
            elif af.f == bf.f == full_f:
                low = (t - a) % m if op == "add" else (a - t) % m
            else:
                low = None
            if low is not None:
                ks = ((blo - low + m - 1) // m, (bhi - low) // m)
                if ks[0] > ks[1]:
                    continue
                b = low + m * rng.randint(*ks)
        A.append(a)
        B.append(b)
    return A, B


#: (op, a_fmt, b_fmt, result formats).  Full-precision widths up to 63 bits.
WIDE_BINARY = [
    ("mult", F(1, 0, 31), F(1, 0, 30), [F(1, 0, 31), F(1, 1, 30), F(1, 0, 15), F(1, -5, 40), F(1, 1, 61)]),
    ("mult", F(1, 0, 15), F(1, 0, 15), [F(1, 0, 15), F(1, 0, 31), F(1, -3, 20)]),
    ("mult", F(1, 15, 16), F(1, 15, 15), [F(1, 31, 31), F(1, 15, 16), F(1, 20, 0), F(1, 40, -10)]),
    ("mult", F(0, 31, 0), F(1, 31, 0), [F(1, 62, 0), F(1, 30, 0), F(1, 50, -12)]),
    ("mult", F(0, 20, 11), F(0, 16, 15), [F(1, 20, 20), F(1, 36, 0)]),
    ("mult", F(1, -10, 40), F(1, 5, 16), [F(1, 3, 40), F(1, -4, 58), F(1, -4, 30)]),
    ("add", F(1, 0, 61), F(1, 0, 61), [F(1, 0, 30), F(1, 1, 60), F(1, 1, 0), F(1, 1, 61)]),
    ("add", F(1, 40, 21), F(1, 10, 21), [F(1, 41, 21), F(1, 30, 10), F(1, 40, 0)]),
    ("add", F(1, 20, 30), F(0, 30, 2), [F(1, 31, 0), F(1, 25, 20)]),
    ("sub", F(1, 0, 61), F(1, 0, 61), [F(1, 0, 30), F(1, 1, 60), F(1, 1, 0)]),
    ("sub", F(0, 40, 21), F(0, 30, 21), [F(1, 41, 21), F(1, 30, 5)]),
    ("sub", F(1, 20, 30), F(1, 5, 40), [F(1, 21, 20), F(1, 10, 30)]),
]

WIDE_UNARY = [
    ("resize", F(1, 20, 42), 0, [F(1, 10, 20), F(1, 30, 0), F(1, 20, 21), F(1, 0, 42)]),
    ("resize", F(1, 0, 62), 0, [F(1, 0, 31), F(1, 1, 0), F(1, 0, 15)]),
    ("neg", F(1, 61, 0), 0, [F(1, 61, 0), F(1, 62, 0), F(1, 40, -10)]),
    ("neg", F(1, 30, 31), 0, [F(1, 30, 31), F(1, 30, 10), F(1, 31, 0)]),
    ("abs", F(1, 61, 0), 0, [F(1, 61, 0), F(1, 62, 0)]),
    ("abs", F(1, 0, 61), 0, [F(1, 0, 61), F(1, 0, 30), F(1, 1, 0)]),
    ("shift", F(1, 40, 22), -30, [F(1, 10, 20), F(1, 10, 52), F(1, 20, 0)]),
    ("shift", F(1, 40, 22), 17, [F(1, 57, 5), F(1, 40, 5), F(1, 30, 0)]),
    ("shift", F(1, 0, 62), 62, [F(1, 62, 0), F(1, 31, 0)]),
]


def _wide_binary_cases():
    for op, af, bf, rs in WIDE_BINARY:
        for r in rs:
            yield pytest.param(op, af, bf, r, id=f"{op}-a{af}-b{bf}-r{r}")


def _wide_unary_cases():
    for op, af, n, rs in WIDE_UNARY:
        for r in rs:
            yield pytest.param(op, af, n, r, id=f"{op}-a{af}-n{n}-r{r}")


@pytest.mark.parametrize("op,af,bf,r", list(_wide_binary_cases()))
def test_wide_binary_vs_apytypes_and_fraction(op, af, bf, r):
    full_f = max(af.f, bf.f) if op in ("add", "sub") else af.f + bf.f
    rng = random.Random(zlib.crc32(f"{op}{af}{bf}{r}".encode()))
    A, B = sample_pairs(op, af, bf, full_f - r.f, 600, rng)
    xa, xb = apy_array(A, af), apy_array(B, bf)
    exact_apy = {"add": xa + xb, "sub": xa - xb, "mult": xa * xb}[op]
    exact = [EXACT_BIN[op](o_value(a, af), o_value(b, bf)) for a, b in zip(A, B)]
    An, Bn = np.array(A, dtype=np.int64), np.array(B, dtype=np.int64)
    for rnd, ovf in MODES:
        what = f"mc_fix_{op} a{af} b{bf} -> r{r} {rnd.name} {ovf.name}"
        got = MODEL_BIN[op](An, af, Bn, bf, r, rnd, ovf)
        assert_array_out(got, An.shape)
        assert_codes(
            got, np.array(apy_codes(apy_cast(exact_apy, r, rnd, ovf), r), dtype=object), what + " vs apytypes", (An, Bn)
        )
        assert_codes(
            got, np.array([o_result(v, r, rnd, ovf) for v in exact], dtype=object), what + " vs Fraction", (An, Bn)
        )
        for a, b in list(zip(A, B))[:60]:
            s = MODEL_BIN[op](a, af, b, bf, r, rnd, ovf)
            assert_scalar_out(s)
            assert s == o_result(EXACT_BIN[op](o_value(a, af), o_value(b, bf)), r, rnd, ovf), (what, a, b)


@pytest.mark.parametrize("op,af,n,r", list(_wide_unary_cases()))
def test_wide_unary_vs_apytypes_and_fraction(op, af, n, r):
    full_f = af.f - n if op == "shift" else af.f
    rng = random.Random(zlib.crc32(f"{op}{af}{n}{r}".encode()))
    A = sample_codes(af, 1500, rng, full_f - r.f)
    xa = apy_array(A, af)
    if op == "shift":
        exact_apy = xa << n if n >= 0 else xa >> -n
        exact = [o_shift(o_value(a, af), n) for a in A]
    else:
        exact_apy = {"resize": xa, "neg": -xa, "abs": abs(xa)}[op]
        exact = [EXACT_UN[op](o_value(a, af)) for a in A]
    An = np.array(A, dtype=np.int64)
    for rnd, ovf in MODES:
        what = f"mc_fix_{op} a{af} n={n} -> r{r} {rnd.name} {ovf.name}"
        if op == "shift":
            got = mc_fix.mc_fix_shift(An, af, n, r, rnd, ovf)
        else:
            got = MODEL_UN[op](An, af, r, rnd, ovf)
        assert_array_out(got, An.shape)
        assert_codes(
            got, np.array(apy_codes(apy_cast(exact_apy, r, rnd, ovf), r), dtype=object), what + " vs apytypes", (An,)
        )
        assert_codes(
            got, np.array([o_result(v, r, rnd, ovf) for v in exact], dtype=object), what + " vs Fraction", (An,)
        )


def test_q31_times_q31_is_over_budget_and_q31_times_q30_is_exact():
    """Signed Q31 x Q31 needs 64 bits (min*min = +1): refused.  The widest legal
    product, Q31 x Q30 (63 bits), rounded to Q31, is exact at near-ties."""
    q31, q30 = F(1, 0, 31), F(1, 0, 30)
    with pytest.raises(FixBudgetError, match=r"mc_fix_mult.*64 bits"):
        mc_fix.mc_fix_mult(0, q31, 0, q31, q31, Rnd.HALF_EVEN, Ovf.SAT)
    rng = random.Random(31)
    A, B = sample_pairs("mult", q31, q30, 30, 5000, rng)
    xa, xb = apy_array(A, q31), apy_array(B, q30)
    An, Bn = np.array(A, dtype=np.int64), np.array(B, dtype=np.int64)
    for rnd in RNDS:
        got = mc_fix.mc_fix_mult(An, q31, Bn, q30, q31, rnd, Ovf.SAT)
        assert_codes(
            got, np.array(apy_codes(apy_cast(xa * xb, q31, rnd, Ovf.SAT), q31), dtype=object), f"Q31xQ30 {rnd.name}"
        )
    # and float64 would not do: the product of codes is not a float64 for most pairs
    assert sum(float(a * b) != a * b for a, b in zip(A, B)) > 1000


# =============================================================================
# fxpmath (<= 53-bit formats only)
# =============================================================================

FXP_RND = {Rnd.FLOOR: "floor", Rnd.ZERO: "trunc", Rnd.HALF_EVEN: "around"}
FXP_OVF = {Ovf.WRAP: "wrap", Ovf.SAT: "saturate"}


def fxp_array(codes, fmt: FixFmt) -> Fxp:
    x = Fxp(None, signed=bool(fmt.s), n_word=fmt.width, n_frac=fmt.f)
    x.set_val(np.asarray(codes, dtype=np.int64), raw=True)
    return x


def fxp_requantise(x: Fxp, r: FixFmt, rnd: Rnd, ovf: Ovf) -> np.ndarray:
    y = Fxp(x, signed=bool(r.s), n_word=r.width, n_frac=r.f, rounding=FXP_RND[rnd], overflow=FXP_OVF[ovf])
    return np.asarray(y.val).astype(object)


def test_fxpmath_mode_mapping():
    """fxpmath rounding names on known values: 'trunc' and 'fix' are toward
    zero, 'floor' is floor, 'around' is half-to-even; none is half-up."""
    vals = [float(v) for v, *_ in TIE_TABLE]
    col = {r: [row[1 + k] for row in TIE_TABLE] for k, r in enumerate(RNDS)}

    def fx(name):
        return [int(Fxp(v, True, 8, 0, rounding=name).val) for v in vals]

    assert fx("floor") == col[Rnd.FLOOR]
    assert fx("trunc") == col[Rnd.ZERO]
    assert fx("fix") == col[Rnd.ZERO]
    assert fx("around") == col[Rnd.HALF_EVEN]
    assert fx("trunc") != col[Rnd.FLOOR]  # the trap: 'trunc' is not floor
    assert all(fx(name) != col[Rnd.HALF_UP] for name in ("floor", "trunc", "fix", "around", "ceil"))
    # overflow names
    assert int(Fxp(9.0, True, 4, 0, overflow="wrap").val) == -7
    assert int(Fxp(9.0, True, 4, 0, overflow="saturate").val) == 7
    assert int(Fxp(-9.0, True, 4, 0, overflow="wrap").val) == 7
    for rnd, name in FXP_RND.items():
        assert [mc_fix.mc_fix_quantise(v, F(1, 7, 0), rnd, Ovf.SAT) for v in vals] == fx(name)


#: (op, a_fmt, b_fmt or None, result formats); every width (inputs, exact result,
#: result) <= 53 bits.
FXP_CASES = [
    ("mult", F(1, 0, 15), F(1, 0, 15), [F(1, 0, 15), F(1, 2, 10)]),
    ("mult", F(1, 10, 15), F(1, 5, 20), [F(1, 16, 20), F(1, 8, 30)]),
    ("mult", F(0, 8, 8), F(0, 4, 12), [F(0, 6, 10), F(0, 12, 3)]),
    ("add", F(1, 20, 10), F(1, 15, 12), [F(1, 18, 5), F(1, 21, 12)]),
    ("add", F(0, 20, 20), F(0, 10, 25), [F(0, 15, 10)]),
    ("sub", F(1, 20, 30), F(1, 10, 25), [F(1, 15, 20), F(1, 21, 8)]),
    ("resize", F(1, 10, 40), None, [F(1, 5, 20), F(1, 12, 30)]),
]


def _fxp_cases():
    for op, af, bf, rs in FXP_CASES:
        for r in rs:
            yield pytest.param(op, af, bf, r, id=f"{op}-a{af}-b{bf}-r{r}")


@pytest.mark.parametrize("op,af,bf,r", list(_fxp_cases()))
def test_fxpmath_sampled_agreement(op, af, bf, r):
    rng = random.Random(zlib.crc32(f"{op}{af}{bf}{r}".encode()))
    if bf is None:
        A = sample_codes(af, 1500, rng, af.f - r.f)
        x = fxp_array(A, af)
        exact = [o_value(a, af) for a in A]
        model = lambda rnd, ovf: mc_fix.mc_fix_resize(np.array(A, dtype=np.int64), af, r, rnd, ovf)  # noqa: E731
    else:
        full_f = max(af.f, bf.f) if op in ("add", "sub") else af.f + bf.f
        A, B = sample_pairs(op, af, bf, full_f - r.f, 1500, rng)
        fa, fb = fxp_array(A, af), fxp_array(B, bf)
        x = {"add": fa + fb, "sub": fa - fb, "mult": fa * fb}[op]
        assert x.n_word <= 53
        exact = [EXACT_BIN[op](o_value(a, af), o_value(b, bf)) for a, b in zip(A, B)]

        def model(rnd, ovf):
            return MODEL_BIN[op](np.array(A, dtype=np.int64), af, np.array(B, dtype=np.int64), bf, r, rnd, ovf)

    for rnd, name in FXP_RND.items():
        for ovf in OVFS:
            got = model(rnd, ovf)
            what = f"mc_fix_{op} a{af} b{bf} -> r{r} {rnd.name}/{name} {ovf.name}"
            assert_codes(got, fxp_requantise(x, r, rnd, ovf), what + " vs fxpmath")
            assert_codes(got, np.array([o_result(v, r, rnd, ovf) for v in exact], dtype=object), what + " vs Fraction")


def test_fxpmath_float64_trap_model_right_where_fxpmath_wrong():
    """Documents the DESIGN.md trap: fxpmath re-quantises a 63-bit Q31 x Q30
    product to Q31 through float64 and gets near-ties wrong; the model is exact."""
    q31, q30 = F(1, 0, 31), F(1, 0, 30)
    rng = random.Random(2265)
    A, B = sample_pairs("mult", q31, q30, 30, 3000, rng)
    p = fxp_array(A, q31) * fxp_array(B, q30)
    assert p.n_word == 63
    fx = fxp_requantise(p, q31, Rnd.HALF_EVEN, Ovf.SAT)
    got = mc_fix.mc_fix_mult(
        np.array(A, dtype=np.int64), q31, np.array(B, dtype=np.int64), q30, q31, Rnd.HALF_EVEN, Ovf.SAT
    )
    exact = np.array(
        [o_result(o_value(a, q31) * o_value(b, q30), q31, Rnd.HALF_EVEN, Ovf.SAT) for a, b in zip(A, B)], dtype=object
    )
    assert_codes(got, exact, "Q31xQ30 -> Q31 HALF_EVEN model vs Fraction")
    fx_wrong = int(np.sum(fx != exact))
    # fxpmath 0.4.10 gets a large share of these wrong (DESIGN.md: 2265 of 5000).
    # If this ever reaches 0, fxpmath was fixed: update the DESIGN.md note.
    assert fx_wrong > 0, "fxpmath no longer shows the float64 re-quantisation trap"


# =============================================================================
# The 63-bit budget
# =============================================================================

S0 = dict(rnd=Rnd.FLOOR, ovf=Ovf.SAT)

#: (op name expected in the message, width expected in the message, call)
OVER_BUDGET = [
    ("mc_fix_mult", 64, lambda: mc_fix.mc_fix_mult(0, F(1, 0, 31), 0, F(1, 0, 31), F(1, 0, 31), **S0)),
    ("mc_fix_mult", 64, lambda: mc_fix.mc_fix_mult(0, F(0, 32, 0), 0, F(0, 0, 32), F(0, 10, 10), **S0)),
    ("mc_fix_mult", 80, lambda: mc_fix.mc_fix_mult(0, F(1, 20, 19), 0, F(1, 20, 19), F(1, 10, 10), **S0)),
    ("mc_fix_add", 64, lambda: mc_fix.mc_fix_add(0, F(1, 31, 31), 0, F(1, 0, 0), F(1, 31, 31), **S0)),
    ("mc_fix_add", 64, lambda: mc_fix.mc_fix_add(0, F(0, 62, 1), 0, F(0, 0, 1), F(0, 10, 0), **S0)),
    ("mc_fix_add", 64, lambda: mc_fix.mc_fix_add(0, F(1, 3, 0), 0, F(1, 3, 0), F(1, 63, 0), **S0)),  # r_fmt
    ("mc_fix_sub", 64, lambda: mc_fix.mc_fix_sub(0, F(0, 31, 31), 0, F(0, 0, 31), F(1, 31, 31), **S0)),
    ("mc_fix_sub", 64, lambda: mc_fix.mc_fix_sub(0, F(1, 61, 1), 0, F(1, 61, 1), F(1, 30, 0), **S0)),
    ("mc_fix_neg", 64, lambda: mc_fix.mc_fix_neg(0, F(1, 62, 0), F(1, 62, 0), **S0)),
    ("mc_fix_neg", 64, lambda: mc_fix.mc_fix_neg(0, F(0, 63, 0), F(1, 40, 0), **S0)),
    ("mc_fix_abs", 64, lambda: mc_fix.mc_fix_abs(0, F(1, 62, 0), F(1, 62, 0), **S0)),
    ("mc_fix_shift", 64, lambda: mc_fix.mc_fix_shift(0, F(1, 63, 0), -5, F(1, 10, 0), **S0)),
    ("mc_fix_shift", 64, lambda: mc_fix.mc_fix_shift(0, F(1, 3, 0), 2, F(1, 0, 63), **S0)),  # r_fmt
    ("mc_fix_resize", 65, lambda: mc_fix.mc_fix_resize(0, F(1, 40, 24), F(1, 10, 10), **S0)),
    ("mc_fix_resize", 64, lambda: mc_fix.mc_fix_resize(0, F(1, 3, 0), F(1, 63, 0), **S0)),  # r_fmt
    # the aligned intermediate when r_fmt has more fractional bits: (1,40,30)
    ("mc_fix_resize", 71, lambda: mc_fix.mc_fix_resize(0, F(1, 40, 0), F(1, 0, 30), **S0)),
    # round / saturate name themselves in the message
    ("mc_fix_round", 64, lambda: mc_fix.mc_fix_round(0, F(1, 63, 0), F(1, 10, 0), Rnd.HALF_EVEN)),
    ("mc_fix_saturate", 64, lambda: mc_fix.mc_fix_saturate(0, F(0, 64, 0), F(0, 10, 0), Ovf.SAT)),
]


@pytest.mark.parametrize("op,width,call", OVER_BUDGET, ids=[f"{k}-{o[0]}-{o[1]}" for k, o in enumerate(OVER_BUDGET)])
def test_over_budget_raises(op, width, call):
    with pytest.raises(FixBudgetError) as ei:
        call()
    msg = str(ei.value)
    assert op in msg, msg
    assert f"{width} bits" in msg, msg
    assert str(BUDGET_BITS) in msg, msg
    assert isinstance(ei.value, ValueError)


def test_budget_is_checked_from_formats_with_array_inputs_too():
    with pytest.raises(FixBudgetError, match="mc_fix_mult"):
        mc_fix.mc_fix_mult(
            np.zeros(3, dtype=np.int64),
            F(1, 0, 31),
            np.zeros(3, dtype=np.int64),
            F(1, 0, 31),
            F(1, 0, 31),
            Rnd.FLOOR,
            Ovf.WRAP,
        )


def _edge_codes(fmt: FixFmt, rng: random.Random) -> list[int]:
    return sample_codes(fmt, 12, rng)


#: Widest legal calls (62/63-bit intermediates), binary: (op, a_fmt, b_fmt, r_fmts)
EDGE_BINARY = [
    ("mult", F(1, 0, 31), F(1, 0, 30), [F(1, 0, 31), F(1, 1, 61), F(1, 0, 0), F(1, 1, 0), F(0, 1, 31)]),
    ("mult", F(0, 31, 0), F(0, 32, 0), [F(0, 63, 0), F(1, 62, 0), F(1, 30, 0), F(0, 40, -20)]),
    ("mult", F(1, 31, 0), F(0, 31, 0), [F(1, 62, 0), F(1, 61, 0), F(0, 62, 0)]),
    ("mult", F(1, 30, 0), F(1, 31, 0), [F(1, 62, 0), F(1, 61, 0), F(1, 70, -10)]),
    ("add", F(1, 0, 61), F(1, 0, 61), [F(1, 1, 61), F(1, 0, 61), F(1, 1, 0), F(1, 0, 30), F(0, 1, 61)]),
    ("add", F(0, 61, 1), F(0, 61, 1), [F(0, 62, 1), F(0, 62, 0), F(1, 61, 0), F(0, 61, 0)]),
    ("sub", F(1, 0, 61), F(1, 0, 61), [F(1, 1, 61), F(1, 0, 61), F(1, 1, 0), F(1, 0, 30)]),
    ("sub", F(0, 60, 1), F(0, 60, 1), [F(1, 61, 1), F(1, 60, 0), F(0, 61, 0)]),
]

#: Widest legal calls, unary: (op, a_fmt, n, r_fmts)
EDGE_UNARY = [
    ("neg", F(1, 61, 0), 0, [F(1, 61, 0), F(1, 62, 0), F(0, 62, 0), F(1, 60, -1)]),
    ("neg", F(0, 62, 0), 0, [F(1, 62, 0), F(1, 61, 0), F(0, 62, 0)]),
    ("abs", F(1, 61, 0), 0, [F(1, 61, 0), F(1, 62, 0), F(0, 61, 0)]),
    ("abs", F(1, 0, 61), 0, [F(1, 0, 61), F(1, 0, 30), F(1, 1, 0)]),
    ("resize", F(1, 62, 0), 0, [F(1, 62, 0), F(1, 30, 0), F(1, 70, -8), F(0, 62, 0)]),
    ("resize", F(0, 63, 0), 0, [F(0, 63, 0), F(1, 62, 0), F(0, 10, 0)]),
    ("resize", F(1, 0, 62), 0, [F(1, 0, 30), F(1, 1, 0), F(1, 0, 1), F(1, 0, 62)]),
    ("resize", F(0, 0, 63), 0, [F(0, 0, 63)]),
    ("resize", F(1, 30, 0), 0, [F(1, 30, 32), F(1, 0, 32)]),  # widening F: aligned 63 bits
    ("shift", F(1, 62, 0), -62, [F(1, 0, 62), F(1, 0, 0), F(1, 1, 30)]),
    ("shift", F(1, 0, 62), 62, [F(1, 62, 0), F(1, 61, 0)]),
]


def _edge_check(op, af, bf_or_n, r, rnd, ovf, rng):
    what = f"mc_fix_{op} a{af} {bf_or_n} -> r{r} {rnd.name} {ovf.name}"
    if op in EXACT_BIN:
        bf = bf_or_n
        pairs = [(a, b) for a in _edge_codes(af, rng) for b in _edge_codes(bf, rng)]
        A = np.array([a for a, _ in pairs], dtype=np.int64)
        B = np.array([b for _, b in pairs], dtype=np.int64)
        exact = [EXACT_BIN[op](o_value(a, af), o_value(b, bf)) for a, b in pairs]
        got = MODEL_BIN[op](A, af, B, bf, r, rnd, ovf)
        scal = [MODEL_BIN[op](a, af, b, bf, r, rnd, ovf) for a, b in pairs]
        ins = (A, B)
    else:
        codes = _edge_codes(af, rng)
        A = np.array(codes, dtype=np.int64)
        if op == "shift":
            exact = [o_shift(o_value(a, af), bf_or_n) for a in codes]
            got = mc_fix.mc_fix_shift(A, af, bf_or_n, r, rnd, ovf)
            scal = [mc_fix.mc_fix_shift(a, af, bf_or_n, r, rnd, ovf) for a in codes]
        else:
            exact = [EXACT_UN[op](o_value(a, af)) for a in codes]
            got = MODEL_UN[op](A, af, r, rnd, ovf)
            scal = [MODEL_UN[op](a, af, r, rnd, ovf) for a in codes]
        ins = (A,)
    exp = np.array([o_result(v, r, rnd, ovf) for v in exact], dtype=object)
    assert_array_out(got, A.shape)
    assert_codes(got, exp, what + " (array)", ins)
    assert all(type(s) is int for s in scal)
    assert_codes(np.array(scal, dtype=object), exp, what + " (scalar)", ins)


def _edge_params(bin_list, un_list):
    for op, af, b, rs in bin_list + un_list:
        for r in rs:
            yield pytest.param(op, af, b, r, id=f"{op}-a{af}-{b}-r{r}")


@pytest.mark.parametrize("op,af,b,r", list(_edge_params(EDGE_BINARY, EDGE_UNARY)))
def test_widest_legal_calls_are_exact(op, af, b, r):
    """62/63-bit intermediates with the most negative / largest codes and
    rounding at the top of the range: exact, no int64 wrap."""
    rng = random.Random(63)
    for rnd, ovf in MODES:
        with warnings.catch_warnings():
            # a numpy overflow warning here would flag an int64 wrap; the known
            # benign ones are tested in test_model_bug_scalar_wrap_warns
            warnings.simplefilter("ignore", RuntimeWarning)
            _edge_check(op, af, b, r, rnd, ovf, rng)


# -----------------------------------------------------------------------------
# Defects found in the model (these fail until mc_fix.py is fixed)
# -----------------------------------------------------------------------------

#: MODEL BUG 1: _round_shift builds ``(1 << sh) - 1`` / ``1 << (sh - 1)`` as
#: int64 constants; when a legal call drops 64 or more fractional bits
#: (sh >= 64) ZERO, HALF_UP and HALF_EVEN raise OverflowError ("Python int too
#: large to convert to C long").  FLOOR is fine (numpy >> saturates the shift).
#: MODEL BUG 2: HALF_UP computes ``(x + half) >> sh`` in int64; for an unsigned
#: 63-bit intermediate near its top, ``x + half`` passes 2**63 and wraps, so the
#: result is garbage (e.g. 0 instead of 2**62 - 1 after SAT).
BUG_BINARY = [
    ("add", F(0, 60, 2), F(0, 60, 2), [F(0, 61, 0), F(1, 61, 0), F(0, 62, 0)]),  # bug 2
    ("mult", F(0, 0, 31), F(0, 0, 32), [F(0, 1, 0), F(0, 0, 31), F(1, 0, 31)]),  # bug 2
]
BUG_UNARY = [
    ("resize", F(0, 62, 1), 0, [F(0, 62, 0), F(0, 63, 0), F(1, 62, 0)]),  # bug 2 (sh = 1)
    ("resize", F(0, 60, 3), 0, [F(0, 60, 2), F(1, 60, 1)]),  # bug 2 (sh = 1, 2)
    ("resize", F(0, 0, 63), 0, [F(0, 1, 0), F(0, 0, 32), F(1, 0, 31)]),  # bug 2 (sh = 63, 31, 32)
    ("resize", F(0, 63, 0), 0, [F(0, 70, -7), F(1, 69, -7)]),  # bug 2 (sh = 7)
    ("resize", F(1, 0, 62), 0, [F(1, 61, -8), F(1, 10, -2)]),  # bug 1 (sh = 70, 64)
    ("resize", F(0, -40, 100), 0, [F(0, 10, 0)]),  # bug 1 (sh = 100)
    ("shift", F(1, 3, 0), -70, [F(1, 3, 0)]),  # bug 1 (sh = 70)
]


@pytest.mark.parametrize("op,af,b,r", list(_edge_params(BUG_BINARY, BUG_UNARY)))
def test_model_bug_wide_rounding(op, af, b, r):
    """MODEL BUG 1 / 2 above: legal calls (every format <= 63 bits) that the
    model gets wrong or crashes on."""
    rng = random.Random(64)
    for rnd, ovf in MODES:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            _edge_check(op, af, b, r, rnd, ovf, rng)


def test_model_bug_examples_spelled_out():
    """The two defects on single values, with the exact answers."""
    # bug 2: (2**63 - 1) * 2**-1 = 2**62 - 0.5 -> HALF_UP 2**62 -> SAT (0,62,0) = 2**62 - 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        got2 = mc_fix.mc_fix_resize(2**63 - 1, F(0, 62, 1), F(0, 62, 0), Rnd.HALF_UP, Ovf.SAT)
    # bug 1: 3 * 2**-62 rounded to a multiple of 2**8: 0 in every mode
    try:
        got1 = mc_fix.mc_fix_resize(3, F(1, 0, 62), F(1, 61, -8), Rnd.HALF_EVEN, Ovf.SAT)
    except OverflowError as e:  # what the model does today
        got1 = f"OverflowError: {e}"
    assert (got2, got1) == (2**62 - 1, 0)


def test_model_bug_scalar_wrap_warns():
    """MODEL DEFECT 3 (minor): on the scalar path, _overflow's WRAP ``x - lo``
    is a numpy-scalar int64 op that can pass 2**63 for legal calls; the result
    is still right (mod 2**63), but numpy emits 'RuntimeWarning: overflow
    encountered in scalar subtract' (an error under -W error; the same
    expression in C would be signed-overflow UB)."""
    cases = [
        # (0,63,-1) code 2**62-1 = value 2**63-2 -> (1,62,0) WRAP = -2
        (2**62 - 1, F(0, 63, -1), F(1, 62, 0), Rnd.FLOOR, -2),
        # (0,62,1) code 2**63-1 -> 2**62 - 0.5 -> HALF_EVEN 2**62 -> wraps to -2**62
        (2**63 - 1, F(0, 62, 1), F(1, 62, 0), Rnd.HALF_EVEN, -(2**62)),
    ]
    for a, af, r, rnd, exp in cases:
        assert exp == o_result(o_value(a, af), r, rnd, Ovf.WRAP)
        with warnings.catch_warnings():
            warnings.simplefilter("error", RuntimeWarning)
            assert mc_fix.mc_fix_resize(a, af, r, rnd, Ovf.WRAP) == exp


# =============================================================================
# mc_fix_quantise
# =============================================================================


def o_quantise(x: float, fmt: FixFmt, rnd: Rnd, ovf: Ovf) -> int:
    return o_result(Fraction(float(x)), fmt, rnd, ovf)


@pytest.mark.parametrize("rnd,ovf", MODES, ids=MODE_IDS)
def test_quantise_exhaustive_small(rnd, ovf):
    """Every eighth of an LSB over (and past) the range of small formats."""
    for fmt in IN_FMTS + R_FMTS[:8]:
        lo, hi = o_range(fmt)
        lsb = 2.0**-fmt.f
        xs = np.array([k / 8 * lsb for k in range(8 * (lo - 3), 8 * (hi + 4))])
        got = mc_fix.mc_fix_quantise(xs, fmt, rnd, ovf)
        assert_array_out(got, xs.shape)
        assert_codes(got, np.array([o_quantise(x, fmt, rnd, ovf) for x in xs]), f"quantise {fmt} {rnd.name} {ovf.name}")
        for x in xs[::7]:
            s = mc_fix.mc_fix_quantise(float(x), fmt, rnd, ovf)
            assert_scalar_out(s)
            assert s == o_quantise(x, fmt, rnd, ovf)


@pytest.mark.parametrize("fmt", [F(1, 7, 0), F(1, 0, 62), F(1, -3, 6), F(1, 10, -4), F(1, 62, 0)], ids=str)
def test_quantise_ties_by_hand(fmt):
    """Ties at +-0.5, +-1.5, +-2.5 LSB (and quarter LSBs), hand-worked."""
    for v, *exp in TIE_TABLE:
        x = float(v * Fraction(2) ** -fmt.f)
        assert Fraction(x) == v * Fraction(2) ** -fmt.f  # the float is exact
        assert [mc_fix.mc_fix_quantise(x, fmt, rnd, Ovf.SAT) for rnd in RNDS] == exp, (fmt, v)


def test_quantise_exact_where_float_arithmetic_is_not():
    q62 = F(1, 0, 62)
    # 2**-60 in Q62 is code 4, in every mode
    for rnd, ovf in MODES:
        assert mc_fix.mc_fix_quantise(2.0**-60, q62, rnd, ovf) == 4
        assert mc_fix.mc_fix_quantise(-(2.0**-60), q62, rnd, ovf) == -4
        assert mc_fix.mc_fix_quantise(2.0**-60 + 2.0**-62, q62, rnd, ovf) == 5
    # half an LSB of Q62
    assert [mc_fix.mc_fix_quantise(2.0**-63, q62, r, Ovf.SAT) for r in RNDS] == [0, 0, 1, 0]
    assert [mc_fix.mc_fix_quantise(-(2.0**-63), q62, r, Ovf.SAT) for r in RNDS] == [-1, 0, 0, 0]
    assert [mc_fix.mc_fix_quantise(3 * 2.0**-63, q62, r, Ovf.SAT) for r in RNDS] == [1, 1, 2, 2]
    # the largest double below 0.5: floor(x + 0.5) in float64 says 1, exact HALF_UP says 0
    x = 0.5 - 2.0**-54
    assert np.floor(x + 0.5) == 1.0
    assert mc_fix.mc_fix_quantise(x, F(1, 7, 0), Rnd.HALF_UP, Ovf.SAT) == 0
    assert mc_fix.mc_fix_quantise(-x, F(1, 7, 0), Rnd.HALF_UP, Ovf.SAT) == 0
    # 2**51 + 0.5 is a double and a tie
    q = F(1, 62, 0)
    assert [mc_fix.mc_fix_quantise(2.0**51 + 0.5, q, r, Ovf.SAT) for r in RNDS] == [2**51, 2**51, 2**51 + 1, 2**51]
    # arbitrary doubles in a 62-bit fraction: all 53 bits kept, exactly
    rng = random.Random(5)
    xs = [1 / 3, -1 / 3, 0.1, -0.1, 1 - 2.0**-53, -1.0, 2.0**-62, 2.0**-70, -(2.0**-70), 2.0**-1074]
    xs += [rng.uniform(-1, 1) for _ in range(300)]
    for rnd, ovf in MODES:
        got = mc_fix.mc_fix_quantise(np.array(xs), q62, rnd, ovf)
        assert_codes(
            got, np.array([o_quantise(x, q62, rnd, ovf) for x in xs], dtype=object), f"Q62 {rnd.name} {ovf.name}"
        )
    assert mc_fix.mc_fix_quantise(0.1, q62, Rnd.FLOOR, Ovf.SAT) == Fraction(0.1) * 2**62  # 0.1 is m * 2**-56
    assert mc_fix.mc_fix_quantise(1 - 2.0**-53, q62, Rnd.FLOOR, Ovf.SAT) == 2**62 - 2**9


def test_quantise_overflow_and_large_values():
    q = F(1, 62, 0)
    lo, hi = -(2**62), 2**62 - 1
    for rnd in RNDS:
        assert mc_fix.mc_fix_quantise(1e300, q, rnd, Ovf.SAT) == hi
        assert mc_fix.mc_fix_quantise(-1e300, q, rnd, Ovf.SAT) == lo
        assert mc_fix.mc_fix_quantise(2.0**62, q, rnd, Ovf.SAT) == hi
        assert mc_fix.mc_fix_quantise(2.0**62, q, rnd, Ovf.WRAP) == lo
        assert mc_fix.mc_fix_quantise(-(2.0**62), q, rnd, Ovf.WRAP) == lo
        assert mc_fix.mc_fix_quantise(-(2.0**62) - 2.0**10, q, rnd, Ovf.WRAP) == hi - 2**10 + 1
        assert mc_fix.mc_fix_quantise(2.0**63, F(0, 63, 0), rnd, Ovf.SAT) == 2**63 - 1
        assert mc_fix.mc_fix_quantise(-1.0, F(0, 63, 0), rnd, Ovf.SAT) == 0
        assert mc_fix.mc_fix_quantise(-1.0, F(0, 63, 0), rnd, Ovf.WRAP) == 2**63 - 1
        assert mc_fix.mc_fix_quantise(40000.0, F(1, 15, 0), rnd, Ovf.WRAP) == 40000 - 65536
        for x in (1e300, -1e300, 1e19, -1e19, 2.0**62 + 2.0**40, 123456789.123):
            for ovf in OVFS:
                for fmt in (q, F(1, 30, 1), F(0, 40, 10), F(1, 30, -20)):
                    assert mc_fix.mc_fix_quantise(x, fmt, rnd, ovf) == o_quantise(x, fmt, rnd, ovf), (x, fmt, rnd, ovf)
    # HALF_UP carry at the top saturates / wraps
    assert mc_fix.mc_fix_quantise(127.5, F(1, 7, 0), Rnd.HALF_UP, Ovf.SAT) == 127
    assert mc_fix.mc_fix_quantise(127.5, F(1, 7, 0), Rnd.HALF_UP, Ovf.WRAP) == -128
    assert mc_fix.mc_fix_quantise(127.5, F(1, 7, 0), Rnd.HALF_EVEN, Ovf.WRAP) == -128
    assert mc_fix.mc_fix_quantise(127.5, F(1, 7, 0), Rnd.ZERO, Ovf.WRAP) == 127


def test_quantise_types_and_shapes():
    fmt = F(1, 3, 4)
    assert_scalar_out(mc_fix.mc_fix_quantise(0.3, fmt, Rnd.HALF_EVEN, Ovf.SAT))
    assert_scalar_out(mc_fix.mc_fix_quantise(np.float64(0.3), fmt, Rnd.HALF_EVEN, Ovf.SAT))
    assert_scalar_out(mc_fix.mc_fix_quantise(-2, fmt, Rnd.HALF_EVEN, Ovf.SAT))
    assert mc_fix.mc_fix_quantise(-2, fmt, Rnd.HALF_EVEN, Ovf.SAT) == -32
    xs = np.linspace(-9, 9, 24).reshape(2, 3, 4)
    got = mc_fix.mc_fix_quantise(xs, fmt, Rnd.HALF_UP, Ovf.WRAP)
    assert_array_out(got, xs.shape)
    assert_codes(
        got, np.array([o_quantise(x, fmt, Rnd.HALF_UP, Ovf.WRAP) for x in xs.ravel()]).reshape(xs.shape), "shape"
    )
    # float32 values are converted exactly (not via a decimal string)
    x32 = np.array([0.1, -0.7, 1.3], dtype=np.float32)
    got = mc_fix.mc_fix_quantise(x32, F(1, 1, 40), Rnd.FLOOR, Ovf.SAT)
    assert got.tolist() == [o_quantise(float(x), F(1, 1, 40), Rnd.FLOOR, Ovf.SAT) for x in x32]
    assert got.tolist() != [o_quantise(v, F(1, 1, 40), Rnd.FLOOR, Ovf.SAT) for v in (0.1, -0.7, 1.3)]
    empty = mc_fix.mc_fix_quantise(np.zeros(0), fmt, Rnd.FLOOR, Ovf.SAT)
    assert_array_out(empty, (0,))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, [0.0, math.nan], np.array([[1.0], [np.inf]])], ids=repr)
def test_quantise_non_finite_raises(bad):
    for rnd, ovf in MODES:
        with pytest.raises(ValueError, match="not finite"):
            mc_fix.mc_fix_quantise(bad, F(1, 3, 4), rnd, ovf)


def test_model_bug_quantise_has_no_budget_check():
    """MODEL GAP 4: mc_fix_quantise never checks its format against the 63-bit
    budget.  Today a scalar call returns a Python int that no int64 holds
    (2**70 here), and the array call raises a bare OverflowError; every other
    call with a format over 63 bits raises FixBudgetError."""
    fmt = F(1, 70, 0)
    with pytest.raises(FixBudgetError, match="71 bits"):
        mc_fix.mc_fix_quantise(2.0**70, fmt, Rnd.FLOOR, Ovf.SAT)
    with pytest.raises(FixBudgetError, match="71 bits"):
        mc_fix.mc_fix_quantise(np.array([1.0]), fmt, Rnd.FLOOR, Ovf.SAT)
