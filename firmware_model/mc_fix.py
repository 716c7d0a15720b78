"""Fixed-point primitives on integer codes: the Python third of ``mc_fix``.

The same functions, with the same names, argument order and integer
encodings of the modes, exist in C (``dsp_c/include/mc_fix.h``) and in VHDL
(``fpga_vhdl/mc_fix_pkg.vhd``); the cross-check tests prove the three equal.

A format ``(S, I, F)`` has ``S`` sign bits (0 or 1), ``I`` integer bits and
``F`` fractional bits; its width is ``S + I + F`` and code ``c`` means the
value ``c * 2**-F``.  What 1.0 means physically (a per-unit base) is said
where the format is declared, in the spec.

Scaling and overflow (identical paragraph in all three languages):
    Every primitive first computes its exact result in a full-precision
    format (``mc_fix_*_fmt``), then resizes it to ``r_fmt``: the dropped
    fractional bits are rounded by ``rnd`` (FLOOR toward -inf, ZERO toward
    zero, HALF_UP ties toward +inf, HALF_EVEN ties to even), then values
    outside ``r_fmt`` are saturated (SAT) or wrapped to its width (WRAP).
    Rounding and overflow are always passed explicitly, never defaulted.
    The full-precision intermediate of every call, and ``r_fmt``, must fit
    63 bits (sign included); this is checked from the formats alone, so a call that
    passes the check never overflows int64, for any input codes.  Input
    codes must be valid codes of their formats.

Functions take Python ints or numpy int64 arrays in one code path and return
an ``int`` when every code argument was a scalar, else an int64 array.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from enum import IntEnum
from fractions import Fraction
from functools import cache, cached_property
from typing import Any

import numpy as np

#: The widest intermediate any primitive may form, sign bit included.
BUDGET_BITS = 63


class Rnd(IntEnum):
    """Rounding of dropped fractional bits (codes shared with C and VHDL)."""

    FLOOR = 0
    ZERO = 1
    HALF_UP = 2
    HALF_EVEN = 3


class Ovf(IntEnum):
    """Overflow handling (codes shared with C and VHDL)."""

    WRAP = 0
    SAT = 1


class FixBudgetError(ValueError):
    """An operation whose full-precision intermediate exceeds 63 bits.  ``operands``: the
    formats of the primitive call that raised (inputs, then result), so a caller can name the
    spec formats at fault."""

    operands: tuple = ()
    fmt: FixFmt | None = None  # the intermediate that does not fit


@dataclass(frozen=True, order=True)
class FixFmt:
    """Fixed-point format ``(S, I, F)``; ``S`` is 0 (unsigned) or 1 (signed)."""

    s: int
    i: int
    f: int

    def __post_init__(self) -> None:
        if self.s not in (0, 1):
            raise ValueError(f"format {self}: sign bits must be 0 or 1")
        if self.width < 1:
            raise ValueError(f"format {self}: width S+I+F must be at least 1")
        object.__setattr__(self, "_hash", hash((self.s, self.i, self.f)))

    def __hash__(self) -> int:  # formats key the primitives' caches: hash once
        return self._hash  # type: ignore[attr-defined]  # set in __post_init__, not a field

    # cached: the bit-true models ask for them in every primitive call
    @cached_property
    def width(self) -> int:
        return self.s + self.i + self.f

    @cached_property
    def min_code(self) -> int:
        return -(1 << (self.i + self.f)) if self.s else 0

    @cached_property
    def max_code(self) -> int:
        return (1 << (self.i + self.f)) - 1

    @property
    def lsb(self) -> Fraction:
        """Value of one code step, exactly."""
        return Fraction(2) ** -self.f

    def __str__(self) -> str:
        return f"({self.s},{self.i},{self.f})"


def _check_budget(fmt: FixFmt, op: str) -> None:
    if fmt.width > BUDGET_BITS:
        e = FixBudgetError(
            f"{op}: full-precision intermediate {fmt} is {fmt.width} bits, over the {BUDGET_BITS}-bit budget"
        )
        e.fmt = fmt
        raise e


# --- range monitoring ---------------------------------------------------------

_MONITOR: RangeMonitor | None = None


class RangeMonitor:
    """While active (``with RangeMonitor(named):``), every primitive whose
    result format is one of the ``named`` format objects ({signal name:
    FixFmt}, recognised by identity: the spec's signal formats, which the
    bit-true blocks pass as their result formats) records the range of its
    rounded results *before* overflow handling and how many fell outside
    the format, by overflow mode.  ``stats``: {name: [min code, max code,
    results, saturated, wrapped]} of the names seen."""

    def __init__(self, named: dict[str, FixFmt]) -> None:
        self.names = {id(f): n for n, f in named.items()}
        self.fmts = dict(named)
        self.stats: dict[str, list[int]] = {}
        self._outer: RangeMonitor | None = None
        #: the program firmware_model.compiled is tracing under this monitor: its traced values
        #: and constants become probes of the kernel; other values then are setup, not the run
        self.tracing: Any = None

    def __enter__(self) -> RangeMonitor:
        global _MONITOR
        self._outer, _MONITOR = _MONITOR, self
        return self

    def __exit__(self, *exc) -> None:
        global _MONITOR
        _MONITOR = self._outer

    def record(self, r_fmt: FixFmt, x, ovf: Ovf) -> None:
        name = self.names.get(id(r_fmt))
        if name is None:
            return
        prog = x.prog if _traced(x) else self.tracing
        if prog is not None:  # a trace: the kernel records it (firmware_model.compiled.trace)
            if _traced(x) or np.ndim(x) == 0:
                prog.probe(name, r_fmt, x, ovf == Ovf.SAT)
            return
        lo, hi = int(np.min(x)), int(np.max(x))
        out = int(np.count_nonzero((x < r_fmt.min_code) | (x > r_fmt.max_code)))
        st = self.stats.setdefault(name, [lo, hi, 0, 0, 0])
        st[0], st[1] = min(st[0], lo), max(st[1], hi)
        st[2] += int(np.size(x))
        st[3 if ovf == Ovf.SAT else 4] += out

    def merge(self, name: str, lo: int, hi: int, results: int, saturated: int, wrapped: int) -> None:
        """Stats gathered elsewhere (a compiled kernel's probes) as if recorded here."""
        if results == 0:
            return
        st = self.stats.setdefault(name, [lo, hi, 0, 0, 0])
        st[0], st[1] = min(st[0], lo), max(st[1], hi)
        st[2] += results
        st[3] += saturated
        st[4] += wrapped


def monitor() -> RangeMonitor | None:
    """The active :class:`RangeMonitor`, if any."""
    return _MONITOR


@contextmanager
def unmonitored():
    """No range monitor inside (a build check's dummy codes are not the run's ranges)."""
    global _MONITOR
    outer, _MONITOR = _MONITOR, None
    try:
        yield
    finally:
        _MONITOR = outer


# --- full-precision formats (exact results) --------------------------------


@cache
def mc_fix_add_fmt(a_fmt: FixFmt, b_fmt: FixFmt) -> FixFmt:
    """Format that holds ``a + b`` exactly."""
    return FixFmt(max(a_fmt.s, b_fmt.s), max(a_fmt.i, b_fmt.i) + 1, max(a_fmt.f, b_fmt.f))


@cache
def mc_fix_sub_fmt(a_fmt: FixFmt, b_fmt: FixFmt) -> FixFmt:
    """Format that holds ``a - b`` exactly (always signed)."""
    return FixFmt(1, max(a_fmt.i, b_fmt.i) + 1, max(a_fmt.f, b_fmt.f))


@cache
def mc_fix_mult_fmt(a_fmt: FixFmt, b_fmt: FixFmt) -> FixFmt:
    """Format that holds ``a * b`` exactly (the extra bit: min * min > 0)."""
    return FixFmt(max(a_fmt.s, b_fmt.s), a_fmt.i + b_fmt.i + (a_fmt.s & b_fmt.s), a_fmt.f + b_fmt.f)


@cache
def mc_fix_neg_fmt(a_fmt: FixFmt) -> FixFmt:
    """Format that holds ``-a`` exactly."""
    return FixFmt(1, a_fmt.i + a_fmt.s, a_fmt.f)


@cache
def mc_fix_abs_fmt(a_fmt: FixFmt) -> FixFmt:
    """Format that holds ``|a|`` exactly (``|min|`` needs one more bit)."""
    return FixFmt(a_fmt.s, a_fmt.i + a_fmt.s, a_fmt.f)


@cache
def mc_fix_shift_fmt(a_fmt: FixFmt, n: int) -> FixFmt:
    """Format in which the code of ``a`` means ``a * 2**n``."""
    return FixFmt(a_fmt.s, a_fmt.i + n, a_fmt.f - n)


# --- helpers -----------------------------------------------------------------


def _codes(*xs):
    """int64 views of the code arguments and whether all were scalars."""
    scalar = True
    out = []
    for x in xs:
        if (type(x) is not np.ndarray or x.dtype != np.int64) and not _traced(x):
            x = np.asarray(x, dtype=np.int64)
        scalar = scalar and x.ndim == 0
        out.append(x)
    return out, scalar


def _out(x: np.ndarray, scalar: bool):
    return int(x) if scalar else x


# The arithmetic of rounding and overflow, written once for numpy int64 arrays and int64
# scalars alike: the numpy model calls them on arrays, the compiled engine
# (firmware_model.compiled) compiles these same functions with numba and calls them on
# scalars.  Modes are their integer codes (Rnd, Ovf), every other argument a plain int.


def round_shift_code(x, sh, rnd, fast_half):
    """``x * 2**-sh`` rounded to an integer by mode ``rnd`` (``sh >= 1``); ``fast_half``:
    ``x + 2**(sh-1)`` cannot pass int64 for any code of x's format (HALF_UP takes one add)."""
    if sh > BUDGET_BITS:
        # |x| < 2**63 < 2**(sh-1) (int64 shifts stop at 63): floor is the
        # sign, every other mode rounds |value| < 1/2 to 0
        return x >> BUDGET_BITS if rnd == 0 else x * 0
    if rnd == 0:  # FLOOR
        return x >> sh
    half = 1 << (sh - 1)
    if rnd == 2 and fast_half:  # HALF_UP without the remainder
        return (x + half) >> sh
    fl = x >> sh
    rem = x & ((1 << sh) - 1)  # non-negative remainder, also for x < 0
    if rnd == 2:  # HALF_UP
        return fl + (rem >= half)
    if rnd == 1:  # ZERO
        return fl + ((x < 0) & (rem != 0))
    # HALF_EVEN
    return fl + ((rem > half) | ((rem == half) & ((fl & 1) == 1)))


def overflow_code(x, min_code, max_code, ovf, width, signed):
    """``x`` saturated (``ovf`` 1, SAT) or wrapped (0, WRAP) to the format of ``width`` bits,
    ``signed`` 0/1, codes ``min_code .. max_code``.  Wrap keeps the low ``width`` bits and
    gives the top one its two's-complement weight, with no intermediate beyond ``x`` itself
    (so no int64 overflow at width 63)."""
    if ovf == 1:
        return np.minimum(np.maximum(x, min_code), max_code)
    low = (1 << (width - signed)) - 1  # value bits below the sign
    if not signed:
        return x & low
    return (x & low) - (x & (1 << (width - 1)))


def _fast_half(x_fmt: FixFmt, sh: int) -> bool:
    return sh <= BUDGET_BITS and x_fmt.max_code <= (1 << BUDGET_BITS) - 1 - (1 << (sh - 1))


def _round_shift(x: np.ndarray, x_fmt: FixFmt, sh: int, rnd: Rnd, owned: bool = False) -> np.ndarray:
    """:func:`round_shift_code` on arrays; ``owned=True`` says ``x`` is a temporary of the
    caller that FLOOR and HALF_UP may overwrite (the same arithmetic in place: fewer
    1e6-element temporaries, the hot path of the vectorised model)."""
    if rnd not in (Rnd.FLOOR, Rnd.ZERO, Rnd.HALF_UP, Rnd.HALF_EVEN):
        raise ValueError(f"unknown rounding mode {rnd!r}")
    fast = rnd == Rnd.HALF_UP and _fast_half(x_fmt, sh)
    if owned and isinstance(x, np.ndarray) and x.ndim > 0 and sh <= BUDGET_BITS and (rnd == Rnd.FLOOR or fast):
        if fast:
            x += 1 << (sh - 1)
        x >>= sh
        return x
    return round_shift_code(x, sh, int(rnd), fast)


def _overflow(x: np.ndarray, r_fmt: FixFmt, ovf: Ovf, owned: bool = False) -> np.ndarray:
    """:func:`overflow_code` on arrays; ``owned=True``: ``x`` is a temporary that SAT may
    overwrite (in place)."""
    if ovf not in (Ovf.SAT, Ovf.WRAP):
        raise ValueError(f"unknown overflow mode {ovf!r}")
    if ovf == Ovf.SAT and owned and isinstance(x, np.ndarray) and x.ndim > 0 and x.dtype == np.int64:
        np.maximum(x, r_fmt.min_code, out=x)  # (minimum/maximum: np.clip's argument handling costs more)
        return np.minimum(x, r_fmt.max_code, out=x)
    return overflow_code(x, r_fmt.min_code, r_fmt.max_code, int(ovf), r_fmt.width, r_fmt.s)


@cache
def _resize_plan(x_fmt: FixFmt, r_fmt: FixFmt, rnd: Rnd, op: str) -> tuple[int, bool]:
    """The budget checks (raising for ``op``) and (shift, fits) of a resize:
    they depend on the formats only, so each combination is checked once."""
    _check_budget(x_fmt, op)
    _check_budget(r_fmt, op)
    sh = x_fmt.f - r_fmt.f
    if sh < 0:
        _check_budget(FixFmt(x_fmt.s, x_fmt.i, r_fmt.f), op)
    return sh, _fits(x_fmt, r_fmt, rnd, sh)


def _resize(
    x: np.ndarray, x_fmt: FixFmt, r_fmt: FixFmt, rnd: Rnd, ovf: Ovf, op: str, owned: bool = False
) -> np.ndarray:
    """``owned=True``: ``x`` is the caller's temporary (never a user's array)
    and may be overwritten."""
    sh, fits = _resize_plan(x_fmt, r_fmt, rnd, op)
    if sh > 0:
        x = _round_shift(x, x_fmt, sh, rnd, owned)
        owned = True
    elif sh < 0:
        x = x << -sh
        owned = True
    if _MONITOR is not None:
        _MONITOR.record(r_fmt, x, ovf)
    if fits:
        # every rounded code of x_fmt is a code of r_fmt: SAT and WRAP are the
        # identity (input codes are valid codes of their formats), skip the pass
        return x if owned or not isinstance(x, np.ndarray) else x.copy()
    return _overflow(x, r_fmt, ovf, owned)


def _fits(x_fmt: FixFmt, r_fmt: FixFmt, rnd: Rnd, sh: int) -> bool:
    """Whether every code of ``x_fmt``, rounded by ``rnd`` to ``r_fmt.f``
    fractional bits, is a code of ``r_fmt`` (so overflow handling is the
    identity): FLOOR and ZERO never leave [min, max] of the integer range,
    nearest rounding can carry max up to 2**i."""
    if x_fmt.s > r_fmt.s:
        return False
    if r_fmt.i > x_fmt.i:
        return True
    return r_fmt.i == x_fmt.i and (sh <= 0 or rnd in (Rnd.FLOOR, Rnd.ZERO))


def _align(x: np.ndarray, x_fmt: FixFmt, f: int) -> np.ndarray:
    """Exact code of ``x`` with ``f`` fractional bits (``f >= x_fmt.f``)."""
    return x << (f - x_fmt.f) if f > x_fmt.f else x


# --- traced values (firmware_model.compiled) -----------------------------------


def _traced(x) -> bool:
    """A symbolic value of firmware_model.compiled's tracer: the primitives run their own code
    on it, so the compiled engine records exactly what they compute."""
    return getattr(type(x), "__traced__", False)


def monitoring() -> bool:
    """Whether a :class:`RangeMonitor` is active (it sees the numpy models' values only)."""
    return _MONITOR is not None


def as_codes(x):
    """``x`` as int64 codes (an array, an int, a list); a traced value passes through.
    Block steps convert their inputs with it, not with ``np.asarray``."""
    return x if _traced(x) else np.asarray(x, dtype=np.int64)


def table_read(table: np.ndarray, k):
    """``table[k]``: the entries of a generated table at integer codes ``k``; a traced ``k``
    records the read (the compiled kernel indexes the same table)."""
    return k.read(table) if _traced(k) else table[k]


# --- the primitives ----------------------------------------------------------


def mc_fix_resize(a, a_fmt: FixFmt, r_fmt: FixFmt, rnd: Rnd, ovf: Ovf):
    """``a`` converted to ``r_fmt``: rounded by ``rnd``, then ``ovf``."""
    return _resize_as("mc_fix_resize", a, a_fmt, r_fmt, rnd, ovf)


def _over_budget(e: FixBudgetError, *fmts: FixFmt) -> FixBudgetError:
    """``e`` with the formats of the call that raised it (the check itself sees only one)."""
    e.operands = fmts
    return e


def _resize_as(op: str, a, a_fmt: FixFmt, r_fmt: FixFmt, rnd: Rnd, ovf: Ovf):
    (a,), scalar = _codes(a)
    try:
        return _out(_resize(a, a_fmt, r_fmt, rnd, ovf, op), scalar)
    except FixBudgetError as e:
        raise _over_budget(e, a_fmt, r_fmt) from None


def mc_fix_round(a, a_fmt: FixFmt, r_fmt: FixFmt, rnd: Rnd):
    """``a`` rounded to ``r_fmt.f`` fractional bits; the integer part wraps
    to ``r_fmt`` (use a ``r_fmt`` one integer bit wider than ``a_fmt`` when a
    carry out of the rounding must be kept)."""
    return _resize_as("mc_fix_round", a, a_fmt, r_fmt, rnd, Ovf.WRAP)


def mc_fix_saturate(a, a_fmt: FixFmt, r_fmt: FixFmt, ovf: Ovf):
    """``a`` limited (SAT) or wrapped (WRAP) to ``r_fmt``; fractional bits
    that ``r_fmt`` drops are floored."""
    return _resize_as("mc_fix_saturate", a, a_fmt, r_fmt, Rnd.FLOOR, ovf)


def mc_fix_add(a, a_fmt: FixFmt, b, b_fmt: FixFmt, r_fmt: FixFmt, rnd: Rnd, ovf: Ovf):
    """``a + b`` in ``r_fmt``."""
    (a, b), scalar = _codes(a, b)
    try:
        full = mc_fix_add_fmt(a_fmt, b_fmt)
        _check_budget(full, "mc_fix_add")
        x = _align(a, a_fmt, full.f) + _align(b, b_fmt, full.f)
        return _out(_resize(x, full, r_fmt, rnd, ovf, "mc_fix_add", owned=True), scalar)
    except FixBudgetError as e:
        raise _over_budget(e, a_fmt, b_fmt, r_fmt) from None


def mc_fix_sub(a, a_fmt: FixFmt, b, b_fmt: FixFmt, r_fmt: FixFmt, rnd: Rnd, ovf: Ovf):
    """``a - b`` in ``r_fmt``."""
    (a, b), scalar = _codes(a, b)
    try:
        full = mc_fix_sub_fmt(a_fmt, b_fmt)
        _check_budget(full, "mc_fix_sub")
        x = _align(a, a_fmt, full.f) - _align(b, b_fmt, full.f)
        return _out(_resize(x, full, r_fmt, rnd, ovf, "mc_fix_sub", owned=True), scalar)
    except FixBudgetError as e:
        raise _over_budget(e, a_fmt, b_fmt, r_fmt) from None


def mc_fix_mult(a, a_fmt: FixFmt, b, b_fmt: FixFmt, r_fmt: FixFmt, rnd: Rnd, ovf: Ovf):
    """``a * b`` in ``r_fmt``."""
    (a, b), scalar = _codes(a, b)
    try:
        full = mc_fix_mult_fmt(a_fmt, b_fmt)
        _check_budget(full, "mc_fix_mult")
        return _out(_resize(a * b, full, r_fmt, rnd, ovf, "mc_fix_mult", owned=True), scalar)
    except FixBudgetError as e:
        raise _over_budget(e, a_fmt, b_fmt, r_fmt) from None


def mc_fix_neg(a, a_fmt: FixFmt, r_fmt: FixFmt, rnd: Rnd, ovf: Ovf):
    """``-a`` in ``r_fmt``."""
    (a,), scalar = _codes(a)
    try:
        full = mc_fix_neg_fmt(a_fmt)
        return _out(_resize(-a, full, r_fmt, rnd, ovf, "mc_fix_neg", owned=True), scalar)
    except FixBudgetError as e:
        raise _over_budget(e, a_fmt, r_fmt) from None


def mc_fix_abs(a, a_fmt: FixFmt, r_fmt: FixFmt, rnd: Rnd, ovf: Ovf):
    """``|a|`` in ``r_fmt``."""
    (a,), scalar = _codes(a)
    try:
        full = mc_fix_abs_fmt(a_fmt)
        return _out(_resize(np.abs(a), full, r_fmt, rnd, ovf, "mc_fix_abs", owned=True), scalar)
    except FixBudgetError as e:
        raise _over_budget(e, a_fmt, r_fmt) from None


def mc_fix_shift(a, a_fmt: FixFmt, n: int, r_fmt: FixFmt, rnd: Rnd, ovf: Ovf):
    """``a * 2**n`` in ``r_fmt`` (``n`` may be negative)."""
    (a,), scalar = _codes(a)
    try:
        full = mc_fix_shift_fmt(a_fmt, n)
        return _out(_resize(a, full, r_fmt, rnd, ovf, "mc_fix_shift"), scalar)
    except FixBudgetError as e:
        raise _over_budget(e, a_fmt, r_fmt) from None


# --- the edges: real numbers <-> codes (generation time, plots) -------------


def mc_fix_quantise(x, fmt: FixFmt, rnd: Rnd, ovf: Ovf):
    """Code of the real ``x`` in ``fmt``, exact for any float (no float64
    rounding on the way: each value goes through ``Fraction``)."""
    _check_budget(fmt, "mc_fix_quantise")
    scalar = np.ndim(x) == 0
    flat = np.atleast_1d(np.asarray(x, dtype=np.float64)).ravel()
    if not np.all(np.isfinite(flat)):
        raise ValueError("mc_fix_quantise: value is not finite")
    codes = [quantise_exact(Fraction(float(v)), fmt, rnd) for v in flat]
    out = _overflow(np.array(codes, dtype=object), fmt, ovf)
    if scalar:
        return int(out[0])
    return np.array(out, dtype=np.int64).reshape(np.shape(x))


def quantise_exact(v: Fraction, fmt: FixFmt, rnd: Rnd) -> int:
    """Unbounded integer code of the exact rational ``v`` rounded to ``fmt.f``
    fractional bits (no overflow handling: callers decide)."""
    scaled = v / fmt.lsb
    fl = scaled.numerator // scaled.denominator
    frac = scaled - fl
    if frac == 0 or rnd == Rnd.FLOOR:
        return fl
    if rnd == Rnd.ZERO:
        return fl + 1 if scaled < 0 else fl
    if frac > Fraction(1, 2):
        return fl + 1
    if frac < Fraction(1, 2):
        return fl
    if rnd == Rnd.HALF_UP:
        return fl + 1
    if rnd == Rnd.HALF_EVEN:
        return fl + (fl & 1)
    raise ValueError(f"unknown rounding mode {rnd!r}")


def mc_fix_to_real(code, fmt: FixFmt):
    """Value of ``code`` as float64 (for plots and comparisons at the edges)."""
    return np.asarray(code, dtype=np.float64) * 2.0**-fmt.f


# --- codes and real values at the model's edges (plant, traces, the host) -------------


def to_code(x_pu, fmt: FixFmt) -> np.ndarray:
    """Per-unit value(s) -> codes of ``fmt``: HALF_UP (floor(x 2**F + 1/2)), saturated."""
    with np.errstate(over="ignore"):  # a product past float range is +-inf: saturated below
        c = np.floor(np.asarray(x_pu, dtype=np.float64) * 2.0**fmt.f + 0.5)
    # above 2**53 max_code as a float rounds up to 2**(I+F), past the code range (2**63 does
    # not even convert): below it the clip is exact, at or above it the code is max_code
    hi = float(fmt.max_code)
    inside = np.clip(c, fmt.min_code, np.nextafter(hi, 0.0)).astype(np.int64)
    return np.where(c >= hi, np.int64(fmt.max_code), inside)[()]


def to_real(code, fmt: FixFmt) -> np.ndarray:
    """Codes -> per-unit values (exact for |code| < 2**53)."""
    return np.asarray(code, dtype=np.float64) * 2.0**-fmt.f


def sgn(x) -> np.ndarray:
    """sgn(x) of codes in {-1, 0, +1} (sgn(0) = 0), int64: the C's and the VHDL's sign."""
    x = as_codes(x)
    return (x > 0).astype(np.int64) - (x < 0)
