"""The C primitives (dsp_c/include/mc_fix.h, built by gcc) equal the Python model.

Every comparison is exact (``np.array_equal``); there is no tolerance
anywhere.  Vectors per primitive and mode: ``$HILKIT_VECTORS`` (default
100000) for the shared-library check, ``$HILKIT_SAN_VECTORS`` (default
20000) for the sanitizer run of the standalone runner.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from firmware_model import mc_fix as fx
from firmware_model.mc_fix import FixFmt, Ovf, Rnd
from firmware_model.verify import gcc
from firmware_model.verify.mc_fix_vectors import (
    BINARY,
    OPS,
    VectorSet,
    apply,
    expected,
    full_fmt,
    generate,
    modes,
)

from .strict_c import EXTRA_WARNINGS

N_VECTORS = int(os.environ.get("HILKIT_VECTORS", "100000"))
N_SAN = int(os.environ.get("HILKIT_SAN_VECTORS", "20000"))
#: Vectors per op/mode with formats up to 63 bits, checked against the exact oracle.
N_WIDE = 3000

STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wconversion", "-Wsign-conversion", "-Wpedantic", "-Werror"]
CASES = [pytest.param(op, r, o, id=f"{op}-{r.name}-{o.name}") for op in OPS for r, o in modes()]


def mismatch_report(vs: VectorSet, got: np.ndarray, want: np.ndarray, limit: int = 5) -> str:
    """'' when ``got`` equals ``want`` exactly, else the count and the first
    ``limit`` mismatching vectors with their formats."""
    if got.shape == want.shape and np.array_equal(got, want):
        return ""
    if got.shape != want.shape:
        return f"{vs.op} {vs.rnd.name} {vs.ovf.name}: shape {got.shape} != {want.shape}"
    bad = np.flatnonzero(got != want)
    lines = [f"{vs.op} {vs.rnd.name} {vs.ovf.name}: {len(bad)} of {len(vs)} vectors differ"]
    for k in bad[:limit]:
        b = f" b={int(vs.b[k])} b_fmt={FixFmt(*map(int, vs.b_fmt[k]))}" if vs.op in BINARY else ""
        n = f" n={int(vs.n[k])}" if vs.op == "shift" else ""
        lines.append(
            f"  [{k}] a={int(vs.a[k])} a_fmt={FixFmt(*map(int, vs.a_fmt[k]))}{b}{n} "
            f"r_fmt={FixFmt(*map(int, vs.r_fmt[k]))}: C={int(got[k])} model={int(want[k])}"
        )
    return "\n".join(lines)


@pytest.fixture(scope="module")
def lib():
    return gcc.mc_fix_vec_lib()


# --- 1. the shared library against the model, every primitive and mode --------


@pytest.mark.gcc
@pytest.mark.parametrize("op,rnd,ovf", CASES)
def test_c_equals_model(lib, op, rnd, ovf):
    vs = generate(op, rnd, ovf, N_VECTORS)
    assert len(vs) >= N_VECTORS
    got = gcc.run_mc_fix(vs, lib)
    want = expected(vs)
    report = mismatch_report(vs, got, want)
    assert not report, report


# --- 2. the standalone runner under UBSan + ASan --------------------------------


@pytest.mark.gcc
def test_sanitized_runner_equals_model(tmp_path):
    exe = gcc.build_exe(gcc.MC_FIX_RUNNER_SOURCES, "mc_fix_runner", sanitize=True)
    sets = [generate(op, r, o, N_SAN, seed=7) for op in OPS for r, o in modes()]
    # formats up to the full 63-bit budget, to exercise the widest shifts and masks
    wide = [generate(op, r, o, 1000, seed=8, max_width=63, group=50) for op in OPS for r, o in modes()]
    env = dict(
        os.environ,
        ASAN_OPTIONS="halt_on_error=1:detect_leaks=1:abort_on_error=0",
        UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1",
    )
    proc, records = gcc.run_mc_fix_exe(exe, sets + wide, tmp_path, env=env)
    assert proc.returncode == 0, f"runner exit {proc.returncode}:\n{proc.stderr[-4000:]}"
    assert proc.stderr == "" and proc.stdout == "", f"runner printed:\n{proc.stderr[-4000:]}{proc.stdout[-2000:]}"
    assert len(records) == len(sets) + len(wide)
    reports = []
    for vs, (status, got) in zip(sets, records[: len(sets)]):
        assert status == 0, (vs.op, vs.rnd, vs.ovf, status)
        reports.append(mismatch_report(vs, got, expected(vs)))
    for vs, (status, got) in zip(wide, records[len(sets) :]):
        assert status == 0, (vs.op, vs.rnd, vs.ovf, status)
        reports.append(mismatch_report(vs, got, exact(vs)))
    reports = [r for r in reports if r]
    assert not reports, "\n".join(reports)


@pytest.mark.gcc
def test_runner_reports_refused_and_truncated_input(tmp_path):
    exe = gcc.build_exe(gcc.MC_FIX_RUNNER_SOURCES, "mc_fix_runner", sanitize=True)
    good = generate("abs", Rnd.ZERO, Ovf.SAT, 500)
    over = _one_vector(
        "mult", 3, FixFmt(1, 31, 0), FixFmt(1, 0, 15), Rnd.FLOOR, Ovf.SAT, b=5, b_fmt=FixFmt(1, 32, 0)
    )  # 64-bit product: refused
    proc, records = gcc.run_mc_fix_exe(exe, [good, over], tmp_path)
    assert proc.returncode == 1 and proc.stderr == ""
    assert [st for st, _ in records] == [0, 1]
    assert np.array_equal(records[0][1], expected(good))
    vin = tmp_path / "mc_fix_vectors.bin"
    vin.write_bytes(vin.read_bytes()[:-8])
    proc = subprocess.run([str(exe), str(vin), str(tmp_path / "out.bin")], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stderr.startswith("mc_fix_runner: truncated codes (record 1)")


@pytest.mark.gcc
def test_sanitizers_catch_undefined_behaviour(tmp_path, monkeypatch):
    """The sanitizer build really aborts on UB (so a clean runner means something)."""
    monkeypatch.setenv("HILKIT_BUILD_DIR", str(tmp_path / "cache"))
    src = tmp_path / "ub.c"
    src.write_text(
        "#include <stdint.h>\n"
        "int main(int argc, char **argv)\n{\n    int32_t x = INT32_MAX - 1;\n    (void)argv;\n"
        "    x += (int32_t)argc; /* signed overflow when argc == 2 */\n    return x > 0 ? 0 : 1;\n}\n"
    )
    exe = gcc.build_exe([src], "ub", sanitize=True)
    clean = subprocess.run([str(exe)], capture_output=True, text=True)
    assert clean.returncode == 0 and clean.stderr == ""
    ub = subprocess.run([str(exe), "overflow"], capture_output=True, text=True)
    assert ub.returncode != 0 and "runtime error: signed integer overflow" in ub.stderr


# --- 3. the comparison can fail ---------------------------------------------------


def _floor_ties_round_shift(x, x_fmt, sh, rnd, *args):
    """A wrong model: HALF_UP / HALF_EVEN send ties toward -inf."""
    half = 1 << (sh - 1)
    if rnd in (Rnd.HALF_UP, Rnd.HALF_EVEN):
        return (x + half - 1) >> sh
    return _ORIG_ROUND_SHIFT(x, x_fmt, sh, rnd, *args)


def _sat_one_short(x, r_fmt, ovf, *args):
    """A wrong model: SAT stops one code below the maximum."""
    if ovf == Ovf.SAT:
        return np.clip(x, r_fmt.min_code, r_fmt.max_code - 1)
    return _ORIG_OVERFLOW(x, r_fmt, ovf, *args)


_ORIG_ROUND_SHIFT = fx._round_shift
_ORIG_OVERFLOW = fx._overflow


@pytest.mark.gcc
@pytest.mark.parametrize(
    "helper,wrong,op,rnd,ovf",
    [
        ("_round_shift", _floor_ties_round_shift, "mult", Rnd.HALF_UP, Ovf.SAT),
        ("_round_shift", _floor_ties_round_shift, "resize", Rnd.HALF_EVEN, Ovf.WRAP),
        ("_overflow", _sat_one_short, "add", Rnd.FLOOR, Ovf.SAT),
    ],
    ids=["half_up_ties_down", "half_even_ties_down", "sat_one_short"],
)
def test_wrong_model_is_detected(lib, monkeypatch, helper, wrong, op, rnd, ovf):
    vs = generate(op, rnd, ovf, 20000)
    got = gcc.run_mc_fix(vs, lib)
    assert mismatch_report(vs, got, expected(vs)) == ""
    monkeypatch.setattr(fx, helper, wrong)
    report = mismatch_report(vs, got, expected(vs))
    assert re.match(rf"{op} {rnd.name} {ovf.name}: [1-9]\d* of {len(vs)} vectors differ", report), report
    assert "a_fmt=(" in report and "r_fmt=(" in report and "C=" in report and "model=" in report


@pytest.mark.parametrize("op,rnd,ovf", CASES)
def test_model_leaves_inputs_untouched(op, rnd, ovf):
    """The model's hot path works in place on its own temporaries only."""
    vs = generate(op, rnd, ovf, 3000, seed=5, group=300)
    before = [x.copy() for x in (vs.a, vs.b, vs.n, vs.a_fmt, vs.b_fmt, vs.r_fmt)]
    out = expected(vs)
    for sl, af, bf, rf, n in vs.groups():
        a, b = vs.a[sl], vs.b[sl]
        r = apply(op, a, af, b, bf, n, rf, rnd, ovf)
        assert not np.shares_memory(r, vs.a) and not np.shares_memory(r, vs.b)
        assert np.array_equal(r, out[sl])
    for x, y in zip(before, (vs.a, vs.b, vs.n, vs.a_fmt, vs.b_fmt, vs.r_fmt)):
        assert np.array_equal(x, y)


@pytest.mark.gcc
def test_wrong_c_result_is_detected(lib):
    vs = generate("sub", Rnd.ZERO, Ovf.WRAP, 5000)
    got = gcc.run_mc_fix(vs, lib)
    got[1234] += 1
    report = mismatch_report(vs, got, expected(vs))
    assert report.startswith(f"sub ZERO WRAP: 1 of {len(vs)} vectors differ") and "[1234]" in report


# --- 4. formats up to the 63-bit budget: C against an exact oracle ---------------


def _exact_one(op, a, af, b, bf, n, rf, rnd, ovf):
    """The contract paragraph on unbounded Python ints (independent of both
    the model's numpy code and the C)."""
    if op == "round":
        ovf = Ovf.WRAP
    if op == "saturate":
        rnd = Rnd.FLOOR
    full = full_fmt(op, af, bf, n)
    if op in ("add", "sub"):
        a, b = a << (full.f - af.f), b << (full.f - bf.f)
        x = a + b if op == "add" else a - b
    else:
        x = {"mult": lambda: a * b, "neg": lambda: -a, "abs": lambda: abs(a)}.get(op, lambda: a)()
    sh = full.f - rf.f
    if sh <= 0:
        y = x << -sh
    else:
        y, rem = divmod(x, 1 << sh)  # floor, rem >= 0
        if rnd == Rnd.ZERO:
            y += x < 0 and rem != 0
        elif rnd in (Rnd.HALF_UP, Rnd.HALF_EVEN) and 2 * rem >= 1 << sh:
            tie = 2 * rem == 1 << sh
            y += not tie or rnd == Rnd.HALF_UP or (y & 1)
    if ovf == Ovf.SAT:
        return min(max(y, rf.min_code), rf.max_code)
    return (y - rf.min_code) % (1 << rf.width) + rf.min_code


def exact(vs: VectorSet) -> np.ndarray:
    out = np.empty(len(vs), dtype=np.int64)
    for sl, af, bf, rf, n in vs.groups():
        for k in range(sl.start, sl.stop):
            out[k] = _exact_one(vs.op, int(vs.a[k]), af, int(vs.b[k]), bf, n, rf, vs.rnd, vs.ovf)
    return out


@pytest.mark.gcc
@pytest.mark.parametrize("op", list(OPS))
def test_c_equals_exact_wide_formats(lib, op):
    """Formats of widths up to 63 (the generator's default stops at 40)."""
    reports = []
    for rnd, ovf in modes():
        vs = generate(op, rnd, ovf, N_WIDE, seed=3, max_width=63, group=60)
        reports.append(mismatch_report(vs, gcc.run_mc_fix(vs, lib), exact(vs)))
    reports = [r for r in reports if r]
    assert not reports, "\n".join(reports)


@pytest.mark.gcc
@pytest.mark.parametrize(
    "a,a_fmt,r_fmt",
    [
        ((1 << 63) - 1, FixFmt(0, 63, 0), FixFmt(0, 63, -1)),
        ((1 << 63) - 256, FixFmt(0, 59, 4), FixFmt(0, 55, -5)),
    ],
)
def test_c_half_up_at_unsigned_63_bits(lib, a, a_fmt, r_fmt):
    """HALF_UP of a 63-bit unsigned code near 2**63 (x + half would overflow
    int64): C gives the exact result, here saturated to max_code."""
    vs = _one_vector("resize", a, a_fmt, r_fmt, Rnd.HALF_UP, Ovf.SAT)
    assert int(gcc.run_mc_fix(vs, lib)[0]) == int(exact(vs)[0]) == r_fmt.max_code


def test_model_half_up_at_unsigned_63_bits():
    a, a_fmt, r_fmt = (1 << 63) - 1, FixFmt(0, 63, 0), FixFmt(0, 63, -1)
    assert fx.mc_fix_resize(a, a_fmt, r_fmt, Rnd.HALF_UP, Ovf.SAT) == r_fmt.max_code


def _one_vector(op, a, a_fmt, r_fmt, rnd, ovf, b=0, b_fmt=None, n=0):
    b_fmt = b_fmt or a_fmt
    row = lambda f: np.array([[f.s, f.i, f.f]], dtype=np.int64)  # noqa: E731
    return VectorSet(
        op,
        rnd,
        ovf,
        np.array([a], dtype=np.int64),
        np.array([b], dtype=np.int64),
        np.array([n], dtype=np.int64),
        row(a_fmt),
        row(b_fmt),
        row(r_fmt),
    )


# --- 5. the harness refuses what the model refuses ---------------------------------


@pytest.mark.gcc
def test_vec_run_refuses_bad_input(lib):
    ok = _one_vector("mult", 3, FixFmt(1, 0, 15), FixFmt(1, 0, 15), Rnd.HALF_UP, Ovf.SAT, b=5, b_fmt=FixFmt(1, 0, 15))
    assert gcc.run_mc_fix(ok, lib)[0] == fx.mc_fix_mult(
        3, FixFmt(1, 0, 15), 5, FixFmt(1, 0, 15), FixFmt(1, 0, 15), Rnd.HALF_UP, Ovf.SAT
    )
    over = _one_vector(
        "mult", 3, FixFmt(1, 31, 0), FixFmt(1, 0, 15), Rnd.FLOOR, Ovf.SAT, b=5, b_fmt=FixFmt(1, 32, 0)
    )  # 64-bit product
    with pytest.raises(fx.FixBudgetError):
        fx.mc_fix_mult(3, FixFmt(1, 31, 0), 5, FixFmt(1, 32, 0), FixFmt(1, 0, 15), Rnd.FLOOR, Ovf.SAT)
    with pytest.raises(ValueError, match="vector 0 refused"):
        gcc.run_mc_fix(over, lib)
    bad_code = _one_vector("neg", 1 << 15, FixFmt(1, 0, 15), FixFmt(1, 1, 15), Rnd.FLOOR, Ovf.WRAP)
    with pytest.raises(ValueError, match="vector 0 refused"):
        gcc.run_mc_fix(bad_code, lib)
    left = _one_vector("resize", 1, FixFmt(1, 40, 0), FixFmt(1, 10, 30), Rnd.FLOOR, Ovf.WRAP)
    with pytest.raises(fx.FixBudgetError):  # aligning to r_fmt.f would need 71 bits
        fx.mc_fix_resize(1, FixFmt(1, 40, 0), FixFmt(1, 10, 30), Rnd.FLOOR, Ovf.WRAP)
    with pytest.raises(ValueError, match="vector 0 refused"):
        gcc.run_mc_fix(left, lib)
    arrays = gcc._c_arrays(ok)
    out = np.empty(1, dtype=np.int64)
    assert lib.mc_fix_vec_run(9, 0, 0, 1, *arrays, out) == -1
    assert lib.mc_fix_vec_run(5, 4, 0, 1, *arrays, out) == -2
    assert lib.mc_fix_vec_run(5, 0, 2, 1, *arrays, out) == -2
    assert lib.mc_fix_vec_run(5, 0, 0, -1, *arrays, out) == -3


# --- 6. the header on its own: strict flags, portability rules, contract text -------

_HEADER = gcc.INCLUDE / "mc_fix.h"

_USE_ALL = r"""
#include "mc_fix.h"
int64_t use_all(int64_t a, int64_t b, mc_fix_fmt_t af, mc_fix_fmt_t bf, mc_fix_fmt_t rf,
                int32_t n, mc_fix_rnd_t rnd, mc_fix_ovf_t ovf);
int64_t use_all(int64_t a, int64_t b, mc_fix_fmt_t af, mc_fix_fmt_t bf, mc_fix_fmt_t rf,
                int32_t n, mc_fix_rnd_t rnd, mc_fix_ovf_t ovf)
{
    const mc_fix_fmt_t q15 = {1, 0, 15};
    return mc_fix_resize(a, af, rf, rnd, ovf) + mc_fix_round(a, af, rf, rnd)
         + mc_fix_saturate(a, af, rf, ovf) + mc_fix_add(a, af, b, bf, rf, rnd, ovf)
         + mc_fix_sub(a, af, b, bf, rf, rnd, ovf) + mc_fix_mult(a, af, b, bf, rf, rnd, ovf)
         + mc_fix_neg(a, af, rf, rnd, ovf) + mc_fix_abs(a, af, rf, rnd, ovf)
         + mc_fix_shift(a, af, n, rf, rnd, ovf)
         + mc_fix_mult(a, q15, b, q15, q15, MC_FIX_RND_HALF_UP, MC_FIX_OVF_SAT)
         + mc_fix_width(mc_fix_add_fmt(af, bf)) + mc_fix_width(mc_fix_sub_fmt(af, bf))
         + mc_fix_width(mc_fix_mult_fmt(af, bf)) + mc_fix_width(mc_fix_neg_fmt(af))
         + mc_fix_width(mc_fix_abs_fmt(af)) + mc_fix_width(mc_fix_shift_fmt(af, n));
}
"""


def _gcc(args, tmp_path):
    cmd = ["gcc", *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    return proc, " ".join(cmd)


@pytest.mark.gcc
def test_header_compiles_strict(tmp_path):
    src = tmp_path / "use_all.c"
    src.write_text(_USE_ALL)
    alone = tmp_path / "alone.c"
    alone.write_text('#include "mc_fix.h"\n#include "mc_fix.h"\n')  # include guard
    extra = EXTRA_WARNINGS
    for opt in ("-O0", "-O2", "-O3"):
        for f in (src, alone):
            proc, cmd = _gcc([*STRICT, *extra, opt, f"-I{gcc.INCLUDE}", "-c", str(f), "-o", "x.o"], tmp_path)
            assert proc.returncode == 0 and proc.stderr == "", f"{cmd}\n{proc.stderr}"
    # as C++ too (the header has an extern "C" block), when g++ is installed
    if shutil.which("g++"):
        cxx = tmp_path / "use_all.cpp"
        cxx.write_text(_USE_ALL)
        cmd = ["g++", "-std=c++11", *STRICT[1:], "-O2", f"-I{gcc.INCLUDE}", "-c", str(cxx), "-o", "xx.o"]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
        assert proc.returncode == 0 and proc.stderr == "", f"{' '.join(cmd)}\n{proc.stderr}"
    # ILP32 as well, when this gcc can target it (gcc's own stdint.h, no 32-bit libc needed)
    probe, _ = _gcc(["-m32", "-ffreestanding", "-c", str(alone), f"-I{gcc.INCLUDE}", "-o", "p.o"], tmp_path)
    if probe.returncode == 0:
        proc, cmd = _gcc(
            [*STRICT, *extra, "-O2", "-m32", "-ffreestanding", f"-I{gcc.INCLUDE}", "-c", str(src), "-o", "x32.o"],
            tmp_path,
        )
        assert proc.returncode == 0 and proc.stderr == "", f"{cmd}\n{proc.stderr}"


def test_header_portability_rules():
    """No float, no malloc, no globals, no type whose width varies (int, long,
    ...): only <stdint.h> types; `char` only in the compile-time checks."""
    code = re.sub(r"/\*.*?\*/", " ", _HEADER.read_text(), flags=re.S)
    code = re.sub(r"//[^\n]*", " ", code)
    words = re.findall(r"\b[A-Za-z_]\w*\b", code)
    for w in ("float", "double", "malloc", "calloc", "free", "int", "long", "short", "unsigned", "signed"):
        assert w not in words, f"mc_fix.h uses `{w}`"
    assert [ln for ln in code.splitlines() if re.search(r"\bchar\b", ln)] == [
        ln for ln in code.splitlines() if re.match(r"typedef char mc_fix_\w+_check\[", ln)
    ]
    assert re.findall(r"#include\s*<([^>]+)>", code) == ["stdint.h"]
    # everything at file scope is a type, a macro or a static inline function (no globals)
    assert not re.search(r"^(?!static inline|typedef|#|\s|[{}]|extern \"C\")\S", code, flags=re.M)


def _contract(text: str, prefix: str) -> list[str]:
    lines = [
        ln[len(prefix) :] if ln.startswith(prefix) else ln.replace(prefix.rstrip(), "", 1).strip()
        for ln in text.splitlines()
    ]
    start = next(i for i, ln in enumerate(lines) if ln.startswith("Scaling and overflow"))
    end = next(i for i in range(start + 1, len(lines)) if not lines[i].strip())
    return lines[start:end]


def test_contract_paragraph_identical():
    py = _contract(Path(fx.__file__).read_text(), "")
    c = _contract(_HEADER.read_text(), " * ")
    assert len(py) > 5 and py == c


# --- 7. gcc builds: rebuild on change only, clear errors ---------------------------------


@pytest.mark.gcc
def test_gcc_build_cache_and_errors(tmp_path, monkeypatch):
    monkeypatch.setenv("HILKIT_BUILD_DIR", str(tmp_path / "cache"))
    src = tmp_path / "f.c"
    src.write_text("#include <stdint.h>\nint32_t f(int32_t x);\nint32_t f(int32_t x) { return x + 1; }\n")
    p1 = gcc.build_shared([src], "f")
    assert gcc.build_shared([src], "f") == p1  # cached
    src.write_text("#include <stdint.h>\nint32_t f(int32_t x);\nint32_t f(int32_t x) { return x + 2; }\n")
    assert gcc.build_shared([src], "f") != p1  # rebuilt
    src.write_text("#include <stdint.h>\nint16_t f(int32_t x);\nint16_t f(int32_t x) { return x; }\n")
    with pytest.raises(gcc.CBuildError, match=r"gcc failed .*\n.*gcc .*-Wconversion.*f\.c") as e:
        gcc.build_shared([src], "f")
    assert "conversion" in str(e.value)
    monkeypatch.setenv("HILKIT_CC", "no-such-gcc-hilkit")
    with pytest.raises(gcc.CBuildError, match="not found on PATH.*gcc"):
        gcc.build_shared([src], "f")
