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
(plus the scenario's band-limited white noise, sampled and held at twice
its bandwidth).

``continuous=True`` is the near-continuous-time reference used to test how
the paper simulated (docs/paper_gains.md): ideal sensors (no ADC or encoder
quantisation; the velocity feedback is the true speed plus the scenario's
noise), no dead time, and every loop -- PWM average, current, velocity,
position -- at one high rate (``CONTINUOUS_HZ``, or ``rates=``).  The loop
structure is unchanged (zero-order hold and one period of computation delay,
now a few nanoseconds).  Rates given by ``rates=`` bypass the spec's FPGA-clock
validation (they need only integer ratios), so a spec keeps its hardware
rates; the trace records every ``record_div``-th period (by default a record
rate of at most ``RECORD_MAX_HZ``) so a 10^8 Hz run does not store 10^8 rows.

The whole loop -- plant, inverter, sensors, controllers -- is one compiled
kernel stepping a batch of drives; the controllers are the step functions
of ``control_float`` and the plant's RK4 of ``plant``, so there is one
implementation of each.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace

import numpy as np
from numba import njit, prange

from firmware_model.compiled.numba_cache import drop_stale
from firmware_model.control import reference as cf
from firmware_model.plant import drive as plant_drive
from firmware_model.plant.drive import (
    P_POLES,
    PlantParams,
    adc_code,
    dq_of,
    drive_plants,
    encoder_turns,
    inverter_one,
    phase_currents,
    plant_rows,
    rk4_one,
)
from firmware_model.sim.scenario import Scenario
from firmware_model.sim.trace import Trace
from firmware_model.spec.schema import RPM, Spec

#: loop rate of the near-continuous mode: the paper's current PI has
#: kp*Ts/L = 0.29 there (one period of delay needs < 1), its c2*Ts = 1.5e-3
CONTINUOUS_HZ = 200_000_000
#: default ceiling of the record rate (one record every record_div periods)
RECORD_MAX_HZ = 1_000_000
RATE_KEYS = ("pwm_hz", "current_loop_hz", "velocity_loop_hz", "position_loop_hz")

#: recorded signal -> unit (the kernel's record columns, in this order)
SIGNALS = {
    "w_ref": "rpm",
    "omega": "rpm",
    "omega_meas": "rpm",
    "iq_ref": "A",
    "i_d": "A",
    "i_q": "A",
    "v_d": "V",
    "v_q": "V",
    "t_load": "N*m",
    "t_e": "N*m",
    "theta": "deg",
    "e": "rpm",
    "sigma": "rad/s^2",
    "s1": "rad/s^2",
    "eso_z1": "rpm",
    "eso_z2": "rad/s^2",
    # the voltage the inverter applied over the period (after SVPWM limiting and dead time), in
    # the rotor frame at the period's start: beside v_d, v_q, the current PI's commands
    "v_d_applied": "V",
    "v_q_applied": "V",
}
N_SIG = len(SIGNALS)


@njit(cache=True)
def _adc(i, bits, full_scale):
    """The ADC's reading of ``i`` in amperes (plant.adc_code back to current)."""
    mid = 2.0 ** (bits - 1)
    return (adc_code(i, bits, full_scale) - mid) * full_scale / mid


def _kernel_py(
    n0,
    n1,
    kind,
    is_position,
    ref,
    load,
    noise,
    noise_hold,
    div,
    sens,
    prm_v,
    prm_i,
    prm_p,
    prm_plant,
    inv,
    substeps,
    x,
    st_v,
    st_i,
    st_p,
    io,
    rec,
):
    """Periods n0..n1-1 for every drive.  ``io`` holds each drive's loop
    registers between calls: [v_alpha_next, v_beta_next, iq_active, iq_next,
    w_active, w_next, theta_enc_prev, omega_meas, noise].  ``div`` =
    [current, velocity, position, record] divisors of the PWM rate;
    ``sens[4]`` = 1 for ideal sensors (true currents, angle and speed).
    ``ref`` and ``load`` are (periods, 1) -- one column for every drive -- or
    (periods, batch), a column per drive (the axes of an arm); ``prm_v``,
    ``prm_i`` and ``prm_p`` are (1, k) or one row per drive likewise."""
    cur_div, vel_div, pos_div, rec_div = div[0], div[1], div[2], div[3]
    adc_bits, adc_fs, enc_lsb, ts_v = sens[0], sens[1], sens[2], sens[3]
    ideal = sens[4] != 0.0
    vdc, dead, t_pwm = inv[0], inv[1], inv[2]
    r3 = np.sqrt(3.0)
    for b in prange(x.shape[0]):  # drives are independent: one core each
        duty = np.empty(3)
        c = s = i_d_m = i_q_m = 0.0  # set in the first period (a current-loop period)
        xs, reg = x[b], io[b]
        p = prm_plant[b, P_POLES]
        # a parfor index compiled in a pool worker can be uint64, and min(uint64, int64) or
        # (uint64 if .. else 0) types as a float64, no index: the row and column as int64
        d = np.int64(b)
        col = d if ref.shape[1] > 1 else 0  # this drive's reference and load column
        pv, pi_, pp_ = (
            prm_v[min(d, prm_v.shape[0] - 1)],
            prm_i[min(d, prm_i.shape[0] - 1)],
            prm_p[min(d, prm_p.shape[0] - 1)],
        )
        for n in range(n0, n1):
            # --- sample the sensors ---------------------------------------------
            i_a, i_b, i_c = phase_currents(xs[0], xs[1], p * xs[3])
            if ideal:
                i_a_m, i_b_m, theta_enc = i_a, i_b, xs[3]
            else:
                i_a_m, i_b_m = _adc(i_a, adc_bits, adc_fs), _adc(i_b, adc_bits, adc_fs)
                theta_enc = encoder_turns(xs[3], enc_lsb) * enc_lsb
            if n % cur_div == 0:  # the current loop's Clarke and Park of this period's samples
                th_e = p * theta_enc
                c, s = np.cos(th_e), np.sin(th_e)
                i_alpha = i_a_m
                i_beta = (i_a_m + 2.0 * i_b_m) / r3
                i_d_m, i_q_m = i_alpha * c + i_beta * s, -i_alpha * s + i_beta * c
            # --- position and velocity loops (DSP) --------------------------------
            if n % vel_div == 0:
                reg[2], reg[4] = reg[3], reg[5]  # last step's outputs take effect now
                if ideal:
                    reg[7] = xs[2]
                elif n > 0:
                    reg[7] = (theta_enc - reg[6]) / ts_v
                reg[6] = theta_enc
                k = n // vel_div
                if k % noise_hold == 0:
                    reg[8] = noise[k // noise_hold, b]
                if is_position:
                    if n % pos_div == 0:
                        reg[5] = cf.position_step(pp_, st_p[b], ref[n, col], theta_enc)
                    w_cmd = reg[4]
                else:
                    w_cmd = ref[n, col]
                    reg[4] = w_cmd
                # the current loop's Park output of this period (a velocity period starts a
                # current period): the measured i_q, sampled with the angle that closes omega's window
                reg[3] = cf.velocity_step(kind, pv, st_v[b], w_cmd, reg[7] + reg[8], i_q_m)
            # --- current loop (FPGA) -------------------------------------------------
            v_alpha, v_beta = reg[0], reg[1]  # computed last period: applied now
            if n % cur_div == 0:
                v_d, v_q = cf.current_step(pi_, st_i[b], 0.0, reg[2], i_d_m, i_q_m)
                reg[0] = v_d * c - v_q * s
                reg[1] = v_d * s + v_q * c
            cf.svpwm_one(v_alpha, v_beta, vdc, duty)
            va, vb = inverter_one(duty, i_a, i_b, i_c, vdc, dead, t_pwm)
            tl = load[n, col]
            # --- record (values during this period) ---------------------------------
            if n % rec_div != 0:
                rk4_one(xs, va, vb, tl, t_pwm / substeps, substeps, prm_plant[b])
                continue
            r = rec[b, n // rec_div]
            r[0] = reg[4] / RPM
            r[1] = xs[2] / RPM
            r[2] = reg[7] / RPM
            r[3] = reg[2]
            r[4], r[5] = xs[0], xs[1]
            r[6], r[7] = st_i[b, 2], st_i[b, 3]
            r[8] = tl
            r[9] = p * (prm_plant[b, 4] * xs[1] + (prm_plant[b, 1] - prm_plant[b, 2]) * xs[0] * xs[1])
            r[10] = xs[3] * 180.0 / np.pi
            r[11] = st_v[b, cf.V_E] / RPM
            r[12], r[13] = st_v[b, cf.V_SIGMA], st_v[b, cf.V_S1]
            r[14] = st_v[b, cf.V_Z1] / RPM
            r[15] = st_v[b, cf.V_Z2]
            r[16], r[17] = dq_of(va, vb, p * xs[3])
            # --- the plant over this period -------------------------------------------
            rk4_one(xs, va, vb, tl, t_pwm / substeps, substeps, prm_plant[b])


# one loop, compiled twice: serially (a thread pool costs more than it saves for
# a few drives) and across the cores for batches
_kernel = njit(cache=True)(_kernel_py)
_kernel_parallel = njit(cache=True, parallel=True)(_kernel_py)
# the loop runs the controllers and the plant of other files, which numba's cache does not watch
drop_stale(_kernel_py, (cf.__file__, plant_drive.__file__))
PARALLEL_FROM = 16


def _progress(label: str, frac: float, t0: float) -> None:
    bar = "#" * int(30 * frac)
    sys.stderr.write(f"\r{label} [{bar:<30s}] {100 * frac:5.1f}%  {time.monotonic() - t0:6.1f} s")
    if frac >= 1.0:
        sys.stderr.write("\n")
    sys.stderr.flush()


def feedback_noise(
    scenario: Scenario, velocity_hz: int, n_velocity: int, batch: int, first: int = 0
) -> tuple[np.ndarray, int]:
    """The scenario's band-limited white noise on the velocity feedback (rad/s):
    Gaussian samples ``(n, batch)``, each held for the returned number of
    velocity periods (the same samples at the same times whatever the rates,
    for one seed and band).  The columns are drives ``first .. first + batch - 1`` of one
    draw, so a batch split into parts sees the noise of the whole."""
    hold = max(1, int(round(velocity_hz / (2 * scenario.noise_bandwidth_hz))))
    n_noise = n_velocity // hold + 2
    rng = np.random.default_rng(scenario.noise_seed)
    if scenario.noise_std_rpm > 0:
        return np.ascontiguousarray(
            rng.normal(0.0, scenario.noise_std_rpm * RPM, (n_noise, first + batch))[:, first:]
        ), hold
    return np.zeros((n_noise, batch)), hold


def loop_rates(spec: Spec, continuous: bool = False, rates: dict | None = None) -> dict[str, int]:
    """The four loop rates a run uses: the spec's, or all ``CONTINUOUS_HZ``
    when ``continuous``, each overridden by ``rates`` (keys ``RATE_KEYS``).
    Each slower loop must be an integer divisor of the faster one; the
    FPGA-clock rule of the spec is not applied (the rates of a
    near-continuous run are no hardware's)."""
    base = {k: CONTINUOUS_HZ for k in RATE_KEYS} if continuous else {k: spec["rates"][k] for k in RATE_KEYS}
    for k, v in (rates or {}).items():
        if k not in RATE_KEYS:
            raise ValueError(f"unknown rate {k!r} (known: {', '.join(RATE_KEYS)})")
        base[k] = int(v)
    chain = [base[k] for k in RATE_KEYS]
    for (kf, f), (ks, sl) in zip(zip(RATE_KEYS, chain), zip(RATE_KEYS[1:], chain[1:])):
        if sl <= 0 or f % sl:
            raise ValueError(f"{ks} = {sl} Hz is not an integer divisor of {kf} = {f} Hz")
    return base


def run_float(
    spec: Spec,
    scenario: Scenario,
    controller: str | None = None,
    batch: int = 1,
    progress: bool = False,
    gains: cf.Gains | None = None,
    substeps: int | None = None,
    continuous: bool = False,
    rates: dict | None = None,
    record_div: int | None = None,
    first: int = 0,
) -> Trace:
    """Simulate ``scenario`` with the float controllers; returns the trace
    (signals of shape (n,) for one drive, (n, batch) for a batch; ``first``: the batch is
    drives ``first ..`` of a larger one, :meth:`~firmware_model.sim.trace.Trace.concat`).

    ``continuous``: ideal sensors, no dead time, all loops at
    ``CONTINUOUS_HZ`` (see the module doc); ``rates`` overrides any of the
    four loop rates (``RATE_KEYS``); ``record_div`` records every n-th PWM
    period (default: every period up to ``RECORD_MAX_HZ``); ``substeps``:
    RK4 steps per PWM period (default 1: see ``plant``'s module doc)."""
    controller = controller or scenario.controller
    r, sens = loop_rates(spec, continuous, rates), spec["sensors"]
    t_pwm = 1.0 / r["pwm_hz"]
    substeps = substeps or 1
    rec_div = int(record_div) if record_div else max(1, r["pwm_hz"] // RECORD_MAX_HZ)
    vel_div = r["pwm_hz"] // r["velocity_loop_hz"]
    div = np.array([r["pwm_hz"] // r["current_loop_hz"], vel_div, r["pwm_hz"] // r["position_loop_hz"], rec_div])
    ts_v = 1.0 / r["velocity_loop_hz"]
    gn = gains or cf.Gains.of(spec)
    pp0 = PlantParams.of(spec)  # each drive's: the scenario's scales and spreads (drive_plants)
    pp = pp0.perturbed(scenario.rs_scale, scenario.j_scale, scenario.b_scale)
    if continuous:
        pp0, pp = replace(pp0, dead_time_s=0.0), replace(pp, dead_time_s=0.0)
    if not continuous:  # (the near-continuous loop runs far above the spec's PWM rate)
        scenario.check(spec)
    n_steps = scenario.periods(r["pwm_hz"])
    t_axis = np.arange(n_steps) * t_pwm
    if scenario.kind == "position":
        ref = np.deg2rad(scenario.reference(t_axis))
    else:
        ref = scenario.reference(t_axis) * RPM
    load = scenario.load(t_axis).astype(np.float64)
    noise, noise_hold = feedback_noise(scenario, r["velocity_loop_hz"], n_steps // vel_div, batch, first)
    sensors = np.array(
        [
            sens["adc_bits"],
            sens["adc_full_scale_a"],
            2 * np.pi / 2 ** sens["encoder_bits"],
            ts_v,
            1.0 if continuous else 0.0,
        ]
    )
    inv = np.array([pp.vdc_v, pp.dead_time_s, t_pwm])
    x = np.zeros((batch, 4))
    st_v = np.zeros((batch, cf.V_HIST + gn.ma_len))
    st_i = np.zeros((batch, 4))
    st_p = np.zeros((batch, 2))
    io = np.zeros((batch, 9))
    n_rec = (n_steps + rec_div - 1) // rec_div
    rec = np.zeros((batch, n_rec, N_SIG))  # one drive's periods contiguous
    args = (
        cf.KIND[controller],
        scenario.kind == "position",
        ref[:, None],
        load[:, None],
        noise,
        noise_hold,
        div,
        sensors,
        gn.velocity_params(ts_v)[None, :],
        gn.current_params(div[0] * t_pwm)[None, :],
        gn.position_params(div[2] * t_pwm)[None, :],
        plant_rows(drive_plants(pp0, scenario, batch, first)),
        inv,
        substeps,
        x,
        st_v,
        st_i,
        st_p,
        io,
        rec,
    )
    label, t0 = f"{scenario.name}/{controller}", time.monotonic()
    chunk = max(1, n_steps // 50) if progress else n_steps
    for n0 in range(0, n_steps, chunk):
        (_kernel_parallel if batch >= PARALLEL_FROM else _kernel)(n0, min(n_steps, n0 + chunk), *args)
        if progress:
            _progress(label, min(n_steps, n0 + chunk) / n_steps, t0)
    # views into the record (no copy: a batch's copy cost a quarter of the run)
    sig = {name: (rec[0, :, k] if batch == 1 else rec[:, :, k].T) for k, name in enumerate(SIGNALS)}
    meta = {
        "mode": "continuous" if continuous else "float",
        "scenario": scenario.name,
        "controller": controller,
        "batch": batch,
        "spec": spec.path,
        "t_pwm_s": t_pwm,
        "rates_hz": dict(r),
        "record_div": rec_div,
    }
    if first:
        meta["first"] = first
    if scenario.spread:
        meta["plant_scales"] = {k: v.tolist() for k, v in scenario.plant_scales(batch, first).items()}
    return Trace(t_axis[::rec_div].copy(), sig, dict(SIGNALS), meta)
