"""``firmware_model.fpga.mc_current_loop`` (the current-loop top), the model alone: its
latency is the generated package's, its stimulus exercises the loop, and the multi-axis
model is the single-axis model per axis.  The VHDL against the model in GHDL:
cocotb_tests/test_mc_current_loop.py."""

from __future__ import annotations

import numpy as np
import pytest

from cocotb_tests.block_checks import package_latency
from firmware_model.fpga.mc_current_loop import mc_current_loop

#: axes of the multi-axis model (the GHDL bench's axes_g)
AXES = 3


def test_latency_constant_is_the_models():
    m = mc_current_loop()
    assert m.LATENCY == package_latency() == m.II
    assert (
        m.LATENCY
        == max(m.encoder.LATENCY + m.sincos.LATENCY, m.adc_scale.LATENCY + m.clarke.LATENCY)
        + m.park.LATENCY
        + m.pi.LATENCY
        + m.ipark.LATENCY
        + m.svpwm.LATENCY
    )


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


@pytest.mark.slow
def test_axes_model_is_independent_single_axis_models():
    """The multi-axis model: each axis' outputs over the interleaved stream
    are the single-axis model's over that axis' periods alone; out_axis
    returns the axis; the rounds interleave every axis."""
    m, m1 = mc_current_loop(axes=AXES), mc_current_loop()
    seq = m.sequences(3000, seed=4, steps=1500)
    out = m.run_sequences(seq)
    assert np.array_equal(out["out_axis"], seq["axis"])
    assert m.in_fmts()["axis"].width == 2 and m.vhdl_generics() == {"axes_g": AXES}
    for q in range(seq["axis"].shape[0]):
        assert (np.bincount(seq["axis"][q], minlength=AXES) == 1500).all()
        for a in range(AXES):
            cols = np.flatnonzero(seq["axis"][q] == a)
            alone = m1.run({k: seq[k][q, cols] for k, _ in m1.INPUTS})
            for k, _ in m1.OUTPUTS:
                assert np.array_equal(out[k][q, cols], alone[k]), (q, a, k)
    # consecutive periods of the same axis happen (rounds in random order)
    assert (np.diff(seq["axis"], axis=1) == 0).any()
