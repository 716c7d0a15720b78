"""mc_eso: the extended state observer of eq. (15), forward Euler, with z2
held per period (z2 = h Ts / W_BASE):

    eps     = z1[k] - omega[k]
    z1[k+1] = z1[k] + z2[k] - eso_l2_ts*eps + eso_g_ts*x[k]
    z2[k+1] = z2[k] - eso_l1_ts2*eps
    u[k+1]  = u[k] + eso_align*(iq_ref[k] - u[k])

x is the input the coefficient eso_input chooses (the spec's dsp.eso_input,
retunable at run time): iq_ref[k] itself (0, "iq_ref", and the unused code
3 of the format), u[k] (1,
"aligned": iq_ref one period late through the closed current loop's
first-order model, the current that acts over the period omega[k+1]
averages), or i_q[k] (2, "measured": the FPGA's Park output of the
currents sampled at the instant omega[k]'s window closes, resized HALF_UP,
SAT to iq_ref's format -- exact when i_dq has no more fractional bits and no
wider range, as in the paper's spec).  u is kept in every case (a signal to
log), in iq_ref's format.

Inputs ``omega`` (``omega``), ``iq_ref`` (``iq_ref``, the realised,
limited output of this step) and ``i_q`` (``i_dq``, the FPGA's measured
i_q of the period omega came from); state ``z1`` (``eso_z1``), ``z2``
(``eso_z2``), ``u`` (``eso_u``), zero after reset.  Called after the
controller of the same step, which reads z2[k].

Scaling and overflow:
    eps = z1 - omega is exact; i_q is resized HALF_UP, SAT to iq_ref's
    format.  Each product (eso_l2_ts*eps, eso_g_ts*x,
    eso_l1_ts2*eps, eso_align*(iq_ref - u)) is formed exactly and rounded
    HALF_UP to the fractional bits of its state (saturating, SAT, at the
    product's own integer range); the sums are exact and saturated (SAT)
    once to eso_z1, eso_z2 and eso_u.  No intermediate exceeds 63 bits
    (checked from the formats when the block is built).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_model.spec.params import Params

from ..mc_fix import (
    FixFmt,
    mc_fix_add,
    mc_fix_add_fmt,
    mc_fix_mult,
    mc_fix_mult_fmt,
    mc_fix_resize,
    mc_fix_sub,
    mc_fix_sub_fmt,
)
from ._common import FLOOR, HALF_UP, SAT, WRAP, DspBlock, coef, sig, state_field, zeros


@dataclass
class mc_eso_t:
    z1: np.ndarray = state_field("eso_z1")
    z2: np.ndarray = state_field("eso_z2")
    u: np.ndarray = state_field("eso_u")


class mc_eso(DspBlock):
    """Bit-true model of ``mc_eso``."""

    INPUTS = (("omega", "omega"), ("iq_ref", "iq_ref"), ("i_q", "i_dq"))
    OUTPUTS = ()  # the estimates are its state (z2 read by the controller)
    STATEFUL = True

    def __init__(self, params: Params | None = None):
        super().__init__(params)
        p = self.params
        self.w_fmt, self.iq_fmt, self.i_fmt = sig(p, "omega"), sig(p, "iq_ref"), sig(p, "i_dq")
        self.z1_fmt, self.z2_fmt, self.u_fmt = sig(p, "eso_z1"), sig(p, "eso_z2"), sig(p, "eso_u")
        self.input = int(coef(p, "eso_input")[0])  # ESO_INPUTS index
        self.aligned = self.input == 1
        self.al, self.al_fmt = coef(p, "eso_align")
        self.l1, self.l1_fmt = coef(p, "eso_l1_ts2")
        self.l2, self.l2_fmt = coef(p, "eso_l2_ts")
        self.g, self.g_fmt = coef(p, "eso_g_ts")
        self.eps_fmt = mc_fix_sub_fmt(self.z1_fmt, self.w_fmt)
        self.a_fmt = FixFmt(1, mc_fix_mult_fmt(self.l2_fmt, self.eps_fmt).i, self.z1_fmt.f)
        self.b_fmt = FixFmt(1, mc_fix_mult_fmt(self.g_fmt, self.iq_fmt).i, self.z1_fmt.f)
        self.c_fmt = FixFmt(1, mc_fix_mult_fmt(self.l1_fmt, self.eps_fmt).i, self.z2_fmt.f)
        self.s1_fmt = mc_fix_add_fmt(self.z1_fmt, self.z2_fmt)
        self.s2_fmt = mc_fix_sub_fmt(self.s1_fmt, self.a_fmt)
        self.du_fmt = mc_fix_sub_fmt(self.iq_fmt, self.u_fmt)
        self.d_fmt = FixFmt(1, mc_fix_mult_fmt(self.al_fmt, self.du_fmt).i, self.u_fmt.f)
        self.check()

    def reset(self, batch: int) -> mc_eso_t:
        return mc_eso_t(zeros(batch), zeros(batch), zeros(batch))

    def step(self, st: mc_eso_t, omega, iq_ref, i_q) -> tuple[()]:
        eps = mc_fix_sub(st.z1, self.z1_fmt, omega, self.w_fmt, self.eps_fmt, FLOOR, WRAP)
        a = mc_fix_mult(self.l2, self.l2_fmt, eps, self.eps_fmt, self.a_fmt, HALF_UP, SAT)
        if self.input == 2:  # the measured current, in iq_ref's format
            x = mc_fix_resize(i_q, self.i_fmt, self.iq_fmt, HALF_UP, SAT)
        else:
            x = st.u if self.aligned else iq_ref  # both in iq_ref's format
        b = mc_fix_mult(self.g, self.g_fmt, x, self.iq_fmt, self.b_fmt, HALF_UP, SAT)
        c = mc_fix_mult(self.l1, self.l1_fmt, eps, self.eps_fmt, self.c_fmt, HALF_UP, SAT)
        s1 = mc_fix_add(st.z1, self.z1_fmt, st.z2, self.z2_fmt, self.s1_fmt, FLOOR, WRAP)
        s2 = mc_fix_sub(s1, self.s1_fmt, a, self.a_fmt, self.s2_fmt, FLOOR, WRAP)
        z1 = mc_fix_add(s2, self.s2_fmt, b, self.b_fmt, self.z1_fmt, FLOOR, SAT)
        z2 = mc_fix_sub(st.z2, self.z2_fmt, c, self.c_fmt, self.z2_fmt, FLOOR, SAT)
        du = mc_fix_sub(iq_ref, self.iq_fmt, st.u, self.u_fmt, self.du_fmt, FLOOR, WRAP)
        d = mc_fix_mult(self.al, self.al_fmt, du, self.du_fmt, self.d_fmt, HALF_UP, SAT)
        u = mc_fix_add(st.u, self.u_fmt, d, self.d_fmt, self.u_fmt, FLOOR, SAT)
        st.z1, st.z2, st.u = z1, z2, u
        return ()
