"""mc_rcsmc: the robust continuous sliding-mode velocity controller, eqs.
(33)-(34) (TCSMC feedback + ESO feed-forward), sampled as in
docs/algorithms.md:

    e      = omega_ref - omega;   de = mc_ma_deriv(e);   T = mc_power(e)
    dwr    = omega_ref[k] - omega_ref[k-1]            (0 at the first step)
    sigma  = rcsmc_c0_ts*T + de                       (only its sign is used)
    inc    = rcsmc_c1_ts*sgn(sigma)
    u      = inv_g_ts*(dwr - z2) + rcsmc_c0*T + s1    (s1 by conditional integration)
    iq_ref = clamp(u, +-cur_limit),  sat = -1 / 0 / +1 (clamped low / not / high)

Inputs ``w_ref``, ``w`` (``omega``) and ``z2`` (``eso_z2``: the ESO estimate
z2[k], read before the ESO step of this period); outputs ``iq_ref``
(``iq_ref``) and ``sat``.  State: ``ma`` (mc_ma_deriv), ``w_ref_prev``,
``w_ref_primed`` (0 after reset, then 1), ``s1`` (``integrator``).

Scaling and overflow:
    e and dwr are exact differences of omega codes (e saturated, SAT, to
    omega_err).  sigma is formed exactly (at most 59 bits) and only its sign
    is used.  dwr - z2 is rounded HALF_UP to omega_ff (SAT); each term of u
    (inv_g_ts*(dwr - z2), rcsmc_c0*T) is formed exactly and rounded HALF_UP
    to iq_sum (SAT); the increment is exact in integrator (SAT), s1 saturates
    (SAT) to integrator and u to iq_sum.  The limit acts on u in iq_sum
    (cur_limit is exact there), then iq_ref is u rounded HALF_UP to iq_ref.
    No intermediate exceeds 63 bits (checked from the formats when the
    block is built).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_model.mc_fix import sgn
from firmware_model.spec.params import Params

from ..mc_fix import mc_fix_add, mc_fix_add_fmt, mc_fix_mult, mc_fix_mult_fmt, mc_fix_sub
from ._common import FLOOR, HALF_UP, SAT, SGN_FMT, WRAP, coef, sig, state_field, zeros
from ._velocity import VelocityBase
from .mc_ma_deriv import mc_ma_deriv, mc_ma_deriv_t
from .mc_power import mc_power


@dataclass
class mc_rcsmc_t:
    ma: mc_ma_deriv_t
    w_ref_prev: np.ndarray = state_field("omega")
    w_ref_primed: np.ndarray = state_field(None)  # 0 after reset, 1 once w_ref_prev holds a sample
    s1: np.ndarray = state_field("integrator")


class mc_rcsmc(VelocityBase):
    """Bit-true model of ``mc_rcsmc``."""

    INPUTS = (("w_ref", "omega"), ("w", "omega"), ("z2", "eso_z2"))

    def __init__(self, params: Params | None = None):
        self._init_common(params)
        p = self.params
        self.ma = mc_ma_deriv(p)
        self.power = mc_power(p)
        self.t_fmt, self.de_fmt = self.power.t_fmt, self.ma.de_fmt
        self.z2_fmt, self.ff_fmt = sig(p, "eso_z2"), sig(p, "omega_ff")
        self.c0, self.c0_fmt = coef(p, "rcsmc_c0")
        self.c0ts, self.c0ts_fmt = coef(p, "rcsmc_c0_ts")
        self.c1ts, self.c1ts_fmt = coef(p, "rcsmc_c1_ts")
        self.sp_fmt = mc_fix_mult_fmt(self.c0ts_fmt, self.t_fmt)
        self.sigma_fmt = mc_fix_add_fmt(self.sp_fmt, self.de_fmt)
        self.check()

    def reset(self, batch: int) -> mc_rcsmc_t:
        return mc_rcsmc_t(self.ma.reset(batch), zeros(batch), zeros(batch), zeros(batch))

    def step(self, st: mc_rcsmc_t, w_ref, w, z2) -> tuple[np.ndarray, np.ndarray]:
        e, dwr = self._prologue(st, w_ref, w)
        (de,) = self.ma.step(st.ma, e)
        (t,) = self.power(e)
        sp = mc_fix_mult(self.c0ts, self.c0ts_fmt, t, self.t_fmt, self.sp_fmt, FLOOR, WRAP)
        sigma = mc_fix_add(sp, self.sp_fmt, de, self.de_fmt, self.sigma_fmt, FLOOR, WRAP)
        inc = mc_fix_mult(sgn(sigma), SGN_FMT, self.c1ts, self.c1ts_fmt, self.s1_fmt, HALF_UP, SAT)
        ffd = mc_fix_sub(dwr, self.dwr_fmt, z2, self.z2_fmt, self.ff_fmt, HALF_UP, SAT)
        ff = mc_fix_mult(self.inv_g, self.inv_g_fmt, ffd, self.ff_fmt, self.u_fmt, HALF_UP, SAT)
        pt = mc_fix_mult(self.c0, self.c0_fmt, t, self.t_fmt, self.u_fmt, HALF_UP, SAT)
        base = mc_fix_add(ff, self.u_fmt, pt, self.u_fmt, self.u_fmt, FLOOR, SAT)
        return self._epilogue(st, base, inc)
