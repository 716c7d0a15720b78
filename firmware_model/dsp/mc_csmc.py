"""mc_csmc: the continuous sliding-mode velocity controller of eq. (48)
(the paper's first baseline), sampled as in docs/algorithms.md:

    e      = omega_ref - omega;   de = mc_ma_deriv(e)
    dwr    = omega_ref[k] - omega_ref[k-1]            (0 at the first step)
    sigma  = csmc_c2_ts*e + de                        (only its sign is used)
    inc    = csmc_c3_ts*sgn(sigma)
    u      = inv_g_ts*dwr + csmc_c2*e + s1            (s1 by conditional integration)
    iq_ref = clamp(u, +-cur_limit),  sat = -1 / 0 / +1

Inputs ``w_ref``, ``w`` (``omega``); outputs ``iq_ref``, ``sat``.  State:
``ma`` (mc_ma_deriv), ``w_ref_prev``, ``w_ref_primed``, ``s1`` (``integrator``).

Scaling and overflow:
    e and dwr are exact differences of omega codes (e saturated, SAT, to
    omega_err).  sigma is formed exactly (at most 63 bits) and only its sign
    is used.  Each term of u (inv_g_ts*dwr, csmc_c2*e) is formed exactly and
    rounded HALF_UP to iq_sum (SAT); the increment is exact in integrator
    (SAT), s1 saturates (SAT) to integrator and u to iq_sum.  The limit acts
    on u in iq_sum (cur_limit is exact there), then iq_ref is u rounded
    HALF_UP to iq_ref.  No intermediate exceeds 63 bits (checked from the
    formats when the block is built).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_model.mc_fix import sgn
from firmware_model.spec.params import Params

from ..mc_fix import mc_fix_add, mc_fix_add_fmt, mc_fix_mult, mc_fix_mult_fmt
from ._common import FLOOR, HALF_UP, SAT, SGN_FMT, WRAP, coef, state_field, zeros
from ._velocity import VelocityBase
from .mc_ma_deriv import mc_ma_deriv, mc_ma_deriv_t


@dataclass
class mc_csmc_t:
    ma: mc_ma_deriv_t
    w_ref_prev: np.ndarray = state_field("omega")
    w_ref_primed: np.ndarray = state_field(None)  # 0 after reset, 1 once w_ref_prev holds a sample
    s1: np.ndarray = state_field("integrator")


class mc_csmc(VelocityBase):
    """Bit-true model of ``mc_csmc``."""

    INPUTS = (("w_ref", "omega"), ("w", "omega"))

    def __init__(self, params: Params | None = None):
        self._init_common(params)
        p = self.params
        self.ma = mc_ma_deriv(p)
        self.de_fmt = self.ma.de_fmt
        self.c2, self.c2_fmt = coef(p, "csmc_c2")
        self.c2ts, self.c2ts_fmt = coef(p, "csmc_c2_ts")
        self.c3ts, self.c3ts_fmt = coef(p, "csmc_c3_ts")
        self.sp_fmt = mc_fix_mult_fmt(self.c2ts_fmt, self.e_fmt)
        self.sigma_fmt = mc_fix_add_fmt(self.sp_fmt, self.de_fmt)
        self.check()

    def reset(self, batch: int) -> mc_csmc_t:
        return mc_csmc_t(self.ma.reset(batch), zeros(batch), zeros(batch), zeros(batch))

    def step(self, st: mc_csmc_t, w_ref, w) -> tuple[np.ndarray, np.ndarray]:
        e, dwr = self._prologue(st, w_ref, w)
        (de,) = self.ma.step(st.ma, e)
        sp = mc_fix_mult(self.c2ts, self.c2ts_fmt, e, self.e_fmt, self.sp_fmt, FLOOR, WRAP)
        sigma = mc_fix_add(sp, self.sp_fmt, de, self.de_fmt, self.sigma_fmt, FLOOR, WRAP)
        inc = mc_fix_mult(sgn(sigma), SGN_FMT, self.c3ts, self.c3ts_fmt, self.s1_fmt, HALF_UP, SAT)
        ff = mc_fix_mult(self.inv_g, self.inv_g_fmt, dwr, self.dwr_fmt, self.u_fmt, HALF_UP, SAT)
        pt = mc_fix_mult(self.c2, self.c2_fmt, e, self.e_fmt, self.u_fmt, HALF_UP, SAT)
        base = mc_fix_add(ff, self.u_fmt, pt, self.u_fmt, self.u_fmt, FLOOR, SAT)
        return self._epilogue(st, base, inc)
