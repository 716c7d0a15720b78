"""A drive spec of another firmware build than the committed headers' (the uniform reading,
paper_drive_uniform.toml: alpha 0.5 is another x^alpha table) runs wherever the default spec
runs: its firmware is built from its own generated headers in the build cache
(sim.firmware.firmware_include, sim.cosim_ghdl.params_package), never the committed one."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.build import accept, build_hash32, load_params
from firmware_model.build.axes import drive_build
from firmware_model.cli.hilkit import main
from firmware_model.sim import modes, scenario
from firmware_model.sim.cosim_ghdl import params_package
from firmware_model.sim.firmware import board_epk, firmware_include
from firmware_model.spec.schema import load, uniform_spec_path

UNIFORM = load(uniform_spec_path())
SHORT = '[scenario]\nname = "short"\nduration_s = 0.004\n[reference]\npoints = [[0.0, 0.0], [0.0005, 600.0]]\n'


def test_the_uniform_reading_is_another_build_with_its_own_headers():
    p, q = load_params(None), accept(UNIFORM)
    assert build_hash32(q) != build_hash32(p)
    assert firmware_include(drive_build(p)) is None and params_package(p) == {}  # the committed files
    inc, pkg = firmware_include(drive_build(q)), params_package(q)
    assert f"0x{build_hash32(q):08x}" in (inc / "mc_params.h").read_text()
    assert f'x"{build_hash32(q):08x}"' in pkg["mc_params_pkg.vhd"].read_text()


@pytest.mark.gcc
@pytest.mark.parametrize("controller", ["rcsmc", "pi"])
def test_sil_of_another_build_equals_its_fixed_model(tmp_path, controller):
    (tmp_path / "short.toml").write_text(SHORT)
    sc = scenario.load(tmp_path / "short.toml")
    fixed, sil = (modes.run(UNIFORM, sc, controller, mode=m) for m in ("fixed", "sil"))
    assert sil.meta["mode"] == "sil" and np.ptp(fixed["omega"]) > 100.0
    for name in fixed.names:
        assert np.array_equal(fixed[name], sil[name]), name


@pytest.mark.gcc
def test_a2l_of_another_build_is_of_its_own_image(tmp_path, capsys):
    """`hilkit a2l --spec` builds the spec's board image: the A2L's EPK names its build."""
    from hil import a2l

    out = tmp_path / "uniform.a2l"
    assert main(["a2l", "--spec", str(uniform_spec_path()), "--out", str(out)]) == 0
    epk, _ = a2l.mod_par_epk(out.read_text())
    assert epk == board_epk(accept(UNIFORM)) != board_epk(load_params(None))
    assert f"build {build_hash32(accept(UNIFORM)):08x}" in epk


@pytest.mark.gcc
@pytest.mark.ghdl
@pytest.mark.slow
def test_cosim_of_another_build_equals_its_fixed_model(tmp_path):
    """The VHDL with the spec's own mc_params_pkg and the DSP as its own firmware C."""
    from firmware_model.sim.trace import first_divergence

    (tmp_path / "short.toml").write_text(SHORT)
    sc = scenario.load(tmp_path / "short.toml")
    a = modes.run(UNIFORM, sc, "rcsmc", mode="fixed")
    b = modes.run(UNIFORM, sc, "rcsmc", mode="cosim", dsp="c")
    assert b.meta["dsp"] == "c" and b.meta["fpga"].startswith("vhdl")
    assert first_divergence(a, b) is None, first_divergence(a, b)


@pytest.mark.gcc
def test_the_emulated_board_of_another_build_runs_it():
    """`board emulate --spec`'s board: the firmware of the spec's build, its table the spec's."""
    from hil.emulator import EmulatedBoard

    q = accept(UNIFORM)
    board = EmulatedBoard(q)
    assert board.lib.mc_fw_emu_build_hash32() == build_hash32(q)
    assert board.params_table() == [c.code for c in q.coefs.values()]


@pytest.mark.gcc
@pytest.mark.qemu
@pytest.mark.slow
def test_the_qemu_board_of_another_build_runs_it(tmp_path):
    """`board emulate --target qemu-m3 --spec`'s image: Cortex-M3 code of the spec's build."""
    from hil import qemu_m3
    from hil.host import Board
    from hil.transport import open_transport

    q = accept(UNIFORM)
    with qemu_m3.QemuBoard(qemu_m3.build(q), tmp_path / "flash.bin") as board:
        with Board(open_transport(f"rs485:{board.url}"), timeout=0.3, retries=2) as host:
            i = host.identify()
    assert (i["spec_hash32"], i["build_hash32"]) == (q.spec_hash32, build_hash32(q))
