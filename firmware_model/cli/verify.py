"""``hilkit verify c|vhdl``: the C and the VHDL against the bit-true model, per block."""

from __future__ import annotations

import sys

from firmware_model.cli.options import COUNT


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
        print(
            f"{'block':14s} {'vectors':>9s} {'steps':>8s} {'mismatches':>10s} {'model steps/s':>14s} {'C steps/s':>12s}"
        )
        for r in rows:
            print(
                f"{r['block']:14s} {r['vectors']:9d} {r['steps']:8d} {r['mismatches']:10d} "
                f"{r['model_steps_per_s']:14.3g} {r['c_steps_per_s']:12.3g}"
            )
            if r["mismatches"]:
                print(r["report"])
    else:
        from firmware_model.verify.vhdl import verify_vhdl

        timing: dict = {}
        if args.periods is not None and args.block not in (None, "mc_current_loop"):
            raise ValueError("--periods applies to mc_current_loop (the top) only")
        rows = verify_vhdl(args.block, args.vectors, periods=args.periods, timing=timing)
        print(
            f"{'block':16s} {'vectors':>9s} {'mismatches':>10s} {'latency':>8s} {'unit':8s} {'clocks':>10s} "
            f"{'build [s]':>9s} {'gen [s]':>8s} {'sim [s]':>8s} {'per s':>9s} backend"
        )
        for r in rows:
            print(
                f"{r['block']:16s} {r['vectors']:9d} {r['mismatches']:10d} {r['latency']!s:>8s} {r['unit']:8s} "
                f"{r['clocks']:10d} {r['build_s']:9.1f} {r['gen_s']:8.1f} {r['sim_s']:8.1f} "
                f"{r['vectors_per_s'] or 0:9.3g} {r['backend']} x{r['shards']}"
                f"{'' if r['ok'] else '  FAILED'}"
            )
            for e in r.get("errors") or []:
                print(e)
        print(
            f"wall {timing['wall_s']:.1f} s for all (builds, vectors and simulations overlapped, "
            f"{sum(r['sim_s'] for r in rows):.0f} core-seconds simulated); sim [s] and per s are per core"
        )
    if args.target == "vhdl":
        return 0 if all(r["ok"] and r["mismatches"] == 0 for r in rows) else 1
    return 0 if all(r["mismatches"] == 0 for r in rows) else 1


def add_parser(sub) -> None:
    """Add ``verify`` to the ``hilkit`` subcommands ``sub``."""
    vf = sub.add_parser(
        "verify",
        help="cross-check the C (gcc) or the VHDL (GHDL) against the model",
        description="Run the bit-true cross-checks from the command line: per block, the "
        "vectors, the mismatches (0 means ==) and the throughput.",
    )
    vf.add_argument("target", choices=["c", "vhdl"], help="c: DSP blocks built with gcc; vhdl: FPGA blocks in GHDL")
    vf.add_argument("--block", default=None, help="one block (default: all)")
    vf.add_argument(
        "--vectors",
        type=COUNT,
        default=100_000,
        help="random vectors per block (default: 1e5); for mc_pwm, clock cycles",
    )
    vf.add_argument(
        "--periods",
        type=COUNT,
        default=None,
        metavar="N",
        help="vhdl: consecutive PWM periods of the top, mc_current_loop (one vector per "
        "period; sequences from reset). Not set by --vectors: default the smaller of "
        "--vectors and 1e5, so `--vectors 1000000` checks every other block over 1e6 "
        "vectors and the top over 1e5 periods (the table prints what ran)",
    )
    vf.set_defaults(func=cmd_verify)
