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
* :func:`loop_io_lockstep` (cocotb): ``cocotb_tests/mc_current_loop_io.py``
  (reset / step / read_state, what the closed-loop co-simulation uses)
  over a few hundred periods against the model's outputs and state words.
"""

from __future__ import annotations

import os
import re

import numpy as np

try:
    import cocotb
except ImportError:  # pragma: no cover
    cocotb = None

from firmware_model.fpga import verify
from firmware_model.fpga.mc_current_loop import mc_current_loop

try:
    from . import block_checks as bc
    from . import ghdl
    from .mc_stream import drive_cycles
except ImportError:
    import block_checks as bc
    import ghdl
    from mc_stream import drive_cycles

BLOCK = "mc_current_loop"
COCOTB_MODULE = "cocotb_tests.test_mc_current_loop"


def package_latency() -> int:
    """``mc_current_loop_latency_c`` of the generated package."""
    text = (ghdl.FPGA_DIR / "mc_params_pkg.vhd").read_text()
    return int(re.search(r"mc_current_loop_latency_c\s*:\s*natural\s*:=\s*(\d+)", text)[1])


# --- the model alone ------------------------------------------------------------------


def test_latency_constant_is_the_models():
    m = mc_current_loop()
    assert m.LATENCY == package_latency() == m.II
    assert m.LATENCY == max(m.encoder.LATENCY + m.sincos.LATENCY, m.adc_scale.LATENCY + m.clarke.LATENCY) \
        + m.park.LATENCY + m.pi.LATENCY + m.ipark.LATENCY + m.svpwm.LATENCY


def test_sequences_exercise_the_loop():
    """The stimulus reaches what the bench should see: PI voltage limit,
    reference saturation, compares at both ends, multi-turn positions."""
    m = mc_current_loop()
    seq = m.sequences(8000, seed=1)
    out = m.run_sequences(seq)
    vl = m.pi.vl
    assert ((out["v_d"] ** 2 + out["v_q"] ** 2) >= (vl - 2) ** 2).any()
    assert ((out["v_d"] ** 2 + out["v_q"] ** 2) < (vl // 2) ** 2).any()
    assert (seq["i_q_ref"] == m.ref_fmt.max_code).any()
    assert out["cmp_a"].min() == 0 or out["cmp_a"].max() > 0
    assert (np.abs(out["position"]) > (1 << m.encoder.c_fmt.f)).any()


# --- GHDL: the shared checks ----------------------------------------------------------------


def test_mc_current_loop_vhdl_equals_model():
    res = bc.bulk(BLOCK)
    assert res["latency"] == package_latency()


def test_mc_current_loop_latency_throughput():
    bc.per_vector(BLOCK)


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
        return super().step(state, adc_a, adc_b, enc_count, np.asarray(i_d_ref) & mask,
                            np.asarray(i_q_ref) & mask)


class _LongWindow(mc_current_loop):
    """Wrong: the encoder's speed window one period longer than velocity_per_current."""

    def __init__(self, params=None):
        super().__init__(params)
        self.encoder.window += 1


def test_bench_fails_for_wrong_models():
    """Expected codes from a wrong model over the same stimulus: the
    streaming bench reports exactly the vectors where it differs from the
    right model (and the right model's file passes)."""
    model = mc_current_loop()
    bench = verify.build_bench(BLOCK)
    n, seed = 6000, 11
    (st,) = verify.stream_vectors(model, n, seed=seed, shards=1)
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
        count = verify.write_stream_file(path, model, verify.Stream(st.valid, st.inputs, e, st.reset, st.wait))
        runs.append(verify.stream_run_kwargs(model, f"mutant-{name}", path, count, errors=n_diff))
        paths.append(path)
    ghdl.check(ghdl.run_many(bench, verify.COCOTB_MODULE, runs))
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
    st, cnt, taken = model.reset_state(1), 0, []
    for t in range(n):
        if rst[t]:
            st, cnt = model.reset_state(1), 0
            continue
        if cnt == 0:
            if valid[t]:
                res = model.step(st, *[np.array([inputs[p][t]]) for p, _ in model.INPUTS])
                taken.append(t)
                cnt = 1
                if not rst[t + 1: t + lat].any():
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
        assert lat == package_latency()
        rng = np.random.default_rng(int(os.environ.get("HILKIT_SEED", "6")))
        n = int(os.environ.get("HILKIT_LOOP_CYCLES", "12000"))
        valid = (rng.random(n) < 0.3).astype(np.int64)
        valid[2000:3500] = 1                               # held high: a period every II clocks
        rst = np.zeros(n, np.int64)
        rst[:3] = 1
        rst[rng.choice(np.arange(10, n - 200), 12, replace=False)] = 1
        rst[4000:4003] = 1
        seq = m.sequences(n, seed=5, steps=n)              # a drive's codes, consecutive per cycle
        junk = m.random_inputs(rng, n)                     # full-range codes in between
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
        dut._log.info("busy/reset: %d cycles, %d periods out (latency %d), %d in_valid ignored while busy "
                      "or in reset, %d periods cancelled by rst", N, len(sel), lat, ignored, cancelled)

    @cocotb.test()
    async def loop_io_lockstep(dut):
        """mc_current_loop_io: reset / step / read_state against the model,
        period by period, over sequences from reset."""
        from . import mc_current_loop_io as io

        m = io.model()
        steps = int(os.environ.get("HILKIT_LOOP_PERIODS", "300"))
        seq = m.sequences(2 * steps, seed=8, steps=steps)
        n_seq = seq["adc_a"].shape[0]
        checked = 0
        for q in range(n_seq):
            await io.reset(dut)
            st = m.reset_state(1)
            got_state = io.read_state(dut)
            want_state = {k: int(v[0]) for k, v in m.state_words(st).items()}
            assert got_state == want_state, f"after reset: {got_state} != {want_state}"
            for t in range(steps):
                ins = {k: int(seq[k][q, t]) for k, _ in m.INPUTS}
                out = await io.step(dut, ins)
                assert io.last_latency == m.LATENCY == package_latency(), io.last_latency
                res = m.step(st, *[np.array([ins[k]]) for k, _ in m.INPUTS])
                want = {p: int(o[0]) for (p, _), o in zip(m.OUTPUTS, res)}
                assert out == want, f"sequence {q} period {t}: {out} != {want}"
                got_state = io.read_state(dut)
                want_state = {k: int(v[0]) for k, v in m.state_words(st).items()}
                assert got_state == want_state, f"sequence {q} period {t}: state {got_state} != {want_state}"
                checked += 1
        dut._log.info("io lock-step: %d periods, outputs and state words (%s) equal the model, latency %d",
                      checked, ", ".join(want_state), io.last_latency)


def test_mc_current_loop_busy_reset_and_io():
    """The two cocotb tests above, in parallel simulations."""
    b = ghdl.build(BLOCK, [])
    res = ghdl.run_many(b, COCOTB_MODULE, [{"name": "busy-reset", "testcase": "loop_busy_and_reset"},
                                            {"name": "io-lockstep", "testcase": "loop_io_lockstep"}])
    ghdl.check(res)
    for r in res:
        print("\n" + "\n".join(s for s in r.log.read_text(errors="replace").splitlines()
                               if "busy/reset:" in s or "io lock-step:" in s) + f" [{r.seconds:.1f} s]")
