"""Range and overflow analysis of the fixed-point firmware, and format
proposals (``hilkit ranges``): the idea of a fixed-point tool's proposals,
on our spec.

:func:`measure` runs scenarios in ``fixed`` mode under a
:class:`~firmware_model.mc_fix.RangeMonitor`: every primitive whose result
is a spec signal's format records the range of its rounded results before
overflow handling, and how many fell outside (saturated or wrapped).  So
the range is what the arithmetic *wanted*, also where the format clipped it,
and internal signals (``iq_sum``, ``omega_ff``, the current-PI sums) are seen
as well as the exchanged ones.

:func:`propose` shrinks formats one signal at a time: the integer bits to
what the run needed (plus ``margin_bits``), then the fractional bits by
bisection, each candidate accepted only if the spec still derives (every
block's format rules hold) and the fixed run still matches the float
reference within the tolerances given (max |error| per signal).  The
search is greedy in spec order; the proposal is checked once more as a
whole.  Only ranges the runs reach are seen: propose from the scenarios
that bound the drive's use.
"""

from __future__ import annotations

import dataclasses
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TypeGuard

import numpy as np

from firmware_model.build import accept
from firmware_model.mc_fix import FixFmt, RangeMonitor, to_real
from firmware_model.sim.scenario import Scenario
from firmware_model.spec import schema as spec_mod
from firmware_model.spec.params import Params
from firmware_model.spec.schema import SignalFmt, Spec, SpecError


@dataclass(frozen=True)
class RangeStat:
    """What a run did with one signal (codes of ``fmt``)."""

    name: str
    fmt: FixFmt
    min_code: int
    max_code: int
    results: int
    saturated: int  # results outside the format, saturated (SAT)
    wrapped: int  # results outside the format, wrapped (WRAP: modular by design, e.g. an angle)

    @property
    def exercised(self) -> bool:
        return self.min_code != self.max_code

    @property
    def needed_s(self) -> int:
        return 1 if (self.fmt.s or self.min_code < 0) else 0

    @property
    def needed_i(self) -> int:
        """Fewest integer bits holding [min, max] at the format's F (may be negative)."""
        mag = max(self.max_code.bit_length(), (-self.min_code - 1).bit_length() if self.min_code < 0 else 0)
        return mag - self.fmt.f

    @property
    def headroom_bits(self) -> int:
        """Integer bits unused by the run (negative: the format clipped it)."""
        return self.fmt.i - self.needed_i

    def value(self, code: int) -> float:
        return float(to_real(code, self.fmt))


def measure(
    spec: Spec, runs: list[tuple[Scenario, str]], params: Params | None = None, engine: str = "compiled"
) -> dict[str, RangeStat]:
    """The ranges of every spec signal over the fixed-mode ``runs``; ``engine`` "compiled": the
    closed-loop kernel records them in probes it was traced with, the same stats as the numpy
    models' (tests/test_ranges.py)."""
    from firmware_model.sim import modes

    params = params or accept(spec)
    named = {n: s.fmt for n, s in params.signals.items()}
    with RangeMonitor(named) as mon:  # one monitor merges the runs
        for sc, ctl in runs:
            modes.run(spec, sc, ctl, mode="fixed", params=params, engine=engine)
    merged = mon.stats
    return {n: RangeStat(n, named[n], *merged[n]) for n in named if n in merged}


def report(stats: dict[str, RangeStat], params: Params) -> str:
    """A text table: per signal the format, the range (per unit), headroom bits and overflows."""
    head = (
        f"{'signal':<17} {'format':<11} {'min':>12} {'max':>12} {'need I':>6} {'headroom':>8} "
        f"{'saturated':>9} {'wrapped':>8} {'results':>8}  1.0 ="
    )
    lines = [head, "-" * len(head)]
    for n, st in stats.items():
        flag = (
            ("  <-- saturates" if st.saturated else "")
            + ("  (wraps: modular)" if st.wrapped else "")
            + ("" if st.exercised else "  (constant: not exercised)")
        )
        lines.append(
            f"{n:<17} {str(st.fmt):<11} {st.value(st.min_code):>12.6g} {st.value(st.max_code):>12.6g} "
            f"{st.needed_i:>6} {st.headroom_bits:>8} {st.saturated:>9} {st.wrapped:>8} {st.results:>8}  "
            f"{params.signals[n].one}{flag}"
        )
    unseen = [n for n in params.signals if n not in stats]
    if unseen:
        lines.append(f"not produced by the blocks' arithmetic in these runs (inputs or unused): {', '.join(unseen)}")
    return "\n".join(lines)


def buildable(spec: Spec) -> Params:
    """The spec's parameters, after every block of the firmware accepted its
    formats (:func:`~firmware_model.build.accept` checks them: SpecError naming
    the key, the block and the rule otherwise)."""
    return accept(spec)


def with_formats(spec: Spec, fmts: dict[str, FixFmt]) -> Spec:
    """``spec`` with the signal formats ``fmts`` replaced (validated by :func:`~firmware_model.build.accept`)."""
    sig = dict(spec.signals)
    for n, f in fmts.items():
        sig[n] = SignalFmt(f, spec.signals[n].one)
    return dataclasses.replace(spec, signals=sig)


@dataclass
class Proposal:
    formats: dict[str, tuple[FixFmt, FixFmt]]  # name -> (spec's, proposed)
    errors: dict[str, float]  # final max |error| per tolerance signal
    evaluations: int
    refused: dict[str, str]  # name -> why a smaller format was not taken

    @property
    def bits_saved(self) -> int:
        return sum(a.width - b.width for a, b in self.formats.values())


def propose(
    spec: Spec,
    runs: list[tuple[Scenario, str]],
    tol: dict[str, float],
    signals: list[str] | None = None,
    margin_bits: int = 1,
    log=None,
) -> Proposal:
    """The smallest formats (see the module doc) for ``signals`` (default:
    every signal the runs produce) keeping each ``tol`` signal of every run
    within its tolerance of the float reference."""
    from firmware_model.sim import float_loop as sim
    from firmware_model.sim import modes

    if not tol:
        raise ValueError("propose: give at least one tolerance (signal -> max |error|, in its unit)")
    params = accept(spec)
    refs = [sim.run_float(spec, sc, ctl) for sc, ctl in runs]
    for name in tol:
        if name not in refs[0]:
            raise ValueError(
                f"propose: tolerance signal {name!r} is not in the trace (known: {', '.join(refs[0].names)})"
            )
    n_eval = 0

    def errors(fmts: dict[str, FixFmt]) -> dict[str, float] | str:
        """max |error| per tol signal over the runs, or why the formats are refused."""
        nonlocal n_eval
        n_eval += 1
        try:
            cand = with_formats(spec, fmts)
            p = buildable(cand)
            worst = dict.fromkeys(tol, 0.0)
            for (sc, ctl), ref in zip(runs, refs):
                tr = modes.run(cand, sc, ctl, mode="fixed", params=p, engine="numpy")
                for s in tol:
                    worst[s] = max(worst[s], float(np.max(np.abs(tr[s] - ref[s]))))
            return worst
        except (SpecError, ValueError) as e:
            return f"refused by the spec or a block: {e}"

    def ok(res: dict[str, float] | str) -> TypeGuard[dict[str, float]]:
        return not isinstance(res, str) and all(res[s] <= tol[s] for s in tol)

    base = errors({})
    if not ok(base):
        raise ValueError(f"propose: the spec itself is not within the tolerances: {base} > {tol}")
    stats = measure(spec, runs, params)
    names = [n for n in (signals or list(params.signals)) if n in stats and stats[n].exercised]
    refused: dict[str, str] = {
        n: "not exercised by the runs (constant)" for n in (signals or []) if n in stats and not stats[n].exercised
    }
    accepted: dict[str, FixFmt] = {}
    for n in names:
        st, f0 = stats[n], stats[n].fmt
        # a wrapping signal is modular (an angle): its range is the format's, keep I
        i_new = f0.i if st.wrapped else min(f0.i, st.needed_i + margin_bits)
        best = f0
        if i_new < f0.i:
            res = errors({**accepted, n: FixFmt(f0.s, i_new, f0.f)})
            if ok(res):
                best = FixFmt(f0.s, i_new, f0.f)
            else:
                refused[n] = f"I = {i_new}: {res if isinstance(res, str) else 'out of tolerance'}"
        lo, hi = max(0, -best.i + 1 - best.s), best.f  # keep width >= 1
        while lo < hi:  # the smallest F within tolerance (bisection: error grows as F shrinks)
            mid = (lo + hi) // 2
            res = errors({**accepted, n: FixFmt(best.s, best.i, mid)})
            if ok(res):
                hi = mid
            else:
                lo = mid + 1
                refused.setdefault(n, f"F = {mid}: {res if isinstance(res, str) else 'out of tolerance'}")
        best = FixFmt(best.s, best.i, hi)
        if best != f0:
            accepted[n] = best
        if log:
            log(f"{n}: {f0} -> {best}")
    final = errors(accepted)
    if not ok(final):  # greedy steps passed one by one; the whole must too
        raise RuntimeError(f"propose: the combined proposal leaves the tolerances: {final}")
    return Proposal({n: (stats[n].fmt, f) for n, f in accepted.items()}, final, n_eval, refused)


_SIF = r"(^\s*{name}\s*=\s*\{{\s*sif\s*=\s*\[)\s*-?\d+\s*,\s*-?\d+\s*,\s*-?\d+\s*(\])"


def write_spec(spec_path: str | Path, proposal: Proposal, out: str | Path) -> Path:
    """The spec file with the proposed signal formats (comments kept), validated
    before it is written."""
    text = Path(spec_path).read_text(encoding="utf-8")
    for n, (_, f) in proposal.formats.items():
        text, k = re.subn(
            _SIF.format(name=re.escape(n)), rf"\g<1>{f.s}, {f.i}, {f.f}\g<2>", text, count=1, flags=re.MULTILINE
        )
        if k != 1:
            raise ValueError(f"{spec_path}: formats.signals.{n}: no `sif = [S, I, F]` entry to rewrite")
    out = Path(out)
    buildable(spec_mod.validate(tomllib.loads(text), out))  # nothing is written for a spec that does not build
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(out)
    return out
