"""``mc_park``: stationary-frame currents to the rotor frame.

Bit-true model of ``fpga_vhdl/mc_park.vhd``.
"""

from __future__ import annotations

from ._block import FpgaBlock
from .mc_park_ipark import mc_park_ipark, rotation_ties


class mc_park(FpgaBlock):
    """``i_d = i_alpha cos + i_beta sin``, ``i_q = i_beta cos - i_alpha sin``.

    ``i_alpha``, ``i_beta`` of ``i_alpha_beta``, ``sin``, ``cos`` of
    ``sin_cos`` (from ``mc_sincos`` of the electrical angle), ``i_d``,
    ``i_q`` of ``i_dq``; all (1,1,16) here, 1.0 = I_BASE for the currents.

    Scaling and overflow: the four products are exact ((1,3,32)), each
    output is their exact sum or difference rounded once (HALF_UP) to
    ``i_dq``, then SAT.  For a unit (sin, cos) the output magnitude is the
    input's (``|i_d|, |i_q| <= sqrt(i_alpha**2 + i_beta**2)``), so only
    inputs beyond the circle of radius 2 saturate; arbitrary (sin, cos) codes
    can reach 8 and saturate.

    Error bound against float math on the same codes (unsaturated): half an
    output lsb, ``2**-(F + 1)``; against the true angle add
    ``(|i_alpha| + |i_beta|) * e_sincos`` (``mc_sincos.error_bound``).

    Pipeline (VHDL): 4 cycles, one vector per clock.  Cycle 1: the operands;
    cycle 2: the four products; cycle 3: the sums; cycle 4: rounding, saturation.
    """

    INPUTS = (("i_alpha", "i_alpha_beta"), ("i_beta", "i_alpha_beta"), ("sin", "sin_cos"), ("cos", "sin_cos"))
    OUTPUTS = (("i_d", "i_dq"), ("i_q", "i_dq"))
    LATENCY = 4
    II = 1

    def __init__(self, params=None) -> None:
        super().__init__(params)
        self.x_fmt = self.fmt("i_alpha_beta")
        self.sc_fmt = self.fmt("sin_cos")
        self.r_fmt = self.fmt("i_dq")

    def step(self, state, i_alpha, i_beta, sin, cos):
        """(i_d, i_q) codes of ``i_dq``."""
        return mc_park_ipark(i_alpha, i_beta, self.x_fmt, sin, cos, self.sc_fmt, self.r_fmt, inverse=False)

    def tie_inputs(self, rng, n):
        return rotation_ties(rng, n, ("i_alpha", "i_beta"), ("sin", "cos"), self.x_fmt, self.sc_fmt)

    def error_bound(self) -> float:
        return 2.0 ** -(self.r_fmt.f + 1)
