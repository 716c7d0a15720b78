"""``hilkit tune``: the three velocity controllers tuned alike (firmware_model.run.tune)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from firmware_model.cli.options import add_spec
from firmware_model.cli.sim import EXIT_NOT_RUN, _spreads
from firmware_model.inputs import Arg, Int, output_dir
from firmware_model.run.executors import EXECUTOR, ExecutorError


def _tune_spreads(text: str) -> dict[str, float]:
    """rs|j|b=HALF_WIDTH as ``hilkit sim --spread``, and load=FACTOR (>= 1: each load factor
    drawn log-uniform in [1/FACTOR, FACTOR])."""
    items = [s for s in text.split(",") if s.strip()]
    load = [s for s in items if s.partition("=")[0].strip() == "load"]
    out: dict[str, float] = _spreads(",".join(s for s in items if s not in load)) if len(load) < len(items) else {}
    for item in load:
        try:
            f = float(item.partition("=")[2])
        except ValueError:
            f = float("nan")
        if not 1.0 <= f <= 100.0:
            raise argparse.ArgumentTypeError(f"spread {item!r}: expected load=FACTOR with 1 <= FACTOR <= 100")
        out["load"] = f
    return out


def cmd_tune(args) -> int:
    from firmware_model.build import load_spec
    from firmware_model.run import open_executor
    from firmware_model.run.tune import PlantSet, tune
    from firmware_model.sim.scenario import CONTROLLERS

    spec = load_spec(args.spec)
    out = output_dir(args.out, "--out")
    spreads = {"rs": 0.5, "j": 0.3, "b": 0.5, "load": 2.0, **(args.spread or {})}
    load = spreads.pop("load")
    train = PlantSet(args.drives, spreads, args.loads, load, args.seed)
    held = PlantSet(args.drives, spreads, args.loads, load, args.seed + 1_000_003)
    ctrls = list(CONTROLLERS) if args.controller == "all" else [args.controller]
    try:
        with open_executor(args.executor, args.workers) as ex:
            tune(spec, ctrls, args.budget, train, held, args.seed, ex, Path(out))
    except ExecutorError as e:
        print(f"hilkit: tune: {e}", file=sys.stderr)
        return EXIT_NOT_RUN
    return 0


def add_parser(sub) -> None:
    """Add ``tune`` to the ``hilkit`` subcommands ``sub``."""
    tp = sub.add_parser(
        "tune",
        help="tune the velocity controllers alike over perturbed drives, scored on held-out ones",
        description="Tune RCSMC, CSMC and PI with one optimiser (optuna TPE), one objective (the paper's "
        "seven metrics, normalised), one trial budget and one set of constraints (gain margin >= 2, "
        "phase margin >= 40 deg, stable at J x0.5 and x2, codes inside their formats) over a seeded "
        "set of perturbed drives; score the best on drives it never saw.  Writes DIR/tuned.toml (a "
        "spec), DIR/tune.json and DIR/tune.md.",
    )
    add_spec(tp)
    tp.add_argument("--controller", choices=["rcsmc", "csmc", "pi", "all"], default="all", help="default: all")
    tp.add_argument("--budget", type=Arg(Int(ge=1, le=100000)), default=60, help="trials per controller (default 60)")
    tp.add_argument("--out", required=True, help="output folder")
    tp.add_argument(
        "--spread",
        type=_tune_spreads,
        default=None,
        metavar="rs=0.5,j=0.3,b=0.5,load=2",
        help="each drive's Rs, J, B scaled by a uniform draw in [1 - spread, 1 + spread]; load factors "
        "log-uniform in [1/load, load] (defaults as shown)",
    )
    tp.add_argument("--drives", type=Arg(Int(ge=1, le=4096)), default=8, help="drives per set (default 8)")
    tp.add_argument("--loads", type=Arg(Int(ge=1, le=64)), default=2, help="load factors per set (default 2)")
    tp.add_argument("--seed", type=Arg(Int(ge=0, le=2**31)), default=1, help="seed of the draws and the sampler")
    tp.add_argument(
        "--executor",
        type=Arg(EXECUTOR),
        default="process",
        metavar="process|dask|dask://HOST:PORT",
        help="where each trial's runs go (default: a process pool)",
    )
    tp.add_argument("--workers", type=Arg(Int(ge=1, le=1024)), default=None, help="executor workers")
    tp.set_defaults(func=cmd_tune)
