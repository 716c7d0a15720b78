"""The compiled engine against the numpy models, in one run.

Closed loop (``hilkit sim --mode fixed|sil``, sim/compiled_loop.py): simulated seconds per wall
second of one drive and drive-seconds per second of a 64-drive batch, on both engines side by
side, the batch keeping every signal and keeping only the metrics' (``signals=``, what a Monte
Carlo's ``simulate(..., reduce=drive_metrics)`` records), and the compiled figure again on the
process's CPU time; ``hilkit ranges`` of the paper's runs; the cold compile of the loop kernel.  Blocks:
microseconds per step of the FPGA top (mc_current_loop) and of each DSP block at batch 1 and 64,
and the cost of building the block kernels (cold and from the disk cache).  The machine is
shared: read the ratios within one run.

    python bench/bench_engine.py [--repeats N] [--duration S] [--no-blocks]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from bench_sim import best_of

from firmware_model.compiled import compile_block
from firmware_model.dsp import BLOCKS as DSP
from firmware_model.fpga import mc_current_loop

COLD = """
import time
from bench_sim import best_of

from firmware_model.compiled import compile_block
from firmware_model.dsp import BLOCKS
from firmware_model.fpga import mc_current_loop
import numpy as np
t0 = time.perf_counter()
for m in (mc_current_loop(), *(c() for c in BLOCKS.values())):
    c = compile_block(m)
    c.step(c.reset(1), *(np.zeros(1, np.int64) for _ in m.INPUTS))
print(time.perf_counter() - t0)
"""


def per_step(block, batch: int, repeats: int) -> float:
    rng = np.random.default_rng(0)
    ins = [rng.integers(f.min_code // 4, f.max_code // 4, batch, endpoint=True) for f in block.in_fmts().values()]
    st = block.reset(batch)
    block.step(st, *ins)
    n = max(20, 2000 // batch)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            block.step(st, *ins)
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


LOOP_COLD = """
import dataclasses, time
from firmware_model.build import accept, load_spec
from firmware_model.sim import modes, scenario
sp = load_spec(); p = accept(sp)
sc = dataclasses.replace(scenario.load("step"), duration_s=0.001)
t0 = time.perf_counter()
modes.run(sp, sc, "rcsmc", mode="fixed", params=p)
print(time.perf_counter() - t0)
"""


def _wall(fn, repeats: int) -> float:
    fn()  # the kernel built (or read from the disk cache) outside the figure
    return best_of(fn, repeats)


def _cpu(fn, repeats: int) -> float:
    """The best of ``repeats`` in this process's CPU seconds: what the run takes on a core of
    its own, which a shared machine's wall time hides (the run is one process)."""
    return best_of(fn, repeats, time.process_time)


def closed_loop(repeats: int, duration: float) -> None:
    import dataclasses

    from firmware_model.analysis import ranges
    from firmware_model.build import accept, load_spec
    from firmware_model.run.study import DRIVE_METRIC_SIGNALS
    from firmware_model.sim import modes, scenario

    sp = load_spec()
    p = accept(sp)
    move = dataclasses.replace(scenario.load("trajectory"), duration_s=duration)
    print(f"closed loop: {duration:g} s of the trajectory scenario (RCSMC), best of {repeats}")
    print(f"{'run':36s} {'numpy':>9s} {'compiled':>9s} {'ratio':>7s} {'compiled, on CPU time':>22s}")
    for mode, batch, signals in (
        ("fixed", 1, None),
        ("sil", 1, None),
        ("fixed", 64, None),
        ("fixed", 64, DRIVE_METRIC_SIGNALS),
        ("sil", 64, None),
        ("sil", 64, DRIVE_METRIC_SIGNALS),
    ):
        runs = {
            e: lambda e=e: modes.run(sp, move, "rcsmc", mode=mode, params=p, batch=batch, engine=e, signals=signals)
            for e in ("numpy", "compiled")
        }
        walls = [_wall(fn, repeats) for fn in runs.values()]
        unit = "x real time" if batch == 1 else "drive-s/s"
        a, b = (batch * duration / w for w in walls)
        c = batch * duration / _cpu(runs["compiled"], repeats)
        what = f"{mode} batch {batch}" + (", metrics" if signals else "")
        print(f"{what + f' ({unit})':36s} {a:9.2f} {b:9.2f} {b / a:6.0f}x {c:22.2f}")
    runs = [(scenario.load(n), c) for n in ("step", "load", "noise") for c in ("rcsmc", "csmc", "pi")]
    walls = [_wall(lambda e=e: ranges.measure(sp, runs, p, engine=e), 1) for e in ("numpy", "compiled")]
    print(f"{'ranges, nine runs (s)':36s} {walls[0]:9.2f} {walls[1]:9.2f} {walls[0] / walls[1]:6.0f}x")
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "HILKIT_JIT_DIR": d}
        cold = float(
            subprocess.run(
                [sys.executable, "-c", LOOP_COLD], env=env, capture_output=True, text=True, check=True
            ).stdout
        )
    print(f"the fixed-mode loop kernel built cold (trace + numba, plant kernels cached): {cold:.1f} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=0.2, help="simulated seconds of the closed-loop runs")
    ap.add_argument("--no-blocks", action="store_true", help="only the closed loop")
    args = ap.parse_args()
    closed_loop(args.repeats, args.duration)
    if args.no_blocks:
        return
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "HILKIT_JIT_DIR": d}
        cold = float(
            subprocess.run([sys.executable, "-c", COLD], env=env, capture_output=True, text=True, check=True).stdout
        )
        warm = float(
            subprocess.run([sys.executable, "-c", COLD], env=env, capture_output=True, text=True, check=True).stdout
        )
    print(f"building the 8 kernels: cold {cold:.1f} s, from the disk cache {warm:.2f} s")
    print(f"{'block':16s} {'batch':>5s} {'numpy us':>10s} {'compiled us':>12s} {'ratio':>7s}")
    for m in (mc_current_loop(), *(c() for c in DSP.values())):
        c = compile_block(m)
        for batch in (1, 64):
            a, b = per_step(m, batch, args.repeats), per_step(c, batch, args.repeats)
            print(f"{m.name:16s} {batch:5d} {a:10.1f} {b:12.2f} {a / b:6.0f}x")


if __name__ == "__main__":
    main()
