"""``hilkit board run``: a bench run from a bench file (:mod:`hil.bench`)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

from ._common import protocol_options

if TYPE_CHECKING:
    from hil.arm_bench import ArmBench
    from hil.bench_file import Bench


def cmd_run(args) -> int:
    """A bench run (:mod:`hil.bench`): exit 0 every limit holds, 1 a limit failed, 2 bad bench
    file (refused before the board is asked to change anything -- at most identify and status
    were read -- and nothing written), 3 link or board error (the board may have acted).
    ``--protocol xcp --a2l FILE``: the step measured over XCP DAQ instead of the capture ring."""
    import dataclasses

    import hil.flash
    from hil.arm_bench import is_arm_bench, load_arm_bench, run_arm_bench
    from hil.bench import run
    from hil.bench_file import BenchError, load_bench
    from hil.host import BoardError, BoardTimeout
    from hil.transport import TransportError
    from hil.xcp_host import XcpRefused, XcpTimeout

    a2l_text = _xcp_a2l(args)  # the options' refusals, before the bench file is read

    bench: Bench | ArmBench
    try:
        if is_arm_bench(args.bench):  # an [arm] section: the manipulator's bench (hil/arm_bench.py)
            bench = load_arm_bench(args.bench, out=args.out)
            return run_arm_bench(bench, quiet=args.quiet, force_flash=args.force_flash)
        bench = load_bench(args.bench, out=args.out)
        if a2l_text is not None:
            _check_xcp_bench(args, bench, a2l_text)
            bench = dataclasses.replace(bench, xcp_a2l=a2l_text)
        return run(bench, quiet=args.quiet, force_flash=args.force_flash)
    except BenchError as e:
        print(f"hilkit: bench error: {e}", file=sys.stderr)
        return 2
    except (BoardTimeout, BoardError, TransportError, hil.flash.FlashError, XcpRefused, XcpTimeout) as e:
        partial = bench.out.with_name(bench.out.name + ".partial")
        print(
            f"hilkit: board run: {e}"
            + (
                f" (partial output kept in {partial}; the board may have acted before "
                f"the error: check it with hilkit board identify / log)"
                if partial.exists()
                else ""
            ),
            file=sys.stderr,
        )
        return 3


def _xcp_a2l(args) -> str | None:
    """``--a2l``'s text for ``--protocol xcp`` (None for the bench protocol), or the refusal."""
    from firmware_model.inputs import InputError
    from hil import a2l

    if args.protocol != "xcp":
        if args.a2l is not None:
            raise InputError("--a2l", "", "only with --protocol xcp (the run measures over XCP DAQ then)")
        return None
    if args.a2l is None:
        raise InputError("--a2l", "", "--protocol xcp measures the A2L's MEASUREMENTs: give the board's A2L")
    try:
        text = args.a2l.read_text()
        a2l.measured(text)
        a2l.mod_par_epk(text)
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise InputError("--a2l", "", f"{args.a2l}: {e}") from None
    return text


def _check_xcp_bench(args, bench, text: str) -> None:
    """What --protocol xcp needs of the bench file: a MEASUREMENT for every channel, on one axis
    (the link either: XCP on CAN, or on SxI sharing the RS485 port with the bench protocol)."""
    from firmware_model.inputs import InputError
    from hil import a2l
    from hil.xcp_host import channel_measurement

    meas = a2l.measured(text)
    for ch in bench.channels:
        if "@" in ch or channel_measurement(meas, ch) is None:
            raise InputError("--a2l", "", f"{args.a2l}: no MEASUREMENT of capture channel {ch!r}")


def add(bs) -> None:
    p = bs.add_parser(
        "run",
        help="a bench run from a bench file: flash, parameters, step, capture, compare, limits",
        description="Flash the image (skipped when the board has it), write and check the parameter "
        "set, run the step, read the capture out, simulate the step with the bit-true "
        "model and compare; traces, bus log and report in the output folder.  A bench file with an "
        "[arm] section moves a system's arm along part of the cuboid's first edge and compares "
        "every axis's capture with run_arm's replay (hil/README.md).",
    )
    p.add_argument("bench", type=Path, help="bench file (TOML; see hil/README.md)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: the bench file's bench.out)")
    p.add_argument("--force-flash", action="store_true", help="flash even if the board has this image")
    p.add_argument("--quiet", action="store_true", help="the summary only")
    protocol_options(
        p,
        "how the step is measured: the board's capture ring (bench protocol), or XCP DAQ (pyxcp: XCP on CAN, or on SxI beside the bench protocol on RS485)",
    )
    p.set_defaults(func=cmd_run)
