"""The executors of the run layer side by side, in one run: wall time of the same study on
serial, a process pool and an embedded Dask LocalCluster (each with ``--workers``), and each
one's ratio to serial; the traces of every executor are checked equal to serial's.

    python bench/bench_run.py [--workers 2] [--batch 64] [--duration S] [--modes float,fixed] [--no-dask]
        [--metrics-only]

Studies: the paper's nine runs (one drive each) and a ``--batch``-drive Monte Carlo of the
step scenario (RCSMC and PI, plant spreads; ``--duration`` lengthens it, the step's 30 ms being
short enough for the pool's start-up to be most of its wall time), in each of ``--modes``; the Monte Carlo twice:
keeping the traces, and keeping each drive's metrics only (``simulate(..., reduce=, signals=)``,
what ``hilkit sim paper --batch`` does: the compiled loop records only the signals the metrics
read, and a worker sends back figures, not full-rate traces).  The pool and cluster
start-up is inside the figure (that is what a user waits for).  The machine is shared: read
the ratios within one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from functools import partial

import numpy as np

from firmware_model.build import load_spec
from firmware_model.run import Study, open_executor, simulate
from firmware_model.run.study import DRIVE_METRIC_SIGNALS, drive_metrics, runs_of, scenarios_of
from firmware_model.sim import scenario


def _same(a: dict, b: dict) -> bool:
    if a.keys() != b.keys():
        return False
    if all(isinstance(v, list) for v in a.values()):  # per-drive metrics
        return all(np.array_equal(_table(a[k]), _table(b[k]), equal_nan=True) for k in a)
    return all(np.array_equal(a[k][n], b[k][n], equal_nan=True) for k in a for n in a[k].signals)


def _table(drives: list[dict]) -> np.ndarray:
    return np.array([[d[m] for m in sorted(d)] for d in drives], dtype=np.float64)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--duration", type=float, default=None, help="the Monte Carlo's scenario length (s)")
    ap.add_argument("--modes", default="float,fixed")
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--metrics-only", action="store_true", help="skip the Monte Carlo keeping its traces")
    args = ap.parse_args()
    sp = load_spec()
    modes = tuple(args.modes.split(","))
    step = scenario.load("step")
    long_step = step if args.duration is None else dataclasses.replace(step, duration_s=args.duration)
    mc = Study(sp, ((long_step, "rcsmc"), (long_step, "pi")), modes, args.batch).with_spread(
        {"rs": 0.3, "j": 0.2, "b": 0.5}, 1
    )
    studies = {
        "paper (9 runs x 1 drive)": (Study(sp, tuple(runs_of(scenarios_of("paper"), "all")), modes), None),
        f"Monte Carlo ({args.batch} drives x 2 runs of {long_step.duration_s:g} s)": (mc, None),
        "  the same, metrics only": (mc, partial(drive_metrics, {})),
    }
    if args.metrics_only:  # 72 signals of 8 bytes a drive-period: 2.9 GB for 256 drives x 2 x 0.5 s
        del studies[f"Monte Carlo ({args.batch} drives x 2 runs of {long_step.duration_s:g} s)"]
    executors = ["serial", "process"] + ([] if args.no_dask else ["dask"])
    with open_executor("serial") as ex:  # compile the kernels once, outside the figures
        simulate(Study(sp, ((step, "pi"),), modes), ex)
    print(f"modes {','.join(modes)}, {args.workers} workers")
    print(
        f"{'study':46s} "
        + " ".join(f"{e + ' [s]':>12s}" for e in executors)
        + "   "
        + " ".join(f"{e + '/serial':>15s}" for e in executors[1:])
        + "  equal"
    )
    for name, (study, reduce) in studies.items():
        walls, ref, equal = {}, None, True
        for e in executors:
            t0 = time.perf_counter()
            with open_executor(e, args.workers if e != "serial" else None) as ex:
                out = simulate(study, ex, reduce=reduce, signals=DRIVE_METRIC_SIGNALS if reduce else None)
            walls[e] = time.perf_counter() - t0
            if ref is None:
                ref = out
            else:
                equal &= _same(ref, out)
        print(
            f"{name:46s} "
            + " ".join(f"{walls[e]:12.2f}" for e in executors)
            + "   "
            + " ".join(f"{walls[e] / walls['serial']:15.2f}" for e in executors[1:])
            + f"  {equal}"
        )


if __name__ == "__main__":
    main()
