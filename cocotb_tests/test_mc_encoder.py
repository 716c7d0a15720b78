"""``fpga_vhdl/mc_encoder.vhd`` against ``firmware_model.fpga.mc_encoder``,
and the model against what it stands for (angle, multi-turn position,
speed over one velocity period).

GHDL: the bulk check streams ``HILKIT_VECTORS`` steps (default 1e5) of the
model's stateful sequences, each from reset, sharded over the cores; the
per-vector check (latency 2, one count per clock) and the bench's own
failure modes are the shared ones (block_checks.py); the cocotb test
:func:`enc_reset_cycles` (run inside GHDL, toplevel mc_encoder) drives
counts every clock with resets in the middle of a stream -- also while
counts are in flight -- and checks the first step after each reset
(history filled, omega = 0, position = the count) and every output against
the model.
"""

from __future__ import annotations

import os

import numpy as np

try:
    import cocotb
except ImportError:  # pragma: no cover
    cocotb = None

from firmware_model.fpga.mc_encoder import mc_encoder
from firmware_model.verify import ghdl
from firmware_model.verify.harness import drive_cycles

try:
    from . import block_checks as bc
except ImportError:
    import block_checks as bc

BLOCK = "mc_encoder"


# --- the model alone ------------------------------------------------------------------


def test_model_angle_position_speed():
    """A shaft at constant speed (several turns, both directions): theta_elec
    is pole_pairs times the count (mod one turn), position counts the turns
    without a jump at the wrap, omega is the W-step difference times
    enc_speed_gain once W steps have passed -- before, the difference to
    the first count (the history is filled with it): k v at step k < W."""
    m = mc_encoder()
    full = 1 << m.c_fmt.f
    W = m.window
    pp = m.pp
    g = m.g * 2.0 ** -m.g_fmt.f
    for v in (0, 1, 37, -5000, 20_000, -(full // (2 * W)) + 1):
        x = (123_456 + v * np.arange(400)).astype(np.int64)
        out = m.run({"enc_count": x % full})
        assert np.array_equal(out["theta_elec"], (x % full) * pp % full >> (m.c_fmt.f - m.th_fmt.f))
        assert np.array_equal(out["position"], x - x[0] + (x[0] % full))
        k = np.minimum(np.arange(400), W)
        want = np.clip(np.round(g * v * k * 2.0 ** (m.w_fmt.f - m.c_fmt.f)), m.w_fmt.min_code, m.w_fmt.max_code)
        assert out["omega"][0] == 0 and np.array_equal(out["omega"], want), v


def test_model_first_step_and_reset():
    m = mc_encoder()
    st = m.reset_state(3)
    c = np.array([0, 77_777, (1 << m.c_fmt.f) - 1])
    _, w, pos = m.step(st, c)
    assert np.array_equal(pos, c) and not w.any() and st["primed"].all()
    assert all(np.array_equal(h, c) for h in st["hist"])


def test_sequences_reach_saturation_and_wrap():
    m = mc_encoder()
    seq = m.sequences(20_000, seed=1)
    out = m.run_sequences(seq)
    f = m.w_fmt
    assert (out["omega"] == f.max_code).any() and (out["omega"] == f.min_code).any()
    d = np.diff(seq["enc_count"], axis=1)
    assert (np.abs(d) > (1 << m.c_fmt.f) // 2).any()                 # the count wraps
    assert (np.abs(out["position"]) > (1 << m.c_fmt.f)).any()        # more than a turn


# --- GHDL -------------------------------------------------------------------------------


def test_mc_encoder_vhdl_equals_model():
    bc.bulk(BLOCK)


def test_mc_encoder_latency_throughput():
    bc.per_vector(BLOCK)


def test_mc_encoder_bench_detects_errors():
    bc.bench_can_fail(BLOCK)


def test_mc_encoder_synthesises(tmp_path):
    bc.synthesises(BLOCK, tmp_path)


def expected_with_resets(model, valid, rst, inputs):
    """What the entity shows, cycle by cycle, for a schedule with resets:
    (out_valid per cycle, outputs per cycle where out_valid).  An input at
    cycle u is a step of the model (from reset after an rst) and appears in
    cycle u + LATENCY unless rst is high in cycles u .. u + LATENCY - 1."""
    n, lat = len(valid), model.LATENCY
    want_valid = np.zeros(n + lat + 1, np.int64)
    want = {p: np.zeros(n + lat + 1, np.int64) for p in model.out_fmts()}
    st = model.reset_state(1)
    for t in range(n):
        if rst[t]:
            st = model.reset_state(1)
            continue
        if valid[t]:
            res = model.step(st, *[np.array([inputs[p][t]]) for p, _ in model.INPUTS])
            if not rst[t + 1: t + lat].any():
                want_valid[t + lat] = 1
                for (p, _), o in zip(model.OUTPUTS, res):
                    want[p][t + lat] = int(o[0])
    return want_valid, want


if cocotb is not None:

    @cocotb.test()
    async def enc_reset_cycles(dut):
        """Counts every clock (bubbles at random), resets in the middle, also
        with counts in flight; each output checked in its cycle."""
        m = mc_encoder()
        rng = np.random.default_rng(int(os.environ.get("HILKIT_SEED", "4")))
        seq = m.sequences(3000, seed=9, steps=300)
        n = 3000
        counts = seq["enc_count"].ravel()[:n]
        valid = (rng.random(n) < 0.8).astype(np.int64)
        valid[:20] = 1
        rst = np.zeros(n + m.LATENCY + 8, np.int64)
        for t in (0, 1, 2, 250, 251, 600, 601, 602, 1200, 1777, 2500):
            rst[t] = 1                                    # single and multi-cycle resets, mid-stream
        rst[n:] = 0
        valid = np.concatenate([valid, np.zeros(m.LATENCY + 8, np.int64)])
        counts = np.concatenate([counts, np.zeros(m.LATENCY + 8, np.int64)])
        N = len(valid)
        want_valid, want = expected_with_resets(m, valid, rst, {"enc_count": counts})

        seen, sel = await drive_cycles(dut, m, valid, rst, {"enc_count": counts}, want_valid, want)
        # the first step after each reset: omega = 0 and position = the count
        firsts = [t for t in range(1, N) if valid[t] and not rst[t] and rst[:t].any()
                  and not valid[np.flatnonzero(rst[:t])[-1] + 1: t].any() and want_valid[t + m.LATENCY]]
        assert len(firsts) >= 5
        for t in firsts:
            assert seen["omega"][t + m.LATENCY] == 0 and seen["position"][t + m.LATENCY] == counts[t]
        dut._log.info("%d cycles, %d outputs, %d resets, %d first steps checked", N, len(sel), int(rst.sum()),
                      len(firsts))


def test_mc_encoder_reset_and_first_step():
    b = ghdl.build(BLOCK, [])
    r = ghdl.run(b, "cocotb_tests.test_mc_encoder", "reset-cycles", testcase="enc_reset_cycles")
    ghdl.check([r])
    print("\n" + "\n".join(s for s in r.log.read_text(errors="replace").splitlines() if "first steps" in s))
