"""A short closed loop of the bit-true outer loop: the fixed-point velocity
controller (``firmware_model.dsp``: mc_rcsmc + mc_eso, mc_csmc or mc_vel_pi)
at the velocity rate, an ideal (or first-order) current loop and the
rigid-rotor mechanics of the float plant's parameters.

One loop, pluggable controller: :func:`run_outer` takes any object with
``reset()``, ``step(w_ref, omega) -> iq_ref`` (SI: rad/s in, A out) and
``state() -> dict`` (SI), so the fixed-point controllers (:class:`FixedVelocity`)
and the float reference (:class:`FloatVelocity`, the step functions of
``control_float``) run in exactly the same loop, and any difference between
the two traces is the controller's.

Model (and what it leaves out, against ``sim.run_float``):

- Position scenarios run the position PI (mc_pos_pi / control_float.
  position_step) every velocity_loop_hz / position_loop_hz velocity periods
  on the encoder angle; its speed reference takes effect at the next velocity
  period, as in sim.py.  Velocity scenarios command the reference directly.
- Timing as sim.py's velocity loop: at the start of velocity period k the
  encoder is sampled, the speed measured, the controller stepped; its
  iq_ref takes effect at the start of period k+1 (one period of computation
  delay, zero-order hold).
- Current loop, ``current=``: "ideal" (the default): i_q = the active
  iq_ref over the whole period, i_d = 0; "lag": i_q follows the active
  iq_ref as the closed-loop response wc/(s + wc) of the spec's
  pole-zero-cancelling current PI (wc = current_kp / Lq = 2 pi 1 kHz), behind
  the same period of delay.  Neither has the voltage limit, the ADC, dead
  time or the current PI's own sampling (sim.run_float has them all).
- Mechanics: J w' = p psi_f i_q - B w - T_L, theta' = w (Ld = Lq, so no
  reluctance torque with i_d = 0), with the current model, integrated EXACTLY
  over each period: the system is linear with held inputs, so one matrix
  exponential (:func:`period_map`) maps [i_q, w, theta, iq_ref, T_L] from the
  start of a period to the next.
- Speed measurement as sim.py: the absolute encoder quantises the angle
  (floor to 2 pi / 2**encoder_bits), the speed is the encoder difference over
  one velocity period (0 at the first sample).  The fixed-point controller
  quantises that speed to ``omega`` codes at its edge (HALF_UP); the float
  controller takes it as is.  No feedback noise (the step scenario has none).

Signals (names and units as sim.SIGNALS where they exist): w_ref, omega,
omega_meas [rpm], iq_ref, i_d, i_q [A], t_load, t_e [N*m], theta [deg],
e [rpm], s1 [rad/s^2], eso_z1 [rpm], eso_z2 [rad/s^2]; one row per velocity
period.  ``sigma`` is not recorded (the bit-true blocks form it exactly but
do not output it).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from firmware_model.control import reference as cf
from firmware_model.dsp import mc_csmc, mc_eso, mc_pos_pi, mc_rcsmc, mc_vel_pi
from firmware_model.mc_fix import to_code, to_real
from firmware_model.plant.drive import PlantParams
from firmware_model.sim import float_loop
from firmware_model.sim.scenario import Scenario
from firmware_model.sim.trace import Trace
from firmware_model.spec.params import Params, default_params
from firmware_model.spec.schema import RPM, Spec

#: recorded signal -> unit: the float loop's signals this loop records, in the same units
SIGNALS = {
    k: float_loop.SIGNALS[k]
    for k in (
        "w_ref",
        "omega",
        "omega_meas",
        "iq_ref",
        "i_d",
        "i_q",
        "t_load",
        "t_e",
        "theta",
        "e",
        "s1",
        "eso_z1",
        "eso_z2",
    )
}

FIXED_BLOCKS = {"rcsmc": mc_rcsmc, "csmc": mc_csmc, "pi": mc_vel_pi}


class FixedVelocity:
    """The bit-true velocity controller ``kind`` (rcsmc | csmc | pi) with SI
    edges: rad/s in (quantised to ``omega`` codes), A out (``iq_ref`` codes
    times I_BASE).  RCSMC runs mc_eso after the controller with the realised
    iq_ref, as docs/algorithms.md orders it."""

    def __init__(self, kind: str, params: Params | None = None):
        p = self.params = params or default_params()
        self.kind = kind
        # mc_rcsmc | mc_csmc | mc_vel_pi: their step()s differ (z2 for rcsmc only), kind decides
        self.ctl: Any = FIXED_BLOCKS[kind](p)
        self.eso = mc_eso(p) if kind == "rcsmc" else None
        self.pos = mc_pos_pi(p)
        self.th_fmt = self.pos.th_fmt
        self.w_base, self.i_base = p.derived.w_base_rad_s, p.derived.i_base_a
        self.ts, self.g = p.derived.ts_velocity_s, p.derived.g
        self.w_fmt, self.iq_fmt = self.ctl.w_fmt, self.ctl.iq_fmt
        self.s1_fmt = self.ctl.s1_fmt
        self.reset()

    def reset(self) -> None:
        self.st = self.ctl.reset(1)
        self.st_eso = self.eso.reset(1) if self.eso else None
        self.st_pos = self.pos.reset(1)
        self._e = 0.0

    def position_step(self, theta_ref: float, theta: float) -> float:
        """mc_pos_pi: rad in (quantised to ``position`` codes, turns), rad/s out."""
        tr = to_code([theta_ref / (2 * math.pi)], self.th_fmt)
        th = to_code([theta / (2 * math.pi)], self.th_fmt)
        w_ref, _ = self.pos.step(self.st_pos, tr, th)
        return float(to_real(w_ref, self.w_fmt)[0]) * self.w_base

    def step(self, w_ref: float, omega: float, i_q: float = 0.0) -> float:
        """``i_q``: the measured current (A; ``i_dq`` codes), the ESO's input when measured."""
        wr = to_code([w_ref / self.w_base], self.w_fmt)
        w = to_code([omega / self.w_base], self.w_fmt)
        self._e = float(to_real(wr - w, self.w_fmt)[0]) * self.w_base
        if self.eso:
            assert self.st_eso is not None  # reset() gives an ESO its state
            iq, _ = self.ctl.step(self.st, wr, w, self.st_eso.z2)
            self.eso.step(self.st_eso, w, iq, to_code([i_q / self.i_base], self.eso.i_fmt))
        else:
            iq, _ = self.ctl.step(self.st, wr, w)
        return float(to_real(iq, self.iq_fmt)[0]) * self.i_base

    def state(self) -> dict[str, float]:
        """e, s1, eso_z1, eso_z2 in the float controller's SI units (rad/s, rad/s^2)."""
        d = {
            "e": self._e,
            "s1": float(to_real(self.st.s1, self.s1_fmt)[0]) * self.i_base * self.g,
            "eso_z1": 0.0,
            "eso_z2": 0.0,
        }
        if self.eso:
            assert self.st_eso is not None  # reset() gives an ESO its state
            d["eso_z1"] = float(to_real(self.st_eso.z1, self.eso.z1_fmt)[0]) * self.w_base
            d["eso_z2"] = float(to_real(self.st_eso.z2, self.eso.z2_fmt)[0]) * self.w_base / self.ts
        return d


class FloatVelocity:
    """The float reference controller (control_float step functions) with
    the same interface as :class:`FixedVelocity`."""

    def __init__(self, kind: str, spec: Spec, gains: cf.Gains | None = None):
        self.kind = kind
        self.ts = 1.0 / spec["rates"]["velocity_loop_hz"]
        gains = gains or cf.Gains.of(spec)
        self.ctl = cf.VELOCITY_CONTROLLERS[kind](gains, self.ts, 1)
        self.prm_pos = gains.position_params(1.0 / spec["rates"]["position_loop_hz"])
        self.st_pos = np.zeros(2)

    def reset(self) -> None:
        self.ctl.reset()
        self.st_pos[:] = 0.0

    def position_step(self, theta_ref: float, theta: float) -> float:
        return float(cf.position_step(self.prm_pos, self.st_pos, theta_ref, theta))

    def step(self, w_ref: float, omega: float, i_q: float = 0.0) -> float:
        return float(self.ctl.step(w_ref, omega, i_q)[0])

    def state(self) -> dict[str, float]:
        s = self.ctl.state()
        return {k: float(s[k][0]) for k in ("e", "s1", "eso_z1", "eso_z2")}


def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of the Taylor series (small,
    well-scaled matrices: the loop's 5x5 period map; relative error ~1e-15)."""
    a = np.asarray(a, dtype=np.float64)
    norm = float(np.abs(a).sum(axis=1).max())
    s = max(0, math.ceil(math.log2(norm)) + 1) if norm > 0.5 else 0
    x = a / 2.0**s
    out, term = np.eye(len(a)), np.eye(len(a))
    for k in range(1, 20):  # |x| <= 1/2: the remainder is below 2**-20 / 20! ~ 4e-25
        term = term @ x / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


#: state columns of the period map: i_q, omega, theta, and the held inputs iq_ref, T_L
X_IQ, X_W, X_TH, X_IQREF, X_TL = range(5)
CURRENT_MODELS = ("ideal", "lag")


def period_map(pp: PlantParams, h: float, current: str = "ideal", wc: float | None = None) -> np.ndarray:
    """The exact map over one period ``h`` of x = [i_q, w, theta, iq_ref, T_L]
    (inputs held): J w' = p psi_f i_q - B w - T_L, theta' = w, and
    ``current`` = "ideal": i_q' = 0 (the loop sets i_q = iq_ref at the start of
    the period), "lag": i_q' = wc (iq_ref - i_q), the closed-loop response of a
    pole-zero-cancelling current PI (wc = kp / Lq)."""
    if current not in CURRENT_MODELS:
        raise ValueError(f"current model {current!r} (known: {', '.join(CURRENT_MODELS)})")
    m = np.zeros((5, 5))
    if current == "lag":
        if wc is None:
            raise ValueError("current model 'lag' needs wc (the closed current loop's bandwidth)")
        m[X_IQ, X_IQ], m[X_IQ, X_IQREF] = -wc, wc
    m[X_W, X_IQ], m[X_W, X_W], m[X_W, X_TL] = (
        pp.kt_nm_per_a / pp.j_kgm2,
        -pp.b_nms_per_rad / pp.j_kgm2,
        -1.0 / pp.j_kgm2,
    )
    m[X_TH, X_W] = 1.0
    return expm(m * h)


def run_outer(spec: Spec, scenario: Scenario, controller, current: str = "ideal") -> Trace:
    """``scenario`` in the outer loop with ``controller`` (``reset/step/state``,
    and ``position_step`` for a position scenario; SI) and the current model ``current`` ("ideal":
    i_q = iq_ref, one period late; "lag": first order at wc = current_kp / Lq
    behind that delay); returns the trace, one row per velocity period."""
    if scenario.noise_std_rpm > 0:
        raise ValueError(f"run_outer: scenario {scenario.name!r} has feedback noise; not modelled here")
    ts = 1.0 / spec["rates"]["velocity_loop_hz"]
    pos_div = spec["rates"]["velocity_loop_hz"] // spec["rates"]["position_loop_hz"]
    is_position = scenario.kind == "position"
    pp = PlantParams.of(spec).perturbed(scenario.rs_scale, scenario.j_scale, scenario.b_scale)
    wc = spec["gains"]["current_kp"] / pp.lq_h
    phi = period_map(pp, ts, current, wc)
    kt = pp.kt_nm_per_a
    enc_lsb = 2 * math.pi / 2 ** spec["sensors"]["encoder_bits"]
    scenario.check(spec)
    n = scenario.periods(spec["rates"]["velocity_loop_hz"], "velocity-loop")
    t = np.arange(n) * ts
    ref = np.deg2rad(scenario.reference(t)) if is_position else scenario.reference(t) * RPM
    load = scenario.load(t).astype(np.float64)
    rec = {k: np.zeros(n) for k in SIGNALS}
    w_active = w_next = 0.0
    controller.reset()
    x = np.zeros(5)
    iq_next = 0.0
    enc_prev = w_meas = 0.0
    for k in range(n):
        i_meas = x[X_IQ]  # the current sampled at t_k, before the new reference acts
        x[X_IQREF] = iq_next  # last step's output takes effect now
        if current == "ideal":
            x[X_IQ] = iq_next
        x[X_TL] = load[k]
        theta = x[X_TH]
        enc = math.floor(theta / enc_lsb) * enc_lsb
        if k > 0:
            w_meas = (enc - enc_prev) / ts
        enc_prev = enc
        if is_position:  # as sim.py: the position output takes effect at the next velocity step
            w_active = w_next
            if k % pos_div == 0:
                w_next = controller.position_step(float(ref[k]), enc)
        else:
            w_active = float(ref[k])
        iq_next = controller.step(w_active, w_meas, i_meas)
        st = controller.state()
        for name, v in (
            ("w_ref", w_active / RPM),
            ("omega", x[X_W] / RPM),
            ("omega_meas", w_meas / RPM),
            ("iq_ref", x[X_IQREF]),
            ("i_d", 0.0),
            ("i_q", x[X_IQ]),
            ("t_load", load[k]),
            ("t_e", kt * x[X_IQ]),
            ("theta", math.degrees(theta)),
            ("e", st["e"] / RPM),
            ("s1", st["s1"]),
            ("eso_z1", st["eso_z1"] / RPM),
            ("eso_z2", st["eso_z2"]),
        ):
            rec[name][k] = v
        x = phi @ x
    meta = {
        "mode": "outer_loop",
        "scenario": scenario.name,
        "controller": getattr(controller, "kind", "?"),
        "implementation": type(controller).__name__,
        "batch": 1,
        "spec": spec.path,
        "ts_velocity_s": ts,
        "current_model": current,
        "current_loop": (
            "ideal: i_q = iq_ref, one period of delay"
            if current == "ideal"
            else f"first-order lag wc = {wc:.6g} rad/s behind one period of delay"
        ),
        "mechanics": "rigid rotor, exact per period",
    }
    return Trace(t, rec, dict(SIGNALS), meta)


def run_fixed(spec: Spec, scenario: Scenario, kind: str, current: str = "ideal", params: Params | None = None) -> Trace:
    """The bit-true velocity controller ``kind`` in :func:`run_outer`."""
    return run_outer(spec, scenario, FixedVelocity(kind, params), current)


def run_float_outer(
    spec: Spec, scenario: Scenario, kind: str, current: str = "ideal", gains: cf.Gains | None = None
) -> Trace:
    """The float velocity controller ``kind`` in the same loop."""
    return run_outer(spec, scenario, FloatVelocity(kind, spec, gains), current)
