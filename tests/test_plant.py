"""Float plant and float controllers against physics derived by hand
(tolerances here are against analytic results, not a bit-true check)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from firmware_model.control import reference as cf
from firmware_model.plant.drive import PlantParams, PmsmPlant, inverter_voltages
from firmware_model.spec.schema import ESO_INPUTS, load

SPEC = load()
PP = PlantParams.of(SPEC)


def _dq_voltage_run(plant, u_d, u_q, t_end, dt, t_load=0.0, record=None):
    """Apply a rotor-frame voltage (re-transformed every dt at the mid-step
    angle, so the zero-order hold does not lag it by half a step)."""
    for _ in range(int(round(t_end / dt))):
        th = plant.theta_e + 0.5 * dt * plant._p * plant.omega
        c, s = np.cos(th), np.sin(th)
        va, vb = u_d * c - u_q * s, u_d * s + u_q * c
        if record is not None:
            record(plant, va, vb, dt)
        plant.step(va, vb, t_load, dt)


def test_short_circuit_currents_at_constant_speed():
    """Terminals shorted, speed held (huge J): the back-EMF drives
    id = -we^2 L psi / (R^2 + we^2 L^2), iq = -R we psi / (R^2 + we^2 L^2)."""
    p = dataclasses.replace(PP, j_kgm2=1e9, b_nms_per_rad=0.0)
    w = 200.0
    plant = PmsmPlant(p)
    plant.reset(omega_rad_s=w)
    _dq_voltage_run(plant, 0.0, 0.0, 0.05, 10e-6)  # 17 L/R time constants
    we, L, R, psi = p.pole_pairs * w, p.ld_h, p.rs_ohm, p.psi_f_wb
    den = R**2 + (we * L) ** 2
    assert plant.i_d[0] == pytest.approx(-(we**2) * L * psi / den, rel=1e-6)
    assert plant.i_q[0] == pytest.approx(-R * we * psi / den, rel=1e-6)
    assert plant.omega[0] == pytest.approx(w, rel=1e-9)


def test_steady_state_speed_under_constant_voltage():
    """ud = 0, uq = U, no load: Bw = p psi iq, id = we L iq / R and
    U = iq (R + we^2 L^2 / R) + we psi, solved for w by bisection."""
    U = 20.0
    p = dataclasses.replace(PP, b_nms_per_rad=2e-3)
    P, L, R, psi, B = p.pole_pairs, p.ld_h, p.rs_ohm, p.psi_f_wb, p.b_nms_per_rad

    def resid(w):
        iq = B * w / (P * psi)
        return iq * (R + (P * w * L) ** 2 / R) + P * w * psi - U

    lo, hi = 0.0, U / (P * psi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if resid(mid) < 0 else (lo, mid)
    plant = PmsmPlant(p)
    plant.reset()
    _dq_voltage_run(plant, 0.0, U, 0.4, 5e-6)
    assert plant.omega[0] == pytest.approx(lo, rel=1e-4)
    assert plant.i_q[0] == pytest.approx(B * lo / (P * psi), rel=1e-3)


def test_energy_balance_over_a_step():
    """Input electrical power = d/dt(stored energy) + copper + friction + load power."""
    plant = PmsmPlant(PP)
    plant.reset()
    e0 = plant.energy()[0]
    acc = {"in": 0.0, "loss": 0.0}
    dt = 2e-6

    def record(pl, va, vb, h):
        # trapezoid-free left-point sums at a small step: error O(dt)
        i_a, i_b, _ = pl.i_abc()
        i_alpha, i_beta = i_a, (i_a + 2 * i_b) / np.sqrt(3)
        acc["in"] += float((va * i_alpha + vb * i_beta)[0]) * h
        acc["loss"] += (
            float((PP.rs_ohm * (pl.i_d**2 + pl.i_q**2) + PP.b_nms_per_rad * pl.omega**2 + 0.3 * pl.omega)[0]) * h
        )

    _dq_voltage_run(plant, 0.0, 60.0, 0.01, dt, t_load=0.3, record=record)
    delta = plant.energy()[0] - e0
    assert acc["in"] == pytest.approx(delta + acc["loss"], rel=2e-3)
    assert delta > 0.1 * acc["in"]  # a real transient, not a trivial balance


def test_batch_drives_step_independently():
    ps = [PP, PP.perturbed(rs_scale=1.5), PP.perturbed(j_scale=2.0)]
    plant = PmsmPlant(ps)
    plant.reset()
    _dq_voltage_run(plant, 0.0, 30.0, 0.005, 10e-6)
    single = PmsmPlant(ps[2])
    single.reset()
    _dq_voltage_run(single, 0.0, 30.0, 0.005, 10e-6)
    assert plant.x[2] == pytest.approx(single.x[0], rel=1e-12)
    assert plant.omega[2] < plant.omega[0]  # twice the inertia accelerates slower


def test_inverter_average_model():
    vdc, td, T = 310.0, 1e-6, 50e-6
    va, vb = inverter_voltages([[0.5], [0.5], [0.5]], [[1.0], [-1.0], [0.0]], vdc, 0.0, T)
    assert (va[0], vb[0]) == (0.0, 0.0)
    # dead time: each conducting phase loses vdc td / T against its current
    va, vb = inverter_voltages([[0.5], [0.5], [0.5]], [[2.0], [-1.0], [-1.0]], vdc, td, T)
    assert va[0] == pytest.approx(-2 / 3 * 2 * vdc * td / T)
    # SVPWM realises the requested vector up to the linear limit vdc/sqrt(3)
    for mag in (10.0, 100.0, vdc / np.sqrt(3) * 0.999):
        for ang in np.linspace(0, 2 * np.pi, 13):
            d = cf.svpwm_minmax(np.array([mag * np.cos(ang)]), np.array([mag * np.sin(ang)]), vdc)
            assert np.all((d >= 0) & (d <= 1))
            va, vb = inverter_voltages(d, np.zeros((3, 1)), vdc, 0.0, T)
            assert va[0] == pytest.approx(mag * np.cos(ang), abs=1e-9)
            assert vb[0] == pytest.approx(mag * np.sin(ang), abs=1e-9)


def test_eso_z2_converges_to_a_constant_disturbance():
    """w' = g iq + h with h constant: z2 -> h, z1 -> w (eq. 15, forward Euler)."""
    g = cf.Gains.of(SPEC)
    ts = 1e-4
    # omega0 = 400 rad/s, fed this period's current (eq. 15 as written: eso_input iq_ref)
    g = dataclasses.replace(g, lambda1=400.0**2, lambda2=800.0, eso_input=ESO_INPUTS.index("iq_ref"))
    eso = cf.Eso(g, ts, 1)
    h, iq, w = -1.2 / PP.j_kgm2, 2.0, 0.0
    for _ in range(2000):
        eso.update(np.array([w]), np.array([iq]))
        w += ts * (g.g * iq + h)
    assert eso.z2[0] == pytest.approx(h, rel=1e-6)
    # z1 lags w by the forward-Euler step of the observer: ~ (g iq + h) Ts / (lambda2 Ts) ...
    assert abs(eso.z1[0] - w) < abs(g.g * iq + h) * ts * 2


def test_conditional_integration_holds_at_the_limit():
    s = np.array([0.0])
    for _ in range(100):
        s, u = cf.conditional_integration(np.array([12.0]), s, np.array([0.5]), 9.7)
    assert s[0] == 0.0 and u[0] == 9.7  # never winds up while clamped
    s, u = cf.conditional_integration(np.array([12.0]), s, np.array([-0.5]), 9.7)
    assert s[0] == -0.5 and u[0] == 9.7  # released at once when the increment points back


def _applied_dq(duty, i_d, i_q, th_e, vdc, td, t_pwm):
    """The inverter's average voltage (dead time: sgn(i) vdc td / T lost per phase), by hand."""
    c, s = np.cos(th_e), np.sin(th_e)
    i_al, i_be = i_d * c - i_q * s, i_d * s + i_q * c
    i_ph = np.stack([i_al, -0.5 * i_al + 0.5 * np.sqrt(3.0) * i_be, -0.5 * i_al - 0.5 * np.sqrt(3.0) * i_be])
    v_ph = vdc * (duty - 0.5) - np.sign(i_ph) * vdc * td / t_pwm
    v_al = (2 * v_ph[0] - v_ph[1] - v_ph[2]) / 3
    v_be = (v_ph[1] - v_ph[2]) / np.sqrt(3.0)
    return v_al * c + v_be * s, -v_al * s + v_be * c


@pytest.mark.parametrize("mode", ["fixed", "float"])
def test_the_trace_records_the_applied_voltage_beside_the_command(mode):
    """v_d_applied, v_q_applied: what the inverter put on the motor over each period, after SVPWM
    limiting and dead time, in the rotor frame at the period's start.  Fixed mode: recomputed by
    hand from the FPGA's compares of the period before and the trace's currents and angle.  Both
    modes: the command is not the applied voltage (one period late, dead time), and the applied
    |v| stays within the inverter's hexagon through the step's current ramp."""
    from firmware_model.build import accept
    from firmware_model.sim import modes, scenario

    sp = load()
    p = accept(sp)
    pp = PlantParams.of(sp)
    tr = modes.run(sp, scenario.load("step"), "rcsmc", mode=mode, params=p)
    vd, vq = tr["v_d_applied"], tr["v_q_applied"]
    assert tr.units["v_d_applied"] == "V" and np.ptp(vq) > 1.0
    if mode == "fixed":
        period = p.coefs["pwm_period"].code
        duty = np.stack([tr[f"fpga.cmp_{k}"] for k in "abc"]) / period
        duty = np.concatenate([np.full((3, 1), 0.5), duty[:, :-1]], axis=1)  # set at the end of a period
        th_e = pp.pole_pairs * np.radians(tr["theta"])
        want_d, want_q = _applied_dq(
            duty, tr["i_d"], tr["i_q"], th_e, pp.vdc_v, pp.dead_time_s, 1 / sp["rates"]["pwm_hz"]
        )
        assert np.max(np.abs(vd - want_d)) < 1e-9 and np.max(np.abs(vq - want_q)) < 1e-9
    assert np.max(np.abs(vq - tr["v_q"])) > 0.1  # the command is not what was applied
    assert np.max(np.hypot(vd, vq)) <= pp.vdc_v * 2 / 3 + 1e-9  # the hexagon's corner
