"""mc_ma_deriv: the moving-average derivative of the speed error (Note 4).

    de[k] = (e[k] - e[k-N]) / N        (per velocity-loop period)

which is the mean of the last N first differences.  N = ``moving_average_len``
must be a power of two (the division is a shift).  State ``e_hist`` holds
e[k-1] .. e[k-N] (``e_hist[0]`` the newest), zero after reset.  Input ``e``
(``omega_err``), output ``de`` (``omega_delta``).

Scaling and overflow:
    e[k] - e[k-N] is exact (one more integer bit than omega_err); the
    division by N = 2**n is a shift by -n, rounded HALF_UP to the fractional
    bits of omega_delta and saturated (SAT) to its range.  With the paper's
    formats (omega_err (1,2,30), N = 8, omega_delta (1,1,40)) it is exact and
    never saturates.  No intermediate exceeds 63 bits (checked from the
    formats when the block is built).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_model.spec.params import Params

from ..mc_fix import as_codes, mc_fix_shift, mc_fix_sub, mc_fix_sub_fmt
from ._common import FLOOR, HALF_UP, SAT, WRAP, DspBlock, sig, state_field


@dataclass
class mc_ma_deriv_t:
    e_hist: np.ndarray = state_field("omega_err")  # (N, batch): e[k-1-j] at row j


class mc_ma_deriv(DspBlock):
    """Bit-true model of ``mc_ma_deriv``."""

    INPUTS = (("e", "omega_err"),)
    OUTPUTS = (("de", "omega_delta"),)
    STATEFUL = True
    USES_COEFS = False  # its C step takes no mc_dsp_coefs_t

    def __init__(self, params: Params | None = None):
        super().__init__(params)
        p = self.params
        self.n = int(p.spec["dsp"]["moving_average_len"])
        if self.n & (self.n - 1):
            raise ValueError(
                f"dsp.moving_average_len = {self.n}: mc_ma_deriv needs a power of two (the division by N is a shift)"
            )
        self.shift = self.n.bit_length() - 1
        self.e_fmt = sig(p, "omega_err")
        self.de_fmt = sig(p, "omega_delta")
        self.diff_fmt = mc_fix_sub_fmt(self.e_fmt, self.e_fmt)
        self.check()

    def reset(self, batch: int) -> mc_ma_deriv_t:
        return mc_ma_deriv_t(np.zeros((self.n, batch), dtype=np.int64))

    def step(self, st: mc_ma_deriv_t, e) -> tuple[np.ndarray]:
        e = as_codes(e)
        h = st.e_hist
        diff = mc_fix_sub(e, self.e_fmt, h[-1], self.e_fmt, self.diff_fmt, FLOOR, WRAP)
        de = mc_fix_shift(diff, self.diff_fmt, -self.shift, self.de_fmt, HALF_UP, SAT)
        if self.n > 1:
            h[1:] = h[:-1]
        h[0] = e
        return (de,)
