"""``firmware_model.fpga.verify.verify_vhdl`` (behind ``hilkit verify vhdl``)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.fpga import BLOCKS
from firmware_model.fpga import verify


def test_verify_vhdl_reports_per_block():
    (res,) = verify.verify_vhdl("mc_clarke", 5000)
    assert res["block"] == "mc_clarke" and res["ok"] and res["mismatches"] == 0
    assert res["vectors"] == res["checked"] == 5000
    assert res["latency"] == BLOCKS["mc_clarke"].LATENCY
    assert res["sim_s"] > 0 and res["vectors_per_s"] > 0
    assert set(res) >= {"vectors", "mismatches", "sim_s", "vectors_per_s", "backend", "shards"}


def test_verify_vhdl_unknown_block():
    with pytest.raises(KeyError, match="mc_nope"):
        verify.verify_vhdl("mc_nope", 10)


def test_streams_cover_every_vector_once_with_bubbles():
    m = BLOCKS["mc_park"]()
    streams = verify.stream_vectors(m, 30_000, seed=2, shards=3)
    stim = m.stimulus(30_000, seed=2)
    got = {k: [] for k in stim}
    for st in streams:
        assert (st.valid == 0).any() and st.valid[:64].all() and not st.reset.any() and not st.wait.any()
        for k in stim:
            got[k].append(st.valid_inputs()[k])
        ref = m.run(st.valid_inputs())
        assert all((ref[k] == st.valid_expected()[k]).all() for k in ref)
    assert all(np.array_equal(np.concatenate(got[k]), stim[k]) for k in stim)
