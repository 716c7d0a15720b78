"""``hilkit sim`` and ``hilkit ranges``: closed-loop runs of scenarios (through the run layer)
and their range analysis."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from firmware_model.cli.options import add_controller, add_spec
from firmware_model.inputs import Arg, InputError, Int, Real, output_dir, output_file
from firmware_model.run.executors import EXECUTOR, ExecutorError

#: exit status of a study whose executor could not be started or reached (nothing ran)
EXIT_NOT_RUN = 3


def _modes(text: str) -> list[str]:
    from firmware_model.sim.modes import MODES

    modes = [m.strip() for m in text.split(",") if m.strip()]
    bad = [m for m in modes if m not in MODES]
    if bad or not modes:
        raise argparse.ArgumentTypeError(
            f"mode {', '.join(bad) or text!r}: choose from {', '.join(MODES)} (comma-separated for several)"
        )
    return modes


def _check_sim_options(args) -> None:
    """Option combinations refused before anything runs or is written."""
    firmware = [m for m in args.mode if m != "float"]
    if firmware and (args.gains != "spec" or args.continuous):
        raise InputError(
            "--gains/--continuous",
            "",
            f"float-mode options (mode {firmware[0]} runs the generated coefficients at the hardware rates)",
        )
    if args.batch > 1 and set(args.mode) & {"sil", "cosim"}:
        raise InputError("--batch", "", "is for the float and fixed modes (sil and cosim run one drive)")
    if (args.spread or args.seed != 1) and args.batch == 1 and args.scenario == "paper":
        raise InputError("--spread/--seed", "", "draw a batch of drives: give --batch N > 1 with them")


def _check_manipulator_options(args) -> None:
    """What a manipulator run refuses: it runs the six coupled axes in float and the bit-true
    modes of sim.arm_loop, its controllers one after the other in this process."""
    from firmware_model.sim.arm_loop import ARM_MODES

    known = ("float", *ARM_MODES)
    for m in args.mode:
        if m not in known:
            raise InputError("--mode", m, f"is not a manipulator mode (known: {', '.join(known)})")
    for flag, given in (
        ("--batch", args.batch != 1),
        ("--spread/--seed", bool(args.spread) or args.seed != 1),
        ("--gains/--continuous", args.gains != "spec" or args.continuous),
        ("--executor/--workers", args.executor != "process" or args.workers is not None),
    ):
        if given:
            raise InputError(flag, "", f"is not for the manipulator scenario {args.scenario!r}")


def cmd_manipulator(args) -> int:
    """``hilkit sim manipulator``: the six coupled axes along the cuboid (the paper's section V)."""
    from firmware_model.analysis import manipulator

    _check_manipulator_options(args)
    output_dir(args.out, "--out")
    ctrls = (
        None if args.controller is None else ["rcsmc", "csmc", "pi"] if args.controller == "all" else [args.controller]
    )
    manipulator.run(
        args.spec,
        args.scenario,
        ctrls,
        Path(args.out),
        cycles=args.cycles,
        duration_s=args.duration,
        progress=args.progress and sys.stderr.isatty(),
        argv=args.argv,
        modes=args.mode,
        engine=args.engine,
        dsp=args.dsp,
    )
    return 0


def cmd_sim(args) -> int:
    from firmware_model.build import load_spec
    from firmware_model.sim.trajectory import is_manipulator

    if is_manipulator(args.scenario):
        return cmd_manipulator(args)
    for flag, given in (("--cycles", args.cycles is not None), ("--duration", args.duration is not None)):
        if given:
            raise InputError(flag, "", "belongs to the manipulator scenario (hilkit sim manipulator)")
    from firmware_model.run import Study, open_executor, run_study
    from firmware_model.run.study import runs_of, scenarios_of

    _check_sim_options(args)
    output_dir(args.out, "--out")
    sp = load_spec(args.spec)
    paper = args.scenario == "paper"
    scenarios = scenarios_of(args.scenario)
    if args.spread and not paper:
        scenarios = [
            dataclasses.replace(sc, spread_seed=args.seed, **{f"{k}_spread": v for k, v in args.spread.items()})
            for sc in scenarios
        ]
    for sc in scenarios:
        sc.check(sp)  # what only the spec can tell (its PWM period, the perturbed plant), before any output
    runs = runs_of(scenarios, "all" if paper else args.controller)
    study = Study(sp, tuple(runs), tuple(args.mode), args.batch, args.dsp, args.gains, args.continuous, args.engine)
    if paper and args.batch > 1:  # Monte Carlo over perturbed drives
        study = study.with_spread(args.spread or {}, args.seed)
    try:
        with open_executor(args.executor, args.workers) as ex:
            run_study(
                study,
                Path(args.out),
                ex,
                paper=paper,
                spreads=args.spread,
                seed=args.seed,
                argv=args.argv,
                progress=args.progress and sys.stderr.isatty(),
            )
    except ExecutorError as e:  # before any run: nothing was written
        print(f"hilkit: sim: {e}", file=sys.stderr)
        return EXIT_NOT_RUN
    return 0


#: a tolerance in a signal's unit: positive and finite (NaN would pass every comparison)
TOLERANCE = Real(gt=0, le=1e12)


def _tolerances(text: str) -> dict[str, float]:
    tol = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, eq, val = part.partition("=")
        if not eq or not name.strip():
            raise argparse.ArgumentTypeError(f"tolerance {part!r}: expected SIGNAL=VALUE (e.g. omega=5,i_q=0.2)")
        try:
            tol[name.strip()] = TOLERANCE.parse(val.strip())
        except ValueError as e:
            raise argparse.ArgumentTypeError(f"tolerance {part!r}: {e}") from None
    if not tol:
        raise argparse.ArgumentTypeError(f"{text!r}: expected SIGNAL=VALUE,... (e.g. omega=5,i_q=0.2)")
    return tol


def cmd_ranges(args) -> int:
    """Range and overflow report of fixed-mode runs; optionally a format proposal."""
    from firmware_model.analysis import ranges
    from firmware_model.build import accept, load_spec
    from firmware_model.run.study import runs_of, scenarios_of

    for flag, given in (("--signals", args.signals), ("--write-spec", args.write_spec)):
        if given and not args.tol:
            raise InputError(flag, "", "belongs to a format proposal: give --tol with it")
    if args.write_spec:
        output_file(args.write_spec, "--write-spec", (".toml",))
    sp = load_spec(args.spec)
    signals = [n.strip() for n in args.signals.split(",")] if args.signals else None
    unknown = [n for n in signals or () if n not in sp.signals]
    if unknown or signals == [""]:
        raise InputError(
            "--signals", "", f"{(unknown or [''])[0]!r} is not a spec signal (known: {', '.join(sp.signals)})"
        )
    runs = runs_of(scenarios_of(args.run), args.controller)
    params = accept(sp)
    stats = ranges.measure(sp, runs, params)
    print(f"ranges over {len(runs)} fixed-mode run(s): " + ", ".join(f"{s.name}/{c}" for s, c in runs))
    print(ranges.report(stats, params))
    if not args.tol:
        return 1 if any(st.saturated for st in stats.values()) and args.strict else 0
    prop = ranges.propose(sp, runs, args.tol, signals, args.margin_bits, log=lambda m: print("  " + m))
    print(
        f"\nproposal ({prop.evaluations} fixed-mode evaluations), max |error| vs float: "
        + ", ".join(f"{k} {v:.4g}" for k, v in prop.errors.items())
        + f" (tolerance {args.tol})"
    )
    for n, (a, b) in prop.formats.items():
        print(f"  {n:<17} {a} -> {b}  ({b.width - a.width:+d} bits)")
    print(f"  {prop.bits_saved} bits saved over {len(prop.formats)} signal(s)")
    for n, why in prop.refused.items():
        print(f"  {n}: kept larger -- {why}")
    if args.write_spec:
        print(f"wrote {ranges.write_spec(sp.path, prop, args.write_spec)}")
    return 0


def _spreads(text: str) -> dict[str, float]:
    out = {}
    for item in text.split(","):
        k, _, v = item.partition("=")
        k = k.strip()
        try:
            val = float(v)
        except ValueError:
            val = float("nan")
        if k not in ("rs", "j", "b") or not 0 <= val < 1:
            raise argparse.ArgumentTypeError(f"spread {item!r}: expected rs|j|b=VALUE with 0 <= VALUE < 1")
        out[k] = val
    return out


def add_parser(sub) -> None:
    """Add ``sim`` and ``ranges`` to the ``hilkit`` subcommands ``sub``."""
    sm = sub.add_parser(
        "sim",
        help="simulate a scenario (or 'paper': the paper's three experiments)",
        description="Simulate a scenario file (or a built-in name: step, load, noise) in "
        "closed loop; 'paper' runs the three experiments for the three "
        "controllers and writes metrics.json, metrics.md, figures and traces; "
        "'manipulator' (or a manipulator scenario file) runs the six joints of the paper's "
        "arm coupled along the cuboid, --spec then naming the system spec "
        "(default: paper_manipulator.toml).",
    )
    add_spec(sm)
    sm.add_argument("scenario", help="scenario TOML file, a built-in name, or 'paper'")
    add_controller(sm)
    sm.add_argument(
        "--mode",
        type=_modes,
        default=["float"],
        help="float (the reference), fixed (bit-true model of DSP and FPGA), sil (DSP as the "
        "gcc-built firmware C, FPGA as the model), cosim (FPGA as the VHDL in GHDL); "
        "comma-separated for several (paper: a table of the modes side by side)",
    )
    sm.add_argument("--dsp", choices=["model", "c"], default="model", help="the DSP of a cosim run")
    sm.add_argument(
        "--engine",
        choices=["compiled", "numpy"],
        default="compiled",
        help="how fixed and sil run the bit-true models: compiled (the closed loop, the blocks' own "
        "steps traced, as one numba kernel cached on disk) or numpy (the models as written: the reference)",
    )
    sm.add_argument(
        "--gains",
        choices=["spec", "paper"],
        default="spec",
        help="the spec's [gains] (default) or the paper's printed values ([gains.paper])",
    )
    sm.add_argument(
        "--continuous",
        action="store_true",
        help="near-continuous time: ideal sensors, no dead time, every loop at "
        "200 MHz (tests how the paper simulated; ~3 s per 30 ms run)",
    )
    sm.add_argument("--out", default="out", help="output folder (default: out)")
    sm.add_argument(
        "--batch",
        type=Arg(Int(ge=1, le=4096)),
        default=1,
        help="number of drives stepped together (identical unless --spread or the scenario's "
        "[perturbation] spreads draw each one's plant); 'paper' with --batch: a Monte Carlo "
        "table, montecarlo.md",
    )
    sm.add_argument(
        "--spread",
        type=_spreads,
        default=None,
        metavar="rs=0.3,j=0.2,b=0.5",
        help="each drive's Rs, J, B scaled by a uniform draw in [1 - spread, 1 + spread]",
    )
    sm.add_argument(
        "--seed", type=Arg(Int(ge=0, le=2**32 - 1)), default=1, help="seed of the --spread draw (default 1)"
    )
    sm.add_argument(
        "--cycles",
        type=Arg(Int(ge=1, le=100)),
        default=None,
        help="manipulator: cuboid cycles to run (default: the scenario's)",
    )
    sm.add_argument(
        "--duration",
        type=Arg(Real(gt=0, le=3600)),
        default=None,
        metavar="S",
        help="manipulator: stop after S simulated seconds (a short run; default: every cycle)",
    )
    sm.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    sm.add_argument(
        "--executor",
        type=Arg(EXECUTOR),
        default="process",
        metavar="process|dask|dask://HOST:PORT",
        help="where the runs go: a process pool (default), an embedded Dask cluster, an existing "
        "Dask scheduler, or serial (this process); the traces are the same on every one",
    )
    sm.add_argument(
        "--workers",
        type=Arg(Int(ge=1, le=1024)),
        default=None,
        help="processes of the pool or the embedded Dask cluster (default: the cores)",
    )
    sm.set_defaults(func=cmd_sim)

    rg = sub.add_parser(
        "ranges",
        help="range and overflow report of fixed-point runs; format proposals",
        description="Run a scenario (or 'paper': the three experiments) in fixed mode with "
        "every spec signal's range and overflows recorded; print headroom in bits "
        "per signal.  With --tol: propose the smallest (S,I,F) per signal that "
        "keeps the run within the tolerances of the float reference.",
    )
    add_spec(rg)
    rg.add_argument("run", help="scenario TOML file, a built-in name, or 'paper'")
    add_controller(rg)
    rg.add_argument(
        "--tol",
        type=_tolerances,
        default=None,
        metavar="SIGNAL=VALUE,...",
        help="propose formats keeping max |fixed - float| of these trace signals within "
        "these values (their units, e.g. omega=5,i_q=0.2)",
    )
    rg.add_argument("--signals", default=None, help="comma-separated signals to propose for (default: all seen)")
    rg.add_argument(
        "--margin-bits", type=Arg(Int(ge=0, le=32)), default=1, help="integer bits above the observed range (default 1)"
    )
    rg.add_argument("--write-spec", default=None, metavar="FILE", help="write the spec with the proposed formats")
    rg.add_argument("--strict", action="store_true", help="exit 1 when a signal saturated")
    rg.set_defaults(func=cmd_ranges)
