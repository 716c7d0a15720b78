"""The paper's three experiments (§IV, Figs. 5-7) for the three velocity
controllers: traces, figures, metrics.json and a markdown table beside the
paper's numbers.

Metric definitions (the paper names its metrics but does not define them;
these are the usual ones, stated so they can be checked):

- step: ``overshoot_pct`` = (max w - w_ref) / w_ref * 100 after the step;
  ``settling_time_s`` = time from the step until w stays within 2 % of w_ref.
- load: ``max_drop_rpm`` = w_ref - min w after the load step;
  ``restabilized_at_s`` = the time (absolute, as the paper gives it) after
  which w stays within ``BAND_RPM`` of w_ref (nan: never; the paper's load hits at
  ~12.5 ms, load.toml's once every controller has settled: metrics.md shifts the paper's
  figure to that clock); ``fluctuation_rpm`` =
  peak to peak of w from then to the end -- nan (null in metrics.json) when w never
  re-stabilises, since there is no settled band to fluctuate in.
- noise: over the steady window (after ``NOISE_WINDOW_S``), with the error
  w_ref - w and w the true speed (the noise is on the feedback only):
  ``max_error_rpm`` = max |error|, ``std_error_rpm`` its standard deviation (the
  paper's two), ``mean_error_rpm`` its mean and ``rms_error_rpm`` its RMS (a bias
  that the std hides: RMS**2 = mean**2 + std**2).

The paper's seven metrics (:data:`PAPER`) are the ones ranked (RCSMC < CSMC < PI);
the others are reported beside them.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.sim import scenario as scen
from firmware_model.sim.scenario import CONTROLLERS
from firmware_model.sim.trace import Trace

PAPER: dict[str, dict[str, dict[str, float]]] = {
    "step": {
        "rcsmc": {"overshoot_pct": 1.8, "settling_time_s": 0.003},
        "csmc": {"overshoot_pct": 3.4, "settling_time_s": 0.006},
        "pi": {"overshoot_pct": 5.5, "settling_time_s": 0.008},
    },
    "load": {
        "rcsmc": {"max_drop_rpm": 8, "restabilized_at_s": 0.0134, "fluctuation_rpm": 6},
        "csmc": {"max_drop_rpm": 15, "restabilized_at_s": 0.0138, "fluctuation_rpm": 9},
        "pi": {"max_drop_rpm": 27, "restabilized_at_s": 0.0175, "fluctuation_rpm": 11},
    },
    "noise": {
        "rcsmc": {"max_error_rpm": 21, "std_error_rpm": 16},
        "csmc": {"max_error_rpm": 37, "std_error_rpm": 22},
        "pi": {"max_error_rpm": 56, "std_error_rpm": 34},
    },
}
#: when the paper's load step hits (Fig. 6, read off the figure): its restabilized_at_s figures
#: are on that clock; metrics.md shifts them to the load scenario's (:func:`paper_figure`)
PAPER_LOAD_T_S = 0.0125
SETTLE_FRAC = 0.02
BAND_RPM = 10.0
NOISE_WINDOW_S = 0.015


def _stays_within(t, err, band, t_from):
    """First time >= t_from after which |err| <= band until the end (nan if never)."""
    after = t >= t_from
    bad = np.flatnonzero(after & (np.abs(err) > band))
    if len(bad) == 0:
        return float(t[np.flatnonzero(after)[0]])
    if bad[-1] + 1 >= len(t):
        return float("nan")
    return float(t[bad[-1] + 1])


def step_response(t: np.ndarray, y: np.ndarray, target: float, band: float, t0: float = 0.0) -> tuple[float, float]:
    """A step of ``y`` to ``target`` at ``t0``: (overshoot past the target in % of |target|,
    negative when ``y`` never reaches it; settling time from ``t0`` to the instant after which
    |y - target| <= ``band`` to the end, nan if never).  The paper's step metrics and a bench
    run's limits both read it."""
    after = t >= t0
    a = abs(target)
    over = float((np.max(y[after] * math.copysign(1.0, target)) - a) / a * 100.0)
    return over, _stays_within(t, y - target, band, t0) - t0


#: the signals :func:`metrics` reads (a run for metrics only records these)
METRIC_SIGNALS = ("omega", "w_ref")


def metrics(name: str, tr: Trace, sc: scen.Scenario) -> dict[str, float]:
    t, w, w_ref = tr.t, tr["omega"], tr["w_ref"]
    if name == "step":
        t0 = float(sc.reference.t[0])
        ref = float(sc.reference.v[-1])
        over, settle = step_response(t, w, ref, SETTLE_FRAC * abs(ref), t0)
        return {"overshoot_pct": over, "settling_time_s": settle}
    if name == "load":
        t0 = float(sc.load.t[0])
        after = t >= t0
        ref_after = w_ref[after]
        stab = _stays_within(t, w - w_ref, BAND_RPM, t0)
        return {
            "max_drop_rpm": float(np.max(ref_after - w[after])),
            "restabilized_at_s": stab,
            "fluctuation_rpm": float(np.ptp(w[t >= stab])) if np.isfinite(stab) else math.nan,
        }
    if name == "noise":
        win = t >= NOISE_WINDOW_S
        err = w_ref[win] - w[win]
        return {
            "max_error_rpm": float(np.max(np.abs(err))),
            "std_error_rpm": float(np.std(err)),
            "mean_error_rpm": float(np.mean(err)),
            "rms_error_rpm": float(np.sqrt(np.mean(err**2))),
        }
    raise ValueError(f"no metrics for scenario {name!r}")


def tracking_metrics(tr: Trace, sc: scen.Scenario) -> dict[str, float]:
    """A position scenario's tracking error e = theta_ref - theta (degrees,
    mechanical): ``max_error_deg``, ``rms_error_deg`` over the run and
    ``final_error_deg`` at its end."""
    err = sc.reference(tr.t) - tr["theta"]
    return {
        "max_error_deg": float(np.max(np.abs(err))),
        "rms_error_deg": float(np.sqrt(np.mean(err**2))),
        "final_error_deg": float(err[-1]),
    }


def figure(name: str, traces: dict[str, Trace], path: Path, sc: scen.Scenario | None = None) -> Path:
    """Speed (or, for a position scenario ``sc``, position and its tracking
    error) and i_q of the controllers overlaid, as the paper's Figs. 5-7."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    reference = sc.reference if sc is not None and sc.kind == "position" else None  # a position scenario's
    position = reference is not None
    fig, axes = plt.subplots(3 if position else 2, 1, figsize=(8, 8 if position else 6), sharex=True)
    ax_w, ax_i = axes[0], axes[-1]
    styles = {"rcsmc": ("C3", "-"), "csmc": ("C0", "--"), "pi": ("C2", "-.")}
    first = next(iter(traces.values()))
    ref = reference(first.t) if reference is not None else first["w_ref"]
    ax_w.plot(first.t * 1e3, ref, "k:", lw=1, label="reference")
    for c, tr in traces.items():
        col, ls = styles.get(c, (None, "-"))
        ax_w.plot(tr.t * 1e3, tr["theta"] if position else tr["omega"], color=col, ls=ls, lw=1.2, label=c.upper())
        if reference is not None:
            axes[1].plot(tr.t * 1e3, reference(tr.t) - tr["theta"], color=col, ls=ls, lw=1.0, label=c.upper())
        ax_i.plot(tr.t * 1e3, tr["i_q"], color=col, ls=ls, lw=1.0, label=c.upper())
    ax_w.set_ylabel("position [deg]" if position else "speed [rpm]")
    if position:
        axes[1].set_ylabel("tracking error [deg]")
    ax_i.set_ylabel("i_q [A]")
    ax_i.set_xlabel("time [ms]")
    ax_w.set_title(
        {
            "step": "Velocity step (paper Fig. 5)",
            "load": "Load step 1.2 N·m (paper Fig. 6)",
            "noise": "Noise on the velocity feedback (paper Fig. 7)",
            "trajectory": "Point-to-point moves through the position loop",
        }.get(name, name)
    )
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def markdown(results: dict, columns: dict[str, dict] | None = None) -> str:
    """Table: scenario | metric | controller | each result column | paper (— where the paper
    gives none); a result that never happened (nan) reads "never"."""
    columns = columns or {"hilkit": results}
    head = "| scenario | metric | controller | " + " | ".join(columns) + " | paper |"
    lines = [head, "|" + "---|" * (4 + len(columns))]
    for s, per_c in PAPER.items():
        shown = dict.fromkeys(per_c["rcsmc"])
        for col in columns.values():  # the paper's metrics first, then those the paper lacks
            shown.update(dict.fromkeys(col.get(s, {}).get("rcsmc", {})))
        for m in shown:
            for c in CONTROLLERS:
                vals = []
                for col in columns.values():
                    v = col.get(s, {}).get(c, {}).get(m)
                    vals.append("—" if v is None else (f"{v:.4g}" if np.isfinite(v) else "never"))
                paper = paper_figure(s, c, m)
                lines.append(
                    f"| {s} | {m} | {c} | " + " | ".join(vals) + f" | {'—' if paper is None else f'{paper:g}'} |"
                )
    return "\n".join(lines) + "\n"


def paper_figure(scenario: str, controller: str, metric: str) -> float | None:
    """The paper's figure of a metric, on hilkit's clock: restabilized_at_s shifted from the
    paper's load instant (:data:`PAPER_LOAD_T_S`) to load.toml's."""
    v = PAPER[scenario][controller].get(metric)
    if v is None or metric != "restabilized_at_s":
        return v
    return v - PAPER_LOAD_T_S + float(scen.load("load").load.t[0])


def strict_metrics(ms: dict[str, float]) -> dict:
    """{metric: value} for strict JSON: a metric that never happened (e.g.
    never re-stabilised, nan) is null."""
    return {m: (v if np.isfinite(v) else None) for m, v in ms.items()}


def strict(results: dict) -> dict:
    """:func:`strict_metrics` of {scenario: {controller: {metric: value}}}."""
    return {s: {c: strict_metrics(ms) for c, ms in per_c.items()} for s, per_c in results.items()}


def ranking_holds(results: dict) -> dict[str, dict[str, bool]]:
    """Per scenario and each of the paper's metrics: RCSMC < CSMC < PI (smaller is better)?"""
    out: dict[str, dict[str, bool]] = {}
    for s, per_c in results.items():
        out[s] = {}
        for m in PAPER[s]["rcsmc"]:
            v = [per_c[c][m] for c in CONTROLLERS]
            out[s][m] = bool(np.all(np.isfinite(v)) and v[0] < v[1] < v[2])
    return out


MODE_TEXT = {
    "float": "the float reference controllers",
    "fixed": "the bit-true fixed-point firmware (Python model of the DSP and FPGA code, generated coefficients)",
    "sil": "the DSP firmware C built by gcc and the bit-true FPGA model",
    "cosim": "the DSP model and the FPGA current loop as VHDL in GHDL (cocotb)",
}


def describe(spec, gains: str = "spec", continuous: bool = False, mode: str = "float") -> str:
    """One paragraph for metrics.md: which gains, mode and time model a run used."""
    g = spec["gains_paper"] if gains == "paper" else spec["gains"]
    which = (
        "the paper's printed gains ([gains.paper])"
        if gains == "paper"
        else "the spec's gains ([gains]: the sampled reading of docs/paper_gains.md)"
    )
    r = spec["rates"]
    when = (
        "near-continuous time (ideal sensors, no dead time, every loop at 200 MHz)"
        if continuous
        else f"the hardware rates (PWM and current loop {r['current_loop_hz'] / 1e3:g} kHz, velocity "
        f"{r['velocity_loop_hz'] / 1e3:g} kHz), ADC and encoder quantisation, dead time"
    )
    vals = ", ".join(
        f"{k} = {g[k]:g}"
        for k in ("c0", "c1", "c2", "c3", "c4", "c5", "lambda1", "lambda2", "current_kp", "current_ki")
        if k in g
    )
    return f"Run with {which}, {MODE_TEXT[mode]}, in {when}: {vals}."


def write_modes_table(results: dict[str, dict], out_dir: Path) -> Path:
    """``out_dir/modes.md`` (+ ``modes.json``): every metric of every mode side
    by side with the paper's, and whether the ranking holds in each mode."""
    out_dir = Path(out_dir)
    rank = {m: ranking_holds(r) for m, r in results.items()}
    md = [
        "# The paper's experiments in every mode",
        "",
        markdown(results, results),
        "",
        "Ranking RCSMC < CSMC < PI per metric:",
        "",
    ]
    for m, rk in rank.items():
        md.append(
            f"- {m}: " + ", ".join(f"{s}.{k} {'yes' if ok else 'NO'}" for s, ks in rk.items() for k, ok in ks.items())
        )
    (out_dir / "modes.md").write_text("\n".join(md) + "\n")
    clean = {m: strict(r) for m, r in results.items()}
    (out_dir / "modes.json").write_text(
        json.dumps({"metrics": clean, "ranking": rank, "paper": PAPER}, indent=2, allow_nan=False) + "\n"
    )
    return out_dir / "modes.md"


def write_scenario(out_dir: Path, sc: scen.Scenario, traces: dict[str, Trace], suffix: str = "", log=print) -> None:
    """The traces of one scenario, one per controller (``{scenario}_{controller}{suffix}.npz``
    and ``.csv``), and for one drive their figure (``{scenario}{suffix}.png``)."""
    for c, tr in traces.items():
        for ext in ("npz", "csv"):
            log(f"wrote {tr.save(out_dir / f'{sc.name}_{c}{suffix}.{ext}')}")
    if all(int(tr.meta.get("batch", 1)) == 1 for tr in traces.values()):  # (a batch: a figure per drive is noise)
        log(f"wrote {figure(sc.name, traces, out_dir / f'{sc.name}{suffix}.png', sc)}")


def run_paper(run, out_dir: Path, scenarios=("step", "load", "noise"), log=print, about: str = "") -> dict:
    """Run the experiments with ``run(scenario, controller) -> Trace`` and
    write traces, figures, metrics.json and metrics.md under ``out_dir``
    (``about``: a paragraph saying which gains and time model were used)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results: dict = {}
    for s in scenarios:
        sc = scen.load(s)
        traces = {c: run(sc, c) for c in CONTROLLERS}
        write_scenario(out_dir, sc, traces, log=lambda _line: None)
        results[s] = {c: metrics(s, tr, sc) for c, tr in traces.items()}
        log(
            f"{s}: "
            + "; ".join(f"{c} " + ", ".join(f"{k}={v:.4g}" for k, v in results[s][c].items()) for c in CONTROLLERS)
        )
    (out_dir / "metrics.json").write_text(json.dumps(strict(results), indent=2, allow_nan=False) + "\n")
    rank = ranking_holds(results)
    md = (
        ["# The paper's experiments", ""]
        + ([about, ""] if about else [])
        + [
            "Scenarios: " + "; ".join(f"{s}: {Path(scen.load(s).path).name}" for s in results) + ". "
            "Metric definitions: firmware_model/analysis/experiments.py; the analysis: docs/paper_gains.md. "
            f"The paper's restabilized_at_s figures are set on load.toml's clock: its load hits at "
            f"{float(scen.load('load').load.t[0]) * 1e3:g} ms, once every controller has settled, the "
            f"paper's at ~{PAPER_LOAD_T_S * 1e3:g} ms.",
            "",
            markdown(results),
            "",
            "Ranking RCSMC < CSMC < PI per metric: "
            + ", ".join(f"{s}.{m} {'yes' if ok else 'NO'}" for s, ms in rank.items() for m, ok in ms.items()),
            "",
        ]
    )
    (out_dir / "metrics.md").write_text("\n".join(md))
    return results


def wilson(k: int, n: int, z: float = 1.96) -> list[float]:
    """The Wilson score interval of ``k`` successes in ``n`` trials (95 % for z = 1.96)."""
    if n == 0:
        return [0.0, 1.0]
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return [max(0.0, mid - half), min(1.0, mid + half)]


def batch_metrics(name: str, tr: Trace, sc: scen.Scenario) -> list[dict[str, float]]:
    """:func:`metrics` of every drive of a batch trace."""
    n = int(tr.meta.get("batch", 1))
    return [metrics(name, tr.drive(b) if n > 1 else tr, sc) for b in range(n)]


def monte_carlo(
    run, out_dir: Path, batch: int, spreads: dict[str, float], seed: int, scenarios=("step", "load", "noise"), log=print
) -> dict:
    """The paper's experiments over ``batch`` drives whose plants are drawn with ``spreads``
    ({"rs"|"j"|"b": relative half-width}, ``seed``): drive k is the same plant for the three
    controllers.  Per metric: each controller's mean, min and max over the drives, and the
    fraction of drives in which RCSMC < CSMC < PI holds.  Writes ``montecarlo.json`` and
    ``montecarlo.md``; ``run(scenario, controller)`` gives the batch's per-drive metrics
    (:func:`batch_metrics`)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    res: dict = {}
    scales = None
    for s in scenarios:
        spread_kw: dict[str, Any] = {f"{k}_spread": float(v) for k, v in spreads.items()}
        sc = dataclasses.replace(scen.load(s), spread_seed=seed, **spread_kw)
        scales = {k: v.tolist() for k, v in sc.plant_scales(batch).items()}
        per = {c: run(sc, c) for c in CONTROLLERS}
        res[s] = {}
        for m in PAPER[s]["rcsmc"]:
            v = {c: np.array([d[m] for d in per[c]]) for c in CONTROLLERS}
            fin = {c: np.where(np.isfinite(x), x, np.inf) for c, x in v.items()}  # never = last
            holds = (fin["rcsmc"] < fin["csmc"]) & (fin["csmc"] < fin["pi"])
            res[s][m] = {
                "ranking_holds_fraction": float(np.mean(holds)),
                "ranking_holds_ci95": wilson(int(holds.sum()), int(holds.size)),
                **{
                    c: {
                        "mean": float(np.nanmean(x)) if np.isfinite(x).any() else None,
                        "min": float(np.nanmin(x)) if np.isfinite(x).any() else None,
                        "max": float(np.nanmax(x)) if np.isfinite(x).any() else None,
                        "never": int(np.sum(~np.isfinite(x))),
                    }
                    for c, x in v.items()
                },
            }
        log(
            f"{s}: " + ", ".join(f"{m} ranking in {r['ranking_holds_fraction'] * 100:.0f} %" for m, r in res[s].items())
        )
    doc = {"batch": batch, "spreads": spreads, "seed": seed, "plant_scales": scales, "metrics": res}
    (out_dir / "montecarlo.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")

    def cell(d):
        if d["mean"] is None:
            return "never"
        never = f", never in {d['never']}" if d["never"] else ""
        return f"{d['mean']:.4g} [{d['min']:.4g}, {d['max']:.4g}]{never}"

    md = [
        "# The paper's experiments over a batch of perturbed drives",
        "",
        f"{batch} drives; each drive's Rs, J and B are the spec's times a uniform draw in "
        "[1 - spread, 1 + spread] ("
        + ", ".join(f"{k} ±{v:g}" for k, v in spreads.items())
        + f"; seed {seed}), the same drive for the three controllers.  Cells: mean [min, max]; "
        "the ranking's fraction with its 95 % Wilson interval.",
        "",
        "| scenario | metric | RCSMC | CSMC | PI | RCSMC < CSMC < PI in |",
        "|---|---|---|---|---|---|",
    ]
    for s, ms in res.items():
        for m, r in ms.items():
            md.append(
                f"| {s} | {m} | "
                + " | ".join(cell(r[c]) for c in CONTROLLERS)
                + f" | {r['ranking_holds_fraction'] * 100:.0f} % of drives "
                f"[{r['ranking_holds_ci95'][0] * 100:.0f}, {r['ranking_holds_ci95'][1] * 100:.0f}] |"
            )
    (out_dir / "montecarlo.md").write_text("\n".join(md) + "\n")
    return doc
