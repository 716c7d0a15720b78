"""mc_eso, the extended state observer: z2 converges to a constant disturbance.

Also of this block: the C twin, tests/dsp/test_c_equality.py (``-k mc_eso``); reset,
tests/dsp/test_dsp_model.py; the bound against float, tests/test_fixed_vs_float.py."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.dsp import mc_eso
from firmware_model.dsp._common import retuned
from firmware_model.spec.schema import ESO_INPUTS

from .codes import P, S, code, cval, real


@pytest.mark.parametrize("eso_input", ["iq_ref", "measured"])
def test_eso_z2_converges_to_a_constant_disturbance(eso_input):
    """Plant omega[k+1] = omega[k] + eso_g_ts iq + h (h per period, speed_rpm),
    iq nearly cancelling h (the speed drifts slowly): z2 settles to h, fed iq_ref or the
    measured i_q (the same current in i_dq: codes on both grids)."""
    m = mc_eso(retuned(P, {"eso_input": ESO_INPUTS.index(eso_input)}))
    g = cval("eso_g_ts")
    i_q = code(np.array([0.0, 0.1, -0.2, 0.3]), S["i_dq"])
    iq_c = i_q << (S["iq_ref"].f - S["i_dq"].f)
    drift = np.array([0.0, 1e-6, -2e-6, 5e-7])
    h = drift - g * real(iq_c, S["iq_ref"])
    st = m.reset(4)
    w = np.full(4, 0.1)
    for _ in range(40000):  # 4 s: the slow observer pole is ~-10 rad/s
        m.step(st, code(w, S["omega"]), iq_c, i_q)
        w = w + g * real(iq_c, S["iq_ref"]) + h
    z2 = real(st.z2, S["eso_z2"])
    assert np.abs(z2 - h).max() < 1e-3 * np.abs(h).max() + 1e-9, (z2, h)
    assert np.abs(real(st.z1, S["eso_z1"]) - w).max() < 1e-5


def test_measured_input_is_i_q_and_only_i_q():
    """eso_input = measured: z1 moves by eso_g_ts * i_q (i_q resized exactly to iq_ref's
    format), whatever iq_ref; the other inputs ignore i_q."""
    meas = mc_eso(retuned(P, {"eso_input": 2}))
    ref = mc_eso(retuned(P, {"eso_input": 0}))  # iq_ref: ignores i_q
    i_q = code(np.array([0.25, -0.5]), S["i_dq"])
    iq_ref = code(np.array([-0.1, 0.3]), S["iq_ref"])
    for m, a, b in ((meas, (iq_ref, i_q), (-iq_ref, i_q)), (ref, (iq_ref, i_q), (iq_ref, -i_q))):
        za, zb = m.reset(2), m.reset(2)
        m.step(za, np.zeros(2, np.int64), *a)
        m.step(zb, np.zeros(2, np.int64), *b)
        assert np.array_equal(za.z1, zb.z1)
    st = meas.reset(2)
    meas.step(st, np.zeros(2, np.int64), iq_ref, i_q)
    want = real(i_q, S["i_dq"]) * cval("eso_g_ts")
    assert np.abs(real(st.z1, S["eso_z1"]) - want).max() <= 2.0 ** -S["eso_z1"].f
