"""Float-reference simulation speed: simulated seconds per wall second.

Prints, in one run, for the paper's load experiment (RCSMC, 20 kHz current
loop): one drive, a batch of 64 drives, and a solve_ivp-per-PWM-period
baseline of the same plant (the motulator approach: scipy's RK45 over each
period with the inverter voltage held); and the near-continuous mode
(``run_float(continuous=True)``: every loop at 200 MHz, the paper's printed
gains) on the first 2 ms of the same experiment.  Best of several repeats; the
machine is shared, so read the ratios in one run, not across runs.

    python bench/bench_sim.py [--repeats N]

Targets: one drive >= 5x real time; a batch of 64 >= 100 drive-seconds per
wall second.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from firmware_model.plant.drive import PlantParams, _deriv_one, plant_rows
from firmware_model.sim import float_loop as sim
from firmware_model.sim import scenario
from firmware_model.spec import schema as spec


def best_of(fn, repeats, clock=time.perf_counter):
    """The shortest of ``repeats`` runs of ``fn`` on ``clock`` (wall time, or the process's CPU)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best


def solve_ivp_baseline(sp, sc, periods: int) -> float:
    """Wall seconds for ``periods`` PWM periods of the plant alone, one
    solve_ivp call per period (voltage held, a fixed q-axis voltage)."""
    from scipy.integrate import solve_ivp

    pp = PlantParams.of(sp)
    prm = plant_rows([pp])[0]
    out = np.empty(4)
    t_pwm = 1.0 / sp["rates"]["pwm_hz"]

    def f(_t, x, va, vb):
        _deriv_one(x, va, vb, 0.0, prm, out)
        return out.copy()

    x = np.zeros(4)
    t0 = time.perf_counter()
    for _ in range(periods):
        th = pp.pole_pairs * x[3]
        va, vb = -20.0 * np.sin(th), 20.0 * np.cos(th)
        x = solve_ivp(f, (0.0, t_pwm), x, args=(va, vb), rtol=1e-8, atol=1e-10).y[:, -1]
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    sp, sc = spec.load(), scenario.load("load")
    sim.run_float(sp, sc, "rcsmc", batch=2)  # compile
    dur = sc.duration_s
    one = best_of(lambda: sim.run_float(sp, sc, "rcsmc"), args.repeats)
    many = best_of(lambda: sim.run_float(sp, sc, "rcsmc", batch=64), args.repeats)
    periods = 200
    try:  # the baseline needs the bench extra's scipy, nothing else here does
        ivp = solve_ivp_baseline(sp, sc, periods) / periods * round(dur * sp["rates"]["pwm_hz"])
    except ModuleNotFoundError as e:
        ivp = None
        why = f"{e.name} not installed: pip install -e '.[bench]'"
    print(
        f"paper load experiment: {dur * 1e3:g} ms simulated, {round(dur * sp['rates']['pwm_hz'])} PWM periods, "
        f"RK4 x1 per period; best of {args.repeats}"
    )
    print(f"{'run':34s} {'wall [s]':>10s} {'sim-s/wall-s':>14s} {'drive-s/wall-s':>15s}")
    print(f"{'one drive (compiled loop)':34s} {one:10.4f} {dur / one:14.1f} {dur / one:15.1f}")
    print(f"{'batch of 64 (compiled, 2 cores)':34s} {many:10.4f} {dur / many:14.2f} {64 * dur / many:15.1f}")
    if ivp is None:
        print(f"{'solve_ivp per period (plant only)':34s} skipped ({why})")
    else:
        print(f"{'solve_ivp per period (plant only)':34s} {ivp:10.4f} {dur / ivp:14.3f} {dur / ivp:15.3f}")
    import dataclasses

    from firmware_model.control.reference import Gains

    short = dataclasses.replace(sc, duration_s=0.002)
    printed = Gains.of(sp, printed=True)
    sim.run_float(sp, dataclasses.replace(sc, duration_s=1e-5), "pi", gains=printed, continuous=True)  # compile
    cont = best_of(lambda: sim.run_float(sp, short, "pi", gains=printed, continuous=True), max(1, args.repeats // 3))
    n_cont = round(short.duration_s * sim.CONTINUOUS_HZ)
    print(
        f"{'continuous 200 MHz (one drive, 2 ms)':34s} {cont:10.4f} {short.duration_s / cont:14.4f} "
        f"{short.duration_s / cont:15.4f}   ({n_cont / cont / 1e6:.1f} M periods/s)"
    )
    print(
        (f"one drive vs solve_ivp: x{ivp / one:.0f};  " if ivp is not None else "")
        + f"targets: one drive >= 5x real time "
        f"({'met' if dur / one >= 5 else 'NOT met'}), batch of 64 >= 100 drive-s/s "
        f"({'met' if 64 * dur / many >= 100 else 'NOT met'})"
    )


if __name__ == "__main__":
    main()
