"""``hilkit compare A B``: parse, compare, write the report, print the summary."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from firmware_model.analysis.compare import (
    DELAY,
    DRIVE,
    MAX_DELAY,
    MAX_DELAY_S,
    TOL,
    TraceFileError,
    compare,
    load_trace,
    skipped_text,
    text_table,
)
from firmware_model.analysis.report import write_report
from firmware_model.inputs import Arg, InputError, output_dir


def _tol_arg(s: str) -> float | dict[str, float]:
    """``0.5`` (every signal) or ``omega=1,iq_ref=0.05``; each value in :data:`TOL`."""
    try:
        if "=" not in s:
            return TOL.parse(s.strip())
        tol = {}
        for part in (p.strip() for p in s.split(",") if p.strip()):
            name, _, v = part.partition("=")
            if not name.strip():
                raise ValueError(f"{part!r}: expected name=value")
            tol[name.strip()] = TOL.parse(v.strip())
        if not tol:
            raise ValueError("expected a number or name=value,...")
        return tol
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{s!r}: {e}") from None


def _delay_arg(s: str) -> str | float:
    """``auto`` or seconds in :data:`DELAY`."""
    if s == "auto":
        return s
    try:
        return DELAY.parse(s)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"expected 'auto' or seconds: {e}") from None


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``compare`` to an argparse subparsers object."""
    p = sub.add_parser(
        "compare",
        help="compare two traces (reference A, under test B): metrics and an HTML report",
        description="Align trace B (fixed point, C, VHDL, HIL log; .npz, .csv or .mf4) on reference A "
        "(zero-order hold on the coarser time axis, after B's delay), print per-signal "
        "errors and write OUT/index.html, OUT/compare.json and a figure per signal.",
    )
    p.add_argument("a", metavar="A", help="reference trace (.npz, .csv or .mf4)")
    p.add_argument("b", metavar="B", help="trace under test (.npz, .csv or .mf4)")
    p.add_argument("--out", metavar="DIR", required=True, help="report folder (created)")
    p.add_argument(
        "--signals",
        type=lambda s: [n.strip() for n in s.split(",") if n.strip()],
        default=None,
        metavar="NAMES",
        help="comma-separated signals (default: every common one)",
    )
    p.add_argument(
        "--tol",
        type=_tol_arg,
        default=None,
        metavar="TOL",
        help="tolerance in the signal's unit: one number, or name=value,...",
    )
    p.add_argument(
        "--delay",
        type=_delay_arg,
        default="auto",
        metavar="auto|SECONDS",
        help="B's lag behind A; auto: estimate it (default)",
    )
    p.add_argument(
        "--max-delay",
        type=Arg(MAX_DELAY),
        default=MAX_DELAY_S,
        metavar="SECONDS",
        help=f"search range of --delay auto (default: {MAX_DELAY_S:g} s)",
    )
    p.add_argument(
        "--lead",
        default=None,
        metavar="SIGNAL",
        help="signal that sets the auto delay (default: the one with the largest variance)",
    )
    p.add_argument("--drive", type=Arg(DRIVE), default=None, metavar="K", help="drive of a batch trace (default 0)")
    p.set_defaults(func=cmd_compare)
    return p


def _labels(a: str, b: str) -> tuple[str, str]:
    na, nb = Path(a).name, Path(b).name
    return (na, nb) if na != nb else (a, b)


def cmd_compare(args) -> int:
    # every refusal comes before the report folder exists
    try:
        output_dir(args.out, "--out")
        a, b = load_trace(args.a, "A"), load_trace(args.b, "B")
    except (InputError, TraceFileError) as e:
        print(f"hilkit: compare: {e}", file=sys.stderr)
        return 2
    try:
        r = compare(
            a,
            b,
            signals=args.signals,
            tol=args.tol,
            delay=args.delay,
            max_delay_s=args.max_delay,
            lead=args.lead,
            drive=args.drive,
            where=(args.a, args.b),
        )
    except ValueError as e:
        print(f"hilkit: compare: {e}", file=sys.stderr)
        return 2
    r.a_path, r.b_path = args.a, args.b
    a_label, b_label = _labels(args.a, args.b)
    index = write_report(r, args.out, a_label, b_label)
    how = f"auto from {r.lead}" if r.delay_mode == "auto" else "given"
    print(f"A: {args.a}\nB: {args.b}\ndelay: {r.delay_s * 1e6:.4g} us ({how}); {r.t.size} samples")
    for w in r.warnings:
        print(f"warning: {w}")
    if r.skipped:
        print("skipped: " + skipped_text(r.skipped))
    print(text_table(r))
    print(f"report: {index}")
    return 0
