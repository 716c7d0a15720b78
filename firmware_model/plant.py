"""Float plant: the paper's dq PMSM (eq. 8, Ld may differ from Lq) with
viscous friction and a load torque, behind an average-model inverter.

Float only: this module never imports the fixed-point code (the plant is
the same for every firmware mode, so loops stay comparable).  Every state is
a float64 array over a batch of drives (Monte Carlo, six axes), stepped
together.

Integration: classical RK4 with ``substeps`` steps per PWM period (default
4: h = 12.5 us at 20 kHz, against an electrical time constant L/R ~ 3 ms
and an electrical period of 2.5 ms at 6000 rpm with 4 pole pairs, so
|lambda h| < 0.07 and the RK4 error per period is ~1e-9 relative).  The
voltage held by the inverter is constant in the stationary frame over the
period; the rotor turns within it, so the dq voltage is re-transformed at
every RK stage.  Exact discretisation would need a matrix exponential per
speed; RK4 is simpler, vectorises, and its error is far below the ADC LSB.

Units: SI (A, V, rad/s mechanical, rad mechanical, N*m).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from .spec import Spec


@dataclass(frozen=True)
class PlantParams:
    """Motor, load and inverter constants (SI)."""

    pole_pairs: int
    rs_ohm: float
    ld_h: float
    lq_h: float
    psi_f_wb: float
    j_kgm2: float
    b_nms_per_rad: float
    vdc_v: float
    dead_time_s: float
    t_pwm_s: float

    @staticmethod
    def of(spec: Spec) -> "PlantParams":
        m, inv = spec["motor"], spec["inverter"]
        return PlantParams(m["pole_pairs"], m["rs_ohm"], m["ld_h"], m["lq_h"], m["psi_f_wb"], m["j_kgm2"],
                           m["b_nms_per_rad"], inv["vdc_v"], inv["dead_time_s"], 1.0 / spec["rates"]["pwm_hz"])

    def perturbed(self, rs_scale: float = 1.0, j_scale: float = 1.0, b_scale: float = 1.0) -> "PlantParams":
        """Parameter perturbation for robustness runs (Rs drift, J and B mismatch)."""
        return replace(self, rs_ohm=self.rs_ohm * rs_scale, j_kgm2=self.j_kgm2 * j_scale,
                       b_nms_per_rad=self.b_nms_per_rad * b_scale)

    @property
    def kt_nm_per_a(self) -> float:
        """Torque constant of the paper's eq. (5) with id = 0: p * psi_f."""
        return self.pole_pairs * self.psi_f_wb


# state columns
I_D, I_Q, OMEGA, THETA = 0, 1, 2, 3


@njit(cache=True)
def _deriv(x, v_alpha, v_beta, t_load, p, ld, lq, rs, psi, j, b, out):
    for n in range(x.shape[0]):
        i_d, i_q, w, th = x[n, 0], x[n, 1], x[n, 2], x[n, 3]
        th_e = p[n] * th
        c, s = np.cos(th_e), np.sin(th_e)
        u_d = v_alpha[n] * c + v_beta[n] * s
        u_q = -v_alpha[n] * s + v_beta[n] * c
        w_e = p[n] * w
        out[n, 0] = (u_d - rs[n] * i_d + w_e * lq[n] * i_q) / ld[n]
        out[n, 1] = (u_q - rs[n] * i_q - w_e * ld[n] * i_d - w_e * psi[n]) / lq[n]
        t_e = p[n] * (psi[n] * i_q + (ld[n] - lq[n]) * i_d * i_q)
        out[n, 2] = (t_e - b[n] * w - t_load[n]) / j[n]
        out[n, 3] = w


@njit(cache=True)
def _rk4(x, v_alpha, v_beta, t_load, h, steps, p, ld, lq, rs, psi, j, b):
    k1 = np.empty_like(x)
    k2 = np.empty_like(x)
    k3 = np.empty_like(x)
    k4 = np.empty_like(x)
    tmp = np.empty_like(x)
    for _ in range(steps):
        _deriv(x, v_alpha, v_beta, t_load, p, ld, lq, rs, psi, j, b, k1)
        tmp[:] = x + 0.5 * h * k1
        _deriv(tmp, v_alpha, v_beta, t_load, p, ld, lq, rs, psi, j, b, k2)
        tmp[:] = x + 0.5 * h * k2
        _deriv(tmp, v_alpha, v_beta, t_load, p, ld, lq, rs, psi, j, b, k3)
        tmp[:] = x + h * k3
        _deriv(tmp, v_alpha, v_beta, t_load, p, ld, lq, rs, psi, j, b, k4)
        x += (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class PmsmPlant:
    """A batch of PMSMs (eq. 8) with their mechanics.

    Parameters
    ----------
    params : PlantParams or sequence of PlantParams (one per drive)
    batch : int
        Number of drives (ignored when ``params`` is a sequence).
    substeps : int
        RK4 steps per call of :meth:`step`.
    """

    def __init__(self, params, batch: int = 1, substeps: int = 4):
        plist = list(params) if isinstance(params, (list, tuple)) else [params] * batch
        self.params = plist
        self.batch = len(plist)
        self.substeps = substeps
        col = lambda name: np.array([getattr(q, name) for q in plist], dtype=np.float64)  # noqa: E731
        self._p = col("pole_pairs")
        self._ld, self._lq, self._rs = col("ld_h"), col("lq_h"), col("rs_ohm")
        self._psi, self._j, self._b = col("psi_f_wb"), col("j_kgm2"), col("b_nms_per_rad")
        self.x = np.zeros((self.batch, 4))

    def reset(self, omega_rad_s=0.0, theta_rad=0.0) -> None:
        self.x[:] = 0.0
        self.x[:, OMEGA] = omega_rad_s
        self.x[:, THETA] = theta_rad

    def step(self, v_alpha, v_beta, t_load, dt: float) -> None:
        """Advance ``dt`` seconds with the stationary-frame voltages and the
        load torque held (zero-order hold over the step)."""
        va = np.broadcast_to(np.asarray(v_alpha, dtype=np.float64), (self.batch,))
        vb = np.broadcast_to(np.asarray(v_beta, dtype=np.float64), (self.batch,))
        tl = np.broadcast_to(np.asarray(t_load, dtype=np.float64), (self.batch,))
        _rk4(self.x, np.ascontiguousarray(va), np.ascontiguousarray(vb), np.ascontiguousarray(tl),
             dt / self.substeps, self.substeps, self._p, self._ld, self._lq, self._rs, self._psi, self._j, self._b)

    # --- outputs ---------------------------------------------------------------
    @property
    def i_d(self):
        return self.x[:, I_D]

    @property
    def i_q(self):
        return self.x[:, I_Q]

    @property
    def omega(self):
        """Mechanical speed, rad/s."""
        return self.x[:, OMEGA]

    @property
    def theta(self):
        """Mechanical angle, rad (multi-turn, unwrapped)."""
        return self.x[:, THETA]

    @property
    def theta_e(self):
        return self._p * self.x[:, THETA]

    def torque(self):
        p, psi, ld, lq = self._p, self._psi, self._ld, self._lq
        return p * (psi * self.i_q + (ld - lq) * self.i_d * self.i_q)

    def i_abc(self):
        """Phase currents (amplitude-invariant inverse Park + inverse Clarke)."""
        c, s = np.cos(self.theta_e), np.sin(self.theta_e)
        i_alpha = self.i_d * c - self.i_q * s
        i_beta = self.i_d * s + self.i_q * c
        i_a = i_alpha
        i_b = -0.5 * i_alpha + (np.sqrt(3) / 2) * i_beta
        return i_a, i_b, -i_a - i_b

    def energy(self):
        """Stored energy: magnetic (1/2 L i^2 per the dq model's power scaling
        of eq. 5, i.e. without the 3/2 factor) plus kinetic, J."""
        return 0.5 * (self._ld * self.i_d ** 2 + self._lq * self.i_q ** 2) + 0.5 * self._j * self.omega ** 2


def inverter_voltages(duty_abc, i_abc, vdc, dead_time_s, t_pwm_s):
    """Average model of a two-level inverter over one PWM period.

    ``duty_abc``: high-side on-time fractions (0..1) per phase; the pole
    voltage to the DC mid-point is vdc (d - 1/2), less the dead-time loss
    sgn(i) vdc td / T_pwm (during dead time the current's diode conducts).
    Returns (v_alpha, v_beta) of the phase voltages (amplitude-invariant
    Clarke; the zero sequence does not reach an isolated star).
    """
    d = np.asarray(duty_abc, dtype=np.float64)
    i = np.asarray(i_abc, dtype=np.float64)
    v_pole = vdc * (d - 0.5) - np.sign(i) * vdc * dead_time_s / t_pwm_s
    v_a, v_b, v_c = v_pole[0], v_pole[1], v_pole[2]
    v_alpha = (2.0 * v_a - v_b - v_c) / 3.0
    v_beta = (v_b - v_c) / np.sqrt(3.0)
    return v_alpha, v_beta
