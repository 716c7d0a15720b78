"""``firmware_model.fpga.mc_pwm``, the model alone: the vectorised model is the state
machine, duty, dead time and ADC strobe, and mc_svpwm's compares through it realise the
voltage.  The VHDL against the model, every output in every clock cycle, in GHDL:
cocotb_tests/test_mc_pwm.py."""

from __future__ import annotations

import numpy as np

from firmware_model.fpga.mc_pwm import PHASES, mc_pwm


def _compares(rng, period, n):
    return mc_pwm(period=period, dead=0).compares(rng, n)


def test_vectorised_model_equals_state_machine():
    rng = np.random.default_rng(1)
    for period, dead in ((1, 0), (2, 1), (5, 0), (10, 3), (13, 5), (6, 20)):
        m = mc_pwm(period=period, dead=dead)
        cmp = {p: _compares(rng, period, 3000) for p in PHASES}
        a, b = m.run(cmp), m.run_scalar(cmp)
        assert all(np.array_equal(a[k], b[k]) for k in m.OUTPUTS), (period, dead)


def test_duty_dead_time_and_strobe():
    """Held compares: exactly 2c clocks on per period (duty c/P), each gate
    edge delayed by the dead time, never both gates on, one ADC strobe per
    period at cnt = 0, compares taking effect at cnt = 0."""
    P, D = 50, 4
    m = mc_pwm(period=P, dead=D)
    n = 2 * P * 6
    for c in (0, 1, 3, 17, 25, 49, 50, 60):
        o = m.run({p: np.full(n, c) for p in PHASES})
        per = slice(2 * P * 2 + 1, 2 * P * 3 + 1)  # one full period after the first load
        r = o["a_hi"][per] + 0
        # raw on time 2c; each on-pulse loses D clocks, each off-pulse too
        c_eff = min(c, P)
        on = 0 if c_eff == 0 else max(0, 2 * c_eff - D) if c_eff < P else 2 * P
        off = 0 if c_eff == P else max(0, 2 * (P - c_eff) - D) if c_eff > 0 else 2 * P
        assert r.sum() == on, (c, r.sum(), on)
        assert o["a_lo"][per].sum() == off, (c, o["a_lo"][per].sum(), off)
        assert not np.any(o["a_hi"] & o["a_lo"])
        assert np.array_equal(np.flatnonzero(o["adc_sample"]), np.flatnonzero(o["cnt"] == 0))
        assert o["adc_sample"].sum() == n // (2 * P)


def test_svpwm_into_pwm_realises_the_voltage():
    """mc_svpwm's compares through mc_pwm (dead time 0): the high-side on time
    per period is 2 cmp clocks, so the mean line voltages over a period give
    back (v_alpha, v_beta) within the compares' rounding (1/P per leg)."""
    from firmware_model.fpga.mc_svpwm import mc_svpwm

    sv = mc_svpwm()
    pw = mc_pwm(sv.params, period=sv.period, dead=0)
    P = sv.period
    rng = np.random.default_rng(3)
    for _ in range(5):
        r, t = np.sqrt(rng.random()), rng.random() * 2 * np.pi
        a = np.array([int(np.floor(r * np.cos(t) * 2**16))])
        b = np.array([int(np.floor(r * np.sin(t) * 2**16))])
        cmps = [int(c[0]) for c in sv(a, b)]
        n = 5 * P
        o = pw.run({p: np.full(n, c) for p, c in zip(PHASES, cmps)})
        per = slice(2 * P, 4 * P)  # the second period: the first with the loaded compares
        on = [int(o[f"{p}_hi"][per].sum()) for p in PHASES]
        assert on == [2 * c for c in cmps]
        d = np.array(on) / (2 * P)  # duties; pole voltages (d - 1/2) vdc
        v_alpha = (2 * d[0] - d[1] - d[2]) / 3 * np.sqrt(3)
        v_beta = d[1] - d[2]
        assert abs(v_alpha - a[0] / 2**16) <= np.sqrt(3) / P + 1e-9
        assert abs(v_beta - b[0] / 2**16) <= 1 / P + 1e-9
