"""``firmware_model.fpga.mc_clarke`` against float math within its documented bound (the
model alone; the VHDL against the model in GHDL: cocotb_tests/test_mc_clarke.py)."""

from __future__ import annotations

import math

import numpy as np

from firmware_model.fpga.mc_clarke import mc_clarke
from firmware_model.mc_fix import FixFmt
from firmware_model.verify import ghdl


def test_constant_is_the_generated_coefficient():
    m = mc_clarke()
    c = m.params.coefs["clarke_inv_sqrt3"]
    assert (m.k, m.k_fmt) == (c.code, c.fmt) == (151349, FixFmt(0, 0, 18))
    assert abs(c.value - 1 / math.sqrt(3)) <= 2.0**-19  # quantised once, to nearest
    assert "mc_clarke_inv_sqrt3_c" in (ghdl.FPGA_DIR / "mc_clarke.vhd").read_text()


def test_model_within_bound_of_float():
    """Corners and random codes over the full range: within the bound of the
    exact (i_a + 2 i_b)/sqrt(3) clamped to the format; i_alpha = i_a."""
    m = mc_clarke()
    st = m.stimulus(200_000, seed=3)
    i_alpha, i_beta = m(st["i_a"], st["i_b"])
    assert np.array_equal(i_alpha, st["i_a"])
    lsb = 2.0**-m.out_fmt.f
    ideal = (st["i_a"] + 2.0 * st["i_b"]) * 2.0**-m.in_fmt.f / math.sqrt(3)
    lo, hi = m.out_fmt.min_code * lsb, m.out_fmt.max_code * lsb
    err = np.abs(i_beta * lsb - np.clip(ideal, lo, hi))
    assert err.max() <= m.error_bound()
    assert np.any(ideal > hi) and np.any(ideal < lo)  # saturation was exercised


def test_model_balanced_three_phase():
    """i_a = I cos(t), i_b = I cos(t - 2 pi/3): i_alpha = I cos t, i_beta = I sin t."""
    m = mc_clarke()
    t = np.linspace(0, 2 * np.pi, 1000)
    amp = 0.9
    f = m.in_fmt
    q = lambda x: np.round(x * 2**f.f).astype(np.int64)  # noqa: E731  (edges only)
    i_alpha, i_beta = m(q(amp * np.cos(t)), q(amp * np.cos(t - 2 * np.pi / 3)))
    lsb = 2.0**-m.out_fmt.f
    assert np.max(np.abs(i_beta * lsb - amp * np.sin(t))) <= m.error_bound() + 3 * lsb / 2 / math.sqrt(3)
