"""mc_eso, the extended state observer: z2 converges to a constant disturbance.

Also of this block: the C twin, tests/dsp/test_c_equality.py (``-k mc_eso``); reset,
tests/dsp/test_dsp_model.py; the bound against float, tests/test_fixed_vs_float.py."""

from __future__ import annotations

import numpy as np

from firmware_model.dsp import mc_eso

from .codes import S, code, cval, real


def test_eso_z2_converges_to_a_constant_disturbance():
    """Plant omega[k+1] = omega[k] + eso_g_ts iq + h (h per period, speed_rpm),
    iq nearly cancelling h (the speed drifts slowly): z2 settles to h."""
    m = mc_eso()
    g = cval("eso_g_ts")
    iq_c = code(np.array([0.0, 0.1, -0.2, 0.3]), S["iq_ref"])
    drift = np.array([0.0, 1e-6, -2e-6, 5e-7])
    h = drift - g * real(iq_c, S["iq_ref"])
    st = m.reset(4)
    w = np.full(4, 0.1)
    for _ in range(40000):  # 4 s: the slow observer pole is ~-10 rad/s
        m.step(st, code(w, S["omega"]), iq_c)
        w = w + g * real(iq_c, S["iq_ref"]) + h
    z2 = real(st.z2, S["eso_z2"])
    assert np.abs(z2 - h).max() < 1e-3 * np.abs(h).max() + 1e-9, (z2, h)
    assert np.abs(real(st.z1, S["eso_z1"]) - w).max() < 1e-5
