"""Float plant: the paper's dq PMSM (eq. 8, Ld may differ from Lq) with
viscous friction and a load torque, behind an average-model inverter.

Float only: this module never imports the fixed-point code (the plant is
the same for every firmware mode, so loops stay comparable).  Every state is
a float64 array over a batch of drives (Monte Carlo, six axes), stepped
together.

Integration: classical RK4 with ``substeps`` steps per PWM period (the
simulator uses 1: h = 50 us at 20 kHz, against an electrical time constant
L/R ~ 3 ms and an electrical period of 2.5 ms at 6000 rpm with 4 pole pairs,
so |lambda h| < 0.14; on the paper's load experiment the speed differs from
a 16-substep run by 5.5e-6 rpm and i_q by 1.5e-7 A, far below the encoder's
speed resolution (4.6 rpm per velocity period) and the ADC LSB (9.8 mA)).
The voltage held by the inverter is constant in the stationary frame over
the period; the rotor turns within it, so the dq voltage is re-transformed
at every RK stage.  Exact discretisation would need a matrix exponential per
speed; RK4 is simpler and its error is far below the ADC LSB.

Units: SI (A, V, rad/s mechanical, rad mechanical, N*m).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from firmware_model.spec.schema import Spec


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
    def of(spec: Spec) -> PlantParams:
        m, inv = spec["motor"], spec["inverter"]
        return PlantParams(
            m["pole_pairs"],
            m["rs_ohm"],
            m["ld_h"],
            m["lq_h"],
            m["psi_f_wb"],
            m["j_kgm2"],
            m["b_nms_per_rad"],
            inv["vdc_v"],
            inv["dead_time_s"],
            1.0 / spec["rates"]["pwm_hz"],
        )

    def perturbed(self, rs_scale: float = 1.0, j_scale: float = 1.0, b_scale: float = 1.0) -> PlantParams:
        """Parameter perturbation for robustness runs (Rs drift, J and B mismatch)."""
        return replace(
            self,
            rs_ohm=self.rs_ohm * rs_scale,
            j_kgm2=self.j_kgm2 * j_scale,
            b_nms_per_rad=self.b_nms_per_rad * b_scale,
        )

    @property
    def kt_nm_per_a(self) -> float:
        """Torque constant of the paper's eq. (5) with id = 0: p * psi_f."""
        return self.pole_pairs * self.psi_f_wb


# state columns
I_D, I_Q, OMEGA, THETA = 0, 1, 2, 3


# per-drive parameter columns
P_POLES, P_LD, P_LQ, P_RS, P_PSI, P_J, P_B = range(7)


@njit(cache=True)
def deriv(i_d, i_q, w, theta, v_alpha, v_beta, t_load, prm):
    """dx/dt of eq. (8) and the mechanics for one drive at the state (i_d, i_q, w, theta)."""
    p, ld, lq, rs, psi = prm[P_POLES], prm[P_LD], prm[P_LQ], prm[P_RS], prm[P_PSI]
    th_e = p * theta
    c, s = np.cos(th_e), np.sin(th_e)
    u_d = v_alpha * c + v_beta * s
    u_q = -v_alpha * s + v_beta * c
    w_e = p * w
    t_e = p * (psi * i_q + (ld - lq) * i_d * i_q)
    return (
        (u_d - rs * i_d + w_e * lq * i_q) / ld,
        (u_q - rs * i_q - w_e * ld * i_d - w_e * psi) / lq,
        (t_e - prm[P_B] * w - t_load) / prm[P_J],
        w,
    )


@njit(cache=True)
def _deriv_one(x, v_alpha, v_beta, t_load, prm, out):
    """:func:`deriv` of the state ``x`` (4,) into ``out`` (4,)."""
    out[0], out[1], out[2], out[3] = deriv(x[0], x[1], x[2], x[3], v_alpha, v_beta, t_load, prm)


@njit(cache=True)
def rk4_one(x, v_alpha, v_beta, t_load, h, steps, prm):
    """``steps`` RK4 steps of size ``h`` for one drive, inputs held.  The stages are scalars:
    four small arrays per call were heap allocations per drive and period, a fifth of the
    compiled closed loop's time."""
    for _ in range(steps):
        a0, a1, a2, a3 = deriv(x[0], x[1], x[2], x[3], v_alpha, v_beta, t_load, prm)
        g = 0.5 * h
        b0, b1, b2, b3 = deriv(x[0] + g * a0, x[1] + g * a1, x[2] + g * a2, x[3] + g * a3, v_alpha, v_beta, t_load, prm)
        c0, c1, c2, c3 = deriv(x[0] + g * b0, x[1] + g * b1, x[2] + g * b2, x[3] + g * b3, v_alpha, v_beta, t_load, prm)
        d0, d1, d2, d3 = deriv(x[0] + h * c0, x[1] + h * c1, x[2] + h * c2, x[3] + h * c3, v_alpha, v_beta, t_load, prm)
        k = h / 6.0
        x[0] += k * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
        x[1] += k * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
        x[2] += k * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
        x[3] += k * (a3 + 2.0 * b3 + 2.0 * c3 + d3)


@njit(cache=True)
def phase_currents(i_d, i_q, th_e):
    """Phase currents (i_a, i_b, i_c) of the dq currents at electrical angle
    ``th_e`` (amplitude-invariant inverse Park + inverse Clarke)."""
    c, s = np.cos(th_e), np.sin(th_e)
    i_alpha = i_d * c - i_q * s
    i_beta = i_d * s + i_q * c
    i_b = -0.5 * i_alpha + 0.5 * np.sqrt(3.0) * i_beta
    return i_alpha, i_b, -i_alpha - i_b


@njit(cache=True)
def adc_code(i, bits, full_scale):
    """Ideal bipolar ADC: code = floor(i / FS * 2**(bits-1) + 1/2) + mid, clipped to 0 .. 2**bits - 1."""
    mid = 2.0 ** (bits - 1)
    return min(2.0**bits - 1, max(0.0, np.floor(i / full_scale * mid + 0.5) + mid))


@njit(cache=True)
def encoder_turns(theta, lsb):
    """Absolute encoder: the angle floored to its resolution ``lsb`` (rad), in counts (multi-turn)."""
    return np.floor(theta / lsb)


@njit(cache=True)
def sense_one(x, prm, adc_bits, adc_fs, enc_lsb, i_abc):
    """The sensors of one drive at the start of a period: (ADC code of i_a, of i_b,
    multi-turn encoder count) as floats; the true phase currents into ``i_abc`` (3,)."""
    i_a, i_b, i_c = phase_currents(x[I_D], x[I_Q], prm[P_POLES] * x[THETA])
    i_abc[0], i_abc[1], i_abc[2] = i_a, i_b, i_c
    return adc_code(i_a, adc_bits, adc_fs), adc_code(i_b, adc_bits, adc_fs), encoder_turns(x[THETA], enc_lsb)


@njit(cache=True)
def sense_batch(x, prm, adc_bits, adc_fs, enc_lsb, adc, enc, i_abc):
    """:func:`sense_one` for every drive: ADC codes into ``adc`` (batch, 2), encoder counts
    into ``enc`` (batch,), phase currents into ``i_abc`` (batch, 3)."""
    for b in range(x.shape[0]):
        adc[b, 0], adc[b, 1], enc[b] = sense_one(x[b], prm[b], adc_bits, adc_fs, enc_lsb, i_abc[b])


@njit(cache=True)
def apply_period_one(x, duty, i_abc, t_load, prm, vdc, dead_time_s, t_pwm_s, substeps):
    """One PWM period of one drive: the inverter at ``duty`` (3,) with the currents
    ``i_abc`` of the period's start, then the plant.  Returns the applied (v_alpha, v_beta)."""
    va, vb = inverter_one(duty, i_abc[0], i_abc[1], i_abc[2], vdc, dead_time_s, t_pwm_s)
    rk4_one(x, va, vb, t_load, t_pwm_s / substeps, substeps, prm)
    return va, vb


@njit(cache=True)
def apply_period_batch(x, duty, i_abc, t_load, prm, vdc, dead_time_s, t_pwm_s, substeps, v_ab):
    """:func:`apply_period_one` for every drive (``duty`` (batch, 3), ``t_load`` (batch,)); the
    applied voltages into ``v_ab`` (batch, 2)."""
    for b in range(x.shape[0]):
        v_ab[b, 0], v_ab[b, 1] = apply_period_one(
            x[b], duty[b], i_abc[b], t_load[b], prm[b], vdc, dead_time_s, t_pwm_s, substeps
        )


@njit(cache=True)
def dq_of(v_alpha, v_beta, th_e):
    """(d, q) of a stationary-frame vector at electrical angle ``th_e`` (Park)."""
    c, s = np.cos(th_e), np.sin(th_e)
    return v_alpha * c + v_beta * s, -v_alpha * s + v_beta * c


@njit(cache=True)
def _rk4_batch(x, v_alpha, v_beta, t_load, h, steps, prm):
    for n in range(x.shape[0]):
        rk4_one(x[n], v_alpha[n], v_beta[n], t_load[n], h, steps, prm[n])


def drive_plants(base: PlantParams, scenario, batch: int, first: int = 0) -> list[PlantParams]:
    """The plant of each drive of a batch (drives ``first ..``): ``base`` perturbed by the
    scenario's scales and spreads (:meth:`firmware_model.sim.scenario.Scenario.plant_scales`)."""
    sc = scenario.plant_scales(batch, first)
    return [base.perturbed(sc["rs"][b], sc["j"][b], sc["b"][b]) for b in range(batch)]


def plant_rows(params) -> np.ndarray:
    """Per-drive parameter rows (columns ``P_*``) of PlantParams."""
    return np.array(
        [[q.pole_pairs, q.ld_h, q.lq_h, q.rs_ohm, q.psi_f_wb, q.j_kgm2, q.b_nms_per_rad] for q in params],
        dtype=np.float64,
    )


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
        self.prm = plant_rows(plist)
        self._p, self._ld, self._lq = self.prm[:, P_POLES], self.prm[:, P_LD], self.prm[:, P_LQ]
        self._psi, self._j = self.prm[:, P_PSI], self.prm[:, P_J]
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
        _rk4_batch(
            self.x,
            np.ascontiguousarray(va),
            np.ascontiguousarray(vb),
            np.ascontiguousarray(tl),
            dt / self.substeps,
            self.substeps,
            self.prm,
        )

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
        return 0.5 * (self._ld * self.i_d**2 + self._lq * self.i_q**2) + 0.5 * self._j * self.omega**2


@njit(cache=True)
def inverter_one(duty, i_a, i_b, i_c, vdc, dead_time_s, t_pwm_s):
    """Average model of a two-level inverter over one PWM period.

    ``duty``: high-side on-time fractions (0..1) of phases a, b, c; the pole
    voltage to the DC mid-point is vdc (d - 1/2), less the dead-time loss
    sgn(i) vdc td / T_pwm (during dead time the current's diode conducts).
    Returns (v_alpha, v_beta) of the phase voltages (amplitude-invariant
    Clarke; the zero sequence does not reach an isolated star).
    """
    loss = vdc * dead_time_s / t_pwm_s
    v_a = vdc * (duty[0] - 0.5) - np.sign(i_a) * loss
    v_b = vdc * (duty[1] - 0.5) - np.sign(i_b) * loss
    v_c = vdc * (duty[2] - 0.5) - np.sign(i_c) * loss
    return (2.0 * v_a - v_b - v_c) / 3.0, (v_b - v_c) / np.sqrt(3.0)


def inverter_voltages(duty_abc, i_abc, vdc, dead_time_s, t_pwm_s):
    """Array form of :func:`inverter_one`: ``duty_abc``, ``i_abc`` of shape (3, batch)."""
    d = np.asarray(duty_abc, dtype=np.float64)
    i = np.asarray(i_abc, dtype=np.float64)
    out = [
        inverter_one(np.ascontiguousarray(d[:, k]), i[0, k], i[1, k], i[2, k], vdc, dead_time_s, t_pwm_s)
        for k in range(d.shape[1])
    ]
    return np.array([o[0] for o in out]), np.array([o[1] for o in out])
