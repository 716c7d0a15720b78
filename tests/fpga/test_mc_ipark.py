"""``firmware_model.fpga.mc_ipark`` against float math within its documented bound (the
model alone; the VHDL against the model in GHDL: cocotb_tests/test_mc_ipark.py)."""

from __future__ import annotations

import numpy as np

from firmware_model.fpga.mc_ipark import mc_ipark
from firmware_model.fpga.mc_park import mc_park
from firmware_model.fpga.mc_sincos import mc_sincos


def test_model_within_half_lsb_of_float_on_the_same_codes():
    m = mc_ipark()
    st = m.stimulus(200_000, seed=6)
    v_alpha, v_beta = m(st["v_d"], st["v_q"], st["sin"], st["cos"])
    d, q, s, c = (st[k] * 2.0**-16 for k in ("v_d", "v_q", "sin", "cos"))
    lsb = 2.0**-m.r_fmt.f
    lo, hi = m.r_fmt.min_code * lsb, m.r_fmt.max_code * lsb
    for got, ideal in ((v_alpha, d * c - q * s), (v_beta, q * c + d * s)):
        assert np.max(np.abs(got * lsb - np.clip(ideal, lo, hi))) <= m.error_bound()
        assert np.any(ideal > hi) and np.any(ideal < lo)


def test_ipark_undoes_park():
    """ipark(park(x, t), t) = x within the rounding and sin/cos errors."""
    pk, ip, sc = mc_park(), mc_ipark(), mc_sincos()
    rng = np.random.default_rng(7)
    n = 50_000
    th = rng.integers(0, 1 << 16, n)
    s, c = sc(th)
    a, b = rng.integers(-(1 << 15), 1 << 15, (2, n))  # inside the circle of radius 1
    d, q = pk(a, b, s, c)
    a2, b2 = ip(d, q, s, c)
    # |R(-t) R(t) - I| <= 2 e_sc (|s|+|c| < 1.5 ...): a few lsb
    tol = 4 * sc.error_bound() + 2 * 2.0**-17 * 1.5
    assert np.max(np.abs(a2 - a)) * 2.0**-16 <= tol
    assert np.max(np.abs(b2 - b)) * 2.0**-16 <= tol
