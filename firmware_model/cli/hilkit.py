"""The ``hilkit`` command line.

Exit codes: 0 success; 1 a check found something (stale generated files);
2 bad input (spec, arguments) -- with one message naming file, key and reason; 3 (sim) the
executor could not be started or reached, nothing ran; board: see cli/board/__init__.py.
"""

from __future__ import annotations

import argparse
import sys

from firmware_model import __version__
from firmware_model.cli import board, calibration, compare, fpga, sim, spec, tune, verify
from firmware_model.inputs import EXIT_BAD_INPUT, InputError, Parser


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(
        prog="hilkit",
        description=(
            "Hardware-in-the-loop firmware co-design for servo drives: one spec -> C header + VHDL "
            "package, bit-true model, C/VHDL cross-checks."
        ),
    )
    ap.add_argument("--version", action="version", version=f"hilkit {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    for group in (spec, sim, tune, verify, fpga, compare, board, calibration):
        group.add_parser(sub)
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
