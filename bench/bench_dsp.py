"""Throughput of the DSP blocks: vectorised bit-true model vs C (gcc -O2),
and host instructions per axis step (position PI + RCSMC + ESO) under
callgrind.

    /work/venv/bin/python bench/bench_dsp.py [--n 1000000] [--repeat 5] [--no-callgrind]

* model: one batched ``step`` of the block's class over n states and input
  vectors (random states, random + corner inputs; the state already in model
  form, as C's is in struct form).  Best of --repeat runs (the state is
  restored before each run).
* C:     ``mc_dsp_run`` over the same n states x 1 step, one ctypes call,
  no trace; best of --repeat runs.  Outputs and final states are compared with
  the model's (must be identical).
* callgrind: ``dsp_c/host/mc_axis_bench.c`` built with gcc -O2, run for S1 and
  S2 steps; instructions per axis step = (Ir(S2) - Ir(S1)) / (S2 - S1).
* the N-axis budget: ``dsp_c/host/mc_fw_axes_bench.c`` (the firmware's ``mc_fw_control_step``
  of all axes, position motions on every axis) built for 1 and 6 axes of the paper's drive
  (``-DMC_AXES_HEADER``), per controller the same difference of callgrind counts: host
  instructions per control period of N axes, against the 150 MHz C28x's 15 000 cycles per
  10 kHz period (host instructions are not C28x cycles: a scale, not a proof).
"""

from __future__ import annotations

import argparse
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_model.dsp import BLOCKS  # noqa: E402
from firmware_model.dsp._common import state_to_words, words_to_state  # noqa: E402
from firmware_model.verify import (
    cbridge,
    gcc,  # noqa: E402
)
from firmware_model.verify.c import random_inputs, random_state  # noqa: E402


def bench_block(name: str, n: int, repeat: int, handle) -> dict:
    m = BLOCKS[name]()
    rng = np.random.default_rng(1)
    st0, ins = random_state(m, rng, n), random_inputs(m, rng, n)
    args = [np.ascontiguousarray(x) for x in ins[:, 0]]
    t_model, t_c = [], []
    for _ in range(repeat):
        st = None if st0 is None else words_to_state(m.reset(1), st0)
        t0 = time.perf_counter()
        res = m.step(st, *args)
        t_model.append(time.perf_counter() - t0)
        sc = None if st0 is None else st0.copy()
        t0 = time.perf_counter()
        out, _ = cbridge.run_c(m, sc, ins, trace=False, handle=handle)
        t_c.append(time.perf_counter() - t0)
    same = all(np.array_equal(out[j, 0], o) for j, o in enumerate(res))
    if st0 is not None:
        same &= np.array_equal(sc, state_to_words(st))
    return {"block": name, "n": n, "model_s": min(t_model), "c_s": min(t_c), "identical": bool(same)}


def callgrind(steps=(2000, 12000)) -> float | None:
    if shutil.which("valgrind") is None:
        return None
    exe = gcc.build_exe(
        [
            gcc.HOST / "mc_axis_bench.c",
            *(gcc.DSP_C / "src" / f"{b}.c" for b in ("mc_pos_pi", "mc_rcsmc", "mc_eso", "mc_ma_deriv", "mc_power")),
        ],
        "mc_axis_bench",
    )
    return _per_step(exe, (), steps)


def _per_step(exe: Path, args: tuple[str, ...], steps: tuple[int, int]) -> float:
    """Instructions per step of ``exe ARGS... STEPS``: the difference of callgrind's counts at the
    two step counts (start-up cost cancels)."""
    ir = []
    with tempfile.TemporaryDirectory() as d:
        for s in steps:
            out = Path(d) / f"cg.{s}"
            p = subprocess.run(
                ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(exe), *args, str(s)],
                capture_output=True,
                text=True,
            )
            m = re.search(r"Collected\s*:\s*(\d+)", p.stderr)
            if p.returncode != 0 or not m:
                raise RuntimeError(p.stderr[-2000:])
            ir.append(int(m.group(1)))
    return (ir[1] - ir[0]) / (steps[1] - steps[0])


#: the C28x's cycles per velocity period: 150 MHz / 10 kHz
C28X_CYCLES = 150_000_000 // 10_000


def fw_axes_callgrind(axes: int, controller: int, steps=(1000, 5000)) -> float:
    """Host instructions per ``mc_fw_control_step`` of ``axes`` axes (the paper's drive on each)."""
    from firmware_model.build.axes import firmware_headers, replicated

    root = gcc.generated_include(firmware_headers(replicated(None, axes)))
    srcs = [
        gcc.HOST / "mc_fw_axes_bench.c",
        gcc.DSP_C / "bsp" / "mc_fw_hal_mute.c",
        *(gcc.DSP_C / "src" / f"{b}.c" for b in ("mc_fw", "mc_proto", "mc_boot", "mc_xcp")),
        *cbridge.DSP_SOURCES,
    ]
    exe = gcc.build_exe(srcs, f"mc_fw_axes_bench{axes}", include_root=root)
    return _per_step(exe, (str(controller),), steps)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-callgrind", action="store_true")
    a = ap.parse_args(argv)
    handle = cbridge.lib()
    print(
        f"# {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
        f"numpy {np.__version__}, n = {a.n}, best of {a.repeat}"
    )
    print(f"{'block':12s} {'model Msteps/s':>15s} {'C Msteps/s':>11s} {'model/C':>8s}  identical")
    ok = True
    for name in BLOCKS:
        r = bench_block(name, a.n, a.repeat, handle)
        ms, cs = r["n"] / r["model_s"], r["n"] / r["c_s"]
        ok &= r["identical"]
        print(f"{name:12s} {ms / 1e6:15.2f} {cs / 1e6:11.2f} {ms / cs:8.1%}  {r['identical']}")
    if not a.no_callgrind:
        ipc = callgrind()
        if ipc is None:
            print("callgrind: valgrind not found")
        else:
            print(
                f"callgrind: {ipc:.0f} host instructions per axis step (position PI + RCSMC + ESO, gcc -O2; "
                f"target < 2000)"
            )
            print(
                "callgrind, mc_fw_control_step of N axes (position motion on every axis, gcc -O2), host "
                f"instructions per 10 kHz period against the C28x's {C28X_CYCLES} cycles:"
            )
            for c, name in enumerate(("rcsmc", "csmc", "pi")):
                one, six = fw_axes_callgrind(1, c), fw_axes_callgrind(6, c)
                print(
                    f"  {name:5s}: 1 axis {one:6.0f} ({one / C28X_CYCLES:5.1%}), 6 axes {six:6.0f} "
                    f"({six / C28X_CYCLES:5.1%}; {six / one:.2f} x one axis)"
                )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
