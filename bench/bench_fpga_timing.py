"""Fmax of every block and of the top over placement seeds and ECP5 speed grades.

    .venv/bin/python bench/bench_fpga_timing.py [--seeds 1 2 3] [--speeds 6 8] [--axes 3]
                                                [--block NAME ...] [--out DIR] [--json FILE]

Runs ``hilkit fpga timing`` (:func:`firmware_model.verify.fpga_timing.run_timing`)
once per (speed grade, seed), one nextpnr at a time, and prints per entity and
for the top the worst and the median Fmax per grade, whether the worst closes at
the spec's clock with the 10 % margin, and the run time.  The CI test
(tests/test_fpga_timing.py) runs grade 6, seed 1 only.

About 10 min per (grade, seed) for everything on one quiet core (the PI and the
top dominate): the default 3 seeds x 2 grades take about an hour.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from firmware_model.verify import fpga_timing as ft  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--speeds", type=int, nargs="+", default=[6, 8], choices=list(ft.SPEEDS))
    ap.add_argument("--axes", type=int, default=3)
    ap.add_argument("--device", default="25k", choices=list(ft.DEVICES))
    ap.add_argument("--block", action="append", help="entities (default: every entity and the top)")
    ap.add_argument("--out", type=Path, default=None, help="keep each run's folder here")
    ap.add_argument("--json", type=Path, help="write the Fmax table as JSON")
    args = ap.parse_args(argv)
    names = args.block or [*ft.ENTITIES, ft.TOP]
    root = args.out or Path(tempfile.mkdtemp(prefix="hilkit-timing-"))
    fmax: dict[str, dict[int, list[float]]] = {n: {s: [] for s in args.speeds} for n in names}
    res_of: dict[str, dict] = {}
    t0 = time.monotonic()
    for speed in args.speeds:
        for seed in args.seeds:
            for name in names:
                t = time.monotonic()
                r = ft.run_timing(
                    root / f"g{speed}-s{seed}" / name,
                    axes=args.axes,
                    device=args.device,
                    speed=speed,
                    seed=seed,
                    block=name,
                )
                row = r["top"] if name == ft.TOP else r["entities"][name]
                fmax[name][speed].append(row["fmax_mhz"])
                res_of[name] = row
                print(
                    f"grade {speed} seed {seed} {name}: {row['fmax_mhz']:.1f} MHz ({time.monotonic() - t:.0f} s)",
                    flush=True,
                )
    need = ft.fpga_clock_hz() / 1e6 * (1 + ft.MARGIN)
    print(f"\nFmax [MHz] over seeds {args.seeds} (worst / median), closure: worst >= {need:g} MHz")
    hdr = (
        f"{'entity':<18}"
        + "".join(f" {'grade ' + str(s):>20}" for s in args.speeds)
        + f" {'LUT4':>6} {'FF':>6} {'MULT18':>6}"
    )
    print(hdr)
    print("-" * len(hdr))
    for n in names:
        cells = []
        for s in args.speeds:
            v = fmax[n][s]
            ok = "ok" if min(v) >= need else "NO"
            cells.append(f" {f'{min(v):.1f} / {statistics.median(v):.1f} {ok}':>20}")
        r = res_of[n]
        print(f"{n:<18}" + "".join(cells) + f" {r['lut4']:>6} {r['ff']:>6} {r['mult18']:>6}")
    print(f"\nwall {time.monotonic() - t0:.0f} s; runs in {root}")
    if args.json:
        args.json.write_text(json.dumps({"fmax_mhz": fmax, "seeds": args.seeds, "need_mhz": need}, indent=1))
    return 0 if all(min(v) >= need for d in fmax.values() for v in d.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
