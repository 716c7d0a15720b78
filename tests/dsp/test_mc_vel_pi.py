"""mc_vel_pi, the velocity PI: the real formula while unsaturated.

Also of this block: anti-windup and reset, tests/dsp/test_dsp_model.py (``-k mc_vel_pi``);
the C twin, tests/dsp/test_c_equality.py; the bound against float, tests/test_fixed_vs_float.py."""

from __future__ import annotations

import numpy as np

from firmware_model.dsp import mc_vel_pi

from .codes import S, code, cval, real


def test_vel_pi_matches_the_real_formula_when_unsaturated():
    m = mc_vel_pi()
    rng = np.random.default_rng(3)
    n = 10000
    st = m.reset(n)
    e = rng.uniform(-1e-4, 1e-4, size=n)
    wr = code(rng.uniform(-0.5, 0.5, size=n), S["omega"])
    w = wr - code(e, S["omega"])
    iq, _ = m.step(st, wr, w)
    e_r = real(wr - w, S["omega"])
    u = cval("pi_c4") * e_r + cval("pi_c5_ts") * e_r  # first step: no reference delta
    lim = cval("cur_limit")
    ok = np.abs(u) < lim
    assert ok.sum() > 1000
    assert np.abs(real(iq, S["iq_ref"])[ok] - u[ok]).max() < 4 * 2.0 ** -S["iq_ref"].f
