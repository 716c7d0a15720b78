"""``mc_clarke``: amplitude-invariant Clarke transform from two phase currents.

Bit-true model of ``fpga_vhdl/mc_clarke.vhd``.
"""

from __future__ import annotations

import numpy as np

from ..mc_fix import Ovf, Rnd, mc_fix_add, mc_fix_add_fmt, mc_fix_mult, mc_fix_resize, mc_fix_shift, mc_fix_shift_fmt
from ._block import FpgaBlock


class mc_clarke(FpgaBlock):
    """``i_alpha = i_a``, ``i_beta = (i_a + 2 i_b) / sqrt(3)`` (amplitude-invariant,
    three-wire: ``i_c = -i_a - i_b`` is not measured).

    ``i_a``, ``i_b`` of format ``i_phase`` ((1,1,16)); ``i_alpha``,
    ``i_beta`` of ``i_alpha_beta`` ((1,1,16)); 1.0 = I_BASE in both.
    ``1/sqrt(3)`` is the generated coefficient ``clarke_inv_sqrt3`` (``k``;
    (0,0,18) in the paper's spec: code 151349 = 0.5773499, error -3.5e-7),
    ``mc_clarke_inv_sqrt3_c`` in the VHDL package.

    Scaling and overflow: ``i_a + 2 i_b`` is exact in (1,3,16) (``2 i_b`` a
    shift), the product with ``k`` exact in (1,3,34); one rounding (HALF_UP)
    to ``i_alpha_beta``, then SAT: with both inputs at full scale
    ``|i_beta|`` reaches 2 sqrt(3) and saturates (a physical three-phase
    current gives ``|i_beta| <= 2/sqrt(3) |i|max``).  ``i_alpha`` is ``i_a``
    resized (HALF_UP, SAT): exact when the formats are equal, as here.

    Error bound against the exact ``(i_a + 2 i_b) / sqrt(3)`` (unsaturated)::

        |i_beta - ideal| <= |k - 1/sqrt(3)| * 3 * 2**I + 2**-(F + 1)

    (``3 * 2**I`` bounds ``|i_a + 2 i_b|``): 2.1e-6 + 7.6e-6 = 9.7e-6 here.

    Pipeline (VHDL): 6 cycles, one pair per clock.  Cycle 1 forms the sum
    (and delays ``i_a``); cycles 2-5 the exact product (mc_mult.vhd); cycle 6
    rounds, saturates.
    """

    INPUTS = (("i_a", "i_phase"), ("i_b", "i_phase"))
    OUTPUTS = (("i_alpha", "i_alpha_beta"), ("i_beta", "i_alpha_beta"))
    LATENCY = 6
    II = 1

    def __init__(self, params=None) -> None:
        super().__init__(params)
        self.in_fmt = self.fmt("i_phase")
        self.out_fmt = self.fmt("i_alpha_beta")
        coef = self.params.coefs["clarke_inv_sqrt3"]
        self.k_fmt, self.k = coef.fmt, coef.code
        self.b2_fmt = mc_fix_shift_fmt(self.in_fmt, 1)
        self.s_fmt = mc_fix_add_fmt(self.in_fmt, self.b2_fmt)

    def step(self, state, i_a, i_b):
        """(i_alpha, i_beta) codes of ``i_alpha_beta``."""
        b2 = mc_fix_shift(i_b, self.in_fmt, 1, self.b2_fmt, Rnd.FLOOR, Ovf.WRAP)  # exact: the code of 2 i_b
        s = mc_fix_add(i_a, self.in_fmt, b2, self.b2_fmt, self.s_fmt, Rnd.FLOOR, Ovf.WRAP)  # exact
        i_beta = mc_fix_mult(s, self.s_fmt, self.k, self.k_fmt, self.out_fmt, Rnd.HALF_UP, Ovf.SAT)
        i_alpha = mc_fix_resize(i_a, self.in_fmt, self.out_fmt, Rnd.HALF_UP, Ovf.SAT)
        return i_alpha, i_beta

    def tie_inputs(self, rng, n):
        """``i_a + 2 i_b`` an odd multiple of 2**(k_fmt.f - 1) codes: with an odd
        ``k`` the dropped bits of the product are then exactly one half."""
        f = self.in_fmt
        h = 1 << (self.k_fmt.f - 1 - (self.s_fmt.f - f.f))
        i_b = rng.integers(f.min_code, f.max_code, 4 * n, endpoint=True)
        odd = 2 * rng.integers(-4, 4, 4 * n) + 1
        i_a = odd * h - 2 * i_b
        ok = np.flatnonzero((i_a >= f.min_code) & (i_a <= f.max_code))[:n]
        return {"i_a": i_a[ok], "i_b": i_b[ok]}

    def error_bound(self) -> float:
        k_err = abs(self.params.coefs["clarke_inv_sqrt3"].error)
        return k_err * 3 * 2.0**self.in_fmt.i + 2.0 ** -(self.out_fmt.f + 1)
