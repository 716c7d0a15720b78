"""``hilkit fpga timing``: the FPGA current loop placed and routed in the open ECP5 flow."""

from __future__ import annotations

import sys

from firmware_model.inputs import Arg, InputError, Int, output_dir

#: exit code of a flow that ran and found a path that does not close (or a latch)
EXIT_FAILS = 1


def cmd_timing(args) -> int:
    """Parse -> :func:`firmware_model.verify.fpga_timing.run_timing` -> print the report."""
    from firmware_model.verify import fpga_timing as ft

    names = (*ft.ENTITIES, ft.TOP)
    if args.block is not None and args.block not in names:
        raise InputError("--block", "", f"unknown block {args.block!r} (one of {', '.join(names)})")
    out = output_dir(args.out, "--out")
    missing = ft.environment_ok()
    if missing:
        print(f"hilkit: fpga timing: {', '.join(missing)} not found: run scripts/setup.sh", file=sys.stderr)
        return 3
    res = ft.run_timing(
        out,
        axes=args.axes,
        device=args.device,
        speed=args.speed,
        seed=args.seed,
        block=args.block,
        log=lambda s: print(s, file=sys.stderr, flush=True),
    )
    print(res["report"], end="")
    print(f"wrote {out / 'timing.json'} and {out / 'timing.txt'}")
    return 0 if res["passed"] else EXIT_FAILS


def add_parser(sub) -> None:
    """Add ``fpga`` (its subcommand ``timing``) to the ``hilkit`` subcommands ``sub``."""
    fp = sub.add_parser(
        "fpga",
        help="FPGA implementation checks (post-route timing in an open flow)",
        description="FPGA implementation checks of fpga_vhdl/.",
    )
    fsub = fp.add_subparsers(dest="fpga_command", required=True, metavar="COMMAND")
    t = fsub.add_parser(
        "timing",
        help="post-route Fmax, slack, critical path and resources of every block and the top (ECP5)",
        description="GHDL synthesis -> yosys synth_ecp5 -> nextpnr-ecp5 at the spec's FPGA clock, per "
        "entity and for the top mc_current_loop, each in a shift-register shell (every path register "
        "to register). Writes OUT/timing.json and OUT/timing.txt; exit 1 when a path misses the "
        "spec's clock by less than 10 % margin or a netlist has a latch, 3 when a tool is missing "
        "(scripts/setup.sh installs them). About 4 min for everything at one seed on one core.",
    )
    t.add_argument(
        "--axes", type=Arg(Int(ge=1, le=16)), default=3, help="axes_g of the top (default 3, one FPGA's axes)"
    )
    t.add_argument("--device", choices=["25k", "45k", "85k"], default="25k", help="ECP5 LFE5U size (default 25k)")
    t.add_argument(
        "--speed", type=Arg(Int(ge=6, le=8)), default=6, help="ECP5 speed grade 6..8 (default 6, the slowest)"
    )
    t.add_argument("--seed", type=Arg(Int(ge=0, le=2**31 - 1)), default=1, help="placement seed (default 1)")
    t.add_argument("--block", default=None, help="one entity or mc_current_loop (default: every entity and the top)")
    t.add_argument("--out", metavar="DIR", required=True, help="folder of timing.json, timing.txt and each run's files")
    t.set_defaults(func=cmd_timing)
