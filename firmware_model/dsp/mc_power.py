"""mc_power: the terminal term T(e) = sgn(e)|e|**alpha of the TCSMC/RCSMC
(eqs. 25, 33-34), from the generated ``power_table`` with linear
interpolation -- never a libm call.  Stateless.

Input ``e`` (format ``omega_err``, 1.0 = speed_rpm); output ``t`` (format
``power_term``).  With ``a = |e|``, ``N = 2**power_bits`` and table ``tab``
(x**alpha at x = k/N, k = 0..N):

    a >= 1:  |T| = tab[N]
    a <  1:  k = floor(a N),  r = a N - k  (in [0, 1)),
             |T| = tab[k] + (tab[k+1] - tab[k]) r
    T = -|T| for e < 0, else |T|   (odd: T(-e) = -T(e); T(0) = 0)

Scaling and overflow:
    |e| is exact (one more integer bit); the index k and the interval
    fraction r are the integer and fractional bits of a*2**power_bits
    (FLOOR, exact).  The interpolation tab[k] + (tab[k+1]-tab[k])*r is
    formed exactly (at most 40 bits) and rounded once, HALF_UP, to the
    fractional bits of power_term, then saturated (SAT) to its unsigned
    range; the sign is applied last (exact), so T is odd.  No intermediate
    exceeds 63 bits (checked from the formats when the block is built).

Error against |e|**alpha (``max_error``): the table's quantisation error,
plus the chord error of linear interpolation (largest on the first interval
for a concave x**alpha), plus half an LSB of ``power_term``.
"""

from __future__ import annotations

import numpy as np

from firmware_model.spec.params import Params

from ..mc_fix import (
    FixFmt,
    as_codes,
    mc_fix_abs,
    mc_fix_abs_fmt,
    mc_fix_add,
    mc_fix_add_fmt,
    mc_fix_mult,
    mc_fix_mult_fmt,
    mc_fix_neg,
    mc_fix_resize,
    mc_fix_shift,
    mc_fix_sub,
    mc_fix_sub_fmt,
    table_read,
)
from ._common import FLOOR, HALF_UP, SAT, WRAP, DspBlock, sig


class mc_power(DspBlock):
    """Bit-true model of ``mc_power`` (C: ``int64_t mc_power(int64_t e)``; stateless, so
    there is no ``mc_power_t``)."""

    INPUTS = (("e", "omega_err"),)
    OUTPUTS = (("t", "power_term"),)
    USES_COEFS = False  # its C function takes no mc_dsp_coefs_t

    def __init__(self, params: Params | None = None):
        super().__init__(params)
        p = self.params
        self.e_fmt = sig(p, "omega_err")
        self.t_fmt = sig(p, "power_term")
        tab = p.tables["power_table"]
        self.tab = np.array(tab.codes, dtype=np.int64)  # a copy: never alias the shared params
        self.tab_fmt = tab.fmt
        self.bits = int(p.spec["tables"]["power_bits"])
        self.n = 1 << self.bits
        self.a_fmt = mc_fix_abs_fmt(self.e_fmt)
        self.k_fmt = FixFmt(1, self.a_fmt.i + self.bits, 0)
        self.r_fmt = FixFmt(0, 0, self.a_fmt.f - self.bits)
        self.d_fmt = mc_fix_sub_fmt(self.tab_fmt, self.tab_fmt)
        self.dr_fmt = mc_fix_mult_fmt(self.d_fmt, self.r_fmt)
        self.sum_fmt = mc_fix_add_fmt(self.tab_fmt, self.dr_fmt)
        self.abs_t_fmt = FixFmt(0, self.t_fmt.i, self.t_fmt.f)
        self.one_a = 1 << self.a_fmt.f  # code of 1.0 in a_fmt
        self.t_end = int(mc_fix_resize(int(self.tab[self.n]), self.tab_fmt, self.abs_t_fmt, HALF_UP, SAT))
        self.check()

    def step(self, state: None, e) -> tuple[np.ndarray]:
        """(T(e),): ``power_term`` codes of ``omega_err`` codes ``e``."""
        e = as_codes(e)
        a = mc_fix_abs(e, self.e_fmt, self.a_fmt, FLOOR, WRAP)
        big = a >= self.one_a
        k = mc_fix_shift(a, self.a_fmt, self.bits, self.k_fmt, FLOOR, WRAP)
        k = np.where(big, 0, k)
        r = mc_fix_shift(a, self.a_fmt, self.bits, self.r_fmt, FLOOR, WRAP)
        t0 = table_read(self.tab, k)
        d = mc_fix_sub(table_read(self.tab, k + 1), self.tab_fmt, t0, self.tab_fmt, self.d_fmt, FLOOR, WRAP)
        dr = mc_fix_mult(d, self.d_fmt, r, self.r_fmt, self.dr_fmt, FLOOR, WRAP)
        m = mc_fix_add(t0, self.tab_fmt, dr, self.dr_fmt, self.abs_t_fmt, HALF_UP, SAT)
        m = np.where(big, self.t_end, m)
        neg = mc_fix_neg(m, self.abs_t_fmt, self.t_fmt, FLOOR, SAT)
        pos = mc_fix_resize(m, self.abs_t_fmt, self.t_fmt, FLOOR, SAT)
        return (np.where(e < 0, neg, pos),)

    def max_error(self) -> float:
        """Bound on |T(e) - sgn(e)|e|**alpha| over all e (see the module doc)."""
        alpha = float(self.params.spec["gains"]["alpha"])
        h = 1.0 / self.n
        # chord error of the concave x**alpha on [k h, (k+1) h]: largest for k = 0,
        # max_t (t h)**alpha - t h**alpha at t = alpha**(1/(1-alpha))
        t = alpha ** (1.0 / (1.0 - alpha))
        chord = h**alpha * (t**alpha - t)
        return chord + self.params.tables["power_table"].max_error + 0.5 * 2.0**-self.t_fmt.f
