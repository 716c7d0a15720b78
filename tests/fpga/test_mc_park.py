"""``firmware_model.fpga.mc_park`` against float math within its documented bound, and
Clarke -> sincos -> Park of balanced currents (the model alone; the VHDL against the model
in GHDL: cocotb_tests/test_mc_park.py)."""

from __future__ import annotations

import numpy as np

from firmware_model.fpga.mc_clarke import mc_clarke
from firmware_model.fpga.mc_park import mc_park
from firmware_model.fpga.mc_sincos import mc_sincos


def test_model_within_half_lsb_of_float_on_the_same_codes():
    """Full-range codes (sin, cos arbitrary): the exact rotation of the codes,
    clamped to the format, rounded once: within half an lsb, saturation included."""
    m = mc_park()
    st = m.stimulus(200_000, seed=4)
    i_d, i_q = m(st["i_alpha"], st["i_beta"], st["sin"], st["cos"])
    a, b, s, c = (st[k] * 2.0**-16 for k in ("i_alpha", "i_beta", "sin", "cos"))
    lsb = 2.0**-m.r_fmt.f
    lo, hi = m.r_fmt.min_code * lsb, m.r_fmt.max_code * lsb
    for got, ideal in ((i_d, a * c + b * s), (i_q, b * c - a * s)):  # exact in float64 (37 bits)
        assert np.max(np.abs(got * lsb - np.clip(ideal, lo, hi))) <= m.error_bound()
        assert np.any(ideal > hi) and np.any(ideal < lo)


def test_model_with_true_angle_within_bound():
    """sin/cos from mc_sincos of random angles: within the bound against the true angle."""
    m, sc = mc_park(), mc_sincos()
    rng = np.random.default_rng(5)
    n = 100_000
    th = rng.integers(0, 1 << 16, n)
    s, c = sc(th)
    a, b = rng.integers(-(1 << 16), 1 << 16, (2, n))
    i_d, i_q = m(a, b, s, c)
    x = 2 * np.pi * th / 2**16
    af, bf = a * 2.0**-16, b * 2.0**-16
    bound = (np.abs(af) + np.abs(bf)) * sc.error_bound() + m.error_bound()
    assert np.all(np.abs(i_d * 2.0**-16 - (af * np.cos(x) + bf * np.sin(x))) <= bound)
    assert np.all(np.abs(i_q * 2.0**-16 - (bf * np.cos(x) - af * np.sin(x))) <= bound)


def test_clarke_park_of_balanced_currents_is_constant_dq():
    """Phase currents I cos(t), I cos(t - 2 pi/3) at electrical angle t give
    i_d = I, i_q = 0 (sign conventions of Clarke, sincos and Park agree)."""
    cl, sc, pk = mc_clarke(), mc_sincos(), mc_park()
    th = np.arange(0, 1 << 16, 37, dtype=np.int64)
    t = 2 * np.pi * th / 2**16
    amp = 0.75
    q = lambda x: np.round(x * 2**16).astype(np.int64)  # noqa: E731  (edges only)
    i_alpha, i_beta = cl(q(amp * np.cos(t)), q(amp * np.cos(t - 2 * np.pi / 3)))
    s, c = sc(th)
    i_d, i_q = pk(i_alpha, i_beta, s, c)
    tol = 2 * amp * sc.error_bound() + cl.error_bound() * 2 + 4 * 2.0**-16
    assert np.max(np.abs(i_d * 2.0**-16 - amp)) <= tol
    assert np.max(np.abs(i_q * 2.0**-16)) <= tol
