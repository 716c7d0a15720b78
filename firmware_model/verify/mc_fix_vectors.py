"""Stimulus for the mc_fix cross-checks (C and VHDL against this model).

One :class:`VectorSet` holds, for one primitive and one (rounding, overflow)
mode, N vectors as flat int64 arrays: the input codes, the shift count and
the three formats per vector.  Formats vary across the set (groups of vectors
share one format triple) and every group carries its corner codes (most
negative, -1, 0, 1, max, rounding ties) besides uniform random codes over the
full input ranges.  Expected outputs come from :func:`expected` -- the
Python model, and only the model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_model import mc_fix as fx
from firmware_model.mc_fix import FixFmt, Ovf, Rnd

#: Primitive name -> numeric id used in vector files (shared with VHDL/C).
OPS = {
    "resize": 0,
    "round": 1,
    "saturate": 2,
    "add": 3,
    "sub": 4,
    "mult": 5,
    "neg": 6,
    "abs": 7,
    "shift": 8,
}
BINARY = {"add", "sub", "mult"}


@dataclass
class VectorSet:
    op: str
    rnd: Rnd
    ovf: Ovf
    a: np.ndarray
    b: np.ndarray
    n: np.ndarray
    a_fmt: np.ndarray  # (N, 3): s, i, f
    b_fmt: np.ndarray
    r_fmt: np.ndarray

    def __len__(self) -> int:
        return len(self.a)

    def groups(self):
        """(slice, a_fmt, b_fmt, r_fmt, n) for each run of equal formats."""
        starts = np.flatnonzero(
            np.r_[True, np.any(np.diff(np.c_[self.a_fmt, self.b_fmt, self.r_fmt, self.n], axis=0) != 0, axis=1)]
        )
        ends = np.r_[starts[1:], len(self)]
        for s, e in zip(starts, ends):
            yield (
                slice(s, e),
                FixFmt(*map(int, self.a_fmt[s])),
                FixFmt(*map(int, self.b_fmt[s])),
                FixFmt(*map(int, self.r_fmt[s])),
                int(self.n[s]),
            )


def full_fmt(op: str, a_fmt: FixFmt, b_fmt: FixFmt, n: int) -> FixFmt:
    """Full-precision format of ``op`` (what the budget is checked on)."""
    if op == "add":
        return fx.mc_fix_add_fmt(a_fmt, b_fmt)
    if op == "sub":
        return fx.mc_fix_sub_fmt(a_fmt, b_fmt)
    if op == "mult":
        return fx.mc_fix_mult_fmt(a_fmt, b_fmt)
    if op == "neg":
        return fx.mc_fix_neg_fmt(a_fmt)
    if op == "abs":
        return fx.mc_fix_abs_fmt(a_fmt)
    if op == "shift":
        return fx.mc_fix_shift_fmt(a_fmt, n)
    return a_fmt


def apply(op: str, a, a_fmt: FixFmt, b, b_fmt: FixFmt, n: int, r_fmt: FixFmt, rnd: Rnd, ovf: Ovf):
    """The model's result of one primitive call."""
    if op == "resize":
        return fx.mc_fix_resize(a, a_fmt, r_fmt, rnd, ovf)
    if op == "round":
        return fx.mc_fix_round(a, a_fmt, r_fmt, rnd)
    if op == "saturate":
        return fx.mc_fix_saturate(a, a_fmt, r_fmt, ovf)
    if op in BINARY:
        return getattr(fx, f"mc_fix_{op}")(a, a_fmt, b, b_fmt, r_fmt, rnd, ovf)
    if op == "shift":
        return fx.mc_fix_shift(a, a_fmt, n, r_fmt, rnd, ovf)
    return getattr(fx, f"mc_fix_{op}")(a, a_fmt, r_fmt, rnd, ovf)


def expected(vs: VectorSet) -> np.ndarray:
    out = np.empty(len(vs), dtype=np.int64)
    for sl, af, bf, rf, n in vs.groups():
        out[sl] = apply(vs.op, vs.a[sl], af, vs.b[sl], bf, n, rf, vs.rnd, vs.ovf)
    return out


def _random_fmt(rng: np.random.Generator, max_width: int) -> FixFmt:
    s = int(rng.integers(0, 2))
    w = int(rng.integers(max(1, s + 1) if s else 1, max_width + 1))
    f = int(rng.integers(-4, w + 5))
    return FixFmt(s, w - s - f, f)


def _corners(fmt: FixFmt, shifts: list[int]) -> np.ndarray:
    lo, hi = fmt.min_code, fmt.max_code
    c = {lo, lo + 1, hi, hi - 1, 0, 1, -1, lo // 2, hi // 2}
    for sh in shifts:  # ties and their neighbours for every dropped-bit count
        if sh >= 1:
            half = 1 << (sh - 1)
            for k in (0, 1, 2, 3, -1, -2, -3):
                base = k << sh
                c.update({base + half, base + half - 1, base + half + 1, base - half, base - half + 1})
            c.update({hi - (hi % (1 << sh)) + half, lo + half})
    return np.array(sorted(x for x in c if lo <= x <= hi), dtype=np.int64)


def _uniform(rng: np.random.Generator, fmt: FixFmt, m: int) -> np.ndarray:
    return rng.integers(fmt.min_code, fmt.max_code, size=m, endpoint=True, dtype=np.int64)


def generate(
    op: str, rnd: Rnd, ovf: Ovf, n_vectors: int = 100_000, seed: int = 0, max_width: int = 40, group: int = 2000
) -> VectorSet:
    """At least ``n_vectors`` vectors for ``op`` in mode (``rnd``, ``ovf``).

    Format triples are drawn at random (widths 1..``max_width``; result
    formats that both narrow and widen the full-precision result, so
    rounding, saturation and wrap all occur); triples whose intermediate
    breaks the 63-bit budget are redrawn, since the model refuses them.
    """
    rng = np.random.default_rng([seed, OPS[op], int(rnd), int(ovf)])
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("a", "b", "n", "a_fmt", "b_fmt", "r_fmt")}
    total = 0
    while total < n_vectors:
        a_fmt = _random_fmt(rng, max_width)
        b_fmt = _random_fmt(rng, max_width) if op in BINARY else a_fmt
        n = int(rng.integers(-12, 13)) if op == "shift" else 0
        full = full_fmt(op, a_fmt, b_fmt, n)
        # result: around the full format, dropping or adding up to a few bits
        r_s = int(rng.integers(0, 2))
        r_f = full.f + int(rng.integers(-12, 5))
        r_i = full.i + int(rng.integers(-6, 3))
        if r_s + r_i + r_f < 1:
            r_i = 1 - r_s - r_f
        r_fmt = FixFmt(r_s, r_i, r_f)
        if (
            max(full.width, r_fmt.width) > fx.BUDGET_BITS
            or FixFmt(full.s, full.i, max(full.f, r_f)).width > fx.BUDGET_BITS
        ):
            continue
        sh = [full.f - r_f, a_fmt.f - r_f]
        ca, cb = _corners(a_fmt, sh), _corners(b_fmt, sh)
        # every corner of a against every corner of b, then random fill
        if op in BINARY:
            a_c = np.repeat(ca, len(cb))
            b_c = np.tile(cb, len(ca))
        else:
            a_c, b_c = ca, np.zeros_like(ca)
        m = max(group - len(a_c), 0)
        a = np.r_[a_c, _uniform(rng, a_fmt, m)]
        b = np.r_[b_c, _uniform(rng, b_fmt, m)] if op in BINARY else np.zeros_like(a)
        k = len(a)
        parts["a"].append(a)
        parts["b"].append(b)
        parts["n"].append(np.full(k, n, dtype=np.int64))
        for key, f in (("a_fmt", a_fmt), ("b_fmt", b_fmt), ("r_fmt", r_fmt)):
            parts[key].append(np.tile(np.array([f.s, f.i, f.f], dtype=np.int64), (k, 1)))
        total += k
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return VectorSet(op, rnd, ovf, **cat)


def modes():
    """Every (rnd, ovf) pair; ``round`` ignores ovf and ``saturate`` ignores
    rnd, but each is still run in every pair so the encodings are checked."""
    return [(r, o) for r in Rnd for o in Ovf]
