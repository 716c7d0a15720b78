"""``fpga_vhdl/mc_current_loop.vhd`` (the current-loop top) against
``firmware_model.fpga.mc_current_loop``.

GHDL checks:

* bulk: ``HILKIT_VECTORS`` (default 1e5) consecutive PWM periods of the
  model's stateful stimulus (``mc_current_loop.sequences``: sequences of
  2000 periods, each from reset), streamed through the entity with inputs
  changing while it is busy, every output of every period compared and
  its latency checked (= the model's LATENCY), sharded over the cores;
* per-vector: cocotb drives it one clock at a time (latency, one period
  every II = LATENCY clocks, the valid strobe, held outputs);
* the bench itself: off-by-one codes, a wrong latency, a truncated file,
  a state leaking across rst, and deliberately wrong models (the
  references rounded FLOOR instead of HALF_UP; the encoder's speed window
  one period too long) are each caught with the exact number of errors;
* :func:`loop_busy_and_reset` (cocotb, per clock): in_valid at random --
  also held high and pulsed while busy -- and rst at random, also with a
  period in flight: only the inputs of idle cycles are taken, out_valid
  exactly mc_current_loop_latency_c clocks later, rst clears the state;
* :func:`loop_io_lockstep` (cocotb): ``firmware_model/verify/mc_current_loop_io.py``
  (reset / step / read_state, what the closed-loop co-simulation uses)
  over a few hundred periods against the model's outputs and state words.

Several axes on one chain (generic ``axes_g`` = 3, model ``axes=3``; that the model is the
single-axis model per axis, and the model's own checks: tests/fpga/test_mc_current_loop.py):

* bulk: 1e4 consecutive periods per axis per sequence, the axes
  interleaved in rounds of random order, every output == the model
  (a bench generated here: the axis port's format is the generic's);
* leak: axis 0 fed another drive, axes 1 and 2 unchanged -- the VHDL equals
  the model both times, the model's axes 1 and 2 are the same both times,
  and a model with one state for all axes is caught in every period it
  differs;
* :func:`axes_io_lockstep` (cocotb): io.step / read_state of every axis'
  bank after every period, and in_valid with a non-existent axis code
  ignored (no out_valid, no state touched).
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

try:
    import cocotb
except ImportError:  # pragma: no cover
    cocotb = None

from firmware_model.fpga.mc_current_loop import mc_current_loop
from firmware_model.verify import ghdl, vhdl
from firmware_model.verify.harness import drive_cycles

try:
    from . import block_checks as bc
except ImportError:
    import block_checks as bc

pytestmark = pytest.mark.ghdl

BLOCK = "mc_current_loop"
COCOTB_MODULE = "cocotb_tests.test_mc_current_loop"


# --- GHDL: the shared checks ----------------------------------------------------------------


@pytest.mark.slow
def test_mc_current_loop_vhdl_equals_model():
    res = bc.bulk(BLOCK)
    assert res["latency"] == bc.package_latency()


@pytest.mark.slow
def test_mc_current_loop_latency_throughput():
    bc.per_vector(BLOCK)


@pytest.mark.slow
def test_mc_current_loop_bench_detects_errors():
    bc.bench_can_fail(BLOCK)


def test_mc_current_loop_synthesises(tmp_path):
    bc.synthesises(BLOCK, tmp_path)


# --- GHDL: deliberately wrong models ------------------------------------------------------------


class _FloorRefs(mc_current_loop):
    """Wrong: the DSP references rounded FLOOR instead of HALF_UP."""

    def step(self, state, adc_a, adc_b, enc_count, i_d_ref, i_q_ref):
        # HALF_UP of a reference with the top dropped bit cleared is FLOOR of the reference
        mask = ~np.int64(1 << (self.ref_fmt.f - self.i_fmt.f - 1))
        return super().step(state, adc_a, adc_b, enc_count, np.asarray(i_d_ref) & mask, np.asarray(i_q_ref) & mask)


class _LongWindow(mc_current_loop):
    """Wrong: the encoder's speed window one period longer than velocity_per_current."""

    def __init__(self, params=None):
        super().__init__(params)
        self.encoder.window += 1


@pytest.mark.slow
def test_bench_fails_for_wrong_models():
    """Expected codes from a wrong model over the same stimulus: the
    streaming bench reports exactly the vectors where it differs from the
    right model (and the right model's file passes)."""
    model = mc_current_loop()
    bench = vhdl.build_bench(BLOCK)
    n, seed = 6000, 11
    (st,) = vhdl.stream_vectors(model, n, seed=seed, shards=1)
    seqs = model.sequences(n, seed)
    sel = st.valid == 1
    runs, paths, diffs = [], [], {}
    for name, mut in (("right", model), ("floor-refs", _FloorRefs()), ("long-window", _LongWindow())):
        out = mut.run_sequences(seqs)
        e = {k: v.copy() for k, v in st.expected.items()}
        for k, v in e.items():
            v[sel] = out[k].ravel()
        n_diff = int(np.sum(np.any([e[k][sel] != st.expected[k][sel] for k in e], axis=0)))
        diffs[name] = n_diff
        assert (n_diff == 0) == (name == "right"), (name, n_diff)
        path = bench.build_dir / f"mutant-{name}" / "vectors.txt"
        count = vhdl.write_stream_file(path, model, vhdl.Stream(st.valid, st.inputs, e, st.reset, st.wait))
        runs.append(vhdl.stream_run_kwargs(model, f"mutant-{name}", path, count, errors=n_diff))
        paths.append(path)
    ghdl.check(ghdl.run_many(bench, vhdl.COCOTB_MODULE, runs))
    print(f"\nwrong models caught: {diffs} of {int(sel.sum())} periods")
    for p in paths:
        p.unlink()


# --- GHDL: cocotb tests of the top and of mc_current_loop_io -----------------------------------


def expected_cycles(model, valid, rst, inputs):
    """What the top shows per cycle for a schedule of in_valid and rst
    (inputs per cycle): an input is taken in a cycle with rst = '0' when
    no period is in flight (II = LATENCY clocks after the last taken one,
    or any time after an rst), stepped from the model's state (reset by
    rst), and shown in cycle u + LATENCY unless rst is high in between.
    Returns (out_valid per cycle, outputs per cycle, cycles taken)."""
    n, lat = len(valid), model.LATENCY
    want_valid = np.zeros(n + lat + 1, np.int64)
    want = {p: np.zeros(n + lat + 1, np.int64) for p in model.out_fmts()}
    st, cnt, taken = model.reset(1), 0, []
    for t in range(n):
        if rst[t]:
            st, cnt = model.reset(1), 0
            continue
        if cnt == 0:
            if valid[t]:
                res = model.step(st, *[np.array([inputs[p][t]]) for p, _ in model.INPUTS])
                taken.append(t)
                cnt = 1
                if not rst[t + 1 : t + lat].any():
                    want_valid[t + lat] = 1
                    for (p, _), o in zip(model.OUTPUTS, res):
                        want[p][t + lat] = int(o[0])
        else:
            cnt = cnt + 1 if cnt < lat - 1 else 0
    return want_valid, want, taken


if cocotb is not None:

    @cocotb.test()
    async def loop_busy_and_reset(dut):
        """in_valid at random (also held high, also while busy), rst at random
        (also with a period in flight); every cycle's out_valid and every
        output checked."""
        m = mc_current_loop()
        lat = m.LATENCY
        assert lat == bc.package_latency()
        rng = np.random.default_rng(int(os.environ.get("HILKIT_SEED", "6")))
        n = int(os.environ.get("HILKIT_LOOP_CYCLES", "12000"))
        valid = (rng.random(n) < 0.3).astype(np.int64)
        valid[2000:3500] = 1  # held high: a period every II clocks
        rst = np.zeros(n, np.int64)
        rst[:3] = 1
        rst[rng.choice(np.arange(10, n - 200), 12, replace=False)] = 1
        rst[4000:4003] = 1
        seq = m.sequences(n, seed=5, steps=n)  # a drive's codes, consecutive per cycle
        junk = m.random_inputs(rng, n)  # full-range codes in between
        use = rng.random(n) < 0.5
        inputs = {k: np.where(use, seq[k][0, :n], junk[k]) for k, _ in m.INPUTS}
        pad = lat + 8
        valid, rst = np.concatenate([valid, np.zeros(pad, np.int64)]), np.concatenate([rst, np.zeros(pad, np.int64)])
        inputs = {k: np.concatenate([v, np.zeros(pad, np.int64)]) for k, v in inputs.items()}
        N = len(valid)
        want_valid, want, taken = expected_cycles(m, valid, rst, inputs)

        _, sel = await drive_cycles(dut, m, valid, rst, inputs, want_valid, want)
        ignored = int(valid[:n].sum()) - len(taken)
        cancelled = len(taken) - len(sel)
        assert ignored > 1000 and cancelled >= 3 and len(sel) > 100
        dut._log.info(
            "busy/reset: %d cycles, %d periods out (latency %d), %d in_valid ignored while busy "
            "or in reset, %d periods cancelled by rst",
            N,
            len(sel),
            lat,
            ignored,
            cancelled,
        )

    @cocotb.test()
    async def loop_io_lockstep(dut):
        """mc_current_loop_io: reset / step / read_state against the model,
        period by period, over sequences from reset."""
        from firmware_model.verify import mc_current_loop_io as io

        m = io.model()
        steps = int(os.environ.get("HILKIT_LOOP_PERIODS", "300"))
        seq = m.sequences(2 * steps, seed=8, steps=steps)
        n_seq = seq["adc_a"].shape[0]
        checked = 0
        for q in range(n_seq):
            await io.reset(dut)
            st = m.reset(1)
            got_state = io.read_state(dut)
            want_state = {k: int(v[0]) for k, v in m.state_words(st).items()}
            assert got_state == want_state, f"after reset: {got_state} != {want_state}"
            for t in range(steps):
                ins = {k: int(seq[k][q, t]) for k, _ in m.INPUTS}
                out = await io.step(dut, ins)
                assert io.last_latency == m.LATENCY == bc.package_latency(), io.last_latency
                res = m.step(st, *[np.array([ins[k]]) for k, _ in m.INPUTS])
                want = {p: int(o[0]) for (p, _), o in zip(m.OUTPUTS, res)}
                assert out == want, f"sequence {q} period {t}: {out} != {want}"
                got_state = io.read_state(dut)
                want_state = {k: int(v[0]) for k, v in m.state_words(st).items()}
                assert got_state == want_state, f"sequence {q} period {t}: state {got_state} != {want_state}"
                checked += 1
        dut._log.info(
            "io lock-step: %d periods, outputs and state words (%s) equal the model, latency %d",
            checked,
            ", ".join(want_state),
            io.last_latency,
        )


@pytest.mark.slow
def test_mc_current_loop_busy_reset_and_io():
    """The two cocotb tests above, in parallel simulations."""
    b = ghdl.build(BLOCK, [])
    res = ghdl.run_many(
        b,
        COCOTB_MODULE,
        [
            {"name": "busy-reset", "testcase": "loop_busy_and_reset"},
            {"name": "io-lockstep", "testcase": "loop_io_lockstep"},
        ],
    )
    ghdl.check(res)
    for r in res:
        print(
            "\n"
            + "\n".join(
                s for s in r.log.read_text(errors="replace").splitlines() if "busy/reset:" in s or "io lock-step:" in s
            )
            + f" [{r.seconds:.1f} s]"
        )


# --- several axes time-sharing one chain (generic axes_g) --------------------------------------

AXES = 3
AXES_TB = "tb_mc_current_loop_axes"


def axes_bench_vhdl(model: mc_current_loop) -> str:
    """The streaming bench of the multi-axis top (``vhdl.bench_vhdl``'s
    shape, plus the axis port, whose format is the generic's and so not in
    the package): ``tb_mc_stream``, the top with ``axes_g`` and the mapping
    x(k) / lanes of y (``vhdl.out_lanes``, the same packing as
    ``vhdl.pack_outputs``)."""
    lanes = vhdl.out_lanes(model)
    assert lanes is not None
    ports_in = [p for p, _ in model.INPUTS]
    fmt = {p: ("axis_fmt_c" if s == "axis" else f"mc_fmt_{s}_c") for p, s in model.INPUTS + model.OUTPUTS}
    sigs = "\n".join(f"  signal {p} : std_logic_vector(mc_fix_width({fmt[p]}) - 1 downto 0);" for p in fmt)
    drive = "\n".join(f"  {p} <= tb_to_slv(x({k}), {fmt[p]});" for k, p in enumerate(ports_in))
    read = ",\n".join(
        f"         {j} => to_integer(unsigned(y_bits({hi - 1} downto {lo})))" for j, (lo, hi) in enumerate(lanes)
    )
    pmap = ",\n".join(f"              {p} => {p}" for p in fmt)
    return f"""-- {AXES_TB}: streaming bench of mc_current_loop with axes_g axes against the Python model.
-- GENERATED by cocotb_tests/test_mc_current_loop.py (axes_bench_vhdl); do not edit.

library ieee;
use ieee.std_logic_1164.all;
use ieee.numeric_std.all;

use work.mc_fix_pkg.all;
use work.mc_params_pkg.all;
use work.mc_axes_pkg.all;
use work.tb_mc_stream_pkg.all;

entity {AXES_TB} is
  generic (
    vector_file_g : string   := "vectors.txt";
    latency_g     : natural  := {model.LATENCY};
    max_reports_g : natural  := 10;
    axes_g        : positive := {model.axes}
  );
  port (
    start           : in  std_logic;
    done            : out std_logic;
    errors          : out std_logic_vector(31 downto 0);
    vectors_checked : out std_logic_vector(31 downto 0)
  );
end entity {AXES_TB};

architecture sim of {AXES_TB} is
  constant axis_fmt_c : mc_fix_fmt_t := (s => 0, i => mc_axis_width(axes_g), f => 0);
  signal clk, rst, in_valid, out_valid : std_logic;
  signal x : int_vec_t(0 to {len(ports_in) - 1});
  signal y : int_vec_t(0 to {len(lanes) - 1});
{sigs}
  signal y_bits : std_logic_vector({lanes[-1][1] - 1} downto 0);
begin

  stream : entity work.tb_mc_stream
    generic map (name_g => "{AXES_TB}", vector_file_g => vector_file_g, latency_g => latency_g,
                 max_reports_g => max_reports_g, n_in_g => {len(ports_in)}, n_out_g => {len(lanes)})
    port map (start => start, done => done, errors => errors, vectors_checked => vectors_checked,
              clk => clk, rst => rst, in_valid => in_valid, x => x, out_valid => out_valid, y => y);

{drive}
  y_bits <= {" & ".join(p for p, _ in reversed(model.OUTPUTS))};
  y <= (
{read});

  dut : entity work.mc_current_loop
    generic map (axes_g => axes_g)
    port map (clk => clk, rst => rst, in_valid => in_valid, out_valid => out_valid,
{pmap});

end architecture sim;
"""


def build_axes_bench(model: mc_current_loop):
    path = ghdl.build_root() / "benches" / f"{AXES_TB}.vhd"
    text = axes_bench_vhdl(model)
    if not path.is_file() or path.read_text() != text:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return ghdl.build(AXES_TB, [vhdl.STREAM_PKG, vhdl.STREAM_ENTITY, path])


def axes_model(steps: int) -> mc_current_loop:
    """The AXES-axis model whose stimulus comes in sequences of ``steps``
    periods per axis (vhdl.stream_vectors calls ``sequences(n, seed)``)."""
    m = mc_current_loop(axes=AXES)
    m.sequences = lambda n, seed=0: mc_current_loop.sequences(m, n, seed, steps=steps)
    return m


def run_axes_streams(model, bench, cases) -> list:
    """Stream files ``(name, Stream, expected errors)`` through the bench."""
    runs, paths = [], []
    for name, st, errors in cases:
        path = bench.build_dir / name / "vectors.txt"
        count = vhdl.write_stream_file(path, model, st)
        runs.append(vhdl.stream_run_kwargs(model, name, path, count, errors=errors))
        paths.append(path)
    res = ghdl.run_many(bench, vhdl.COCOTB_MODULE, runs)
    ghdl.check(res)
    for p in paths:
        p.unlink()
    return res


@pytest.mark.slow
def test_mc_current_loop_axes_vhdl_equals_model():
    """mc_current_loop with axes_g = 3: the axes' periods interleaved (a
    random order per round), 1e4 consecutive periods per axis per sequence
    (HILKIT_AXES_PERIODS), the stateful drive stimulus of each axis; every
    output of every period == the model, at the model's latency."""
    n = int(float(os.environ.get("HILKIT_AXES_PERIODS", "20000")))
    m = axes_model(steps=10_000)
    bench = build_axes_bench(m)
    streams = vhdl.stream_vectors(m, n, seed=21, shards=max(1, min(ghdl.jobs(), -(-n // 10_000))))
    cases = [(f"axes-shard{j}", st, 0) for j, st in enumerate(streams)]
    total = sum(st.count for st in streams)
    assert total >= AXES * 10_000
    for st in streams:
        v = st.valid_inputs()["axis"]
        assert (np.bincount(v, minlength=AXES) >= 10_000).all()
    res = run_axes_streams(m, bench, cases)
    checked = 0
    for r in res:
        c = json.loads((r.test_dir / "mc_stream.json").read_text())
        assert c["errors"] == 0
        checked += c["checked"]
    assert checked == total
    print(
        f"\naxes: {total} periods ({AXES} axes interleaved) == model, latency {m.LATENCY}, "
        f"{sum(r.seconds for r in res):.1f} s of simulation"
    )


@pytest.mark.slow
def test_mc_current_loop_axes_do_not_leak():
    """Axis 0 fed two different drives, axes 1 and 2 the same: the VHDL
    equals the model both times, and the model's results of axes 1 and 2
    are the same in both (so are the VHDL's); a model with one state shared
    by all axes differs, and the bench counts exactly its differing periods."""
    m = axes_model(steps=2000)
    bench = build_axes_bench(m)
    (st,) = vhdl.stream_vectors(m, 2000, seed=31, shards=1)
    sel = st.valid == 1
    other = m.axis_sequences(2000, seed=32, steps=2000)
    ax = st.inputs["axis"][sel]
    cols = np.flatnonzero(sel)[ax == 0]
    ins2 = {k: v.copy() for k, v in st.inputs.items()}
    for k, v in other.items():
        ins2[k][cols] = v[0]
    exp2_valid = m.run({k: v[sel] for k, v in ins2.items()})
    exp2 = {k: v.copy() for k, v in st.expected.items()}
    for k, v in exp2.items():
        v[sel] = exp2_valid[k]
    base = st.valid_expected()
    for k, _ in m.OUTPUTS:
        assert np.array_equal(base[k][ax != 0], exp2_valid[k][ax != 0]), k
    assert np.any([base[k][ax == 0] != exp2_valid[k][ax == 0] for k in base])
    # one state for all axes: the single-axis model over the interleaved periods
    m1 = mc_current_loop()
    shared = m1.run({k: v[sel] for k, v in st.inputs.items() if k != "axis"})
    exp3 = {k: v.copy() for k, v in st.expected.items()}
    for k in shared:
        exp3[k][sel] = shared[k]
    n_leak = int(np.sum(np.any([shared[k] != base[k] for k in shared], axis=0)))
    assert n_leak > 0
    st2 = vhdl.Stream(st.valid, ins2, exp2, st.reset, st.wait)
    st3 = vhdl.Stream(st.valid, st.inputs, exp3, st.reset, st.wait)
    run_axes_streams(m, bench, [("leak-base", st, 0), ("leak-axis0", st2, 0), ("leak-shared", st3, n_leak)])
    print(
        f"\naxes leak: {int(sel.sum())} periods twice (axis 0 changed): axes 1, 2 unchanged; "
        f"a shared-state model differs in {n_leak} periods, all reported"
    )


if cocotb is not None:

    @cocotb.test()
    async def axes_io_lockstep(dut):
        """mc_current_loop_io with axes_g = HILKIT_AXES: step / read_state of
        every axis against the model after every period."""
        from firmware_model.verify import mc_current_loop_io as io

        m = io.use_axes(int(os.environ["HILKIT_AXES"]))
        steps = int(os.environ.get("HILKIT_LOOP_PERIODS", "150"))
        seq = m.sequences(steps, seed=9, steps=steps)
        await io.reset(dut)
        st = m.reset(1)
        checked = ignored = 0
        for t in range(seq["axis"].shape[1]):
            ins = {k: int(seq[k][0, t]) for k, _ in m.INPUTS}
            out = await io.step(dut, ins)
            res = m.step(st, *[np.array([ins[k]]) for k, _ in m.INPUTS])
            want = {p: int(o[0]) for (p, _), o in zip(m.OUTPUTS, res)}
            assert out == want, f"period {t}: {out} != {want}"
            for a in range(m.axes):
                got_state = io.read_state(dut, a)
                want_state = {k: int(v[0]) for k, v in m.state_words(st, a).items()}
                assert got_state == want_state, f"period {t} axis {a}: {got_state} != {want_state}"
            checked += 1
            if t % 50 == 25 and m.axes < 1 << m.axis_fmt.width:
                await _period_of_no_axis(dut, m, ins)
                ignored += 1
                for a in range(m.axes):
                    want_state = {k: int(v[0]) for k, v in m.state_words(st, a).items()}
                    assert io.read_state(dut, a) == want_state, f"axis code {m.axes} changed axis {a}'s state"
        assert ignored > 0
        dut._log.info(
            "axes io lock-step: %d periods of %d axes, outputs and every axis' state words equal "
            "the model; %d periods of axis code %d ignored",
            checked,
            m.axes,
            ignored,
            m.axes,
        )

    async def _period_of_no_axis(dut, m, ins):
        """in_valid with the axis code ``axes`` (no such axis): not accepted,
        no out_valid, no state touched."""
        from cocotb.triggers import FallingEdge, ReadOnly, RisingEdge

        await FallingEdge(dut.clk)
        for port, f in m.in_fmts().items():
            getattr(dut, port).value = (m.axes if port == "axis" else int(ins[port])) & ((1 << f.width) - 1)
        dut.in_valid.value = 1
        await RisingEdge(dut.clk)
        dut.in_valid.value = 0
        for _ in range(m.LATENCY + 4):
            await ReadOnly()
            assert int(dut.out_valid.value) == 0, "a period of a non-existent axis was taken"
            await RisingEdge(dut.clk)


@pytest.mark.slow
def test_mc_current_loop_axes_io_lockstep():
    b = ghdl.build(BLOCK, [])
    r = ghdl.run(
        b,
        COCOTB_MODULE,
        "axes-io-lockstep",
        parameters={"axes_g": AXES},
        extra_env={"HILKIT_AXES": str(AXES)},
        testcase="axes_io_lockstep",
    )
    ghdl.check([r])
    print("\n" + "\n".join(s for s in r.log.read_text(errors="replace").splitlines() if "axes io lock-step" in s))
