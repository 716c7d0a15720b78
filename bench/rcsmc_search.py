"""Can any tuning of the RCSMC's own free parameters win the paper's seven
metrics against the spec's CSMC and PI?  A seeded random search, with the
baselines held fixed (never tuned: the issue's rule), then a held-out check
of the best designs.

    python bench/rcsmc_search.py [--samples N] [--seed S]

Searched (the paper's design procedure, §III.C: "c0 and alpha for stability
and rapidity, c1 to eliminate the steady-state error, lambda1 and lambda2
for the estimation accuracy of the ESO"; plus Note 4's moving-average
length):

- the terminal term through its equivalent linear gain at |e| = 5 rad/s
  (the load test's error level), K = c0 * 5**(alpha - 1), so that designs
  with different alpha are comparable; K log-uniform in [800, 4000] 1/s
  (the baselines' c2 = c4 = 2000);
- alpha uniform in [0.45, 0.98];
- c1 log-uniform in [5e4, 1e7] rad/s^3;
- the ESO bandwidth w0 log-uniform in [150, 3000] rad/s (lambda1 = w0**2,
  lambda2 = 2 w0);
- the moving-average length N in {1, 2, 4, 8} velocity periods.

A design "wins" a metric when its value is strictly below both baselines';
the margin is (best baseline - RCSMC) / best baseline.  The settling time
of the 1000 rpm step is reported against its physical floor: every
controller saturates the current, and none can reach the 2 % band before
0.98 * step * J / (kt * i_limit) plus the loops' delays.

The held-out check reruns the five best designs on conditions the search
never saw: other noise seeds, J and Rs perturbed, half and double the load.
Figures printed are the tables of docs/paper_gains.md section 8.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from firmware_model.analysis import experiments
from firmware_model.control.reference import Gains
from firmware_model.sim import float_loop as sim
from firmware_model.sim import scenario
from firmware_model.spec import schema as spec

E_REF = 5.0  # rad/s: the load test's error level, where K is measured


def design(base: Gains, k: float, alpha: float, c1: float, w0: float, n: int) -> Gains:
    return dataclasses.replace(
        base, c0=k * E_REF ** (1 - alpha), alpha=alpha, c1=c1, lambda1=w0 * w0, lambda2=2 * w0, ma_len=n
    )


def run(sp, scs: dict, controller: str, g: Gains) -> dict:
    return {n: experiments.metrics(n, sim.run_float(sp, sc, controller, gains=g), sc) for n, sc in scs.items()}


def flat(res: dict) -> dict[str, float]:
    return {f"{s}.{m}": (v if np.isfinite(v) else np.inf) for s, ms in res.items() for m, v in ms.items()}


def margins(r: dict, base: dict) -> dict[str, float]:
    """Per metric: (best baseline - RCSMC) / best baseline (> 0: RCSMC wins)."""
    out = {}
    for m, v in r.items():
        b = min(base["csmc"][m], base["pi"][m])
        out[m] = -np.inf if not np.isfinite(v) else (1.0 if not np.isfinite(b) else (b - v) / b)
    return out


def settling_floor(sp) -> float:
    """Current-limited time to 98 % of the step (s), no loop delay."""
    m, step = sp["motor"], float(scenario.load("step").reference.v[-1]) * 2 * np.pi / 60
    kt = m["pole_pairs"] * m["psi_f_wb"]
    return 0.98 * step * m["j_kgm2"] / (kt * sp["inverter"]["current_limit_a"] - m["b_nms_per_rad"] * step)


def held_out(sp) -> dict[str, dict]:
    """Conditions the search never saw: name -> {scenario name: Scenario}."""
    rep = dataclasses.replace
    sc = {n: scenario.load(n) for n in ("step", "load", "noise")}
    out = {f"noise seed {s}": {"noise": rep(sc["noise"], noise_seed=s)} for s in (1, 2, 3, 4)}
    for j in (0.7, 1.3):
        out[f"J x{j}"] = {n: rep(v, j_scale=j) for n, v in sc.items()}
    out["Rs x1.5"] = {n: rep(v, rs_scale=1.5) for n, v in sc.items()}
    for f in (0.5, 2.0):
        ld = sc["load"].load
        out[f"load x{f}"] = {"load": rep(sc["load"], load=dataclasses.replace(ld, v=ld.v * f))}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=6000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    sp = spec.load(spec.uniform_spec_path())  # sections 3 and 7 are of the uniform reading
    g0 = Gains.of(sp)
    scs = {n: scenario.load(n) for n in ("step", "load", "noise")}
    base = {c: flat(run(sp, scs, c, g0)) for c in ("csmc", "pi")}
    spec_rcsmc = flat(run(sp, scs, "rcsmc", g0))
    names = list(spec_rcsmc)
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    rows = []
    for _ in range(args.samples):
        p = (
            float(np.exp(rng.uniform(np.log(800), np.log(4000)))),
            float(rng.uniform(0.45, 0.98)),
            float(np.exp(rng.uniform(np.log(5e4), np.log(1e7)))),
            float(np.exp(rng.uniform(np.log(150), np.log(3000)))),
            int(rng.choice([1, 2, 4, 8])),
        )
        mg = margins(flat(run(sp, scs, "rcsmc", design(g0, *p))), base)
        rows.append((p, mg))
    wall = time.perf_counter() - t0

    def wins(mg, skip=()):
        return sum(v > 0 for k, v in mg.items() if k not in skip)

    print(f"{args.samples} RCSMC designs in {wall:.1f} s (baselines fixed: the spec's CSMC and PI)\n")
    hist = np.bincount([wins(mg) for _, mg in rows], minlength=8)
    print("| metrics won (of 7) | " + " | ".join(str(k) for k in range(8)) + " |")
    print("|---|" + "---|" * 8)
    print("| designs | " + " | ".join(str(h) for h in hist) + " |")
    print(f"\nspec's RCSMC wins {wins(margins(spec_rcsmc, base))}/7.")
    floor = settling_floor(sp)
    best_settle = min(v["step.settling_time_s"] for v in (base["csmc"], base["pi"]))
    n_settle = sum(mg["step.settling_time_s"] > 0 for _, mg in rows)
    print(
        f"step.settling_time_s: floor {floor * 1e3:.2f} ms (current limit), baselines "
        f"{base['csmc']['step.settling_time_s'] * 1e3:.2f} / {base['pi']['step.settling_time_s'] * 1e3:.2f} ms; "
        f"{n_settle} of {len(rows)} designs settle before {best_settle * 1e3:.2f} ms"
    )
    both = sum(mg["load.restabilized_at_s"] > 0 and mg["load.fluctuation_rpm"] > 0 for _, mg in rows)
    print(f"load.restabilized_at_s and load.fluctuation_rpm both won by {both} designs")

    # the best designs: most wins, then the largest smallest margin over the won metrics
    def rank(r):
        mg = r[1]
        won = [v for v in mg.values() if v > 0]
        return (wins(mg), min(won) if won else -np.inf)

    rows.sort(key=rank, reverse=True)
    top = rows[:5]
    print("\nBest designs (margin = (best baseline - RCSMC) / best baseline; > 0 wins):\n")
    print("| K | alpha | c0 | c1 | w0 | N | won | " + " | ".join(names) + " |")
    print("|---|---|---|---|---|---|---|" + "---|" * len(names))
    for p, mg in top:
        g = design(g0, *p)
        print(
            f"| {p[0]:.0f} | {p[1]:.3f} | {g.c0:.0f} | {p[2]:.3g} | {p[3]:.0f} | {p[4]} | {wins(mg)} | "
            + " | ".join(f"{mg[k] * 100:+.1f} %" for k in names)
            + " |"
        )

    print("\nHeld out (metrics won / evaluated on each condition, the same five designs):\n")
    conds = held_out(sp)
    print("| design | " + " | ".join(conds) + " |")
    print("|---|" + "---|" * len(conds))
    for i, (p, _) in enumerate(top):
        cells = []
        for sub in conds.values():
            b = {c: flat(run(sp, sub, c, g0)) for c in ("csmc", "pi")}
            mg = margins(flat(run(sp, sub, "rcsmc", design(g0, *p))), b)
            cells.append(f"{wins(mg)}/{len(mg)}")
        print(f"| #{i + 1} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
