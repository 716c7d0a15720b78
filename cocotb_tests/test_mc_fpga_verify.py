"""``firmware_model.verify.vhdl.verify_vhdl`` (behind ``hilkit verify vhdl``): the runs in GHDL,
and the stimulus streams and the plan, which need no simulator."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.fpga import BLOCKS
from firmware_model.verify import ghdl, vhdl


@pytest.mark.ghdl
def test_verify_vhdl_reports_per_block():
    (res,) = vhdl.verify_vhdl("mc_clarke", 5000)
    assert res["block"] == "mc_clarke" and res["ok"] and res["mismatches"] == 0
    assert res["vectors"] == res["checked"] == 5000
    assert res["latency"] == BLOCKS["mc_clarke"].LATENCY
    assert res["sim_s"] > 0 and res["vectors_per_s"] > 0
    assert set(res) >= {"vectors", "mismatches", "sim_s", "vectors_per_s", "backend", "shards"}


def test_verify_vhdl_unknown_block():
    with pytest.raises(KeyError, match="mc_nope"):
        vhdl.verify_vhdl("mc_nope", 10)


def test_streams_cover_every_vector_once_with_bubbles():
    m = BLOCKS["mc_park"]()
    streams = vhdl.stream_vectors(m, 30_000, seed=2, shards=3)
    stim = m.stimulus(30_000, seed=2)
    got = {k: [] for k in stim}
    for st in streams:
        assert (st.valid == 0).any() and st.valid[:64].all() and not st.reset.any() and not st.wait.any()
        for k in stim:
            got[k].append(st.valid_inputs()[k])
        ref = m.run(st.valid_inputs())
        assert all((ref[k] == st.valid_expected()[k]).all() for k in ref)
    assert all(np.array_equal(np.concatenate(got[k]), stim[k]) for k in stim)


def test_verify_plan_periods_of_the_top():
    plan = dict(vhdl.verify_plan(None, 1_000_000))
    assert set(plan) == set(BLOCKS) | {"mc_pwm"}
    assert plan["mc_current_loop"] == vhdl.DEFAULT_PERIODS and plan["mc_park"] == plan["mc_pwm"] == 1_000_000
    assert dict(vhdl.verify_plan(None, 2000))["mc_current_loop"] == 2000
    assert vhdl.verify_plan("mc_current_loop", 10, periods=123_456) == [("mc_current_loop", 123_456)]


def test_late_inputs_of_a_busy_block_stay_short_and_random():
    m = BLOCKS["mc_current_pi"]()
    (st,) = vhdl.stream_vectors(m, 4000, seed=1, shards=1)
    gaps = st.wait[st.wait > 0]
    late = gaps[gaps > m.II - 2] - (m.II - 2)
    assert late.size > 0 and late.max() <= vhdl.LATE_MAX and np.unique(late).size > 1


@pytest.mark.ghdl
def test_verify_vhdl_pwm_every_cycle():
    (res,) = vhdl.verify_vhdl("mc_pwm", 6000)
    assert res["ok"] and res["mismatches"] == 0 and res["unit"] == "cycles"
    assert res["vectors"] == res["checked"] >= 6000
    assert res["shards"] == len(vhdl.PwmStream.CONFIGS)


@pytest.mark.ghdl
def test_pwm_stream_catches_a_wrong_model():
    """Expected codes from a PWM with the dead time one clock longer, or the
    compares latched an edge late: the bench counts exactly the cycles where
    they differ from the right model (whose file passes)."""
    from firmware_model.fpga.mc_pwm import PHASES, mc_pwm

    pw = vhdl.PwmStream()
    bench = vhdl.build_bench("mc_pwm")
    m = mc_pwm(period=10, dead=3)
    rng = np.random.default_rng(4)
    cmp = m.stimulus(rng, 3000)
    right = m.run(cmp)
    late = {p: np.roll(v, 1) for p, v in cmp.items()}
    cases = {"right": right, "dead+1": mc_pwm(period=10, dead=4).run(cmp), "latch-late": m.run(late)}
    runs, want = [], {}
    for name, exp in cases.items():
        n_diff = int(np.sum(np.any([exp[k] != right[k] for k in m.OUTPUTS], axis=0)))
        assert (n_diff == 0) == (name == "right"), name
        reset, wait = np.zeros(3000, np.int64), np.zeros(3000, np.int64)
        reset[0], wait[-1] = vhdl.RESET_CYCLES, 2
        st = vhdl.Stream(np.ones(3000, np.int64), {f"cmp_{p}": cmp[p] for p in PHASES}, exp, reset, wait)
        path = bench.build_dir / f"pwm-{name}" / "vectors.txt"
        count = vhdl.write_stream_file(path, pw, st)
        runs.append(vhdl.stream_run_kwargs(pw, f"pwm-{name}", path, count, errors=n_diff, generics=m.vhdl_generics()))
        want[name] = n_diff
    ghdl.check(ghdl.run_many(bench, vhdl.COCOTB_MODULE, runs))
    assert want["dead+1"] > 0 and want["latch-late"] > 0


@pytest.mark.ghdl
def test_bench_conversions_equal_numeric_std(tmp_path):
    """tb_to_slv / tb_to_int / tb_to_uint (bit loops on integers) give what
    numeric_std's to_signed / to_unsigned / to_integer give, at the corners
    of every width the benches use and at random codes; a metavalue in an
    output converts to tb_meta_c (a mismatch, not numeric_std's silent 0)."""
    import subprocess

    rng = np.random.default_rng(0)
    cases = []
    for s, w in ((1, 32), (0, 31), (1, 31), (1, 16), (0, 16), (1, 2), (0, 1), (1, 1)):
        lo, hi = (-(1 << (w - 1)), (1 << (w - 1)) - 1) if s else (0, (1 << w) - 1)
        codes = {lo, lo + 1, -1, 0, 1, hi - 1, hi} | set(rng.integers(lo, hi, 20, endpoint=True).tolist())
        cases += [(s, w, c) for c in sorted(codes) if lo <= c <= hi]
    lit = lambda c: "integer'low" if c == -(1 << 31) else str(c)  # noqa: E731 -- -2**31 is no VHDL literal
    checks = "\n".join(
        f"    chk(({s}, {w - s}, 0), {lit(c)}, std_logic_vector(to_{'signed' if s else 'unsigned'}({lit(c)}, {w})));"
        for s, w, c in cases
    )
    (tmp_path / "tconv.vhd").write_text(f"""library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;
use work.mc_fix_pkg.all;
use work.tb_mc_stream_pkg.all;
entity tconv is end entity tconv;
architecture sim of tconv is
begin
  process
    variable bad_v : natural := 0;
    procedure chk(f : mc_fix_fmt_t; c : integer; ref : std_logic_vector) is
    begin
      if tb_to_slv(c, f) /= ref or tb_to_int(ref, f) /= c then
        bad_v := bad_v + 1;
        report "conversion of " & integer'image(c) & " wrong" severity error;
      end if;
      if f.s = 0 and ref'length <= 31 and tb_to_uint(ref) /= c then
        bad_v := bad_v + 1;
        report "tb_to_uint of " & integer'image(c) & " wrong" severity error;
      end if;
    end procedure;
  begin
{checks}
    assert tb_to_int(std_logic_vector'("01X1"), (1, 3, 0)) = tb_meta_c severity failure;
    assert tb_to_uint(std_logic_vector'("U000")) = tb_meta_c severity failure;
    assert tb_to_int(std_logic'('U')) = tb_meta_c and tb_to_int(std_logic'('1')) = 1 severity failure;
    assert bad_v = 0 severity failure;
    report "conversions ok: {len(cases)} codes" severity note;
    wait;
  end process;
end architecture sim;
""")
    _, binary = ghdl.choose_backend()
    srcs = [ghdl.FPGA_DIR / "mc_fix_pkg.vhd", vhdl.STREAM_PKG, tmp_path / "tconv.vhd"]
    for cmd in (["-a", "--std=08", *map(str, srcs)], ["-e", "--std=08", "tconv"], ["-r", "--std=08", "tconv"]):
        p = subprocess.run([binary, *cmd], cwd=tmp_path, capture_output=True, text=True)
        assert p.returncode == 0, p.stdout + p.stderr
    assert f"conversions ok: {len(cases)} codes" in p.stdout + p.stderr
    assert len(cases) > 100


@pytest.mark.ghdl
def test_a_build_is_redone_only_when_a_source_changes(tmp_path, monkeypatch):
    """ghdl.build skips a bench built from the same sources (the stamp), and builds again
    when a source's content changes: the new code is what runs."""
    monkeypatch.setenv("HILKIT_SIM_BUILD", str(tmp_path / "sim"))
    src = tmp_path / "tstamp.vhd"

    def write(n: int) -> None:
        src.write_text(
            "entity tstamp is end entity tstamp;\n"
            f'architecture sim of tstamp is begin\n  assert false report "build {n}" severity note;\nend architecture sim;\n'
        )

    def output(b) -> str:
        import subprocess

        exe = b.build_dir / "tstamp" if b.backend in ("llvm", "gcc") else None
        cmd = [str(exe)] if exe else [b.binary, "-r", "--std=08", f"--workdir={b.build_dir}", "tstamp"]
        return subprocess.run(cmd, cwd=b.build_dir, capture_output=True, text=True).stdout

    write(1)
    b1 = ghdl.build("tstamp", [src], with_compile_order=False)
    log = b1.build_dir / "build.log"
    first = log.stat().st_mtime_ns
    assert "build 1" in output(b1)
    b2 = ghdl.build("tstamp", [src], with_compile_order=False)
    assert log.stat().st_mtime_ns == first and b2.seconds < 0.5  # not rebuilt
    write(2)
    b3 = ghdl.build("tstamp", [src], with_compile_order=False)
    assert log.stat().st_mtime_ns != first and "build 2" in output(b3)
    (b3.build_dir / ghdl.STAMP).unlink()  # no stamp (an older checkout's build): built again
    ghdl.build("tstamp", [src], with_compile_order=False)
    assert (b3.build_dir / ghdl.STAMP).is_file()
