"""``fpga_vhdl/mc_fix_pkg.vhd`` against the Python model, bit for bit.

pytest side: for every primitive and every (rounding, overflow) mode,
:func:`firmware_model.verify.mc_fix_vectors.generate` makes the stimulus and
:func:`~firmware_model.verify.mc_fix_vectors.expected` (the model, and only the
model) the expected codes; they are written to vector files, sharded over the
cores, and ``cocotb_tests/tb_mc_fix.vhd`` streams each file through the VHDL
functions in GHDL and counts mismatches.  cocotb (the coroutine
:func:`mc_fix_stream`, which runs inside the simulator) only drives ``clk`` and
``start``, waits for ``done`` and checks the two counters.

Besides the bulk check (random formats up to 40 bits, the generator's corner
codes): every code of tiny formats (1-bit signed, more dropped bits than the
value has), formats up to the 63-bit budget, the int64 edges against an exact
oracle independent of the model, a mutated model and a truncated file that
the bench must catch, and ``ghdl --synth`` of every primitive.

``HILKIT_VECTORS`` sets the vectors per primitive and mode of the bulk check
(9 primitives x 8 modes); the default :data:`DEFAULT_VECTORS` fits the CI
budget (see its comment).  ``HILKIT_WAVES``, ``HILKIT_GHDL_BACKEND`` and ``HILKIT_SIM_JOBS``
are described in :mod:`firmware_model.verify.ghdl`.
"""

from __future__ import annotations

import os
import re
import subprocess
import time
from fractions import Fraction
from pathlib import Path

import cocotb
import numpy as np
import pytest
from cocotb.clock import Clock
from cocotb.triggers import ClockCycles, ReadOnly, RisingEdge, with_timeout

from firmware_model import mc_fix as fx
from firmware_model.verify import ghdl
from firmware_model.verify import mc_fix_vectors as mv

TOPLEVEL = "tb_mc_fix"
BENCH_VHD = Path(__file__).resolve().parent / "tb_mc_fix.vhd"
SIM_BENCH_VHD = Path(__file__).resolve().parent / "tb_mc_fix_sim.vhd"
PKG_VHD = ghdl.FPGA_DIR / "mc_fix_pkg.vhd"
CLK_NS = 10
VECTORS_PER_CLK = 256

#: Vectors per primitive and mode when HILKIT_VECTORS is unset: the full
#: 100 000 x 72 = 7.2e6.  Measured on the 2-core machine with ghdl-llvm and
#: two simulations at once (idle machine): ~70k vectors/s for mult,
#: ~160-215k/s for the others, ~7.2e6 vectors in ~45 s; this whole file takes
#: ~1 min (~2 min with mcode, ~1.5 min llvm on a loaded machine), well inside
#: the ~15 min CI share, so CI runs the full default.
DEFAULT_VECTORS = 100_000


def n_vectors() -> int:
    return int(os.environ.get("HILKIT_VECTORS", DEFAULT_VECTORS))


# --- the cocotb side (runs inside GHDL) ----------------------------------------------


@cocotb.test()
async def mc_fix_stream(dut):
    """Start tb_mc_fix, wait for done, check the mismatch and vector counters."""
    want_vectors = int(os.environ["HILKIT_EXPECTED_VECTORS"])
    want_errors = int(os.environ.get("HILKIT_EXPECTED_ERRORS", "0"))
    per_clk = int(os.environ.get("HILKIT_VECTORS_PER_CLK", VECTORS_PER_CLK))
    Clock(dut.clk, CLK_NS, unit="ns").start()
    dut.start.value = 0
    await ClockCycles(dut.clk, 2)
    dut.start.value = 1
    cycles = want_vectors // per_clk + 100
    await with_timeout(RisingEdge(dut.done), cycles * CLK_NS, "ns")
    await ReadOnly()
    errors = dut.errors.value.to_unsigned()
    checked = dut.vectors_checked.value.to_unsigned()
    dut._log.info("tb_mc_fix: %d vectors checked, %d mismatches", checked, errors)
    assert checked == want_vectors, f"bench checked {checked} vectors, Python wrote {want_vectors}"
    assert errors == want_errors, f"{errors} mismatches (expected {want_errors}); see the MISMATCH reports above"


# --- vector files ----------------------------------------------------------------------

_HEX = np.frombuffer(b"0123456789abcdef", dtype=np.uint8)
_NIBBLES = np.arange(60, -1, -4, dtype=np.uint64)
_LINE = 51  # 3 x 16 hex digits, 2 spaces, newline


def _hex64(x: np.ndarray) -> np.ndarray:
    """(N,) int64 -> (N, 16) ASCII hex digits of the 64-bit two's complement."""
    u = np.ascontiguousarray(x, dtype=np.int64).view(np.uint64)
    return _HEX[((u[:, None] >> _NIBBLES) & np.uint64(15)).astype(np.intp)]


def _vector_lines(a: np.ndarray, b: np.ndarray, e: np.ndarray) -> bytes:
    buf = np.full((len(a), _LINE), ord(" "), dtype=np.uint8)
    buf[:, 0:16] = _hex64(a)
    buf[:, 17:33] = _hex64(b)
    buf[:, 34:50] = _hex64(e)
    buf[:, 50] = ord("\n")
    return buf.tobytes()


def _config_line(vs: mv.VectorSet, af: fx.FixFmt, bf: fx.FixFmt, rf: fx.FixFmt, n: int) -> bytes:
    fields = [mv.OPS[vs.op], int(vs.rnd), int(vs.ovf), af.s, af.i, af.f, bf.s, bf.i, bf.f, rf.s, rf.i, rf.f, n]
    return ("C " + " ".join(map(str, fields)) + "\n").encode()


def write_vector_file(path: Path, parts, end: bool = True) -> int:
    """Write ``parts`` -- (VectorSet, expected codes, slice) triples -- in the
    format read by tb_mc_fix.vhd; returns the number of vectors written.
    ``end=False`` leaves out the end line (a truncated file, for the test
    that the bench notices)."""
    count = 0
    with open(path, "wb") as fh:
        fh.write(b"# mc_fix vectors: stimulus and expected codes from firmware_model.mc_fix\n")
        for vs, exp, sl in parts:
            for gsl, af, bf, rf, n in vs.groups():
                lo, hi = max(int(gsl.start), sl.start), min(int(gsl.stop), sl.stop)
                if lo >= hi:
                    continue
                fh.write(_config_line(vs, af, bf, rf, n))
                fh.write(_vector_lines(vs.a[lo:hi], vs.b[lo:hi], exp[lo:hi]))
                count += hi - lo
        if end:
            fh.write(f"E {count}\n".encode())
    return count


def shard(sets, k: int):
    """Split every (VectorSet, expected) into ``k`` contiguous parts; shard j
    gets part j of each set, so the shards cost about the same."""
    return [[(vs, exp, slice(j * len(vs) // k, (j + 1) * len(vs) // k)) for vs, exp in sets] for j in range(k)]


def stream_run(name: str, count: int, path: Path, errors: int = 0) -> dict:
    """Keyword arguments of :func:`ghdl.run` for one streaming simulation."""
    return dict(
        name=name,
        parameters={"vector_file_g": str(path), "vectors_per_clk_g": VECTORS_PER_CLK},
        extra_env={
            "HILKIT_EXPECTED_VECTORS": str(count),
            "HILKIT_EXPECTED_ERRORS": str(errors),
            "HILKIT_VECTORS_PER_CLK": str(VECTORS_PER_CLK),
        },
        testcase="mc_fix_stream",
    )


# --- pytest side ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bench():
    """tb_mc_fix analysed and elaborated (fails, never skips, without GHDL)."""
    return ghdl.build(TOPLEVEL, [BENCH_VHD])


def _scaling_paragraph(lines: list[str]) -> list[str]:
    start = next(i for i, s in enumerate(lines) if s.startswith("Scaling and overflow"))
    out = []
    for s in lines[start:]:
        if not s.strip():
            break
        out.append(s.rstrip())
    return out


def test_contract_paragraph_identical():
    """The "Scaling and overflow" paragraph of mc_fix.py is the package's."""
    py = _scaling_paragraph(fx.__doc__.splitlines())
    vhd_comments = [re.sub(r"^-- ?", "", s) for s in PKG_VHD.read_text().splitlines() if s.startswith("--")]
    assert _scaling_paragraph(vhd_comments) == py


def test_op_ids_match_bench():
    """The op ids hard-coded in tb_mc_fix.vhd are mc_fix_vectors.OPS."""
    ids = {m[1]: int(m[2]) for m in re.finditer(r"op_(\w+)_c\s*:\s*natural\s*:=\s*(\d+)", BENCH_VHD.read_text())}
    assert ids == mv.OPS


def _run_sets(bench, tag: str, sets) -> tuple[int, list]:
    """Shard (VectorSet, expected) pairs over the cores, simulate, check."""
    runs, total = [], 0
    for j, parts in enumerate(shard(sets, ghdl.jobs())):
        name = f"{tag}-shard{j}"
        path = bench.build_dir / name / "vectors.txt"
        path.parent.mkdir(parents=True, exist_ok=True)
        count = write_vector_file(path, parts)
        total += count
        runs.append((stream_run(name, count, path), path))
    t0 = time.perf_counter()
    results = ghdl.run_many(bench, __name__, [kw for kw, _ in runs])
    wall = time.perf_counter() - t0
    print(
        f"\nmc_fix {tag}: {total} vectors on {bench.backend}, {len(results)} sims: {wall:.1f} s "
        f"({total / wall:,.0f} vectors/s)"
    )
    ghdl.check(results)
    for _, path in runs:  # keep the files of a failing run only
        path.unlink(missing_ok=True)
    return total, results


@pytest.mark.slow
@pytest.mark.ghdl
@pytest.mark.parametrize("op", list(mv.OPS))
def test_mc_fix_vhdl_equals_model(bench, op):
    """Every mode of ``op``: the VHDL result equals the model's on every vector."""
    t0 = time.perf_counter()
    sets = []
    for rnd, ovf in mv.modes():
        vs = mv.generate(op, rnd, ovf, n_vectors())
        sets.append((vs, mv.expected(vs)))
    print(
        f"\nmc_fix {op}: {sum(len(vs) for vs, _ in sets)} vectors generated in {time.perf_counter() - t0:.1f} s", end=""
    )
    _run_sets(bench, op, sets)


def _vector_set(op, rnd, ovf, rows) -> mv.VectorSet:
    """VectorSet from rows (a, a_fmt, b, b_fmt, n, r_fmt)."""
    a, af, b, bf, n, rf = zip(*rows)
    fm = lambda fs: np.array([[f.s, f.i, f.f] for f in fs], dtype=np.int64)  # noqa: E731
    return mv.VectorSet(
        op,
        rnd,
        ovf,
        np.array(a, dtype=np.int64),
        np.array(b, dtype=np.int64),
        np.array(n, dtype=np.int64),
        fm(af),
        fm(bf),
        fm(rf),
    )


def exact(op, a, af, b, bf, n, rf, rnd, ovf) -> int:
    """The contract computed independently of the model's int64 path: the
    exact rational result (Python ints and Fractions), rounded by
    ``mc_fix.quantise_exact``, then saturated or wrapped."""
    va = Fraction(int(a)) * Fraction(2) ** -af.f
    vb = Fraction(int(b)) * Fraction(2) ** -bf.f
    v = {
        "add": lambda: va + vb,
        "sub": lambda: va - vb,
        "mult": lambda: va * vb,
        "neg": lambda: -va,
        "abs": lambda: abs(va),
        "shift": lambda: va * Fraction(2) ** n,
    }.get(op, lambda: va)()
    if op == "saturate":
        rnd = fx.Rnd.FLOOR
    if op == "round":
        ovf = fx.Ovf.WRAP
    q = fx.quantise_exact(v, rf, rnd)
    if ovf == fx.Ovf.SAT:
        return min(max(q, rf.min_code), rf.max_code)
    return (q - rf.min_code) % (1 << rf.width) + rf.min_code


def _small_fmt(rng, max_w: int) -> fx.FixFmt:
    s = int(rng.integers(0, 2))
    w = int(rng.integers(1, max_w + 1))
    f = int(rng.integers(-3, 7))
    return fx.FixFmt(s, w - s - f, f)


def small_format_sets(op: str, triples: int, seed: int = 0):
    """Every code (pair) of ``triples`` random tiny format triples (widths
    1..4, 1..3 for binary ops, including 1-bit signed formats), with results
    that drop up to 8 more fraction bits than the value has: the corners the
    random generator reaches rarely.  Same vectors in every mode."""
    rng = np.random.default_rng([seed, mv.OPS[op], 99])
    binary = op in mv.BINARY
    rows = []
    for _ in range(triples):
        af = _small_fmt(rng, 3 if binary else 4)
        bf = _small_fmt(rng, 3) if binary else af
        n = int(rng.integers(-4, 5)) if op == "shift" else 0
        full = mv.full_fmt(op, af, bf, n)
        r_s, r_w = int(rng.integers(0, 2)), int(rng.integers(1, 7))
        r_f = full.f + int(rng.integers(-8, 3))
        rf = fx.FixFmt(r_s, r_w - r_s - r_f, r_f)
        codes_a = range(af.min_code, af.max_code + 1)
        codes_b = range(bf.min_code, bf.max_code + 1) if binary else [0]
        rows += [(ca, af, cb, bf, n, rf) for ca in codes_a for cb in codes_b]
    return [_vector_set(op, rnd, ovf, rows) for rnd, ovf in mv.modes()]


@pytest.mark.slow
@pytest.mark.ghdl
def test_mc_fix_vhdl_equals_model_small_formats(bench):
    """Exhaustive codes of tiny formats, every primitive and mode."""
    sets = []
    for op in mv.OPS:
        for vs in small_format_sets(op, 200 if op in mv.BINARY else 400):
            sets.append((vs, mv.expected(vs)))
    _run_sets(bench, "small-formats", sets)


@pytest.mark.slow
@pytest.mark.ghdl
def test_mc_fix_vhdl_equals_model_wide_formats(bench):
    """Input formats up to the 63-bit budget (the bulk test stops at 40 bits),
    so intermediates reach 63 bits, signed and unsigned."""
    sets = []
    for op in mv.OPS:
        for rnd, ovf in mv.modes():
            vs = mv.generate(op, rnd, ovf, 6000, seed=1, max_width=63, group=100)
            sets.append((vs, mv.expected(vs)))
    _run_sets(bench, "wide-formats", sets)


F = fx.FixFmt
#: (op, a, a_fmt, b, b_fmt, n, r_fmt) at the edges of int64 and of the
#: budget; expected values come from :func:`exact`, not from the model.
EDGE_CASES = (
    # unsigned 63-bit intermediates: x + half passes 2**63 - 1
    [("resize", x, F(0, 62, 1), 0, F(0, 62, 1), 0, F(0, 62, 0)) for x in (2**63 - 1, 2**63 - 2, 2**63 - 3, 2**62, 1, 0)]
    + [
        ("resize", x, F(0, 63, 0), 0, F(0, 63, 0), 0, r)
        for x in (2**63 - 1, 2**62 + 1, 2**62, 2**62 - 1, 1, 0)
        for r in (F(0, 64, -63), F(1, 63, -63), F(1, 62, 0), F(0, 61, -2))
    ]
    + [("shift", 2**63 - 1, F(0, 63, 0), 0, F(0, 63, 0), -1, F(0, 62, 0))]
    + [
        ("add", a, F(0, 62, 0), b, F(0, 62, 0), 0, r)
        for a, b in ((2**62 - 1, 2**62 - 1), (2**62 - 1, 2**62 - 2))
        for r in (F(0, 62, 0), F(0, 64, -2), F(1, 62, 0))
    ]
    + [
        ("mult", 2**32 - 1, F(0, 31, 1), 2**31 - 1, F(0, 30, 1), 0, r)
        for r in (F(0, 61, 2), F(0, 61, -34), F(1, 60, 0))
    ]
    + [("mult", -(2**31), F(1, 31, 0), -(2**30), F(1, 30, 0), 0, r) for r in (F(1, 62, 0), F(1, 61, 0), F(0, 62, 0))]
    + [("neg", x, F(1, 61, 0), 0, F(1, 61, 0), 0, r) for x in (-(2**61), 2**61 - 1) for r in (F(1, 62, 0), F(1, 61, 0))]
    + [("abs", -(2**61), F(1, 61, 0), 0, F(1, 61, 0), 0, r) for r in (F(1, 62, 0), F(0, 61, 0), F(1, 61, 0))]
    # more dropped fraction bits than the value has, up to and past 64
    + [
        ("resize", x, F(1, 0, 62), 0, F(1, 0, 62), 0, F(1, 1 + sh - 62, 62 - sh))
        for sh in (1, 61, 62, 63, 64, 65, 100)
        for x in (-(2**62), -(2**62) + 1, -(2**61) - 1, -(2**61), -1, 0, 1, 2**61, 2**62 - 1)
    ]
    + [
        ("resize", x, F(0, 63, 0), 0, F(0, 63, 0), 0, F(0, 63 + sh, -sh))
        for sh in (63, 64, 70)
        for x in (2**63 - 1, 2**62, 2**62 - 1, 1, 0)
    ]
    # 1-bit signed formats
    + [
        ("resize", x, F(1, -3, 3), 0, F(1, -3, 3), 0, r)
        for x in (-1, 0)
        for r in (F(1, -4, 4), F(1, -2, 2), F(0, 1, 0))
    ]
)


@pytest.mark.ghdl
def test_mc_fix_vhdl_exact_at_int64_edges(bench):
    """At the edges of int64 (where an int64 implementation overflows unless
    it takes care) the VHDL gives the exact result of the contract, checked
    against :func:`exact` rather than against the model."""
    sets = []
    for op in mv.OPS:
        rows = [(a, af, b, bf, n, rf) for o, a, af, b, bf, n, rf in EDGE_CASES if o == op]
        if not rows:
            continue
        for rnd, ovf in mv.modes():
            vs = _vector_set(op, rnd, ovf, rows)
            exp = np.array([exact(op, a, af, b, bf, n, rf, rnd, ovf) for a, af, b, bf, n, rf in rows], dtype=np.int64)
            sets.append((vs, exp))
    _run_sets(bench, "int64-edges", sets)


@pytest.mark.ghdl
def test_bench_detects_wrong_expected(bench):
    """The bench can fail: expected codes from a mutated model are caught,
    each differing vector exactly once, and so is a truncated file."""
    vs = mv.generate("resize", fx.Rnd.HALF_EVEN, fx.Ovf.SAT, 4000, seed=7)
    good = mv.expected(vs)
    # mutated model 1: HALF_EVEN ties rounded like HALF_UP
    bad = mv.expected(
        mv.VectorSet("resize", fx.Rnd.HALF_UP, fx.Ovf.SAT, vs.a, vs.b, vs.n, vs.a_fmt, vs.b_fmt, vs.r_fmt)
    )
    # mutated model 2: one more expected code off by one lsb (inside r_fmt)
    same = np.flatnonzero(bad == good)
    k = int(same[len(same) // 2])
    rf = fx.FixFmt(*map(int, vs.r_fmt[k]))
    bad[k] = good[k] + 1 if good[k] < rf.max_code else good[k] - 1
    n_diff = int(np.sum(bad != good))
    assert n_diff > 1, "the mutation must change some vectors"

    full = slice(0, len(vs))
    runs = []
    p_bad = bench.build_dir / "mutated" / "vectors.txt"
    p_bad.parent.mkdir(parents=True, exist_ok=True)
    runs.append(stream_run("mutated", write_vector_file(p_bad, [(vs, bad, full)]), p_bad, errors=n_diff))
    p_cut = bench.build_dir / "truncated" / "vectors.txt"
    p_cut.parent.mkdir(parents=True, exist_ok=True)
    runs.append(stream_run("truncated", write_vector_file(p_cut, [(vs, good, full)], end=False), p_cut, errors=1))
    results = ghdl.run_many(bench, __name__, runs)
    ghdl.check(results)
    log = results[0].log.read_text(errors="replace")
    assert log.count("tb_mc_fix: MISMATCH") == min(n_diff, 10)  # max_reports_g
    assert "has no end line" in results[1].log.read_text(errors="replace")
    p_bad.unlink()
    p_cut.unlink()


SYNTH_PROBE = """\
library ieee;
use ieee.std_logic_1164.all;
use work.mc_fix_pkg.all;

entity mc_fix_synth_probe is
  port (
    clk : in std_logic;
    a   : in std_logic_vector(15 downto 0);   -- (1,0,15)
    b   : in std_logic_vector(11 downto 0);   -- (0,2,10)
    y_resize, y_round, y_saturate, y_add, y_sub, y_mult, y_neg, y_abs, y_shift
        : out std_logic_vector(15 downto 0)   -- (1,1,14)
  );
end entity mc_fix_synth_probe;

architecture rtl of mc_fix_synth_probe is
  constant a_fmt_c : mc_fix_fmt_t := (s => 1, i => 0, f => 15);
  constant b_fmt_c : mc_fix_fmt_t := (s => 0, i => 2, f => 10);
  constant r_fmt_c : mc_fix_fmt_t := (s => 1, i => 1, f => 14);
begin
  p_reg : process (clk)
  begin
    if rising_edge(clk) then
      y_resize   <= mc_fix_resize(a, a_fmt_c, r_fmt_c, mc_fix_rnd_half_even, mc_fix_ovf_sat);
      y_round    <= mc_fix_round(a, a_fmt_c, r_fmt_c, mc_fix_rnd_zero);
      y_saturate <= mc_fix_saturate(b, b_fmt_c, r_fmt_c, mc_fix_ovf_sat);
      y_add      <= mc_fix_add(a, a_fmt_c, b, b_fmt_c, r_fmt_c, mc_fix_rnd_half_up, mc_fix_ovf_sat);
      y_sub      <= mc_fix_sub(a, a_fmt_c, b, b_fmt_c, r_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_wrap);
      y_mult     <= mc_fix_mult(a, a_fmt_c, b, b_fmt_c, r_fmt_c, mc_fix_rnd_half_even, mc_fix_ovf_sat);
      y_neg      <= mc_fix_neg(a, a_fmt_c, r_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_sat);
      y_abs      <= mc_fix_abs(a, a_fmt_c, r_fmt_c, mc_fix_rnd_floor, mc_fix_ovf_sat);
      y_shift    <= mc_fix_shift(a, a_fmt_c, -3, r_fmt_c, mc_fix_rnd_half_even, mc_fix_ovf_sat);
    end if;
  end process p_reg;
end architecture rtl;
"""


@pytest.mark.ghdl
def test_mc_fix_pkg_synthesises(tmp_path):
    """``ghdl --synth`` accepts every primitive with constant formats."""
    _, binary = ghdl.choose_backend()
    probe = tmp_path / "mc_fix_synth_probe.vhd"
    probe.write_text(SYNTH_PROBE)
    sources = [str(p) for p in ghdl.compile_order()] + [str(probe)]
    proc = subprocess.run(
        [binary, "--synth", "--std=08", f"--workdir={tmp_path}", *sources, "-e", "mc_fix_synth_probe"],
        cwd=tmp_path,
        text=True,
        capture_output=True,
    )
    assert proc.returncode == 0, f"ghdl --synth failed:\n{proc.stderr[-4000:]}"
    assert "entity mc_fix_synth_probe" in proc.stdout


@pytest.mark.ghdl
@pytest.mark.parametrize(("mutate", "max_w", "random"), [(False, 36, 24), (True, 6, 2)])
def test_simulation_forms_equal_numeric_std(tmp_path, mutate, max_w, random):
    """What a simulator runs of mc_fix_smul / mc_fix_sadd / mc_fix_ssub (their
    integer forms, translate_off) equals numeric_std's ``*`` / ``+`` / ``-``, what
    synthesis sees: every pair of widths 1..36 at the corners and at random, the
    metavalues, past the integer form's width limit.  With ``mutate_g`` (a wrong
    expected sum) the bench reports every sum as a mismatch."""
    _, binary = ghdl.choose_backend()
    sources = [str(ghdl.FPGA_DIR / "mc_fix_pkg.vhd"), str(SIM_BENCH_VHD)]
    gen = [f"-gmax_w_g={max_w}", f"-grandom_g={random}", f"-gmutate_g={str(mutate).lower()}"]
    opts = ["--std=08", f"--workdir={tmp_path}"]
    for cmd in (["-a", *opts, *sources], ["-e", *opts, "tb_mc_fix_sim"], ["-r", *opts, "tb_mc_fix_sim", *gen]):
        proc = subprocess.run([binary, *cmd], cwd=tmp_path, text=True, capture_output=True)
        assert proc.returncode == 0, f"ghdl {cmd[0]} failed:\n{(proc.stdout + proc.stderr)[-3000:]}"
    m = re.search(r"tb_mc_fix_sim: (\d+) checked, (\d+) mismatches", proc.stdout + proc.stderr)
    assert m, (proc.stdout + proc.stderr)[-3000:]
    pairs = max_w * max_w * (7 * 7 + random) + 20  # corners crossed, random, the wide pairs
    assert int(m[1]) == pairs + 5  # + 4 metavalues + H/L
    assert int(m[2]) == (pairs if mutate else 0)
