"""mc_pos_pi, the position PI: speed-reference limits, anti-windup, the linear formula.

Also of this block: the C twin, tests/dsp/test_c_equality.py (``-k mc_pos_pi``); reset,
tests/dsp/test_dsp_model.py; the bound against float, tests/test_fixed_vs_float.py."""

from __future__ import annotations

import numpy as np

from firmware_model.dsp import mc_pos_pi

from .codes import S, code, cval, real


def test_position_pi_limits_and_anti_windup():
    m = mc_pos_pi()
    st = m.reset(3)
    one = 1 << S["omega"].f
    th = S["position"]
    ref = code([10.0, -10.0, 0.001], th)
    z = np.zeros(3, dtype=np.int64)
    for _ in range(3000):
        w_ref, sat = m.step(st, ref, z)
    assert w_ref[0] == one and w_ref[1] == -one
    assert np.array_equal(sat[:2], [1, -1])
    assert np.all(np.abs(real(st.s[:2], S["omega_integrator"])) <= 1.0 + 1e-6)  # held at the limit
    # small error: kp e + accumulated ki e
    kp, ki = cval("pos_kp"), cval("pos_ki_ts")
    expect = kp * 0.001 + 3000 * ki * real(ref[2], th)
    assert abs(real(w_ref[2], S["omega"]) - expect) < 1e-6
