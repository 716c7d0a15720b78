"""Multirate closed-loop simulator (float reference mode).

The loop owns time: one iteration per PWM period.  At the start of each
period the sensors are sampled (ADC codes of i_a, i_b; encoder count);
every ``velocity_per_current`` current periods the velocity loop runs, every
``position_per_velocity`` velocity periods the position loop runs.  Each
loop's output takes effect at the start of its next period (one period of
computation delay, zero-order hold), as on the hardware: the voltage the
current loop computes in period n is applied by the inverter in period n+1,
the iq reference of velocity step k reaches the current loop at step k+1.

Sensors are the hardware's: the ADC quantises the phase currents (its
span and bits from the spec), the absolute encoder quantises the angle, and
the measured speed is the encoder difference over one velocity period
(plus the scenario's band-limited white noise).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from . import control_float as cf
from .plant import PlantParams, PmsmPlant, inverter_voltages
from .scenario import Scenario
from .spec import Spec
from .trace import Trace

RPM = 2 * np.pi / 60  # rad/s per rpm

#: signal -> unit, in the order they are recorded
SIGNALS = {
    "w_ref": "rpm", "omega": "rpm", "omega_meas": "rpm", "iq_ref": "A", "i_d": "A", "i_q": "A",
    "v_d": "V", "v_q": "V", "t_load": "N*m", "t_e": "N*m", "theta": "deg", "e": "rpm",
    "sigma": "rad/s^2", "s1": "rad/s^2", "eso_z1": "rpm", "eso_z2": "rad/s^2",
}


class _Progress:
    def __init__(self, total: int, enabled: bool, label: str):
        self.total, self.enabled, self.label = total, enabled, label
        self.t0, self.last = time.monotonic(), 0.0

    def __call__(self, n: int) -> None:
        now = time.monotonic()
        if self.enabled and (now - self.last > 0.5 or n == self.total):
            self.last = now
            frac = n / self.total
            bar = "#" * int(30 * frac)
            sys.stderr.write(f"\r{self.label} [{bar:<30s}] {100 * frac:5.1f}%  {now - self.t0:6.1f} s")
            if n == self.total:
                sys.stderr.write("\n")
            sys.stderr.flush()


def _quantise_adc(i, bits: int, full_scale: float):
    """Ideal ADC of a bipolar current: code = round(i / FS * 2**(bits-1)) + mid, clipped."""
    mid = 2 ** (bits - 1)
    return np.clip(np.floor(i / full_scale * mid + 0.5) + mid, 0, 2 ** bits - 1)


def run_float(spec: Spec, scenario: Scenario, controller: str | None = None, batch: int = 1,
              progress: bool = False, gains: cf.Gains | None = None) -> Trace:
    """Simulate ``scenario`` with the float controllers; returns the trace."""
    controller = controller or scenario.controller
    r, sens = spec["rates"], spec["sensors"]
    t_pwm = 1.0 / r["pwm_hz"]
    cur_div = r["pwm_hz"] // r["current_loop_hz"]
    vel_div = r["pwm_hz"] // r["velocity_loop_hz"]
    pos_div = r["pwm_hz"] // r["position_loop_hz"]
    ts_v = 1.0 / r["velocity_loop_hz"]
    gn = gains or cf.Gains.of(spec)
    pp = PlantParams.of(spec).perturbed(scenario.rs_scale, scenario.j_scale, scenario.b_scale)
    plant = PmsmPlant(pp, batch=batch)
    plant.reset()
    cur = cf.CurrentPi(gn, cur_div * t_pwm, batch)
    vel = cf.VELOCITY_CONTROLLERS[controller](gn, ts_v, batch)
    pos = cf.PosPi(gn, 1.0 / r["position_loop_hz"], batch)
    adc_bits, adc_fs = sens["adc_bits"], sens["adc_full_scale_a"]
    adc_lsb = adc_fs / 2 ** (adc_bits - 1)
    enc_lsb = 2 * np.pi / 2 ** sens["encoder_bits"]
    rng = np.random.default_rng(scenario.noise_seed)
    noise_hold = max(1, int(round(r["pwm_hz"] / (2 * scenario.noise_bandwidth_hz))))
    noise = np.zeros(batch)

    n_steps = int(round(scenario.duration_s / t_pwm))
    rec = {name: np.zeros((n_steps, batch)) for name in SIGNALS}
    t_axis = np.arange(n_steps) * t_pwm

    v_alpha_next = np.zeros(batch)
    v_beta_next = np.zeros(batch)
    iq_ref_active = np.zeros(batch)
    iq_ref_next = np.zeros(batch)
    w_ref_active = np.zeros(batch)
    w_ref_next = np.zeros(batch)
    theta_enc_prev = np.zeros(batch)
    omega_meas = np.zeros(batch)
    v_d = np.zeros(batch)
    v_q = np.zeros(batch)
    show = _Progress(n_steps, progress, f"{scenario.name}/{controller}")
    for n in range(n_steps):
        t = n * t_pwm
        # --- sample the sensors ---------------------------------------------
        i_a, i_b, i_c = plant.i_abc()
        i_a_m = (_quantise_adc(i_a, adc_bits, adc_fs) - 2 ** (adc_bits - 1)) * adc_lsb
        i_b_m = (_quantise_adc(i_b, adc_bits, adc_fs) - 2 ** (adc_bits - 1)) * adc_lsb
        theta_enc = np.floor(plant.theta / enc_lsb) * enc_lsb
        # --- position and velocity loops (DSP) --------------------------------
        if n % vel_div == 0:
            iq_ref_active = iq_ref_next
            w_ref_active = w_ref_next
            if n > 0:
                omega_meas = (theta_enc - theta_enc_prev) / ts_v
            theta_enc_prev = theta_enc
            if scenario.noise_std_rpm > 0 and (n // vel_div) % max(1, noise_hold // vel_div) == 0:
                noise = rng.normal(0.0, scenario.noise_std_rpm * RPM, batch)
            w_fb = omega_meas + noise
            if scenario.kind == "position":
                if n % pos_div == 0:
                    w_ref_next = pos.step(np.deg2rad(scenario.reference(t)), theta_enc)
                w_cmd = w_ref_active
            else:
                w_cmd = np.full(batch, scenario.reference(t) * RPM)
                w_ref_active = w_cmd
            iq_ref_next = vel.step(w_cmd, w_fb).copy()
        # --- current loop (FPGA) -------------------------------------------------
        v_alpha, v_beta = v_alpha_next, v_beta_next  # computed last period: applied now
        if n % cur_div == 0:
            th_e = pp.pole_pairs * (theta_enc)
            c, s = np.cos(th_e), np.sin(th_e)
            i_alpha = i_a_m
            i_beta = (i_a_m + 2 * i_b_m) / np.sqrt(3)
            i_d_m = i_alpha * c + i_beta * s
            i_q_m = -i_alpha * s + i_beta * c
            v_d, v_q = cur.step(0.0, iq_ref_active, i_d_m, i_q_m)
            v_alpha_next = v_d * c - v_q * s
            v_beta_next = v_d * s + v_q * c
        duty = cf.svpwm_minmax(v_alpha, v_beta, pp.vdc_v)
        va, vb = inverter_voltages(duty, np.stack([i_a, i_b, i_c]), pp.vdc_v, pp.dead_time_s, pp.t_pwm_s)
        t_load = np.full(batch, scenario.load(t))
        # --- record (values during this period) ---------------------------------
        vs = vel.state()
        rec["w_ref"][n] = w_ref_active / RPM
        rec["omega"][n] = plant.omega / RPM
        rec["omega_meas"][n] = omega_meas / RPM
        rec["iq_ref"][n] = iq_ref_active
        rec["i_d"][n] = plant.i_d
        rec["i_q"][n] = plant.i_q
        rec["v_d"][n] = v_d
        rec["v_q"][n] = v_q
        rec["t_load"][n] = t_load
        rec["t_e"][n] = plant.torque()
        rec["theta"][n] = np.rad2deg(plant.theta)
        rec["e"][n] = vs["e"] / RPM
        rec["sigma"][n] = vs["sigma"]
        rec["s1"][n] = vs["s1"]
        rec["eso_z1"][n] = vs.get("eso_z1", np.zeros(batch)) / RPM
        rec["eso_z2"][n] = vs.get("eso_z2", np.zeros(batch))
        # --- the plant over this period -------------------------------------------
        plant.step(va, vb, t_load, t_pwm)
        show(n + 1)
    sig = {k: (v[:, 0] if batch == 1 else v) for k, v in rec.items()}
    meta = {"mode": "float", "scenario": scenario.name, "controller": controller, "batch": batch,
            "spec": spec.path, "t_pwm_s": t_pwm}
    return Trace(t_axis, sig, dict(SIGNALS), meta)
