"""Common prologue and state of the three velocity controllers (mc_rcsmc,
mc_csmc, mc_vel_pi): speed error, reference delta, conditional integration,
limit.  See docs/algorithms.md, velocity loop."""

from __future__ import annotations

import numpy as np

from firmware_model.spec.params import Params

from ..mc_fix import as_codes, mc_fix_resize, mc_fix_sub, mc_fix_sub_fmt
from ._common import FLOOR, HALF_UP, SAT, DspBlock, coef, cond_integrate, limit_code, sig


class VelocityBase(DspBlock):
    OUTPUTS = (("iq_ref", "iq_ref"), ("sat", "sign"))
    STATEFUL = True

    def _init_common(self, params: Params | None):
        super().__init__(params)
        p = self.params
        self.w_fmt = sig(p, "omega")
        self.e_fmt = sig(p, "omega_err")
        self.dwr_fmt = mc_fix_sub_fmt(self.w_fmt, self.w_fmt)  # exact delta omega_ref
        self.s1_fmt = sig(p, "integrator")
        self.u_fmt = sig(p, "iq_sum")
        self.iq_fmt = sig(p, "iq_ref")
        self.inv_g, self.inv_g_fmt = coef(p, "inv_g_ts")
        self.lim = limit_code(*coef(p, "cur_limit"), self.u_fmt)

    def _prologue(self, st, w_ref, w):
        """(e, delta omega_ref) and the reference history update."""
        w_ref = as_codes(w_ref)
        e = mc_fix_sub(w_ref, self.w_fmt, w, self.w_fmt, self.e_fmt, FLOOR, SAT)
        d = mc_fix_sub(w_ref, self.w_fmt, st.w_ref_prev, self.w_fmt, self.dwr_fmt, FLOOR, SAT)
        dwr = np.where(st.w_ref_primed != 0, d, 0)
        st.w_ref_prev = w_ref.copy()
        st.w_ref_primed = np.ones_like(st.w_ref_primed)
        return e, dwr

    def _epilogue(self, st, base, inc) -> tuple[np.ndarray, np.ndarray]:
        st.s1, u, sat = cond_integrate(base, self.u_fmt, st.s1, inc, self.s1_fmt, self.lim, self.u_fmt)
        u = np.clip(u, -self.lim, self.lim)
        return mc_fix_resize(u, self.u_fmt, self.iq_fmt, HALF_UP, SAT), sat
