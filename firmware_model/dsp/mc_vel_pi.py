"""mc_vel_pi: the PI velocity controller of eq. (49) (the paper's second
baseline), sampled as in docs/algorithms.md:

    e      = omega_ref - omega
    dwr    = omega_ref[k] - omega_ref[k-1]            (0 at the first step)
    inc    = pi_c5_ts*e
    u      = inv_g_ts*dwr + pi_c4*e + s1              (s1 by conditional integration)
    iq_ref = clamp(u, +-cur_limit),  sat = -1 / 0 / +1

Inputs ``w_ref``, ``w`` (``omega``); outputs ``iq_ref``, ``sat``.  State:
``w_ref_prev``, ``w_ref_primed``, ``s1`` (``integrator``).

Scaling and overflow:
    e and dwr are exact differences of omega codes (e saturated, SAT, to
    omega_err).  The increment pi_c5_ts*e is formed exactly and rounded
    HALF_UP to integrator (SAT); each term of u (inv_g_ts*dwr, pi_c4*e) is
    formed exactly and rounded HALF_UP to iq_sum (SAT); s1 saturates (SAT)
    to integrator and u to iq_sum.  The limit acts on u in iq_sum (cur_limit
    is exact there), then iq_ref is u rounded HALF_UP to iq_ref.  No
    intermediate exceeds 63 bits (checked from the formats when the block
    is built).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_model.spec.params import Params

from ..mc_fix import mc_fix_add, mc_fix_mult
from ._common import FLOOR, HALF_UP, SAT, coef, state_field, zeros
from ._velocity import VelocityBase


@dataclass
class mc_vel_pi_t:
    w_ref_prev: np.ndarray = state_field("omega")
    w_ref_primed: np.ndarray = state_field(None)  # 0 after reset, 1 once w_ref_prev holds a sample
    s1: np.ndarray = state_field("integrator")


class mc_vel_pi(VelocityBase):
    """Bit-true model of ``mc_vel_pi``."""

    INPUTS = (("w_ref", "omega"), ("w", "omega"))

    def __init__(self, params: Params | None = None):
        self._init_common(params)
        p = self.params
        self.c4, self.c4_fmt = coef(p, "pi_c4")
        self.c5ts, self.c5ts_fmt = coef(p, "pi_c5_ts")
        self.check()

    def reset(self, batch: int) -> mc_vel_pi_t:
        return mc_vel_pi_t(zeros(batch), zeros(batch), zeros(batch))

    def step(self, st: mc_vel_pi_t, w_ref, w) -> tuple[np.ndarray, np.ndarray]:
        e, dwr = self._prologue(st, w_ref, w)
        inc = mc_fix_mult(self.c5ts, self.c5ts_fmt, e, self.e_fmt, self.s1_fmt, HALF_UP, SAT)
        ff = mc_fix_mult(self.inv_g, self.inv_g_fmt, dwr, self.dwr_fmt, self.u_fmt, HALF_UP, SAT)
        pt = mc_fix_mult(self.c4, self.c4_fmt, e, self.e_fmt, self.u_fmt, HALF_UP, SAT)
        base = mc_fix_add(ff, self.u_fmt, pt, self.u_fmt, self.u_fmt, FLOOR, SAT)
        return self._epilogue(st, base, inc)
