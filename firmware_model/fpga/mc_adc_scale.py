"""``mc_adc_scale``: phase-current ADC codes to per-unit currents.

Bit-true model of ``fpga_vhdl/mc_adc_scale.vhd``.
"""

from __future__ import annotations

import numpy as np

from ..mc_fix import Ovf, Rnd, mc_fix_mult, mc_fix_sub, mc_fix_sub_fmt
from ._block import FpgaBlock


class mc_adc_scale(FpgaBlock):
    """``i_a, i_b = (adc_a - adc_offset) * adc_scale, (adc_b - adc_offset) * adc_scale``.

    ``adc_a``, ``adc_b`` are raw codes of format ``adc_code`` ((0,12,0));
    ``adc_offset`` ((0,12,0), the code of zero current) and ``adc_scale``
    ((0,1,24), per-unit current per LSB) are the spec's coefficients;
    ``i_a``, ``i_b`` have format ``i_phase`` ((1,1,16), 1.0 = I_BASE).

    Scaling and overflow: the difference is exact in (1,12,0), the product
    exact in (1,13,24); one rounding (HALF_UP) to ``i_phase``, then SAT.  For
    the paper's spec the scale is 2**-11 exactly and the result spans
    [-1, 1 - 2**-11]: neither rounding nor saturation acts, but both are
    there for specs whose scale is not a power of two or whose range exceeds
    the format.

    Error bound against ``(adc - offset) * scale_ideal`` (unsaturated)::

        |i - ideal| <= |adc_scale - scale_ideal| * 2**12 + 2**-(F + 1)

    Pipeline (VHDL): 2 cycles, one pair per clock.  Cycle 1 subtracts the
    offset; cycle 2 multiplies, rounds, saturates.
    """

    INPUTS = (("adc_a", "adc_code"), ("adc_b", "adc_code"))
    OUTPUTS = (("i_a", "i_phase"), ("i_b", "i_phase"))
    LATENCY = 2
    II = 1

    def __init__(self, params=None) -> None:
        super().__init__(params)
        self.adc_fmt = self.fmt("adc_code")
        off, sc = self.params.coefs["adc_offset"], self.params.coefs["adc_scale"]
        self.offset, self.offset_fmt = off.code, off.fmt
        self.scale, self.scale_fmt = sc.code, sc.fmt
        self.d_fmt = mc_fix_sub_fmt(self.adc_fmt, self.offset_fmt)
        self.i_fmt = self.fmt("i_phase")

    def _one(self, adc):
        d = mc_fix_sub(adc, self.adc_fmt, self.offset, self.offset_fmt, self.d_fmt, Rnd.FLOOR, Ovf.WRAP)  # exact
        return mc_fix_mult(d, self.d_fmt, self.scale, self.scale_fmt, self.i_fmt, Rnd.HALF_UP, Ovf.SAT)

    def step(self, state, adc_a, adc_b):
        """(i_a, i_b) codes of ``i_phase``."""
        return self._one(adc_a), self._one(adc_b)

    def error_bound(self) -> float:
        sc = self.params.coefs["adc_scale"]
        return abs(sc.error) * 2**self.adc_fmt.width + 2.0 ** -(self.i_fmt.f + 1)

    def corner_inputs(self):
        """Every code on each channel (the other reversed), and every pair of
        a dense set of codes around the offset and the ends."""
        f = self.adc_fmt
        c = sorted({*range(0, 8), *range(self.offset - 8, self.offset + 9), *range(f.max_code - 7, f.max_code + 1)})
        a, b = np.meshgrid(np.array(c, dtype=np.int64), np.array(c, dtype=np.int64))
        every = np.arange(f.max_code + 1, dtype=np.int64)
        return {"adc_a": np.concatenate([every, a.ravel()]), "adc_b": np.concatenate([every[::-1], b.ravel()])}
