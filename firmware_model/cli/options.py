"""Options shared by the hilkit command groups."""

from __future__ import annotations

import argparse
from pathlib import Path

from firmware_model.inputs import Arg, Int
from firmware_model.spec.schema import default_spec_path


def add_spec(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--spec",
        metavar="FILE",
        type=Path,
        default=None,
        help=f"drive spec (TOML); default: the paper's drive ({default_spec_path().name})",
    )


def add_controller(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--controller",
        choices=["rcsmc", "csmc", "pi", "all"],
        default=None,
        help="velocity controller (default: the scenario's)",
    )


#: vectors, periods or cycles of a cross-check, written 100000 or 1e5
COUNT = Arg(Int(ge=1, le=10**9))
