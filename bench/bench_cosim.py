"""Speed of each simulation mode on the paper's load experiment (RCSMC,
30 ms, 600 PWM periods), in one run: wall time and simulated seconds per
wall second (x real time) of float, fixed, sil and cosim for one drive,
fixed for a batch of drives (drive-seconds per wall second), and the
three-experiment x three-controller cosim run (``hilkit sim paper --mode
cosim``'s work).  Best of ``--repeats`` (cosim: once; its GHDL build is
reported apart).  The machine is shared: read the ratios within one run.

    python bench/bench_cosim.py [--repeats N] [--batch 64] [--no-cosim]

Targets (issue: closed-loop co-simulation): fixed >= 5x real time for one
drive and >= 100 drive-seconds/s for a batch of 64; sil >= 2x real time;
cosim: the figure, and the 3 x 3 run under 5 minutes.
"""

from __future__ import annotations

import argparse
import time

from bench_sim import best_of  # (bench/ is the script's directory)

from firmware_model.analysis import experiments
from firmware_model.sim import float_loop as sim
from firmware_model.sim import modes, scenario
from firmware_model.spec import schema as spec
from firmware_model.spec.params import derive


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--no-cosim", action="store_true", help="skip the GHDL runs")
    args = ap.parse_args()
    sp = spec.load()
    params = derive(sp)
    sc = scenario.load("load")
    dur = sc.duration_s
    rows = []
    sim.run_float(sp, sc, "rcsmc")  # compile
    for mode in ("float", "fixed", "sil"):
        w = best_of(lambda m=mode: modes.run(sp, sc, "rcsmc", mode=m, params=params), args.repeats)
        rows.append((mode, 1, w, dur / w, {"fixed": 5.0, "sil": 2.0}.get(mode, 5.0)))
    w = best_of(lambda: modes.run(sp, sc, "rcsmc", mode="fixed", params=params, batch=args.batch), 1)
    rows.append(("fixed", args.batch, w, args.batch * dur / w, 100.0))
    w = best_of(lambda: sim.run_float(sp, sc, "rcsmc", batch=args.batch), args.repeats)
    rows.append(("float", args.batch, w, args.batch * dur / w, 100.0))
    if not args.no_cosim:
        from firmware_model.sim.cosim_ghdl import run_cosim

        t0 = time.perf_counter()
        tr = run_cosim(sp, [(sc, "rcsmc")], params, shards=1)[0]
        w = time.perf_counter() - t0
        rows.append(("cosim (incl. build)", 1, w, dur / w, None))
        rows.append(("cosim (loop only)", 1, tr.meta["loop_wall_s"], dur / tr.meta["loop_wall_s"], None))
    print(f"paper load experiment, {dur * 1e3:g} ms simulated, {round(dur * sp['rates']['pwm_hz'])} PWM periods")
    print(f"{'mode':<22} {'drives':>6} {'wall s':>9} {'x real time':>12} {'target':>8}")
    for mode, b, w, rate, target in rows:
        unit = "drive-s/s" if b > 1 else "x"
        print(f"{mode:<22} {b:>6} {w:>9.3f} {rate:>10.3g} {unit:<3} {'' if target is None else f'{target:g}':>6}")
    if not args.no_cosim:
        runs = [(scenario.load(s), c) for s in ("step", "load", "noise") for c in experiments.CONTROLLERS]
        t0 = time.perf_counter()
        run_cosim(sp, runs, params)
        print(
            f"cosim, 3 experiments x 3 controllers (2 GHDL processes): {time.perf_counter() - t0:.1f} s "
            f"(target < 300 s)"
        )


if __name__ == "__main__":
    main()
