"""mc_pos_pi: the position PI of the outer loop (docs/algorithms.md,
position loop):

    e_theta = theta_ref - theta                       (mechanical turns)
    inc     = pos_ki_ts*e_theta
    u       = pos_kp*e_theta + s                      (s by conditional integration)
    w_ref   = clamp(u, +-1.0),  sat = -1 / 0 / +1

Inputs ``theta_ref``, ``theta`` (``position``); outputs ``w_ref``
(``omega``) and ``sat``.  State ``s`` (``omega_integrator``), zero after reset.

Scaling and overflow:
    e_theta is the exact difference of position codes.  The increment
    pos_ki_ts*e_theta is formed exactly and rounded HALF_UP to
    omega_integrator (SAT); pos_kp*e_theta is formed exactly and rounded
    HALF_UP (SAT) to its own integer range with the fractional bits of
    omega_integrator; s saturates (SAT) to omega_integrator and u = p + s is
    exact.  The limit +-1.0 acts on u, then w_ref is u rounded HALF_UP to
    omega.  No intermediate exceeds 63 bits (checked from the formats when
    the block is built).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_model.spec.params import Params

from ..mc_fix import FixFmt, mc_fix_add_fmt, mc_fix_mult, mc_fix_mult_fmt, mc_fix_resize, mc_fix_sub, mc_fix_sub_fmt
from ._common import FLOOR, HALF_UP, ONE_FMT, SAT, WRAP, DspBlock, coef, cond_integrate, sig, state_field, zeros


@dataclass
class mc_pos_pi_t:
    s: np.ndarray = state_field("omega_integrator")


class mc_pos_pi(DspBlock):
    """Bit-true model of ``mc_pos_pi``."""

    INPUTS = (("theta_ref", "position"), ("theta", "position"))
    OUTPUTS = (("w_ref", "omega"), ("sat", "sign"))
    STATEFUL = True

    def __init__(self, params: Params | None = None):
        super().__init__(params)
        p = self.params
        self.th_fmt = sig(p, "position")
        self.s_fmt = sig(p, "omega_integrator")
        self.w_fmt = sig(p, "omega")
        self.kp, self.kp_fmt = coef(p, "pos_kp")
        self.ki, self.ki_fmt = coef(p, "pos_ki_ts")
        self.e_fmt = mc_fix_sub_fmt(self.th_fmt, self.th_fmt)
        self.p_fmt = FixFmt(1, mc_fix_mult_fmt(self.kp_fmt, self.e_fmt).i, self.s_fmt.f)
        self.u_fmt = mc_fix_add_fmt(self.p_fmt, self.s_fmt)
        self.lim = int(mc_fix_resize(1, ONE_FMT, self.u_fmt, FLOOR, SAT))  # 1.0
        self.check()

    def reset(self, batch: int) -> mc_pos_pi_t:
        return mc_pos_pi_t(zeros(batch))

    def step(self, st: mc_pos_pi_t, theta_ref, theta) -> tuple[np.ndarray, np.ndarray]:
        e = mc_fix_sub(theta_ref, self.th_fmt, theta, self.th_fmt, self.e_fmt, FLOOR, WRAP)
        inc = mc_fix_mult(self.ki, self.ki_fmt, e, self.e_fmt, self.s_fmt, HALF_UP, SAT)
        pt = mc_fix_mult(self.kp, self.kp_fmt, e, self.e_fmt, self.p_fmt, HALF_UP, SAT)
        st.s, u, sat = cond_integrate(pt, self.p_fmt, st.s, inc, self.s_fmt, self.lim, self.u_fmt)
        u = np.clip(u, -self.lim, self.lim)
        return mc_fix_resize(u, self.u_fmt, self.w_fmt, HALF_UP, SAT), sat
