"""The compiled engine against the numpy models, block by block, in one run: microseconds per
step of the FPGA top (mc_current_loop) and of each DSP block at batch 1 (one drive: what the
closed loop pays per period) and batch 64 (a Monte Carlo), the ratio side by side; and the
cost of building the kernels (tracing + numba, cold and from the disk cache).  The machine is
shared: read the ratios within one run.

    python bench/bench_engine.py [--repeats N]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from firmware_model.compiled import compile_block
from firmware_model.dsp import BLOCKS as DSP
from firmware_model.fpga import mc_current_loop

COLD = """
import time
from firmware_model.compiled import compile_block
from firmware_model.dsp import BLOCKS
from firmware_model.fpga import mc_current_loop
import numpy as np
t0 = time.perf_counter()
for m in (mc_current_loop(), *(c() for c in BLOCKS.values())):
    c = compile_block(m)
    c.step(c.reset(1), *(np.zeros(1, np.int64) for _ in m.INPUTS))
print(time.perf_counter() - t0)
"""


def per_step(block, batch: int, repeats: int) -> float:
    rng = np.random.default_rng(0)
    ins = [rng.integers(f.min_code // 4, f.max_code // 4, batch, endpoint=True) for f in block.in_fmts().values()]
    st = block.reset(batch)
    block.step(st, *ins)
    n = max(20, 2000 // batch)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            block.step(st, *ins)
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "HILKIT_JIT_DIR": d}
        cold = float(
            subprocess.run([sys.executable, "-c", COLD], env=env, capture_output=True, text=True, check=True).stdout
        )
        warm = float(
            subprocess.run([sys.executable, "-c", COLD], env=env, capture_output=True, text=True, check=True).stdout
        )
    print(f"building the 8 kernels: cold {cold:.1f} s, from the disk cache {warm:.2f} s")
    print(f"{'block':16s} {'batch':>5s} {'numpy us':>10s} {'compiled us':>12s} {'ratio':>7s}")
    for m in (mc_current_loop(), *(c() for c in DSP.values())):
        c = compile_block(m)
        for batch in (1, 64):
            a, b = per_step(m, batch, args.repeats), per_step(c, batch, args.repeats)
            print(f"{m.name:16s} {batch:5d} {a:10.1f} {b:12.2f} {a / b:6.0f}x")


if __name__ == "__main__":
    main()
