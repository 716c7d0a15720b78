"""Float reference controllers, sampled exactly as ``docs/algorithms.md``
says (same order of operations, same anti-windup), in SI units.

They are the yardstick for the bit-true model: the same discrete algorithm
with real numbers instead of codes.  Each controller is a numba-compiled
step function on one drive's state row (so the simulator runs a whole
closed loop compiled), wrapped by a class over a batch of drives with
``reset()``, ``step()`` and ``state()`` (a dict of arrays, for logging).

Units: speeds in mechanical rad/s, currents in A, voltages in V, angles in
mechanical rad, time in s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from firmware_model.spec.schema import ESO_INPUTS, RPM, Spec


@dataclass(frozen=True)
class Gains:
    """The controller constants of a spec, in SI (the paper's symbols)."""

    c0: float
    c1: float
    c2: float
    c3: float
    c4: float
    c5: float
    lambda1: float
    lambda2: float
    alpha: float
    current_kp: float
    current_ki: float
    position_kp: float
    position_ki: float
    g: float  # eq. (12): p psi_f / J, rad/s^2 per A
    i_limit_a: float
    v_limit_v: float  # voltage-circle radius
    w_limit_rad_s: float  # speed-reference limit of the position loop
    ma_len: int
    eso_input: int  # index in ESO_INPUTS: 0 iq_ref, 1 aligned, 2 measured
    current_bw_rad_s: float  # kp/Lq: the closed current loop as a first-order lag (eso_input aligned)

    @staticmethod
    def of(spec: Spec, printed: bool = False) -> Gains:
        """The spec's gains; ``printed``: the source's printed values of the
        ``[gains.paper]`` record instead, where it gives them (the paper
        gives no alpha or position gains: those stay the spec's)."""
        gn, m = spec["gains"], spec["motor"]
        if printed:
            gn = {**gn, **spec["gains_paper"]}
        return Gains(
            gn["c0"],
            gn["c1"],
            gn["c2"],
            gn["c3"],
            gn["c4"],
            gn["c5"],
            gn["lambda1"],
            gn["lambda2"],
            gn["alpha"],
            gn["current_kp"],
            gn["current_ki"],
            gn["position_kp"],
            gn["position_ki"],
            m["pole_pairs"] * m["psi_f_wb"] / m["j_kgm2"],
            spec["inverter"]["current_limit_a"],
            spec["inverter"]["modulation_limit"] * spec["inverter"]["vdc_v"] / np.sqrt(3.0),
            spec["base"]["speed_rpm"] * RPM,
            spec["dsp"]["moving_average_len"],
            ESO_INPUTS.index(spec["dsp"]["eso_input"]),
            gn["current_kp"] / m["lq_h"],
        )

    def velocity_params(self, ts: float) -> np.ndarray:
        return np.array(
            [
                self.c0,
                self.c1,
                self.c2,
                self.c3,
                self.c4,
                self.c5,
                self.lambda1,
                self.lambda2,
                self.alpha,
                self.g,
                self.i_limit_a,
                float(self.ma_len),
                ts,
                float(self.eso_input),
                1.0 - np.exp(-self.current_bw_rad_s * ts),
            ]
        )

    def current_params(self, ts: float) -> np.ndarray:
        return np.array([self.current_kp, self.current_ki, self.v_limit_v, ts])

    def position_params(self, ts: float) -> np.ndarray:
        return np.array([self.position_kp, self.position_ki, self.w_limit_rad_s, ts])


# --- one drive: compiled step functions ---------------------------------------------

KIND = {"rcsmc": 0, "csmc": 1, "pi": 2}
# velocity-state columns (one row per drive); the moving-average history follows
V_S1, V_WPREV, V_HAVE, V_E, V_SIGMA, V_U, V_Z1, V_Z2, V_EU, V_MAPOS, V_HIST = range(11)
VELOCITY_STATE = ("s1", "w_ref_prev", "have_prev", "e", "sigma", "u", "eso_z1", "eso_z2", "eso_u", "ma_pos")


@njit(cache=True)
def _sgn(x):
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


@njit(cache=True)
def _clamp(x, lim):
    return lim if x > lim else (-lim if x < -lim else x)


@njit(cache=True)
def cond_int(others, s_prev, inc, limit):
    """The anti-windup of docs/algorithms.md: drop the increment when the
    unlimited output is beyond ``limit`` and the increment points outward.
    Returns (s_new, u_limited)."""
    u_try = others + s_prev + inc
    s_new = s_prev if (abs(u_try) > limit and _sgn(inc) == _sgn(u_try)) else s_prev + inc
    return s_new, _clamp(others + s_new, limit)


@njit(cache=True)
def eso_update(prm, st, omega, iq_ref, i_q):
    """Eq. (15), forward Euler, driven by the realised current reference (eso_input 0), by
    it one period late through the closed current loop's first-order lag (1: aligned) or by
    the measured current ``i_q`` (2: the current loop's Park output of the currents sampled
    with the encoder angle that closes omega's window)."""
    ts = prm[12]
    x = i_q if prm[13] == 2.0 else (st[V_EU] if prm[13] == 1.0 else iq_ref)
    err = st[V_Z1] - omega
    z1 = st[V_Z1] + ts * (st[V_Z2] - prm[7] * err + prm[9] * x)
    st[V_Z2] = st[V_Z2] - ts * prm[6] * err
    st[V_Z1] = z1
    st[V_EU] += prm[14] * (iq_ref - st[V_EU])


@njit(cache=True)
def velocity_step(kind, prm, st, w_ref, omega, i_q):
    """One velocity-loop step of RCSMC (0), CSMC (1) or PI (2) on the measured speed ``omega``
    and current ``i_q`` (A, the ESO's input when measured); returns iq_ref (A)."""
    c0, c1, c2, c3, c4, c5 = prm[0], prm[1], prm[2], prm[3], prm[4], prm[5]
    alpha, g, ilim, n, ts = prm[8], prm[9], prm[10], int(prm[11]), prm[12]
    e = w_ref - omega
    pos = int(st[V_MAPOS])
    de = (e - st[V_HIST + pos]) / (n * ts)  # Note 4: (e[k] - e[k-N]) / (N Ts)
    st[V_HIST + pos] = e
    st[V_MAPOS] = (pos + 1) % n
    dw_ref = (w_ref - st[V_WPREV]) / ts if st[V_HAVE] else 0.0
    st[V_WPREV] = w_ref
    st[V_HAVE] = 1.0
    if kind == 0:
        term = c0 * _sgn(e) * abs(e) ** alpha
        sigma = term + de
        others, inc = dw_ref + term - st[V_Z2], ts * c1 * _sgn(sigma)
    elif kind == 1:
        sigma = c2 * e + de
        others, inc = dw_ref + c2 * e, ts * c3 * _sgn(sigma)
    else:
        sigma = 0.0
        others, inc = dw_ref + c4 * e, ts * c5 * e
    # the limit is on the current: compare in A (others/g), keep s1 in rad/s^2
    s_new, iq = cond_int(others / g, st[V_S1] / g, inc / g, ilim)
    st[V_S1] = s_new * g
    st[V_E], st[V_SIGMA], st[V_U] = e, sigma, iq
    if kind == 0:
        eso_update(prm, st, omega, iq, i_q)
    return iq


@njit(cache=True)
def position_step(prm, st, theta_ref, theta):
    """Position PI; st = [s, w_ref]; returns the speed reference (rad/s)."""
    e = theta_ref - theta
    st[0], st[1] = cond_int(prm[0] * e, st[0], prm[3] * prm[1] * e, prm[2])
    return st[1]


@njit(cache=True)
def current_step(prm, st, id_ref, iq_ref, i_d, i_q):
    """d/q PI with the voltage-circle limit; st = [s_d, s_q, v_d, v_q]."""
    kp, ki, vl, ts = prm[0], prm[1], prm[2], prm[3]
    e_d, e_q = id_ref - i_d, iq_ref - i_q
    inc_d, inc_q = ts * ki * e_d, ts * ki * e_q
    ud_try, uq_try = kp * e_d + st[0] + inc_d, kp * e_q + st[1] + inc_q
    over = np.hypot(ud_try, uq_try) > vl
    if not (over and _sgn(inc_d) == _sgn(ud_try)):
        st[0] += inc_d
    if not (over and _sgn(inc_q) == _sgn(uq_try)):
        st[1] += inc_q
    v_d, v_q = kp * e_d + st[0], kp * e_q + st[1]
    mag = np.hypot(v_d, v_q)
    if mag > vl:
        v_d, v_q = v_d * vl / mag, v_q * vl / mag
    st[2], st[3] = v_d, v_q
    return v_d, v_q


@njit(cache=True)
def svpwm_one(v_alpha, v_beta, vdc, duty):
    """Duty cycles by min-max (zero-sequence) injection; linear up to
    |v| = vdc/sqrt(3) (the voltage base)."""
    r3 = np.sqrt(3.0) / 2
    va, vb, vc = v_alpha, -0.5 * v_alpha + r3 * v_beta, -0.5 * v_alpha - r3 * v_beta
    off = -(max(va, vb, vc) + min(va, vb, vc)) / 2
    duty[0] = min(1.0, max(0.0, 0.5 + (va + off) / vdc))
    duty[1] = min(1.0, max(0.0, 0.5 + (vb + off) / vdc))
    duty[2] = min(1.0, max(0.0, 0.5 + (vc + off) / vdc))


# --- batch wrappers -------------------------------------------------------------------


def conditional_integration(others, s_prev, inc, limit):
    """Array form of :func:`cond_int` (one element per drive)."""
    out = [
        cond_int(float(o), float(s), float(i), float(limit))
        for o, s, i in zip(np.atleast_1d(others), np.atleast_1d(s_prev), np.atleast_1d(inc))
    ]
    return np.array([o[0] for o in out]), np.array([o[1] for o in out])


@njit(cache=True)
def _velocity_batch(kind, prm, st, w_ref, omega, i_q, out):
    for b in range(st.shape[0]):
        out[b] = velocity_step(kind, prm, st[b], w_ref[b], omega[b], i_q[b])


@njit(cache=True)
def _eso_batch(prm, st, omega, iq_ref, i_q):
    for b in range(st.shape[0]):
        eso_update(prm, st[b], omega[b], iq_ref[b], i_q[b])


class _VelocityController:
    kind = -1

    def __init__(self, g: Gains, ts: float, batch: int):
        self.prm = g.velocity_params(ts)
        self.st = np.zeros((batch, V_HIST + g.ma_len))
        self.batch = batch

    def reset(self):
        self.st[:] = 0.0

    def _row(self, x):
        return np.ascontiguousarray(np.broadcast_to(np.asarray(x, np.float64), (self.batch,)))

    def step(self, w_ref, omega, i_q=0.0):
        out = np.empty(self.batch)
        _velocity_batch(self.kind, self.prm, self.st, self._row(w_ref), self._row(omega), self._row(i_q), out)
        return out

    def state(self):
        return {name: self.st[:, k].copy() for k, name in enumerate(VELOCITY_STATE)}


class Rcsmc(_VelocityController):
    """RCSMC, eqs. (33)-(34): TCSMC plus ESO feed-forward."""

    kind = KIND["rcsmc"]


class Csmc(_VelocityController):
    """CSMC baseline, eq. (48), sliding variable c2 e + e'."""

    kind = KIND["csmc"]


class VelPi(_VelocityController):
    """PI baseline, eq. (49)."""

    kind = KIND["pi"]


VELOCITY_CONTROLLERS = {"rcsmc": Rcsmc, "csmc": Csmc, "pi": VelPi}


class Eso(_VelocityController):
    """The ESO of eq. (15) alone (its columns of the velocity state)."""

    def update(self, omega, iq_ref, i_q=0.0):
        _eso_batch(self.prm, self.st, self._row(omega), self._row(iq_ref), self._row(i_q))

    @property
    def z1(self):
        return self.st[:, V_Z1]

    @property
    def z2(self):
        return self.st[:, V_Z2]


def svpwm_minmax(v_alpha, v_beta, vdc):
    """Array form of :func:`svpwm_one`: duties of shape (3, batch)."""
    va, vb = np.atleast_1d(v_alpha), np.atleast_1d(v_beta)
    d = np.empty((3, len(va)))
    tmp = np.empty(3)
    for k in range(len(va)):
        svpwm_one(float(va[k]), float(vb[k]), float(vdc), tmp)
        d[:, k] = tmp
    return d
