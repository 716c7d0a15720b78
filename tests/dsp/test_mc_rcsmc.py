"""mc_rcsmc, the reaching-law sliding-mode controller: the ESO feed-forward.

Also of this block: anti-windup and reset, tests/dsp/test_dsp_model.py (``-k mc_rcsmc``);
the C twin, tests/dsp/test_c_equality.py; the bound against float, tests/test_fixed_vs_float.py."""

from __future__ import annotations

import numpy as np

from firmware_model.dsp import mc_rcsmc

from .codes import S, code, cval, real


def test_rcsmc_feed_forward_cancels_the_disturbance_estimate():
    """e = 0 and a steady reference: u = -inv_g_ts z2 (+ s1 = 0)."""
    m = mc_rcsmc()
    z2 = code(np.array([1e-4, -2e-4, 3e-3]), S["eso_z2"])
    st = m.reset(3)
    wr = code(np.full(3, 0.25), S["omega"])
    for _ in range(3):
        iq, _ = m.step(st, wr, wr, z2)
    expect = np.clip(-cval("inv_g_ts") * real(z2, S["eso_z2"]), -cval("cur_limit"), cval("cur_limit"))
    assert np.abs(real(iq, S["iq_ref"]) - expect).max() < 1e-8
    assert not st.s1.any()  # sigma = 0 -> no switching increment
