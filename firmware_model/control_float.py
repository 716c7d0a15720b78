"""Float reference controllers, sampled exactly as ``docs/algorithms.md``
says (same order of operations, same anti-windup), in SI units.

They are the yardstick for the bit-true model: the same discrete algorithm
with real numbers instead of codes.  Every controller works on a batch of
drives (state arrays of shape (batch,)), has ``reset()`` and ``step()``, and
exposes its state as ``state()`` (a dict of arrays) for logging.

Units: speeds in mechanical rad/s, currents in A, voltages in V, angles in
mechanical rad, time in s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .spec import Spec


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

    @staticmethod
    def of(spec: Spec) -> "Gains":
        gn, m = spec["gains"], spec["motor"]
        return Gains(
            gn["c0"], gn["c1"], gn["c2"], gn["c3"], gn["c4"], gn["c5"], gn["lambda1"], gn["lambda2"],
            gn["alpha"], gn["current_kp"], gn["current_ki"], gn["position_kp"], gn["position_ki"],
            m["pole_pairs"] * m["psi_f_wb"] / m["j_kgm2"], spec["inverter"]["current_limit_a"],
            spec["inverter"]["modulation_limit"] * spec["inverter"]["vdc_v"] / np.sqrt(3.0),
            spec["base"]["speed_rpm"] * 2 * np.pi / 60, spec["dsp"]["moving_average_len"])


def _sgn(x):
    return np.sign(x)


def conditional_integration(others, s_prev, inc, limit):
    """The anti-windup of docs/algorithms.md: drop the increment when the
    unlimited output is beyond ``limit`` and the increment points outward.
    Returns (s_new, u_limited)."""
    u_try = others + s_prev + inc
    hold = (np.abs(u_try) > limit) & (_sgn(inc) == _sgn(u_try))
    s_new = np.where(hold, s_prev, s_prev + inc)
    return s_new, np.clip(others + s_new, -limit, limit)


class MaDeriv:
    """Moving-average derivative of Note 4: (e[k] - e[k-N]) / (N Ts)."""

    def __init__(self, n: int, ts: float, batch: int):
        self.n, self.ts, self.batch = n, ts, batch
        self.reset()

    def reset(self):
        self.hist = np.zeros((self.n, self.batch))
        self.pos = 0

    def step(self, e):
        old = self.hist[self.pos].copy()
        self.hist[self.pos] = e
        self.pos = (self.pos + 1) % self.n
        return (e - old) / (self.n * self.ts)


class Eso:
    """Extended state observer, eq. (15), forward Euler at Ts."""

    def __init__(self, g: Gains, ts: float, batch: int):
        self.gn, self.ts, self.batch = g, ts, batch
        self.reset()

    def reset(self):
        self.z1 = np.zeros(self.batch)
        self.z2 = np.zeros(self.batch)

    def update(self, omega, iq_ref):
        """Advance with the measured speed and the realised current reference."""
        err = self.z1 - omega
        z1 = self.z1 + self.ts * (self.z2 - self.gn.lambda2 * err + self.gn.g * iq_ref)
        self.z2 = self.z2 - self.ts * self.gn.lambda1 * err
        self.z1 = z1

    def state(self):
        return {"eso_z1": self.z1.copy(), "eso_z2": self.z2.copy()}


class _VelocityBase:
    """Shared parts of the three velocity controllers: error, its moving-
    average derivative, the reference feed-forward and the switching integral."""

    def __init__(self, g: Gains, ts: float, batch: int):
        self.gn, self.ts, self.batch = g, ts, batch
        self.deriv = MaDeriv(g.ma_len, ts, batch)
        self.reset()

    def reset(self):
        self.deriv.reset()
        self.s1 = np.zeros(self.batch)
        self.w_ref_prev = None
        self.e = np.zeros(self.batch)
        self.sigma = np.zeros(self.batch)
        self.u = np.zeros(self.batch)

    def _common(self, w_ref, omega):
        w_ref = np.broadcast_to(np.asarray(w_ref, dtype=np.float64), (self.batch,))
        e = w_ref - omega
        de = self.deriv.step(e)
        prev = w_ref if self.w_ref_prev is None else self.w_ref_prev
        dw_ref = (w_ref - prev) / self.ts
        self.w_ref_prev = w_ref.copy()
        self.e = e
        return e, de, dw_ref

    def _finish(self, others_acc, inc_acc):
        """``others_acc``/``inc_acc`` in rad/s^2; output in A."""
        g = self.gn.g
        s_new, iq = conditional_integration(others_acc / g, self.s1 / g, inc_acc / g, self.gn.i_limit_a)
        self.s1 = s_new * g
        self.u = iq
        return iq

    def state(self):
        return {"e": self.e.copy(), "sigma": self.sigma.copy(), "s1": self.s1.copy()}


class Rcsmc(_VelocityBase):
    """RCSMC, eqs. (33)-(34): TCSMC plus ESO feed-forward."""

    def __init__(self, g: Gains, ts: float, batch: int):
        self.eso = Eso(g, ts, batch)
        super().__init__(g, ts, batch)

    def reset(self):
        super().reset()
        self.eso.reset()

    def step(self, w_ref, omega):
        e, de, dw_ref = self._common(w_ref, omega)
        term = self.gn.c0 * _sgn(e) * np.abs(e) ** self.gn.alpha
        self.sigma = term + de
        iq = self._finish(dw_ref + term - self.eso.z2, self.ts * self.gn.c1 * _sgn(self.sigma))
        self.eso.update(omega, iq)
        return iq

    def state(self):
        return {**super().state(), **self.eso.state()}


class Csmc(_VelocityBase):
    """CSMC baseline, eq. (48), sliding variable c2 e + e'."""

    def step(self, w_ref, omega):
        e, de, dw_ref = self._common(w_ref, omega)
        self.sigma = self.gn.c2 * e + de
        return self._finish(dw_ref + self.gn.c2 * e, self.ts * self.gn.c3 * _sgn(self.sigma))


class VelPi(_VelocityBase):
    """PI baseline, eq. (49)."""

    def step(self, w_ref, omega):
        e, _de, dw_ref = self._common(w_ref, omega)
        self.sigma = np.zeros(self.batch)
        return self._finish(dw_ref + self.gn.c4 * e, self.ts * self.gn.c5 * e)


VELOCITY_CONTROLLERS = {"rcsmc": Rcsmc, "csmc": Csmc, "pi": VelPi}


class PosPi:
    """Position PI: mechanical rad -> speed reference rad/s, limited."""

    def __init__(self, g: Gains, ts: float, batch: int):
        self.gn, self.ts, self.batch = g, ts, batch
        self.reset()

    def reset(self):
        self.s = np.zeros(self.batch)
        self.w_ref = np.zeros(self.batch)

    def step(self, theta_ref, theta):
        e = theta_ref - theta
        self.s, self.w_ref = conditional_integration(self.gn.position_kp * e, self.s,
                                                     self.ts * self.gn.position_ki * e, self.gn.w_limit_rad_s)
        return self.w_ref

    def state(self):
        return {"pos_s": self.s.copy(), "w_ref": self.w_ref.copy()}


class CurrentPi:
    """d and q current PI with the voltage-circle limit; conditional
    integration per axis on the realised (limited) vector."""

    def __init__(self, g: Gains, ts: float, batch: int):
        self.gn, self.ts, self.batch = g, ts, batch
        self.reset()

    def reset(self):
        self.s_d = np.zeros(self.batch)
        self.s_q = np.zeros(self.batch)
        self.v_d = np.zeros(self.batch)
        self.v_q = np.zeros(self.batch)

    def step(self, id_ref, iq_ref, i_d, i_q):
        kp, ki, vl = self.gn.current_kp, self.gn.current_ki, self.gn.v_limit_v
        e_d, e_q = id_ref - i_d, iq_ref - i_q
        inc_d, inc_q = self.ts * ki * e_d, self.ts * ki * e_q
        ud_try, uq_try = kp * e_d + self.s_d + inc_d, kp * e_q + self.s_q + inc_q
        over = np.hypot(ud_try, uq_try) > vl
        self.s_d = np.where(over & (_sgn(inc_d) == _sgn(ud_try)), self.s_d, self.s_d + inc_d)
        self.s_q = np.where(over & (_sgn(inc_q) == _sgn(uq_try)), self.s_q, self.s_q + inc_q)
        v_d, v_q = kp * e_d + self.s_d, kp * e_q + self.s_q
        mag = np.hypot(v_d, v_q)
        scale = np.where(mag > vl, vl / np.maximum(mag, 1e-300), 1.0)
        self.v_d, self.v_q = v_d * scale, v_q * scale
        return self.v_d, self.v_q

    def state(self):
        return {"cur_s_d": self.s_d.copy(), "cur_s_q": self.s_q.copy(), "v_d": self.v_d.copy(),
                "v_q": self.v_q.copy()}


def svpwm_minmax(v_alpha, v_beta, vdc):
    """Duty cycles by min-max (zero-sequence) injection; linear up to
    |v| = vdc/sqrt(3) (the voltage base)."""
    v_a = v_alpha
    v_b = -0.5 * v_alpha + (np.sqrt(3) / 2) * v_beta
    v_c = -0.5 * v_alpha - (np.sqrt(3) / 2) * v_beta
    v = np.stack([v_a, v_b, v_c])
    off = -(v.max(axis=0) + v.min(axis=0)) / 2
    return np.clip(0.5 + (v + off) / vdc, 0.0, 1.0)
