"""``cosim`` mode in lock step: the paper's three experiments x three
controllers with the FPGA current loop as the VHDL in GHDL
(`hilkit sim paper --mode fixed,cosim`, the CLI as a user runs it) give
traces identical, signal by signal and period by period, to the bit-true
model's -- plant, sensor codes, every FPGA output and state word, every DSP
loop-state word.  (fixed == sil: tests/test_cosim.py.)"""

from __future__ import annotations

import json

import pytest

from firmware_model.analysis import experiments
from firmware_model.cli import hilkit as cli
from firmware_model.sim import modes, scenario
from firmware_model.sim.trace import Trace, first_divergence
from firmware_model.spec import schema as spec_mod

pytestmark = [pytest.mark.ghdl, pytest.mark.slow]


def test_paper_in_fixed_and_cosim_is_identical(tmp_path):
    assert cli.main(["sim", "paper", "--mode", "fixed,cosim", "--out", str(tmp_path)]) == 0
    for s in ("step", "load", "noise"):
        for c in experiments.CONTROLLERS:
            a = Trace.load(tmp_path / "fixed" / f"{s}_{c}.npz")
            b = Trace.load(tmp_path / "cosim" / f"{s}_{c}.npz")
            assert b.meta["mode"] == "cosim" and b.meta["fpga"].startswith("vhdl")
            assert len(b.t) > 500 and "fpga.pi.s_q" in b and "fpga.enc.position" in b
            assert first_divergence(a, b) is None, f"{s}/{c}: {first_divergence(a, b)}"
    data = json.loads((tmp_path / "modes.json").read_text())
    assert data["metrics"]["fixed"] == data["metrics"]["cosim"]
    assert "| float" not in (tmp_path / "modes.md").read_text()  # only the modes asked for
    assert "| fixed | cosim | paper |" in (tmp_path / "modes.md").read_text()


@pytest.mark.gcc
def test_cosim_with_the_firmware_c_as_dsp():
    """DSP as the gcc-built firmware and FPGA as the VHDL: the whole firmware
    as real code, against the model."""
    sp = spec_mod.load()
    sc = scenario.load("load")
    a = modes.run(sp, sc, "csmc", mode="fixed")
    b = modes.run(sp, sc, "csmc", mode="cosim", dsp="c")
    assert b.meta["dsp"] == "c"
    assert first_divergence(a, b) is None, first_divergence(a, b)


@pytest.mark.gcc
def test_cosim_with_the_measured_eso_input():
    """dsp.eso_input = measured (the default spec's): the DSP's ESO reads the VHDL top's i_q
    port, and the loop equals the model's, DSP as model and as C; retuned at run time to iq_ref
    (a runtime code the cosim job carries) it equals the model's again, and differs."""
    from firmware_model.build import accept
    from firmware_model.dsp._common import retuned

    sp = spec_mod.load()
    assert sp["dsp"]["eso_input"] == "measured"
    sc = scenario.load("load")
    a = modes.run(sp, sc, "rcsmc", mode="fixed")
    for dsp in ("model", "c"):
        b = modes.run(sp, sc, "rcsmc", mode="cosim", dsp=dsp)
        assert first_divergence(a, b) is None, (dsp, first_divergence(a, b))
    p = retuned(accept(sp), {"eso_input": 0})
    r = modes.run(sp, sc, "rcsmc", mode="fixed", params=p)
    b = modes.run(sp, sc, "rcsmc", mode="cosim", params=p, dsp="c")
    assert first_divergence(r, b) is None, first_divergence(r, b)
    assert first_divergence(a, r) is not None  # the input acts
