"""The ``hilkit`` command line.

Exit codes: 0 success; 1 a check found something (stale generated files);
2 bad input (spec, arguments) -- with one message naming file, key and reason.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from firmware_model import __version__
from firmware_model.build import codegen
from firmware_model.inputs import (
    EXIT_BAD_INPUT,
    Arg,
    InputError,
    Int,
    Parser,
    Real,
    output_dir,
    output_file,
)
from firmware_model.spec.params import Params, canonical
from firmware_model.build import load_params
from firmware_model.run.executors import EXECUTOR
from firmware_model.spec.schema import SCHEMA, default_spec_path


def _add_spec(p: argparse.ArgumentParser) -> None:
    p.add_argument("--spec", metavar="FILE", type=Path, default=None,
                   help=f"drive spec (TOML); default: the paper's drive ({default_spec_path().name})")


def _add_controller(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", choices=["rcsmc", "csmc", "pi", "all"], default=None,
                   help="velocity controller (default: the scenario's)")


def _targets(args) -> tuple[Path, Path]:
    root = Path(args.root)
    c_out = Path(args.c_out) if args.c_out else root / codegen.C_HEADER
    v_out = Path(args.vhdl_out) if args.vhdl_out else root / codegen.VHDL_PACKAGE
    for out, flag in ((c_out, "--c-out"), (v_out, "--vhdl-out")):
        given = getattr(args, flag[2:].replace("-", "_"))
        try:
            output_file(out, flag if given else "--root", (out.suffix,))
        except InputError as e:
            raise InputError(e.file, "", f"{e.reason} (run from the project root, or give --root or {flag})") from None
    return c_out, v_out


def cmd_gen(args) -> int:
    params = load_params(args.spec)
    c_out, v_out = _targets(args)
    files = codegen.render(params, c_out, v_out)
    if args.check:
        stale = [g.path for g in files if g.stale]
        for path in stale:
            print(f"stale: {path} (regenerate with: {codegen.regen_command(params)})", file=sys.stderr)
        if not stale:
            print(f"up to date: {c_out}, {v_out} (spec sha256 {params.spec_hash[:16]}...)")
        return 1 if stale else 0
    written = codegen.write(files)
    for g in files:
        print(f"{'wrote' if g.path in written else 'unchanged'}: {g.path}")
    return 0


def _show_text(params: Params) -> str:
    s, d = params.spec, params.derived
    lines = [f"spec: {s.path}", f"sha256: {params.spec_hash}", ""]
    for section, keys in SCHEMA.items():
        lines.append(f"[{section}]")
        for key, (_typ, unit, meaning) in keys.items():
            v = s[section][key]
            lines.append(f"  {key:22s} = {v!s:>14} {unit:10s} {meaning}")
        lines.append("")
    lines.append("[derived]")
    for name, value, unit in (
        ("ts_current", d.ts_current_s, "s"), ("ts_velocity", d.ts_velocity_s, "s"),
        ("ts_position", d.ts_position_s, "s"), ("i_base", d.i_base_a, "A"),
        ("v_base = vdc/sqrt(3)", d.v_base_v, "V"), ("w_base", d.w_base_rad_s, "rad/s"),
        ("g = p psi_f / J", d.g, "rad/s^2/A"), ("pwm half period", d.pwm_half_period_counts, "counts"),
    ):
        lines.append(f"  {name:22s} = {value:>14.6g} {unit}")
    lines += ["", "[formats.signals]   (S,I,F)    width  1.0 means"]
    for name, sig in s.signals.items():
        lines.append(f"  {name:16s} {str(sig.fmt):10s} {sig.fmt.width:5d}  {sig.one}")
    lines += ["", "[coefficients]      (S,I,F)             ideal                code             realised      error  unit"]
    for c in params.coefs.values():
        lines.append(f"  {c.name:16s} {str(c.fmt):10s} {c.ideal:>16.9g} {c.code:>20d} {c.value:>20.10g} "
                     f"{c.error:+10.2e}  {c.unit}")
    lines += ["", "[tables]            (S,I,F)    entries  max error"]
    for t in params.tables.values():
        lines.append(f"  {t.name:16s} {str(t.fmt):10s} {len(t.codes):7d}  {t.max_error:.3g}   {t.doc}")
    return "\n".join(lines)


def cmd_spec_show(args) -> int:
    params = load_params(args.spec)
    if args.json:
        doc = json.loads(canonical(params.spec))
        doc["sha256"] = params.spec_hash
        doc["codes"] = {c.name: {"code": c.code, "sif": [c.fmt.s, c.fmt.i, c.fmt.f], "ideal": c.ideal,
                                 "value": c.value, "unit": c.unit} for c in params.coefs.values()}
        print(json.dumps(doc, indent=2))
    else:
        print(_show_text(params))
    return 0


def cmd_check(args) -> int:
    from firmware_model.analysis import check
    from firmware_model.build import load_spec

    text, warnings = check.report(load_spec(args.spec), step_rpm=args.step_rpm)
    print(text)
    return 1 if (args.strict and warnings) else 0


def _modes(text: str) -> list[str]:
    from firmware_model.sim.cosim import MODES

    modes = [m.strip() for m in text.split(",") if m.strip()]
    bad = [m for m in modes if m not in MODES]
    if bad or not modes:
        raise argparse.ArgumentTypeError(f"mode {', '.join(bad) or text!r}: choose from {', '.join(MODES)} "
                                         "(comma-separated for several)")
    return modes


def _check_sim_options(args) -> None:
    """Option combinations refused before anything runs or is written."""
    firmware = [m for m in args.mode if m != "float"]
    if firmware and (args.gains != "spec" or args.continuous):
        raise InputError("--gains/--continuous", "", f"float-mode options (mode {firmware[0]} runs the generated "
                                                     "coefficients at the hardware rates)")
    if args.batch > 1 and set(args.mode) & {"sil", "cosim"}:
        raise InputError("--batch", "", "is for the float and fixed modes (sil and cosim run one drive)")
    if (args.spread or args.seed != 1) and args.batch == 1 and args.scenario == "paper":
        raise InputError("--spread/--seed", "", "draw a batch of drives: give --batch N > 1 with them")


def cmd_sim(args) -> int:
    from firmware_model.analysis import experiments
    from firmware_model.build import load_spec
    from firmware_model.run import Study, open_executor, run_study
    from firmware_model.sim import scenario

    _check_sim_options(args)
    output_dir(args.out, "--out")
    sp = load_spec(args.spec)
    paper = args.scenario == "paper"
    if paper:
        runs = [(scenario.load(s), c) for s in ("step", "load", "noise") for c in experiments.CONTROLLERS]
    else:
        sc = scenario.load(args.scenario)
        if args.spread:
            sc = dataclasses.replace(sc, spread_seed=args.seed, **{f"{k}_spread": v for k, v in args.spread.items()})
        sc.check(sp)  # what only the spec can tell (its PWM period, the perturbed plant), before any output
        runs = [(sc, c) for c in (experiments.CONTROLLERS if args.controller == "all"
                                  else [args.controller or sc.controller])]
    study = Study(sp, tuple(runs), tuple(args.mode), args.batch, args.dsp, args.gains, args.continuous)
    if paper and args.batch > 1:  # Monte Carlo over perturbed drives
        study = study.with_spread(args.spread or {}, args.seed)
    with open_executor(args.executor, args.workers) as ex:
        run_study(study, Path(args.out), ex, paper=paper, spreads=args.spread, seed=args.seed,
                  argv=args.argv, progress=args.progress and sys.stderr.isatty())
    return 0


def _runs(sp_name: str, controller: str | None) -> list:
    """(scenario, controller) pairs of a RUN argument: a scenario, or 'paper' (its three)."""
    from firmware_model.analysis import experiments
    from firmware_model.sim import scenario

    names = ["step", "load", "noise"] if sp_name == "paper" else [sp_name]
    out = []
    for n in names:
        sc = scenario.load(n)
        ctls = experiments.CONTROLLERS if controller == "all" else [controller or sc.controller]
        out += [(sc, c) for c in ctls]
    return out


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
    from firmware_model.build import load_spec
    from firmware_model.build import accept

    for flag, given in (("--signals", args.signals), ("--write-spec", args.write_spec)):
        if given and not args.tol:
            raise InputError(flag, "", "belongs to a format proposal: give --tol with it")
    if args.write_spec:
        output_file(args.write_spec, "--write-spec", (".toml",))
    sp = load_spec(args.spec)
    signals = [n.strip() for n in args.signals.split(",")] if args.signals else None
    unknown = [n for n in signals or () if n not in sp.signals]
    if unknown or signals == [""]:
        raise InputError("--signals", "", f"{(unknown or [''])[0]!r} is not a spec signal "
                                          f"(known: {', '.join(sp.signals)})")
    runs = _runs(args.run, args.controller)
    params = accept(sp)
    stats = ranges.measure(sp, runs, params)
    print(f"ranges over {len(runs)} fixed-mode run(s): " + ", ".join(f"{s.name}/{c}" for s, c in runs))
    print(ranges.report(stats, params))
    if not args.tol:
        return 1 if any(st.saturated for st in stats.values()) and args.strict else 0
    prop = ranges.propose(sp, runs, args.tol, signals, args.margin_bits, log=lambda m: print("  " + m))
    print(f"\nproposal ({prop.evaluations} fixed-mode evaluations), max |error| vs float: "
          + ", ".join(f"{k} {v:.4g}" for k, v in prop.errors.items()) + f" (tolerance {args.tol})")
    for n, (a, b) in prop.formats.items():
        print(f"  {n:<17} {a} -> {b}  ({b.width - a.width:+d} bits)")
    print(f"  {prop.bits_saved} bits saved over {len(prop.formats)} signal(s)")
    for n, why in prop.refused.items():
        print(f"  {n}: kept larger -- {why}")
    if args.write_spec:
        print(f"wrote {ranges.write_spec(sp.path, prop, args.write_spec)}")
    return 0


def cmd_verify(args) -> int:
    """C or VHDL against the bit-true model, per block; exit 1 on any mismatch."""
    try:
        return _verify(args)
    except (KeyError, ValueError) as e:  # unknown block
        print(f"hilkit: verify {args.target}: {e.args[0]}", file=sys.stderr)
        return 2


def _verify(args) -> int:
    if args.target == "c":
        from firmware_model.verify.c import verify_c

        rows = verify_c(args.block, args.vectors)
        print(f"{'block':14s} {'vectors':>9s} {'steps':>8s} {'mismatches':>10s} {'model steps/s':>14s} "
              f"{'C steps/s':>12s}")
        for r in rows:
            print(f"{r['block']:14s} {r['vectors']:9d} {r['steps']:8d} {r['mismatches']:10d} "
                  f"{r['model_steps_per_s']:14.3g} {r['c_steps_per_s']:12.3g}")
            if r["mismatches"]:
                print(r["report"])
    else:
        from firmware_model.verify.vhdl import verify_vhdl

        timing: dict = {}
        if args.periods is not None and args.block not in (None, "mc_current_loop"):
            raise ValueError("--periods applies to mc_current_loop (the top) only")
        rows = verify_vhdl(args.block, args.vectors, periods=args.periods, timing=timing)
        print(f"{'block':16s} {'vectors':>9s} {'mismatches':>10s} {'latency':>8s} {'unit':8s} {'clocks':>10s} "
              f"{'build [s]':>9s} {'gen [s]':>8s} {'sim [s]':>8s} {'per s':>9s} backend")
        for r in rows:
            print(f"{r['block']:16s} {r['vectors']:9d} {r['mismatches']:10d} {r['latency']!s:>8s} {r['unit']:8s} "
                  f"{r['clocks']:10d} {r['build_s']:9.1f} {r['gen_s']:8.1f} {r['sim_s']:8.1f} "
                  f"{r['vectors_per_s'] or 0:9.3g} {r['backend']} x{r['shards']}"
                  f"{'' if r['ok'] else '  FAILED'}")
            for e in r.get("errors") or []:
                print(e)
        print(f"wall {timing['wall_s']:.1f} s for all (builds, vectors and simulations overlapped, "
              f"{sum(r['sim_s'] for r in rows):.0f} core-seconds simulated); sim [s] and per s are per core")
    if args.target == "vhdl":
        return 0 if all(r["ok"] and r["mismatches"] == 0 for r in rows) else 1
    return 0 if all(r["mismatches"] == 0 for r in rows) else 1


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


#: vectors, periods or cycles of a cross-check, written 100000 or 1e5
COUNT = Arg(Int(ge=1, le=10**9))


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(prog="hilkit", description=(
        "Hardware-in-the-loop firmware co-design for servo drives: one spec -> C header + VHDL "
        "package, bit-true model, C/VHDL cross-checks."))
    ap.add_argument("--version", action="version", version=f"hilkit {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    g = sub.add_parser("gen", help="generate the C header and VHDL package from the spec",
                       description="Write dsp_c/include/mc_params.h and fpga_vhdl/mc_params_pkg.vhd "
                                   "from the spec (only files whose text changed are rewritten, "
                                   "atomically; a bad spec writes nothing).")
    _add_spec(g)
    g.add_argument("--root", default=".", help="project root holding dsp_c/ and fpga_vhdl/ (default: .)")
    g.add_argument("--c-out", metavar="PATH", help=f"C header path (default: ROOT/{codegen.C_HEADER})")
    g.add_argument("--vhdl-out", metavar="PATH", help=f"VHDL package path (default: ROOT/{codegen.VHDL_PACKAGE})")
    g.add_argument("--check", action="store_true", help="write nothing; exit 1 if a generated file is stale")
    g.set_defaults(func=cmd_gen)

    sp = sub.add_parser("spec", help="inspect a spec", description="Inspect a spec.")
    spsub = sp.add_subparsers(dest="spec_command", required=True, metavar="SUBCOMMAND")
    show = spsub.add_parser("show", help="print the resolved spec with units and codes",
                            description="Print the resolved spec: values with units, derived "
                                        "quantities, formats, and every coefficient's code.")
    _add_spec(show)
    show.add_argument("--json", action="store_true", help="machine-readable output")
    show.set_defaults(func=cmd_spec_show)

    ck = sub.add_parser("check", help="stability and design checks of the spec's gains at its rates",
                        description="Closed-loop poles and margins of each loop at its rate, the ESO poles "
                                    "(continuous and discretised), the sampled limit cycle of the terminal "
                                    "term and the finite-time bound of eq. (40), with warnings.")
    _add_spec(ck)
    ck.add_argument("--step-rpm", type=Arg(Real(gt=0, le=1e6)), default=1000.0, help="error for the finite-time bound (rpm)")
    ck.add_argument("--strict", action="store_true", help="exit 1 when there are warnings")
    ck.set_defaults(func=cmd_check)

    sm = sub.add_parser("sim", help="simulate a scenario (or 'paper': the paper's three experiments)",
                        description="Simulate a scenario file (or a built-in name: step, load, noise) in "
                                    "closed loop; 'paper' runs the three experiments for the three "
                                    "controllers and writes metrics.json, metrics.md, figures and traces.")
    _add_spec(sm)
    sm.add_argument("scenario", help="scenario TOML file, a built-in name, or 'paper'")
    _add_controller(sm)
    sm.add_argument("--mode", type=_modes, default=["float"],
                    help="float (the reference), fixed (bit-true model of DSP and FPGA), sil (DSP as the "
                         "gcc-built firmware C, FPGA as the model), cosim (FPGA as the VHDL in GHDL); "
                         "comma-separated for several (paper: a table of the modes side by side)")
    sm.add_argument("--dsp", choices=["model", "c"], default="model", help="the DSP of a cosim run")
    sm.add_argument("--gains", choices=["spec", "paper"], default="spec",
                    help="the spec's [gains] (default) or the paper's printed values ([gains.paper])")
    sm.add_argument("--continuous", action="store_true",
                    help="near-continuous time: ideal sensors, no dead time, every loop at "
                         "200 MHz (tests how the paper simulated; ~3 s per 30 ms run)")
    sm.add_argument("--out", default="out", help="output folder (default: out)")
    sm.add_argument("--batch", type=Arg(Int(ge=1, le=4096)), default=1,
                    help="number of drives stepped together (identical unless --spread or the scenario's "
                         "[perturbation] spreads draw each one's plant); 'paper' with --batch: a Monte Carlo "
                         "table, montecarlo.md")
    sm.add_argument("--spread", type=_spreads, default=None, metavar="rs=0.3,j=0.2,b=0.5",
                    help="each drive's Rs, J, B scaled by a uniform draw in [1 - spread, 1 + spread]")
    sm.add_argument("--seed", type=Arg(Int(ge=0, le=2**32 - 1)), default=1, help="seed of the --spread draw (default 1)")
    sm.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    sm.add_argument("--executor", type=Arg(EXECUTOR), default="process", metavar="process|dask|dask://HOST:PORT",
                    help="where the runs go: a process pool (default), an embedded Dask cluster, an existing "
                         "Dask scheduler, or serial (this process); the traces are the same on every one")
    sm.add_argument("--workers", type=Arg(Int(ge=1, le=1024)), default=None,
                    help="processes of the pool or the embedded Dask cluster (default: the cores)")
    sm.set_defaults(func=cmd_sim)

    rg = sub.add_parser("ranges", help="range and overflow report of fixed-point runs; format proposals",
                        description="Run a scenario (or 'paper': the three experiments) in fixed mode with "
                                    "every spec signal's range and overflows recorded; print headroom in bits "
                                    "per signal.  With --tol: propose the smallest (S,I,F) per signal that "
                                    "keeps the run within the tolerances of the float reference.")
    _add_spec(rg)
    rg.add_argument("run", help="scenario TOML file, a built-in name, or 'paper'")
    _add_controller(rg)
    rg.add_argument("--tol", type=_tolerances, default=None, metavar="SIGNAL=VALUE,...",
                    help="propose formats keeping max |fixed - float| of these trace signals within "
                         "these values (their units, e.g. omega=5,i_q=0.2)")
    rg.add_argument("--signals", default=None, help="comma-separated signals to propose for (default: all seen)")
    rg.add_argument("--margin-bits", type=Arg(Int(ge=0, le=32)), default=1, help="integer bits above the observed range (default 1)")
    rg.add_argument("--write-spec", default=None, metavar="FILE", help="write the spec with the proposed formats")
    rg.add_argument("--strict", action="store_true", help="exit 1 when a signal saturated")
    rg.set_defaults(func=cmd_ranges)

    vf = sub.add_parser("verify", help="cross-check the C (gcc) or the VHDL (GHDL) against the model",
                        description="Run the bit-true cross-checks from the command line: per block, the "
                                    "vectors, the mismatches (0 means ==) and the throughput.")
    vf.add_argument("target", choices=["c", "vhdl"], help="c: DSP blocks built with gcc; vhdl: FPGA blocks in GHDL")
    vf.add_argument("--block", default=None, help="one block (default: all)")
    vf.add_argument("--vectors", type=COUNT, default=100_000,
                    help="random vectors per block (default: 1e5); for mc_pwm, clock cycles")
    vf.add_argument("--periods", type=COUNT, default=None, metavar="N",
                    help="vhdl: consecutive PWM periods of the top, mc_current_loop (one vector per "
                         "period; sequences from reset). Not set by --vectors: default the smaller of "
                         "--vectors and 1e5, so `--vectors 1000000` checks every other block over 1e6 "
                         "vectors and the top over 1e5 periods (the table prints what ran)")
    vf.set_defaults(func=cmd_verify)
    from firmware_model.analysis.compare import add_parser as add_compare_parser
    add_compare_parser(sub)
    from firmware_model.cli.board import add_board_parser
    add_board_parser(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.argv = ["hilkit", *(sys.argv[1:] if argv is None else argv)]  # for a results folder's manifest
    try:
        return args.func(args)
    except InputError as e:  # spec, scenario, option combinations: refused before acting
        kind = {"SpecError": "spec error", "ScenarioError": "scenario error"}.get(type(e).__name__, "error")
        print(f"hilkit: {kind}: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
