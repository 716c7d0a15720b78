"""Readings of the paper's printed gains at the hardware rates: stability margins
and the ranking RCSMC < CSMC < PI of the three experiments, per reading.

Prints the tables of docs/paper_gains.md (so its numbers can be re-made):

    python bench/paper_readings.py [--continuous]

Each reading is one rule applied to all three velocity controllers (the
paper's relations c2 = c4, c3 = c5, c0 = c2/2, c1 = c3/2 are kept by every
rule); the current loop is the spec's (pole-zero cancellation at 1 kHz)
except for the printed reading.  ``--continuous`` adds the printed gains in
near-continuous time (ideal sensors, every loop at 200 MHz: ~2 minutes).
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from firmware_model.analysis import check, experiments
from firmware_model.control.reference import Gains
from firmware_model.sim import float_loop as sim
from firmware_model.sim import scenario
from firmware_model.spec import schema as spec

P_PRINTED, I_PRINTED = 300000.0, 30000.0  # c2 = c4 and c3 = c5 as printed (c0, c1 are half)


def reading(base: Gains, p: float, i: float, w0: float) -> Gains:
    """c2 = c4 = p, c0 = p/2, c3 = c5 = i, c1 = i/2, ESO in bandwidth form at w0."""
    return dataclasses.replace(base, c0=p / 2, c1=i / 2, c2=p, c3=i, c4=p, c5=i, lambda1=w0**2, lambda2=2 * w0)


def readings(sp) -> dict[str, Gains]:
    g = Gains.of(sp)
    ts = 1.0 / sp["rates"]["velocity_loop_hz"]
    k = 150.0  # P-type: printed / k, c2*Ts = 0.2
    return {
        "printed (SI)": Gains.of(sp, printed=True),
        "common factor /150": reading(g, P_PRINTED / k, I_PRINTED / k, 200.0),
        "time-scaled k=150 (P/k, I/k^2)": reading(g, P_PRINTED / k, I_PRINTED / k**2, 200.0),
        "per-sample x1e-6 at 10 kHz": reading(g, P_PRINTED * 1e-6 / ts, I_PRINTED * 1e-6 / ts**2, 200.0),
        "ideal form, k=100": reading(g, P_PRINTED / 100, I_PRINTED * P_PRINTED / 100**2, 200.0),
        "ideal form, k=150 (chosen)": g,
        "ideal form, k=150, w0=2000": reading(g, g.c2, g.c3, 2000.0),
        "ideal form, k=200": reading(g, P_PRINTED / 200, I_PRINTED * P_PRINTED / 200**2, 200.0),
    }


def margins(sp, g: Gains) -> str:
    reps = [check.current_loop(sp, g), *check.velocity_loops(sp, g)]

    def one(r):
        if not r.stable:
            return f"UNSTABLE |z| {r.max_abs_pole:.3g}"
        return f"x{r.gain_margin:.2f} {r.phase_margin_deg:.0f} deg"

    return " | ".join(one(r) for r in reps)


def run_all(sp, g: Gains, **kw) -> dict:
    res = {}
    for s in ("step", "load", "noise"):
        sc = scenario.load(s)
        res[s] = {
            c: experiments.metrics(s, sim.run_float(sp, sc, c, gains=g, **kw), sc) for c in experiments.CONTROLLERS
        }
    return res


def fmt(v: float) -> str:
    return "—" if not np.isfinite(v) else f"{v:.3g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--continuous", action="store_true", help="also the printed gains in near-continuous time")
    args = ap.parse_args()
    sp = spec.load(spec.uniform_spec_path())  # sections 3 and 7 are of the uniform reading
    rows = list(readings(sp).items())
    print("| reading | c2 = c4 | c3 = c5 | w0 | margins: current | PI | CSMC lin | RCSMC lin |")
    print("|---|---|---|---|---|---|---|---|")
    for name, g in rows:
        print(
            f"| {name} | {g.c2:g} | {g.c3:.4g} | {np.sqrt(g.lambda1):g} (l2 {g.lambda2:g}) | " + margins(sp, g) + " |"
        )
    print()
    metrics = [(s, m) for s, per in experiments.PAPER.items() for m in per["rcsmc"]]
    print("| reading | holds | " + " | ".join(f"{s}.{m} R/C/P" for s, m in metrics) + " |")
    print("|---|---|" + "---|" * len(metrics))
    runs = [(n, g, {}) for n, g in rows]
    if args.continuous:
        runs.append(("printed, continuous 200 MHz", Gains.of(sp, printed=True), {"continuous": True}))
    for name, g, kw in runs:
        res = run_all(sp, g, **kw)
        rk = experiments.ranking_holds(res)
        n = sum(ok for ms in rk.values() for ok in ms.values())
        cells = []
        for s, m in metrics:
            v = "/".join(fmt(res[s][c][m] * (1e3 if m.endswith("_s") else 1)) for c in experiments.CONTROLLERS)
            cells.append(f"**{v}**" if rk[s][m] else v)
        print(f"| {name} | {n}/7 | " + " | ".join(cells) + " |", flush=True)
    print(
        "| paper | 7/7 | "
        + " | ".join(
            "/".join(
                f"{experiments.PAPER[s][c][m] * (1e3 if m.endswith('_s') else 1):g}" for c in experiments.CONTROLLERS
            )
            for s, m in metrics
        )
        + " |"
    )
    print("\n(times in ms; bold: RCSMC < CSMC < PI holds)")


if __name__ == "__main__":
    main()
