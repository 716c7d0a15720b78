"""``mc_sincos``: sine and cosine of the electrical angle from the generated table.

Bit-true model of ``fpga_vhdl/mc_sincos.vhd``.
"""

from __future__ import annotations

import math

import numpy as np

from ..mc_fix import FixFmt, Ovf, Rnd, as_codes, mc_fix_add, mc_fix_mult, mc_fix_mult_fmt, mc_fix_sub, table_read
from ._block import FpgaBlock


def step_fmt(table: np.ndarray, t_fmt: FixFmt) -> FixFmt:
    """Narrowest signed format with ``t_fmt.f`` fractional bits that holds every
    difference of neighbouring entries (wrapping), ``T[k+1 mod N] - T[k]``.

    The VHDL computes the same format from the same table at elaboration
    (``step_fmt_c`` in mc_sincos.vhd); the difference is then exact in it."""
    d = np.roll(table, -1) - table
    m = int(max(d.max(), -d.min() - 1, 0))
    bits = max(m.bit_length(), 1)  # value bits below the sign
    return FixFmt(1, bits - t_fmt.f, t_fmt.f)


class mc_sincos(FpgaBlock):
    """``sin``, ``cos`` of ``theta_elec`` (unsigned binary turns).

    Table and interpolation: ``sin_table`` holds ``T[k] = sin(2 pi k / N)``,
    ``k = 0 .. N-1``, ``N = 2**sin_bits`` (1024 for the paper's spec), in
    format ``sin_table`` ((1,1,16)), quantised once by the generator.  The
    angle ``theta`` of format ``(0,0,F)`` (F = 16) splits into the index
    ``k = theta >> (F - sin_bits)`` (top ``sin_bits`` bits) and the fraction
    ``r = theta mod 2**(F - sin_bits)`` of format ``(0,0,F - sin_bits)``;
    then::

        sin = T[k] + (T[k+1 mod N] - T[k]) * r
        cos = T[c] + (T[c+1 mod N] - T[c]) * r,  c = k + N/4 mod N

    (``cos(x) = sin(x + 1/4 turn)`` exactly, a quarter turn being N/4 table
    steps).  The step ``T[k+1] - T[k]`` is exact in :func:`step_fmt` of the
    table ((1,-6,16): 11 bits), the product exact, and the sum is rounded once
    to ``sin_cos`` with HALF_UP and saturated (SAT; the table's largest entry
    is 1.0, so saturation never acts for a valid table).

    Scaling and overflow: a single rounding (HALF_UP, ties toward +inf) of the
    exact interpolated value to ``sin_cos``; SAT at its range.

    Error bound against ``sin(2 pi theta)`` at the exact angle of the code::

        |sin - sin(2 pi theta)| <= e_table + (2 pi / N)**2 / 8 + 2**-(F_out + 1)

    ``e_table`` the table's largest quantisation error (interpolating between
    two entries carries at most that), ``(2 pi/N)**2/8`` the linear
    interpolation error of a function with ``|f''| <= 1`` over a step of
    ``2 pi / N`` rad, and half an output lsb for the final rounding: for the
    paper's spec 7.58e-6 + 4.71e-6 + 7.63e-6 = 1.99e-5 (1.31 lsb).  The same
    for cos.  :meth:`error_bound` computes it from the spec.

    Pipeline (VHDL): 5 cycles, one angle per clock.  Cycle 1 reads the four
    table entries (synchronous ROM reads); cycle 2 registers them; cycle 3
    forms the steps, cycle 4 the products; cycle 5 adds, rounds and
    saturates.
    """

    INPUTS = (("theta_elec", "theta_elec"),)
    OUTPUTS = (("sin", "sin_cos"), ("cos", "sin_cos"))
    LATENCY = 5
    II = 1

    def __init__(self, params=None) -> None:
        super().__init__(params)
        t = self.params.tables["sin_table"]
        self.table = t.codes.astype(np.int64)
        self.t_fmt = t.fmt
        self.n = len(self.table)
        self.sin_bits = self.n.bit_length() - 1
        th = self.fmt("theta_elec")
        if th.s != 0 or th.i != 0:
            raise ValueError(f"mc_sincos: theta_elec must be unsigned turns (0,0,F), not {th}")
        if self.n != 1 << self.sin_bits or th.f <= self.sin_bits:
            raise ValueError(f"mc_sincos: sin_table size {self.n} must be 2**sin_bits < 2**{th.f}")
        self.frac_bits = th.f - self.sin_bits
        self.r_fmt = FixFmt(0, 0, self.frac_bits)
        self.d_fmt = step_fmt(self.table, self.t_fmt)
        self.p_fmt = mc_fix_mult_fmt(self.d_fmt, self.r_fmt)
        self.y_fmt = self.fmt("sin_cos")

    def _interp(self, k: np.ndarray, r: np.ndarray) -> np.ndarray:
        t0 = table_read(self.table, k)
        t1 = table_read(self.table, (k + 1) & (self.n - 1))
        d = mc_fix_sub(t1, self.t_fmt, t0, self.t_fmt, self.d_fmt, Rnd.FLOOR, Ovf.WRAP)  # exact
        p = mc_fix_mult(d, self.d_fmt, r, self.r_fmt, self.p_fmt, Rnd.FLOOR, Ovf.WRAP)  # exact
        return mc_fix_add(t0, self.t_fmt, p, self.p_fmt, self.y_fmt, Rnd.HALF_UP, Ovf.SAT)

    def step(self, state, theta_elec):
        """(sin, cos) codes of ``sin_cos`` for ``theta_elec`` codes."""
        th = as_codes(theta_elec)
        k = th >> self.frac_bits
        r = th & ((1 << self.frac_bits) - 1)
        c = (k + self.n // 4) & (self.n - 1)
        return self._interp(k, r), self._interp(c, r)

    # --- contract ----------------------------------------------------------------

    def error_bound(self) -> float:
        """Bound on ``|sin - sin(2 pi theta)|`` (and cos) in real units, from the spec."""
        e_table = self.params.tables["sin_table"].max_error
        return e_table + (2 * math.pi / self.n) ** 2 / 8 + 2.0 ** -(self.y_fmt.f + 1)

    def corner_inputs(self):
        """Every angle code (2**16 for the paper's spec: the angle wrap, each
        table entry and every fraction), when there are at most 2**20."""
        th = self.fmt("theta_elec")
        if th.width <= 20:
            return {"theta_elec": np.arange(th.max_code + 1, dtype=np.int64)}
        k = np.arange(self.n, dtype=np.int64) << self.frac_bits
        return {"theta_elec": np.concatenate([k, k + (1 << self.frac_bits) - 1, k + (1 << (self.frac_bits - 1))])}
