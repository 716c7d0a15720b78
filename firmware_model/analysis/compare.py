"""Compare two traces: a reference A (e.g. the float run) and a trace under test B
(fixed point, C, VHDL, or a HIL log read from CSV/npz) -- ``hilkit compare A B``.

Alignment.  The traces may be sampled at different rates and B may lag A.  B is
shifted by the delay (``t_B - delay``, so a positive delay means B is late), then
both are resampled onto the *coarser* trace's own sample instants inside the
common time span, with a zero-order hold: the value at or before each instant.
The controller's signals are piecewise constant (each loop holds its output for
a period), so the held value is what the hardware had at that instant, whereas
linear interpolation would invent values between two updates and blur a one-
period disagreement into two half errors.  Using the coarser axis means every
compared sample of the coarser trace is an actual recorded sample, never a
repeated one.  Instants within a thousandth of the finer period count as equal,
so float time axes built as ``k*dt`` at two rates coincide where they should.
All reported times are on A's time axis.

Delay.  ``delay="auto"`` tries every integer multiple of the coarser period in
±``max_delay_s`` on one lead signal and keeps the shift with the least RMS error
(ties go to the smaller shift); one delay serves every signal of the pair.

Metrics per signal (in the signal's unit): max |B-A|, RMS, SQNR
``10 log10(sum A^2 / sum (B-A)^2)`` (+inf when B == A; -inf when A is all zero
and B is not), the max error in LSBs of B's format (``B.meta["lsb"][name]``,
which the fixed-point traces carry), the instant of the max error and the first
instant beyond the tolerance.
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from firmware_model.inputs import Int, Real
from firmware_model.sim.trace import Trace

#: instants closer than this fraction of the finer period are the same instant
SAME_INSTANT = 1e-3
#: default search range of delay="auto" (s): a few periods of the slowest loop
MAX_DELAY_S = 1e-3
#: plotted points per line; longer series are reduced to per-bin min/max so spikes stay visible
PLOT_POINTS = 8000

# The domains of the parameters (the CLI's options and the API's arguments alike).  NaN would
# pass every tolerance test and shift every sample out of the common span, so nothing here may
# be non-finite.
#: a tolerance in the signal's unit: 0 asks for equality; above 1e12 no signal's range is met
TOL = Real(ge=0, le=1e12)
#: B's given lag behind A (s): either sign, at most an hour
DELAY = Real(ge=-3600, le=3600)
#: search range of the auto delay (s): each multiple of the coarser period in it is tried
MAX_DELAY = Real(ge=0, le=1.0)
#: drive of a batch trace
DRIVE = Int(ge=0, le=10**6)


@dataclass
class SignalMetrics:
    """Errors of one signal, B - A, on the common axis (values in ``unit``, times in s on A's axis)."""

    name: str
    unit: str
    n_samples: int
    max_abs_err: float
    rms_err: float
    sqnr_db: float
    lsb: float | None
    err_lsb: float | None
    t_max_err: float
    tol: float | None
    first_out_of_tol_s: float | None

    @property
    def out_of_tol(self) -> bool:
        return self.first_out_of_tol_s is not None


@dataclass
class CompareResult:
    """What :func:`compare` found; ``t`` and the value arrays are the resampled, compared series."""

    t: np.ndarray
    a_values: dict[str, np.ndarray]
    b_values: dict[str, np.ndarray]
    metrics: dict[str, SignalMetrics]
    skipped: dict[str, str]
    delay_s: float
    delay_mode: str  # "auto" or "given"
    lead: str | None
    max_delay_s: float
    dt_a_s: float
    dt_b_s: float
    grid: str  # "a" or "b": whose sample instants were compared
    drive: int
    meta_a: dict = field(default_factory=dict)
    meta_b: dict = field(default_factory=dict)
    a_path: str | None = None
    b_path: str | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def out_of_tol(self) -> list[str]:
        return [n for n, m in self.metrics.items() if m.out_of_tol]

    @property
    def dt_compared_s(self) -> float:
        return self.dt_a_s if self.grid == "a" else self.dt_b_s

    def to_dict(self, a_label: str = "A", b_label: str = "B") -> dict:
        """Everything but the arrays, JSON-ready (non-finite floats as the strings "inf", "-inf", "nan")."""
        d = {
            "labels": {"a": a_label, "b": b_label},
            "inputs": {"a": self.a_path, "b": self.b_path},
            "delay_s": self.delay_s,
            "delay_mode": self.delay_mode,
            "lead": self.lead,
            "max_delay_s": self.max_delay_s,
            "rates_hz": {"a": 1 / self.dt_a_s, "b": 1 / self.dt_b_s, "compared": 1 / self.dt_compared_s},
            "grid": self.grid,
            "drive": self.drive,
            "span_s": [float(self.t[0]), float(self.t[-1])],
            "n_samples": int(self.t.size),
            "skipped": self.skipped,
            "out_of_tol": self.out_of_tol,
            "warnings": self.warnings,
            "signals": {n: asdict(m) for n, m in self.metrics.items()},
            "meta": {"a": self.meta_a, "b": self.meta_b},
        }
        return _jsonable(d)


# --- alignment ----------------------------------------------------------------------------

#: default lead signals of the "auto" delay, in order (a drive's speed is
#: in every trace and is what a delay shows in first; variance across units
#: is no criterion)
LEADS = ("omega", "w_ref", "i_q")


def _period(t: np.ndarray) -> float:
    return float(np.median(np.diff(t)))


def _nonfinite(what: str, t: np.ndarray, v: np.ndarray, name: str) -> None:
    """ValueError naming ``name``'s non-finite samples (the count and the first instant)."""
    if not np.issubdtype(v.dtype, np.number):
        raise ValueError(f"{what}: {name}: not numeric (dtype {v.dtype})")
    bad = ~np.isfinite(v.reshape(v.shape[0], -1)).all(axis=1) if v.ndim else ~np.isfinite(v)
    if np.any(bad):
        k = int(np.argmax(bad))
        at = f"sample {k}" if name == "t" else f"t = {float(t[k]):.9g} s"
        raise ValueError(f"{what}: {name}: {int(np.count_nonzero(bad))} non-finite samples, first at {at}")


def check_trace(tr: Trace, what: str = "trace") -> None:
    """Raise ValueError unless ``tr`` has a usable time axis (finite, strictly increasing) and
    signals matching it."""
    t = np.asarray(tr.t)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"{what}: needs a 1-D time axis of at least 2 samples (got shape {t.shape})")
    _nonfinite(what, t, t, "t")
    if not np.all(np.diff(t) > 0):
        raise ValueError(f"{what}: time axis is not strictly increasing")
    for name, v in tr.signals.items():
        if np.asarray(v).shape[0] != t.size:
            raise ValueError(f"{what}: signal {name!r} has {np.asarray(v).shape[0]} samples, t has {t.size}")


def _align(
    ta: np.ndarray, tb: np.ndarray, delay_s: float, grid: str, eps: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compared instants (A's axis) and the zero-order-hold sample index into A and into B at each."""
    tb = tb - delay_s
    lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
    g = ta if grid == "a" else tb
    g = g[(g >= lo - eps) & (g <= hi + eps)]
    if g.size == 0:
        raise ValueError(
            f"the traces share no time span after a delay of {delay_s:.6g} s "
            f"(A: {ta[0]:.6g}..{ta[-1]:.6g} s, B shifted: {tb[0]:.6g}..{tb[-1]:.6g} s)"
        )
    ia = np.clip(np.searchsorted(ta, g + eps, side="right") - 1, 0, ta.size - 1)
    ib = np.clip(np.searchsorted(tb, g + eps, side="right") - 1, 0, tb.size - 1)
    return g, ia, ib


def _estimate_delay(ta, xa, tb, xb, grid: str, period: float, max_delay_s: float, eps: float) -> float:
    """The multiple of ``period`` within ±max_delay_s minimising the RMS error of one signal."""
    n_max = math.floor(max_delay_s / period + 1e-9)
    n0 = _align(ta, tb, 0.0, grid, eps)[0].size
    best_k, best_rms = 0, math.inf
    for k in sorted(range(-n_max, n_max + 1), key=abs):  # ties keep the smaller shift
        try:
            g, ia, ib = _align(ta, tb, k * period, grid, eps)
        except ValueError:
            continue
        if g.size < max(2, n0 // 2):  # a sliver of overlap fits anything
            continue
        rms = float(np.sqrt(np.mean((xb[ib] - xa[ia]) ** 2)))
        if rms < best_rms:
            best_k, best_rms = k, rms
    return round(best_k * period, 12)  # on a ps grid: k * a float period carries rounding noise


# --- metrics ------------------------------------------------------------------------------


def _metrics(
    name: str, unit: str, t: np.ndarray, a: np.ndarray, b: np.ndarray, lsb: float | None, tol: float | None
) -> SignalMetrics:
    err = b - a
    abs_err = np.abs(err)
    k = int(np.argmax(abs_err))
    max_abs = float(abs_err[k])
    p_err, p_ref = float(np.sum(err**2)), float(np.sum(a**2))
    if p_err == 0:
        sqnr = math.inf
    elif p_ref == 0:
        sqnr = -math.inf
    else:
        sqnr = 10 * math.log10(p_ref / p_err)
    first = None
    if tol is not None:
        out = np.flatnonzero(abs_err > tol)
        first = float(t[out[0]]) if out.size else None
    return SignalMetrics(
        name=name,
        unit=unit,
        n_samples=int(t.size),
        max_abs_err=max_abs,
        rms_err=float(np.sqrt(np.mean(err**2))),
        sqnr_db=sqnr,
        lsb=lsb,
        err_lsb=None if lsb is None else max_abs / lsb,
        t_max_err=float(t[k]),
        tol=tol,
        first_out_of_tol_s=first,
    )


def _unit(a: Trace, b: Trace, name: str) -> str:
    """The common unit; an empty/missing unit on one side (a CSV without units) takes the other's."""
    ua, ub = a.units.get(name, ""), b.units.get(name, "")
    if ua and ub and ua != ub:
        raise ValueError(f"signal {name!r}: units differ (A in {ua!r}, B in {ub!r}); convert one trace first")
    return ua or ub


def _lsb(b: Trace, name: str) -> float | None:
    lsb = b.meta.get("lsb")
    v = lsb.get(name) if isinstance(lsb, dict) else None
    return None if v is None else float(v)


def _pick_drive(tr: Trace, drive: int, what: str) -> Trace:
    batched = [v for v in tr.signals.values() if np.ndim(v) == 2]
    if not batched:
        return tr  # a single drive: it is the one meant
    n = batched[0].shape[1]
    if not 0 <= drive < n:
        raise ValueError(f"{what}: drive {drive} out of range (batch of {n})")
    return tr.drive(drive)


def _as_trace(x: Trace | str | Path) -> tuple[Trace, str | None]:
    return (x, None) if isinstance(x, Trace) else (Trace.load(x), str(x))


def compare(
    a: Trace | str | Path,
    b: Trace | str | Path,
    signals: list[str] | None = None,
    tol: float | dict[str, float] | None = None,
    delay: str | float = "auto",
    max_delay_s: float = MAX_DELAY_S,
    lead: str | None = None,
    drive: int | None = None,
    where: tuple[str, str] | None = None,
) -> CompareResult:
    """Compare B (under test) against A (reference); see the module doc for alignment and metrics.

    Parameters
    ----------
    a, b : Trace, or path of a ``.npz``/``.csv`` trace
    signals : names to compare (default: every name both traces have); names missing on
        either side are skipped and listed in ``result.skipped``
    tol : one tolerance for every signal, or {name: tolerance} (in the signal's unit)
    delay : "auto", or B's lag behind A in seconds (0: none)
    max_delay_s : search range of "auto" (s)
    lead : signal that sets the "auto" delay (default: the first of ``LEADS`` compared, else
        the compared signal of A with the largest variance, the first one on a tie)
    drive : drive of a batch trace (default 0)
    where : what to call A and B in refusals (default: their paths, else "A" and "B")

    Raises ValueError on units that differ, no common signal, no common time span, a bad
    trace (also: a compared signal with non-finite samples), a bad drive or lead, or a
    parameter outside its domain (:data:`TOL`, :data:`DELAY`, :data:`MAX_DELAY`, :data:`DRIVE`).
    """
    (a, a_path), (b, b_path) = _as_trace(a), _as_trace(b)
    wa, wb = where or (a_path or "A", b_path or "B")
    tols_in = tol.values() if isinstance(tol, dict) else ([] if tol is None else [tol])
    for name, v, dom in [
        *(("tol", x, TOL) for x in tols_in),
        ("max_delay_s", max_delay_s, MAX_DELAY),
        *([] if delay == "auto" else [("delay", delay, DELAY)]),
        *([] if drive is None else [("drive", drive, DRIVE)]),
    ]:
        why = dom.check(v)
        if why:
            raise ValueError(f"{name}: {why}")
    check_trace(a, wa)
    check_trace(b, wb)
    drive = 0 if drive is None else drive
    a, b = _pick_drive(a, drive, wa), _pick_drive(b, drive, wb)

    wanted = signals if signals is not None else a.names + [n for n in b.names if n not in a]
    names, skipped = [], {}
    for n in wanted:
        if n in a and n in b:
            names.append(n)
        else:
            skipped[n] = "missing in " + " and ".join(s for s, tr in (("A", a), ("B", b)) if n not in tr)
    if not names:
        raise ValueError(
            "no signal to compare: the traces have no common signal name"
            + (f" among {', '.join(wanted)}" if signals is not None else "")
        )
    units = {n: _unit(a, b, n) for n in names}
    tols = tol if isinstance(tol, dict) else dict.fromkeys(names, tol)
    unknown = sorted(set(tols) - set(names)) if isinstance(tol, dict) else []
    if unknown:
        raise ValueError(f"tolerance given for signal(s) not compared: {', '.join(unknown)}")

    for tr, w in ((a, wa), (b, wb)):  # a NaN sample passes every tolerance test: refused
        for n in names:
            _nonfinite(w, np.asarray(tr.t), np.asarray(tr[n]), f"signal {n}")
    ta, tb = np.asarray(a.t, float), np.asarray(b.t, float)
    dt_a, dt_b = _period(ta), _period(tb)
    grid = "a" if dt_a >= dt_b else "b"  # the coarser; A's on equal rates
    eps = SAME_INSTANT * min(dt_a, dt_b)
    fa = {n: np.asarray(a[n], float) for n in names}
    fb = {n: np.asarray(b[n], float) for n in names}

    warnings: list[str] = []
    if delay == "auto":
        if lead is None:
            lead = next((n for n in LEADS if n in names), None) or max(
                names, key=lambda n: float(np.var(fa[n]))
            )  # max() keeps the first of equals
        elif lead not in names:
            raise ValueError(f"lead signal {lead!r} is not among the compared signals")
        delay_s = _estimate_delay(ta, fa[lead], tb, fb[lead], grid, max(dt_a, dt_b), max_delay_s, eps)
        mode = "auto"
        if delay_s != 0 and abs(delay_s) > max_delay_s - max(dt_a, dt_b) / 2:
            warnings.append(
                f"the estimated delay {delay_s * 1e6:.4g} us is at the edge of the search range "
                f"(±{max_delay_s * 1e6:g} us): widen it, or choose another lead than {lead!r}"
            )
    else:
        delay_s, mode, lead = float(delay), "given", None

    t, ia, ib = _align(ta, tb, delay_s, grid, eps)
    va = {n: fa[n][ia] for n in names}
    vb = {n: fb[n][ib] for n in names}
    metrics = {n: _metrics(n, units[n], t, va[n], vb[n], _lsb(b, n), tols.get(n)) for n in names}
    return CompareResult(
        t=t,
        a_values=va,
        b_values=vb,
        metrics=metrics,
        skipped=skipped,
        delay_s=delay_s,
        delay_mode=mode,
        lead=lead,
        max_delay_s=max_delay_s,
        dt_a_s=dt_a,
        dt_b_s=dt_b,
        grid=grid,
        drive=drive,
        meta_a=dict(a.meta),
        meta_b=dict(b.meta),
        a_path=a_path,
        b_path=b_path,
        warnings=warnings,
    )


# --- report -------------------------------------------------------------------------------


def _jsonable(x):
    """JSON-safe copy: non-finite floats as strings, numpy scalars as Python, the rest via str()."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    return str(x)


def _fmt(v: float | None, spec: str = ".4g") -> str:
    if v is None:
        return "-"
    return ("+inf" if v > 0 else "-inf") if math.isinf(v) else format(v, spec)


def _fmt_ms(v: float | None) -> str:
    return "-" if v is None else f"{v * 1e3:.4g} ms"


#: summary columns: header, cell text, sort key -- shared by the text table and the HTML
COLUMNS: list[tuple[str, Callable[[SignalMetrics], str], Callable[[SignalMetrics], float | str]]] = [
    ("signal", lambda m: m.name, lambda m: m.name),
    ("unit", lambda m: m.unit, lambda m: m.unit),
    ("max abs err", lambda m: _fmt(m.max_abs_err), lambda m: m.max_abs_err),
    ("RMS err", lambda m: _fmt(m.rms_err), lambda m: m.rms_err),
    ("SQNR dB", lambda m: _fmt(m.sqnr_db, ".1f"), lambda m: m.sqnr_db),
    ("err LSB", lambda m: _fmt(m.err_lsb, ".3g"), lambda m: -1.0 if m.err_lsb is None else m.err_lsb),
    (
        "first out of tol",
        lambda m: _fmt_ms(m.first_out_of_tol_s),
        lambda m: math.inf if m.first_out_of_tol_s is None else m.first_out_of_tol_s,
    ),
]


def text_table(result: CompareResult) -> str:
    """The summary as aligned text (the CLI prints it)."""
    rows = [[c[0] for c in COLUMNS]] + [[c[1](m) for c in COLUMNS] for m in result.metrics.values()]
    widths = [max(len(r[i]) for r in rows) for i in range(len(COLUMNS))]
    lines = [
        "  ".join(cell.ljust(w) if i < 2 else cell.rjust(w) for i, (cell, w) in enumerate(zip(r, widths))) for r in rows
    ]
    for m in result.metrics.values():
        if m.out_of_tol:
            lines.append(
                f"out of tolerance: {m.name} (|err| > {m.tol:g} {m.unit} from {_fmt_ms(m.first_out_of_tol_s)})"
            )
    return "\n".join(lines)


def skipped_text(skipped: dict[str, str]) -> str:
    """The skipped signals grouped by reason (a fixed-point trace has dozens of codes that a
    float trace lacks: one line, not a page)."""
    by: dict[str, list[str]] = {}
    for n, why in skipped.items():
        by.setdefault(why, []).append(n)
    return "; ".join(f"{len(ns)} {why}: {', '.join(ns[:6])}{', ...' if len(ns) > 6 else ''}" for why, ns in by.items())


class TraceFileError(ValueError):
    """A trace file that cannot be compared: the path and why."""

    def __init__(self, path: str, reason: str):
        super().__init__(f"{path}: {reason}")


def load_trace(path: str, what: str) -> Trace:
    """The trace at ``path`` (.npz, .csv or .mf4) checked for comparison (:func:`check_trace`);
    :class:`TraceFileError` naming the path and the reason otherwise."""
    if not Path(path).exists():
        raise TraceFileError(path, "no such file")
    if not Path(path).is_file():
        raise TraceFileError(path, "not a file")
    try:
        tr = Trace.load(path)
    except KeyError as e:
        raise TraceFileError(path, f"not a hilkit trace (no {e} entry)") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, UnicodeDecodeError) as e:
        raise TraceFileError(path, f"not a readable trace ({type(e).__name__}: {e})") from None
    try:
        check_trace(tr, what)
    except ValueError as e:
        raise TraceFileError(path, str(e).removeprefix(f"{what}: ")) from None
    return tr
