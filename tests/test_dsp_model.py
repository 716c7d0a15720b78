"""What the bit-true DSP blocks mean (firmware_model/dsp): reset, observer
convergence, anti-windup at the limit, the T(e) table's error bound, the
moving-average derivative, agreement with the real-valued formulas.

These are tests of meaning, so they compare with real numbers within stated
bounds; the bit-for-bit C equality is tests/test_c_dsp.py."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from firmware_model.dsp import BLOCKS, McCsmc, McEso, McMaDeriv, McPosPi, McPower, McRcsmc, McVelPi
from firmware_model.dsp._common import field_names, state_to_words
from firmware_model.spec.params import default_params

P = default_params()
S = {k: v.fmt for k, v in P.signals.items()}


def code(x, fmt):
    return np.round(np.asarray(x, dtype=np.float64) * 2.0 ** fmt.f).astype(np.int64)


def real(c, fmt):
    return np.asarray(c, dtype=np.float64) * 2.0 ** -fmt.f


def cval(name):
    return P.coefs[name].value


@pytest.mark.parametrize("name", [n for n in BLOCKS if BLOCKS[n].stateful])
def test_reset_gives_zeros(name):
    m = BLOCKS[name]()
    st = m.reset(7)
    w = state_to_words(st)
    assert w.shape == (7, len(field_names(st))) and not w.any()
    for f in dataclasses.fields(st):
        v = getattr(st, f.name)
        if not dataclasses.is_dataclass(v):
            assert v.dtype == np.int64 and v.shape[-1] == 7


def test_power_within_stated_error_odd_and_monotone():
    m = McPower()
    alpha = P.spec["gains"]["alpha"]
    e = np.unique(np.concatenate([
        np.arange(-5000, 5000), np.linspace(S["omega_err"].min_code, S["omega_err"].max_code, 400001).astype(np.int64),
        (np.geomspace(1, 2.0 ** 32, 20000)).astype(np.int64)]))
    e = np.unique(np.concatenate([e, -e]))
    e = e[(e >= S["omega_err"].min_code + 1) & (e <= S["omega_err"].max_code)]
    t = m(e)
    x = real(e, S["omega_err"])
    ideal = np.sign(x) * np.minimum(np.abs(x), 1.0) ** alpha
    err = np.abs(real(t, S["power_term"]) - ideal)
    bound = m.max_error()
    assert err.max() <= bound, (err.max(), bound)
    assert bound < 0.01  # 1024 intervals, alpha = 0.5: chord error 2**-7 on the first interval
    assert np.array_equal(m(-e), -t) and m(np.zeros(1, np.int64))[0] == 0
    assert np.all(np.diff(t) >= 0)
    # away from the first intervals the error is near the table's quantisation
    far = np.abs(x) > 0.05
    assert err[far].max() < 1e-4


def test_ma_deriv_of_a_ramp_is_its_slope():
    m = McMaDeriv()
    n = m.n
    slope = np.array([0, 1, -1, 12345, -(1 << 20)], dtype=np.int64)
    st = m.reset(len(slope))
    out = [m.step(st, slope * (k + 1))["de"] for k in range(3 * n)]
    de = S["omega_delta"]
    for k in range(n, 3 * n):  # the history is full: exactly the slope per period
        assert np.array_equal(out[k], slope << (de.f - S["omega_err"].f))
    assert np.array_equal(out[0], code(real(slope, S["omega_err"]) / n, de))  # zero history after reset


def test_eso_z2_converges_to_a_constant_disturbance():
    """Plant omega[k+1] = omega[k] + eso_g_ts iq + h (h per period, speed_rpm),
    iq nearly cancelling h (the speed drifts slowly): z2 settles to h."""
    m = McEso()
    g = cval("eso_g_ts")
    iq_c = code(np.array([0.0, 0.1, -0.2, 0.3]), S["iq_ref"])
    drift = np.array([0.0, 1e-6, -2e-6, 5e-7])
    h = drift - g * real(iq_c, S["iq_ref"])
    st = m.reset(4)
    w = np.full(4, 0.1)
    for _ in range(40000):  # 4 s: the slow observer pole is ~-10 rad/s
        m.step(st, code(w, S["omega"]), iq_c)
        w = w + g * real(iq_c, S["iq_ref"]) + h
    z2 = real(st.z2, S["eso_z2"])
    assert np.abs(z2 - h).max() < 1e-3 * np.abs(h).max() + 1e-9, (z2, h)
    assert np.abs(real(st.z1, S["eso_z1"]) - w).max() < 1e-5


@pytest.mark.parametrize("cls", [McVelPi, McCsmc, McRcsmc])
def test_velocity_anti_windup_holds_at_the_limit_and_releases(cls):
    m = cls()
    st = m.reset(2)
    lim_iq = P.coefs["cur_limit"].code << (S["iq_ref"].f - P.coefs["cur_limit"].fmt.f)
    wr = code([0.5, -0.5], S["omega"])
    w0 = np.zeros(2, dtype=np.int64)
    extra = (np.zeros(2, dtype=np.int64),) if cls is McRcsmc else ()
    # The RCSMC terminal term alone reaches at most rcsmc_c0 (|T| <= 1: 8.4 A with the spec's
    # c0 = 1000) < cur_limit: a disturbance estimate z2 (feed-forward -z2/g) drives it into the
    # limit, and is gone (0) for the release below.
    sat_extra = (code([-0.01, 0.01], S["eso_z2"]),) if cls is McRcsmc else ()
    s1 = []
    for k in range(5000):  # long saturation: the speed is stuck at 0
        out = m.step(st, wr, w0, *sat_extra)
        s1.append(st.s1.copy())
    assert np.array_equal(out["iq_ref"], [lim_iq, -lim_iq]) and np.array_equal(out["sat"], [1, -1])
    s1 = np.array(s1)
    assert np.all(np.abs(s1[-1]) <= np.abs(s1[10]) + 1)  # no wind-up while clamped
    s1_sat = np.abs(real(s1[-1], S["integrator"]))
    assert np.all(s1_sat < 1.0)  # bounded by the limit plus the other terms, not 128
    # release: the speed overshoots the reference slightly -> out of the limit within a few steps
    w_over = wr + np.sign(wr) * code(1e-4, S["omega"])
    left = None
    for k in range(200):
        out = m.step(st, wr, w_over, *extra)
        if np.all(out["sat"] == 0):
            left = k
            break
    assert left is not None and left < 50


def test_position_pi_limits_and_anti_windup():
    m = McPosPi()
    st = m.reset(3)
    one = 1 << S["omega"].f
    th = S["position"]
    ref = code([10.0, -10.0, 0.001], th)
    z = np.zeros(3, dtype=np.int64)
    for _ in range(3000):
        out = m.step(st, ref, z)
    assert out["w_ref"][0] == one and out["w_ref"][1] == -one
    assert np.array_equal(out["sat"][:2], [1, -1])
    assert np.all(np.abs(real(st.s[:2], S["omega_integrator"])) <= 1.0 + 1e-6)  # held at the limit
    # small error: kp e + accumulated ki e
    kp, ki = cval("pos_kp"), cval("pos_ki_ts")
    expect = kp * 0.001 + 3000 * ki * real(ref[2], th)
    assert abs(real(out["w_ref"][2], S["omega"]) - expect) < 1e-6


def test_vel_pi_matches_the_real_formula_when_unsaturated():
    m = McVelPi()
    rng = np.random.default_rng(3)
    n = 10000
    st = m.reset(n)
    e = rng.uniform(-1e-4, 1e-4, size=n)
    wr = code(rng.uniform(-0.5, 0.5, size=n), S["omega"])
    w = wr - code(e, S["omega"])
    out = m.step(st, wr, w)
    e_r = real(wr - w, S["omega"])
    u = cval("pi_c4") * e_r + cval("pi_c5_ts") * e_r  # first step: no reference delta
    lim = cval("cur_limit")
    ok = np.abs(u) < lim
    assert ok.sum() > 1000
    assert np.abs(real(out["iq_ref"], S["iq_ref"])[ok] - u[ok]).max() < 4 * 2.0 ** -S["iq_ref"].f


def test_rcsmc_feed_forward_cancels_the_disturbance_estimate():
    """e = 0 and a steady reference: u = -inv_g_ts z2 (+ s1 = 0)."""
    m = McRcsmc()
    z2 = code(np.array([1e-4, -2e-4, 3e-3]), S["eso_z2"])
    st = m.reset(3)
    wr = code(np.full(3, 0.25), S["omega"])
    for _ in range(3):
        out = m.step(st, wr, wr, z2)
    expect = np.clip(-cval("inv_g_ts") * real(z2, S["eso_z2"]), -cval("cur_limit"), cval("cur_limit"))
    assert np.abs(real(out["iq_ref"], S["iq_ref"]) - expect).max() < 1e-8
    assert not st.s1.any()  # sigma = 0 -> no switching increment
