"""``firmware_model.fpga.mc_svpwm`` against the float reference ``control_float.svpwm_one``
within its documented bound (the model alone; the VHDL against the model in GHDL:
cocotb_tests/test_mc_svpwm.py)."""

from __future__ import annotations

import numpy as np

from firmware_model.control.reference import svpwm_one
from firmware_model.fpga.mc_svpwm import mc_svpwm


def _float_compares(m, v_alpha, v_beta):
    """``pwm_period * svpwm_one`` of the codes, in volts as the float loop sees them."""
    vdc = 310.0
    vb = vdc / np.sqrt(3.0)
    lsb = 2.0**-m.v_fmt.f
    d = np.zeros(3)
    out = np.zeros((3, len(v_alpha)))
    for i, (a, b) in enumerate(zip(v_alpha.tolist(), v_beta.tolist())):
        svpwm_one(a * lsb * vb, b * lsb * vb, vdc, d)
        out[:, i] = d
    return out * m.period


def test_model_within_bound_of_svpwm_one():
    """Corners, ties, the disc |v| <= 1.2 and the full code range: every
    compare within 1/2 count + 1.5 |v_alpha| e_g of the float reference,
    clamping included (and the stimulus does clamp and does stay linear)."""
    m = mc_svpwm()
    st = m.stimulus(60_000, seed=7)
    a, b = st["v_alpha"], st["v_beta"]
    got = np.array(m(a, b))
    ref = _float_compares(m, a, b)
    err = np.abs(got - ref)
    assert np.all(err <= m.error_bound(a)[None, :] + 1e-9), float(err.max())
    assert np.any(got == 0) and np.any(got == m.period)
    r = np.hypot(a, b) * 2.0**-m.v_fmt.f
    assert np.all((got[:, r < 0.999] > 0) & (got[:, r < 0.999] < m.period))


def test_linear_region_realises_the_requested_voltage():
    """Inside |v| <= 1 nothing clamps: the duties' line-to-line differences
    give back (v_alpha, v_beta) (the zero sequence cancels), to within the
    rounding of the compares; and the injected sequence centres the duties."""
    m = mc_svpwm()
    rng = np.random.default_rng(11)
    n = 50_000
    r = np.sqrt(rng.random(n)) * (1 << m.v_fmt.f)
    t = rng.random(n) * 2 * np.pi
    a, b = np.floor(r * np.cos(t)).astype(np.int64), np.floor(r * np.sin(t)).astype(np.int64)
    ca, cb, cc = m(a, b)
    p = m.period
    assert np.all((np.minimum(np.minimum(ca, cb), cc) >= 0) & (np.maximum(np.maximum(ca, cb), cc) <= p))
    # d_x - mean(d) = (v_x - mean v) / sqrt(3); v_alpha = (2 d_a - d_b - d_c)/3 * sqrt(3)
    va = (2 * ca - cb - cc) / 3 / p * np.sqrt(3)
    vbeta = (cb - cc) / p
    lsb = 2.0**-m.v_fmt.f
    assert np.max(np.abs(va - a * lsb)) <= 2 * 0.5 / p * np.sqrt(3) + 1e-9
    assert np.max(np.abs(vbeta - b * lsb)) <= 1.0 / p + 1e-9
    # min-max injection: max + min of the compares is P (within rounding)
    assert np.all(np.abs(np.maximum(np.maximum(ca, cb), cc) + np.minimum(np.minimum(ca, cb), cc) - p) <= 1)


def test_zero_vector_and_sector_boundaries():
    m = mc_svpwm()
    p = m.period
    assert [int(x[0]) for x in m(np.array([0]), np.array([0]))] == [(p + 1) // 2] * 3
    # |v| = 1 at 30 degrees (a sector boundary after injection's symmetry): one
    # leg at P, one at 0 -- the linear limit, just reached
    one = 1 << m.v_fmt.f
    a = np.array([int(np.floor(np.cos(np.pi / 6) * one + 0.5))])
    b = np.array([int(np.floor(np.sin(np.pi / 6) * one + 0.5))])
    ca, cb, cc = (int(x[0]) for x in m(a, b))
    assert ca in (p, p - 1) and cc in (0, 1) and abs(cb - p // 2) <= 1 + p // 1000


def test_stimulus_reaches_rounding_ties():
    """The stimulus hits exact half counts, where HALF_UP differs from
    HALF_EVEN / floor / truncation: a wrong rounding would be caught by the bench."""
    m = mc_svpwm()
    st = m.stimulus(20_000, seed=0)
    nums = np.array(m.exact(st["v_alpha"], st["v_beta"]))
    frac = nums & ((1 << m.shift) - 1)
    ties = frac == (1 << (m.shift - 1))
    assert ties.sum() >= 100
    q = nums >> m.shift
    assert np.any(ties & (q % 2 == 0))  # HALF_EVEN would round these down
