"""``firmware_model.fpga.mc_encoder`` against what it stands for (angle, multi-turn position,
speed over one velocity period), the model alone; the VHDL against the model in GHDL:
cocotb_tests/test_mc_encoder.py."""

from __future__ import annotations

import numpy as np

from firmware_model.fpga.mc_encoder import mc_encoder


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
    g = m.g * 2.0**-m.g_fmt.f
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
    st = m.reset(3)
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
    assert (np.abs(d) > (1 << m.c_fmt.f) // 2).any()  # the count wraps
    assert (np.abs(out["position"]) > (1 << m.c_fmt.f)).any()  # more than a turn
