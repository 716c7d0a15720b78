"""``mc_park_ipark``: Park and inverse Park on one set of four multipliers.

Bit-true model of ``fpga_vhdl/mc_park_ipark.vhd``, the entity ``mc_current_loop``
shares between the two transforms (they never run in the same clock), and of which
``mc_park`` and ``mc_ipark`` are the two halves: one exact sum of two exact products,
rounded once.  Not a block of its own in ``BLOCKS``: its two output strobes do not fit
the one-strobe stream bench, and its two halves are checked as ``mc_park`` and
``mc_ipark``.
"""

from __future__ import annotations

import numpy as np

from ..mc_fix import FixFmt, Ovf, Rnd, mc_fix_add, mc_fix_mult, mc_fix_mult_fmt, mc_fix_sub


def mc_park_ipark(x, y, x_fmt: FixFmt, s, c, sc_fmt: FixFmt, r_fmt: FixFmt, inverse: bool):
    """``(x c + y s, y c - x s)`` in ``r_fmt`` (HALF_UP, SAT), Park (rotation by
    ``-theta``); with ``inverse`` the inverse Park ``(x c - y s, y c + x s)``."""
    p_fmt = mc_fix_mult_fmt(x_fmt, sc_fmt)
    xc = mc_fix_mult(x, x_fmt, c, sc_fmt, p_fmt, Rnd.FLOOR, Ovf.WRAP)  # exact
    ys = mc_fix_mult(y, x_fmt, s, sc_fmt, p_fmt, Rnd.FLOOR, Ovf.WRAP)
    yc = mc_fix_mult(y, x_fmt, c, sc_fmt, p_fmt, Rnd.FLOOR, Ovf.WRAP)
    xs = mc_fix_mult(x, x_fmt, s, sc_fmt, p_fmt, Rnd.FLOOR, Ovf.WRAP)
    if not inverse:
        u = mc_fix_add(xc, p_fmt, ys, p_fmt, r_fmt, Rnd.HALF_UP, Ovf.SAT)
        v = mc_fix_sub(yc, p_fmt, xs, p_fmt, r_fmt, Rnd.HALF_UP, Ovf.SAT)
    else:
        u = mc_fix_sub(xc, p_fmt, ys, p_fmt, r_fmt, Rnd.HALF_UP, Ovf.SAT)
        v = mc_fix_add(yc, p_fmt, xs, p_fmt, r_fmt, Rnd.HALF_UP, Ovf.SAT)
    return u, v


def rotation_ties(rng, n: int, x_ports, sc_ports, x_fmt: FixFmt, sc_fmt: FixFmt) -> dict:
    """Random x, y with sin and cos drawn from small multiples of half an
    input lsb-product step (0, +-2**(F-1), +-2**F, 3*2**(F-1)): the exact sums
    are multiples of 2**(F-1) lsb of the product, so about half of them are
    rounding ties of the output."""
    h = 1 << (sc_fmt.f - 1)
    pool = np.array([0, h, -h, 2 * h, -2 * h, 3 * h], dtype=np.int64)
    pool = pool[(pool >= sc_fmt.min_code) & (pool <= sc_fmt.max_code)]
    out = {p: rng.integers(x_fmt.min_code, x_fmt.max_code, n, endpoint=True) for p in x_ports}
    out.update({p: rng.choice(pool, n) for p in sc_ports})
    return out
