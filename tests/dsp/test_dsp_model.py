"""What the bit-true DSP blocks mean (firmware_model/dsp), the checks shared by several
blocks: reset gives zeros, and the velocity controllers' anti-windup at the limit.  The
parametrisations are named by block stem (``-k mc_csmc``); each block's own checks are in
tests/dsp/test_mc_<block>.py.

These are tests of meaning, so they compare with real numbers within stated bounds; the
bit-for-bit C equality is tests/dsp/test_c_equality.py."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from firmware_model.dsp import BLOCKS, mc_rcsmc
from firmware_model.dsp._common import field_names, state_to_words

from .codes import P, S, code, real

#: the velocity controllers, by block stem
VELOCITY = {n: BLOCKS[n] for n in ("mc_vel_pi", "mc_csmc", "mc_rcsmc")}


@pytest.mark.parametrize("name", [n for n in BLOCKS if BLOCKS[n].STATEFUL])
def test_reset_gives_zeros(name):
    m = BLOCKS[name]()
    st = m.reset(7)
    w = state_to_words(st)
    assert w.shape == (7, len(field_names(st))) and not w.any()
    for f in dataclasses.fields(st):
        v = getattr(st, f.name)
        if not dataclasses.is_dataclass(v):
            assert v.dtype == np.int64 and v.shape[-1] == 7


@pytest.mark.parametrize("cls", list(VELOCITY.values()), ids=list(VELOCITY))
def test_velocity_anti_windup_holds_at_the_limit_and_releases(cls):
    m = cls()
    st = m.reset(2)
    lim_iq = P.coefs["cur_limit"].code << (S["iq_ref"].f - P.coefs["cur_limit"].fmt.f)
    wr = code([0.5, -0.5], S["omega"])
    w0 = np.zeros(2, dtype=np.int64)
    extra = (np.zeros(2, dtype=np.int64),) if cls is mc_rcsmc else ()
    # The RCSMC terminal term alone reaches at most rcsmc_c0 (|T| <= 1: 8.4 A with the spec's
    # c0 = 1000) < cur_limit: a disturbance estimate z2 (feed-forward -z2/g) drives it into the
    # limit, and is gone (0) for the release below.
    sat_extra = (code([-0.01, 0.01], S["eso_z2"]),) if cls is mc_rcsmc else ()
    s1 = []
    for _ in range(5000):  # long saturation: the speed is stuck at 0
        iq, sat = m.step(st, wr, w0, *sat_extra)
        s1.append(st.s1.copy())
    assert np.array_equal(iq, [lim_iq, -lim_iq]) and np.array_equal(sat, [1, -1])
    s1 = np.array(s1)
    assert np.all(np.abs(s1[-1]) <= np.abs(s1[10]) + 1)  # no wind-up while clamped
    s1_sat = np.abs(real(s1[-1], S["integrator"]))
    assert np.all(s1_sat < 1.0)  # bounded by the limit plus the other terms, not 128
    # release: the speed overshoots the reference slightly -> out of the limit within a few steps
    w_over = wr + np.sign(wr) * code(1e-4, S["omega"])
    left = None
    for k in range(200):
        _, sat = m.step(st, wr, w_over, *extra)
        if np.all(sat == 0):
            left = k
            break
    assert left is not None and left < 50
