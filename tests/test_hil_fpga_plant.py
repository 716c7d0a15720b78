"""The emulated board with the drive's physics (hil.emulator.FpgaPlant): the
gcc-built firmware behind the bit-true FPGA and the float PMSM is the
simulator's sil loop -- a velocity step on the board gives, code for code,
the firmware loop's trace (firmware_model/sim/modes.py, fixed mode)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.build import accept, build_hash32
from firmware_model.dsp._common import retuned
from firmware_model.sim import modes, scenario
from firmware_model.sim.firmware import CONTROLLERS, MODES
from firmware_model.spec import schema as spec_mod
from firmware_model.spec.schema import ESO_INPUTS
from hil.emulator import EmulatedBoard

SPEC = spec_mod.load()


@pytest.mark.gcc
@pytest.mark.parametrize(("controller", "eso_input"), [("rcsmc", "iq_ref"), ("pi", "iq_ref"), ("rcsmc", "measured")])
def test_board_with_fpga_plant_is_the_firmware_loop(tmp_path, controller, eso_input):
    """A velocity step on the board equals the fixed loop code for code, also with the ESO fed
    the FPGA's i_q (eso_input measured, written to the board as a runtime parameter): the board
    hands the firmware the FPGA's i_q register beside its speed and position."""
    params = retuned(accept(SPEC), {"eso_input": ESO_INPUTS.index(eso_input)})
    p = tmp_path / "step0.toml"
    p.write_text(
        '[scenario]\nname = "step0"\nduration_s = 0.01\n\n[reference]\nkind = "velocity"\n'
        'interp = "step"\npoints = [[0.0, 800.0]]\n\n[load]\npoints = [[0.0, 0.0]]\n'
    )
    tr = modes.run(SPEC, scenario.load(p), controller, mode="fixed", params=params)
    board = EmulatedBoard(plant="fpga")
    codes = np.array([c.code for c in params.coefs.values()], np.int64)
    assert board.lib.mc_fw_emu_param_write(board.h, build_hash32(params), 0, len(codes), codes.ctypes.data) == 0
    target = int(tr["dsp.omega_ref"][0])
    assert board.lib.mc_fw_emu_motion_start(board.h, MODES["velocity"], CONTROLLERS[controller], target) == 0
    n_vel = len(tr.t) // 2
    got = {"dsp.iq_ref": [], "fpga.omega": [], "fpga.position": [], "fpga.cmp_a": [], "fpga.i_q": []}
    for _ in range(n_vel):
        board.run(1)
        got["dsp.iq_ref"].append(board.iq_ref_code)
        th, w = board.codes()
        got["fpga.omega"].append(w)
        got["fpga.position"].append(th)
        got["fpga.cmp_a"].append(int(board.plant.out["cmp_a"][0]))
        got["fpga.i_q"].append(board.plant.i_q())
    for name, v in got.items():
        # after board.run(1) of velocity step k: the DSP's output of period 2k and the FPGA's
        # registers of its last run, period 2k + 1 (the current loop runs every PWM period)
        want = tr[name][0::2] if name.startswith("dsp.") else tr[name][1::2]
        bad = np.flatnonzero(np.asarray(v) != want)
        assert len(bad) == 0, f"{name}: first difference at velocity step {bad[0]}: {v[bad[0]]} vs {want[bad[0]]}"
    assert board.plant.w * 60 / (2 * np.pi) > 400.0  # and it moved: 10 ms into the 800 rpm step
    assert np.ptp(got["fpga.cmp_a"]) > 100


@pytest.mark.gcc
def test_power_cut_clears_the_fpga_but_not_the_rotor():
    board = EmulatedBoard(plant="fpga")
    board.lib.mc_fw_emu_motion_start(board.h, MODES["velocity"], CONTROLLERS["pi"], 1 << 28)
    board.run(100)
    w = board.plant.w
    assert w > 10 and int(board.plant.state["pi"]["s_q"][0]) != 0
    board.reset()
    assert board.plant.w == w and int(board.plant.state["pi"]["s_q"][0]) == 0 and board.codes() == (0, 0)


def test_unknown_plant_refused():
    with pytest.raises(ValueError, match="plant 'hw'"):
        EmulatedBoard(plant="hw")
