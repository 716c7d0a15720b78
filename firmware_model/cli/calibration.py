"""``hilkit a2l`` and ``hilkit dbc``: the calibration tools' descriptions of the board (hil/a2l.py,
hil/dbc.py).

Exit codes: 0 written; 2 bad input (spec, --out, --elf), one line naming it, nothing written;
3 a tool (gcc, a2ltool) could not run or failed, nothing written.
"""

from __future__ import annotations

import sys
from pathlib import Path

from firmware_model.build import load_params
from firmware_model.cli.options import add_spec
from firmware_model.inputs import Arg, InputError, output_file

EXIT_TOOL = 3


def cmd_a2l(args) -> int:
    from firmware_model.sim.firmware import axes_board_image, board_image
    from firmware_model.spec.schema import SpecError
    from firmware_model.verify.gcc import CBuildError
    from hil import a2l
    from hil.arm_board import system_of

    try:
        system = system_of(args.spec)
    except SpecError as e:
        raise InputError("--spec", "", str(e)) from None
    if system is None:
        params, axes, sb = load_params(args.spec), None, None
    else:  # a system: every axis of its one build, NAME_axisK
        from firmware_model.build.axes import system_build

        sb = system_build(system)
        params, axes = sb.axes[0], list(sb.axes)
    out = output_file(args.out, "--out", ())
    try:
        if args.elf is not None:
            elf = a2l.check_elf(args.elf, "--elf")
        else:
            elf = board_image(params) if sb is None else axes_board_image(sb)  # the spec's own build
        report = a2l.write(params, out, elf, axes)
    except (CBuildError, a2l.A2lToolError) as e:
        print(f"hilkit: error: {' '.join(str(e).split())}", file=sys.stderr)
        return EXIT_TOOL
    each = axes or [params]
    n_c = sum(len(a2l.characteristics(p)) for p in each)
    n_m = sum(len(a2l.measurements(p)) for p in each)
    print(
        f"wrote: {out} ({out.stat().st_size} bytes: {len(each)} axes, {n_c} characteristics, {n_m} measurements, "
        f"addresses from {elf})"
    )
    print(f"a2ltool --check --strict: {report}")
    return 0


def cmd_dbc(args) -> int:
    from hil import dbc

    out = output_file(args.out, "--out", ())
    db = dbc.database((args.node,))
    dbc.write(out, (args.node,))
    ids = ", ".join(f"0x{m.frame_id:03X} {m.name}" for m in db.messages)
    print(f"wrote: {out} ({out.stat().st_size} bytes: {ids})")
    return 0


def add_parser(sub) -> None:
    """Add ``a2l`` and ``dbc`` to the ``hilkit`` subcommands ``sub``."""
    from hil.protocol import NODE, PROTO

    p = sub.add_parser(
        "a2l",
        help="write the board's A2L (ASAM MCD-2 MC): parameters, loop state, XCP on CAN and SxI",
        description="Write an A2L generated from the spec: every parameter-table entry as a "
        "CHARACTERISTIC, every outer-loop state word as a MEASUREMENT (fixed-point conversions "
        "from the formats), the XCP IF_DATA of CAN and SxI with the loop events; addresses "
        "from the board image's DWARF (a2ltool --update), checked with a2ltool --check --strict.",
    )
    p.add_argument("--out", required=True, type=Path, metavar="FILE", help="the A2L file to write")
    p.add_argument(
        "--elf",
        type=Path,
        metavar="ELF",
        default=None,
        help="the board image whose addresses the A2L takes (default: build it with gcc from dsp_c/)",
    )
    add_spec(p)
    p.set_defaults(func=cmd_a2l)

    d = sub.add_parser(
        "dbc",
        help="write the DBC of the board's CAN frames (cantools), from hil/protocol.toml",
        description="Write a DBC of every CAN frame the board sends or receives: the bench "
        "protocol's request and response segments (frame type, packet header, command and status "
        "names, bytes), generated from hil/protocol.toml with cantools.",
    )
    d.add_argument("--out", required=True, type=Path, metavar="FILE", help="the DBC file to write")
    d.add_argument(
        "--node", type=Arg(NODE), default=PROTO.node_default, help=f"the board's node (default {PROTO.node_default})"
    )
    d.set_defaults(func=cmd_dbc)
