"""``mc_ipark``: rotor-frame voltage references to the stationary frame.

Bit-true model of ``fpga_vhdl/mc_ipark.vhd``.
"""

from __future__ import annotations

from ._block import FpgaBlock
from .mc_park_ipark import mc_park_ipark, rotation_ties


class mc_ipark(FpgaBlock):
    """``v_alpha = v_d cos - v_q sin``, ``v_beta = v_q cos + v_d sin``.

    ``v_d``, ``v_q`` of ``v_dq``, ``sin``, ``cos`` of ``sin_cos``,
    ``v_alpha``, ``v_beta`` of ``v_alpha_beta``; all (1,1,16) here, 1.0 =
    V_BASE = vdc/sqrt(3) for the voltages.

    Scaling and overflow: as ``mc_park`` -- four exact products ((1,3,32)),
    each output their exact sum or difference rounded once (HALF_UP) to
    ``v_alpha_beta``, then SAT.

    Error bound against float math on the same codes (unsaturated): half an
    output lsb.

    Pipeline (VHDL): 4 cycles, one vector per clock.  Cycle 1: the operands;
    cycle 2: the four products; cycle 3: the sums; cycle 4: rounding, saturation.
    """

    INPUTS = (("v_d", "v_dq"), ("v_q", "v_dq"), ("sin", "sin_cos"), ("cos", "sin_cos"))
    OUTPUTS = (("v_alpha", "v_alpha_beta"), ("v_beta", "v_alpha_beta"))
    LATENCY = 4
    II = 1

    def __init__(self, params=None) -> None:
        super().__init__(params)
        self.x_fmt = self.fmt("v_dq")
        self.sc_fmt = self.fmt("sin_cos")
        self.r_fmt = self.fmt("v_alpha_beta")

    def step(self, state, v_d, v_q, sin, cos):
        """(v_alpha, v_beta) codes of ``v_alpha_beta``."""
        return mc_park_ipark(v_d, v_q, self.x_fmt, sin, cos, self.sc_fmt, self.r_fmt, inverse=True)

    def tie_inputs(self, rng, n):
        return rotation_ties(rng, n, ("v_d", "v_q"), ("sin", "cos"), self.x_fmt, self.sc_fmt)

    def error_bound(self) -> float:
        return 2.0 ** -(self.r_fmt.f + 1)
