"""Throughput of the mc_fix primitives: numpy model vs fxpmath vs C (gcc -O2).

    /work/venv/bin/python bench/bench_mc_fix.py [--n 1000000] [--repeat 7]

Operations (Q15 = (1,0,15), Q31 = (1,0,31), all HALF_UP + SAT):
    mult    mc_fix_mult(a, Q15, b, Q15, Q15, HALF_UP, SAT)   (multiply, round, saturate)
    add     mc_fix_add(a, Q15, b, Q15, Q15, HALF_UP, SAT)    (add, saturate)
    resize  mc_fix_resize(a, Q31, Q15, HALF_UP, SAT)         (round 16 bits off, saturate)

* model:   firmware_model.mc_fix on int64 arrays of n codes (one call).
* fxpmath: the same operation on Fxp arrays (raw codes in; HALF_UP as
           "+ half an LSB, then floor", since fxpmath has no ties-up rounding),
           and per scalar on a small sample.
* C:       the mc_fix.h primitive in a gcc -O2 loop over the same int64 arrays,
           called once through ctypes; the time is the WHOLE ctypes call
           (argument conversion + loop), measured from Python; C writes into
           a preallocated array, the model allocates its result.  "C const fmt"
           has the formats as compile-time constants (how the firmware calls
           it: everything folds); "C vec_run" is the checking entry point with
           per-vector formats (and input validation).

Every path's output is compared with the model's (must be identical).  Times
are the best of --repeat runs, model and C taking turns in each round
(fxpmath arrays: best of --repeat-slow).  At 1e6 int64 elements (24 MB of
operands and result) the C loop is memory-bound, ~1 ns/element.
"""

from __future__ import annotations

import argparse
import ctypes
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_model import mc_fix as fx  # noqa: E402
from firmware_model.mc_fix import FixFmt, Ovf, Rnd  # noqa: E402
from firmware_model.verify import gcc  # noqa: E402
from firmware_model.verify.mc_fix_vectors import OPS, VectorSet  # noqa: E402

Q15 = FixFmt(1, 0, 15)
Q31 = FixFmt(1, 0, 31)
HU, SAT = Rnd.HALF_UP, Ovf.SAT

C_BENCH = r"""
#include <stdint.h>
#include "mc_fix.h"

void bench_mult_q15(int64_t n, const int64_t *a, const int64_t *b, int64_t *out);
void bench_add_q15(int64_t n, const int64_t *a, const int64_t *b, int64_t *out);
void bench_resize_q31_q15(int64_t n, const int64_t *a, const int64_t *b, int64_t *out);

void bench_mult_q15(int64_t n, const int64_t *a, const int64_t *b, int64_t *out)
{
    const mc_fix_fmt_t q15 = {1, 0, 15};
    int64_t k;
    for (k = 0; k < n; ++k) {
        out[k] = mc_fix_mult(a[k], q15, b[k], q15, q15, MC_FIX_RND_HALF_UP, MC_FIX_OVF_SAT);
    }
}

void bench_add_q15(int64_t n, const int64_t *a, const int64_t *b, int64_t *out)
{
    const mc_fix_fmt_t q15 = {1, 0, 15};
    int64_t k;
    for (k = 0; k < n; ++k) {
        out[k] = mc_fix_add(a[k], q15, b[k], q15, q15, MC_FIX_RND_HALF_UP, MC_FIX_OVF_SAT);
    }
}

void bench_resize_q31_q15(int64_t n, const int64_t *a, const int64_t *b, int64_t *out)
{
    const mc_fix_fmt_t q31 = {1, 0, 31};
    const mc_fix_fmt_t q15 = {1, 0, 15};
    int64_t k;
    (void)b;
    for (k = 0; k < n; ++k) {
        out[k] = mc_fix_resize(a[k], q31, q15, MC_FIX_RND_HALF_UP, MC_FIX_OVF_SAT);
    }
}
"""


def best(fn, repeat: int) -> float:
    t = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        t.append(time.perf_counter() - t0)
    return min(t)


def best_interleaved(fns: dict, repeat: int) -> dict:
    """Best time of each function, the functions taking turns in every round
    (so a burst of load on a shared machine hits them alike)."""
    t = {k: [] for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            t[k].append(time.perf_counter() - t0)
    return {k: min(v) for k, v in t.items()}


# --- the three implementations of each operation --------------------------------


def model_op(name, a, b):
    if name == "mult":
        return fx.mc_fix_mult(a, Q15, b, Q15, Q15, HU, SAT)
    if name == "add":
        return fx.mc_fix_add(a, Q15, b, Q15, Q15, HU, SAT)
    return fx.mc_fix_resize(a, Q31, Q15, HU, SAT)


def fxp_op(name, a, b, Fxp):
    """The same operation in fxpmath, returning int64 codes."""
    if name == "mult":
        x = Fxp(a, signed=True, n_word=16, n_frac=15, raw=True)
        y = Fxp(b, signed=True, n_word=16, n_frac=15, raw=True)
        s = x * y + Fxp(2.0**-16, signed=True, n_word=18, n_frac=16)  # + half of the Q15 LSB
    elif name == "add":
        x = Fxp(a, signed=True, n_word=16, n_frac=15, raw=True)
        y = Fxp(b, signed=True, n_word=16, n_frac=15, raw=True)
        s = x + y  # no fractional bits dropped
    else:
        x = Fxp(a, signed=True, n_word=32, n_frac=31, raw=True)
        s = x + Fxp(2.0**-16, signed=True, n_word=18, n_frac=16)
    r = Fxp(s, signed=True, n_word=16, n_frac=15, rounding="floor", overflow="saturate")
    return np.asarray(r.val).astype(np.int64)


def c_vectorset(name, a, b) -> VectorSet:
    n = len(a)
    fa = Q31 if name == "resize" else Q15
    rows = lambda f: np.tile(np.array([f.s, f.i, f.f], dtype=np.int64), (n, 1))  # noqa: E731
    return VectorSet(
        name,
        HU,
        SAT,
        a,
        b if name != "resize" else np.zeros_like(a),
        np.zeros(n, dtype=np.int64),
        rows(fa),
        rows(Q15),
        rows(Q15),
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000, help="array length (default 1e6)")
    ap.add_argument("--repeat", type=int, default=25, help="repeats, best taken (default 25)")
    ap.add_argument("--repeat-slow", type=int, default=3, help="repeats for fxpmath arrays (default 3)")
    ap.add_argument("--scalar-sample", type=int, default=200, help="scalar calls timed (default 200)")
    ap.add_argument("--no-fxpmath", action="store_true", help="skip fxpmath (it takes ~30 s)")
    args = ap.parse_args(argv)
    n = args.n

    rng = np.random.default_rng(12345)
    a15 = rng.integers(Q15.min_code, Q15.max_code, size=n, endpoint=True, dtype=np.int64)
    b15 = rng.integers(Q15.min_code, Q15.max_code, size=n, endpoint=True, dtype=np.int64)
    a31 = rng.integers(Q31.min_code, Q31.max_code, size=n, endpoint=True, dtype=np.int64)
    a15[:4], b15[:4] = [-32768, -32768, 16384, -1], [-32768, 32767, 1, 1]  # SAT and ties
    a31[:3] = [Q31.max_code, Q31.min_code, (1 << 15) + (1 << 16)]
    data = {"mult": (a15, b15), "add": (a15, b15), "resize": (a31, np.zeros(n, dtype=np.int64))}

    src = gcc.build_dir() / "bench_mc_fix.c"
    if not src.exists() or src.read_text() != C_BENCH:
        src.write_text(C_BENCH)
    bench_lib = ctypes.CDLL(str(gcc.build_shared([src], "bench_mc_fix")))
    p = np.ctypeslib.ndpointer(dtype=np.int64, flags="C_CONTIGUOUS")
    cfun = {}
    for name, sym in (("mult", "bench_mult_q15"), ("add", "bench_add_q15"), ("resize", "bench_resize_q31_q15")):
        f = getattr(bench_lib, sym)
        f.restype, f.argtypes = None, [ctypes.c_int64, p, p, p]
        cfun[name] = f
    vec_lib = gcc.mc_fix_vec_lib()

    try:
        from fxpmath import Fxp
        from fxpmath import __version__ as fxp_version
    except ImportError:
        Fxp, fxp_version = None, None
    if args.no_fxpmath:
        Fxp = None

    print(
        f"mc_fix throughput, n = {n:,} int64 codes per array; best of {args.repeat} "
        f"(fxpmath arrays: best of {args.repeat_slow})"
    )
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, fxpmath {fxp_version}, "
        f"{platform.processor() or platform.machine()}; C: gcc -O2 (verify.gcc flags), time = whole ctypes call"
    )
    print()
    hdr = (
        f"{'op':<7} {'model':>9} {'fxpmath':>9} {'C const':>9} {'C vec_run':>10}   "
        f"{'model/fxpmath':>13} {'model/C const':>13} {'model/C vec':>11}  identical"
    )
    print("M ops/s (1e6 element arrays)")
    print(hdr)
    print("-" * len(hdr))
    results = {}
    for name in ("mult", "add", "resize"):
        a, b = data[name]
        want = model_op(name, a, b)
        out = np.empty(n, dtype=np.int64)
        vs = c_vectorset(name, a, b)
        got_vec = gcc.run_mc_fix(vs, vec_lib)
        arrays = gcc._c_arrays(vs)
        out2 = np.empty(n, dtype=np.int64)
        t = best_interleaved(
            {
                "model": lambda: model_op(name, a, b),
                "c": lambda: cfun[name](n, a, b, out),
                "vec": lambda: vec_lib.mc_fix_vec_run(OPS[name], int(HU), int(SAT), n, *arrays, out2),
            },
            args.repeat,
        )
        t_model, t_c, t_vec = t["model"], t["c"], t["vec"]
        same = np.array_equal(out, want) and np.array_equal(got_vec, want) and np.array_equal(out2, want)
        if Fxp is not None:
            got_fxp = fxp_op(name, a, b, Fxp)
            same_fxp = np.array_equal(got_fxp, want)
            t_fxp = best(lambda: fxp_op(name, a, b, Fxp), args.repeat_slow)
        else:
            same_fxp, t_fxp = None, float("nan")
        results[name] = (t_model, t_fxp, t_c, t_vec)
        mops = lambda t: n / t / 1e6  # noqa: E731
        ident = "C yes" if same else "C NO"
        ident += "" if same_fxp is None else (", fxpmath yes" if same_fxp else ", fxpmath NO")
        print(
            f"{name:<7} {mops(t_model):9.1f} {mops(t_fxp):9.2f} {mops(t_c):9.1f} {mops(t_vec):10.1f}   "
            f"{t_fxp / t_model:12.0f}x {t_c / t_model:12.0%} {t_vec / t_model:11.0%}  {ident}"
        )
    print()
    print(
        "ms per 1e6-element call: "
        + ", ".join(f"{k}: model {v[0] * 1e3:.2f} / C {v[2] * 1e3:.2f}" for k, v in results.items())
    )

    # per-scalar cost (Python ints in, int out)
    k = args.scalar_sample
    sa, sb = [int(x) for x in a15[:k]], [int(x) for x in b15[:k]]

    def model_scalars():
        for x, y in zip(sa, sb):
            fx.mc_fix_mult(x, Q15, y, Q15, Q15, HU, SAT)

    t_ms = best(model_scalars, args.repeat) / k
    line = f"per scalar (mult, {k} calls): model {t_ms * 1e6:.1f} us/op"
    if Fxp is not None:

        def fxp_scalars():
            for x, y in zip(sa, sb):
                fxp_op("mult", x, y, Fxp)

        t_fs = best(fxp_scalars, 3) / k
        line += f", fxpmath {t_fs * 1e6:.0f} us/op ({t_fs / t_ms:.0f}x the model)"
    print(line)
    print()
    print("targets: model/fxpmath >= 100x (array); model/C >= 25 % (model throughput as a share of C's)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
