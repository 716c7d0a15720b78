"""``firmware_model.fpga.mc_sincos`` against float math within its documented bound, and
the table's structure (the model alone; the VHDL against the model in GHDL:
cocotb_tests/test_mc_sincos.py)."""

from __future__ import annotations

import math

import numpy as np

from firmware_model.fpga.mc_sincos import mc_sincos, step_fmt
from firmware_model.mc_fix import FixFmt


def test_model_within_bound_of_float_sin_cos_every_angle():
    """Every angle code: |sin - sin(2 pi theta)| and the same for cos stay
    within the bound derived from the table size and formats, and the bound
    is not loose (the worst case reaches 80 % of it)."""
    m = mc_sincos()
    th_fmt = m.fmt("theta_elec")
    th = np.arange(th_fmt.max_code + 1, dtype=np.int64)
    s, c = m(th)
    x = 2 * np.pi * th / 2.0**th_fmt.f
    lsb = 2.0**-m.y_fmt.f
    err = max(np.max(np.abs(s * lsb - np.sin(x))), np.max(np.abs(c * lsb - np.cos(x))))
    bound = m.error_bound()
    assert bound == m.params.tables["sin_table"].max_error + (2 * math.pi / 1024) ** 2 / 8 + 2.0**-17
    assert err <= bound
    assert err >= 0.8 * bound, f"bound {bound:.3g} is loose: worst error {err:.3g}"


def test_model_structure():
    """Table entries are returned exactly at the grid angles; cos is sin a
    quarter turn later; the angle wraps (theta = max -> interpolation toward T[0])."""
    m = mc_sincos()
    n, fb = m.n, m.frac_bits
    assert (n, fb) == (1024, 6)
    k = np.arange(n, dtype=np.int64)
    s, c = m(k << fb)
    assert np.array_equal(s, m.table) and np.array_equal(c, np.roll(m.table, -n // 4))
    th = np.arange(1 << 16, dtype=np.int64)
    s, c = m(th)
    assert np.array_equal(c, s[(th + (1 << 14)) & 0xFFFF])
    # the last interval interpolates between T[N-1] and T[0]: monotone up to 0
    last = s[-(1 << fb) :]
    assert np.all(np.diff(last) >= 0) and last[-1] <= 0 <= int(m(0)[0])
    # the step format holds every neighbour difference and is the narrowest
    d = np.roll(m.table, -1) - m.table
    f = step_fmt(m.table, m.t_fmt)
    assert f.min_code <= d.min() and d.max() <= f.max_code
    narrower = FixFmt(1, f.i - 1, f.f)
    assert d.min() < narrower.min_code or d.max() > narrower.max_code


def test_model_scalar_and_array_agree():
    m = mc_sincos()
    th = np.array([0, 1, 12345, 65535], dtype=np.int64)
    s, c = m(th)
    for k, t in enumerate(th):
        assert m(int(t)) == (int(s[k]), int(c[k]))
