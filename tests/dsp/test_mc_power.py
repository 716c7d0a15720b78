"""mc_power, the T(e) = sgn(e) |e|^alpha table: within its stated error, odd, monotone.

Also of this block: the C twin, tests/dsp/test_c_equality.py (``-k mc_power``); the pointwise
bound against float, tests/test_fixed_vs_float.py."""

from __future__ import annotations

import numpy as np

from firmware_model.dsp import mc_power

from .codes import P, S, real


def test_power_within_stated_error_odd_and_monotone():
    m = mc_power()
    alpha = P.spec["gains"]["alpha"]
    e = np.unique(
        np.concatenate(
            [
                np.arange(-5000, 5000),
                np.linspace(S["omega_err"].min_code, S["omega_err"].max_code, 400001).astype(np.int64),
                (np.geomspace(1, 2.0**32, 20000)).astype(np.int64),
            ]
        )
    )
    e = np.unique(np.concatenate([e, -e]))
    e = e[(e >= S["omega_err"].min_code + 1) & (e <= S["omega_err"].max_code)]
    (t,) = m(e)
    x = real(e, S["omega_err"])
    ideal = np.sign(x) * np.minimum(np.abs(x), 1.0) ** alpha
    err = np.abs(real(t, S["power_term"]) - ideal)
    bound = m.max_error()
    assert err.max() <= bound, (err.max(), bound)
    assert bound < 0.01  # 1024 intervals, alpha = 0.5: chord error 2**-7 on the first interval
    assert np.array_equal(m(-e)[0], -t) and m(np.zeros(1, np.int64))[0][0] == 0
    assert np.all(np.diff(t) >= 0)
    # away from the first intervals the error is near the table's quantisation
    far = np.abs(x) > 0.05
    assert err[far].max() < 1e-4
