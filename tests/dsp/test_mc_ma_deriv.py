"""mc_ma_deriv, the moving-average derivative: a ramp gives its slope.

Also of this block: the C twin, tests/dsp/test_c_equality.py (``-k mc_ma_deriv``); reset,
tests/dsp/test_dsp_model.py."""

from __future__ import annotations

import numpy as np

from firmware_model.dsp import mc_ma_deriv

from .codes import S, code, real


def test_ma_deriv_of_a_ramp_is_its_slope():
    m = mc_ma_deriv()
    n = m.n
    slope = np.array([0, 1, -1, 12345, -(1 << 20)], dtype=np.int64)
    st = m.reset(len(slope))
    out = [m.step(st, slope * (k + 1))[0] for k in range(3 * n)]
    de = S["omega_delta"]
    for k in range(n, 3 * n):  # the history is full: exactly the slope per period
        assert np.array_equal(out[k], slope << (de.f - S["omega_err"].f))
    assert np.array_equal(out[0], code(real(slope, S["omega_err"]) / n, de))  # zero history after reset
