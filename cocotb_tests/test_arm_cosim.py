"""The manipulator in ``cosim`` (sim.arm_loop, cosim_ghdl.run_cosim_arm): both FPGAs as the
VHDL in GHDL (one lock-stepped simulation per core; all in one with ``sims=1``) against the
bit-true model (fixed), every code of every axis, every PWM period, with all six axes moving;
a swapped lane and a shared lane state reported; the command's modes table.

The runs are on edge A-B of the tilted cuboid (``manipulator_tilted``: the paper's cuboid with
the tool 30 deg off the vertical, no hold), where every joint moves from the first period --
on the paper's own scenario wrist2 is held on every edge.  Each run asserts that every axis's
position reference and measured position moved by MIN_COUNTS encoder counts or more over the
compared periods.  HILKIT_ARM_COSIM_SECONDS sets the length: 0.05 s in CI (1000 periods, all
moving); on request 0.1 (2000) or 1.875 (the whole edge A-B: 37 500 periods), e.g.
``HILKIT_ARM_COSIM_SECONDS=0.1 .venv/bin/python -m pytest cocotb_tests/test_arm_cosim.py -k equals``.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

try:
    import cocotb
except ImportError:  # pragma: no cover
    cocotb = None

from firmware_model.analysis.manipulator import first_difference
from firmware_model.sim import arm_loop
from firmware_model.sim.cosim_ghdl import run_cosim_arm
from firmware_model.verify import ghdl

pytestmark = pytest.mark.ghdl

COCOTB_MODULE = "cocotb_tests.test_arm_cosim"
SECONDS = float(os.environ.get("HILKIT_ARM_COSIM_SECONDS", "0.05"))
#: the least each axis moves over a compared run, in encoder counts (2^-17 turn: the codes of
#: dsp.theta_ref and fpga.position), as tests/test_arm_loop.py asks (the tilted edge's first
#: 50 ms: references >= 29 counts, measured positions >= 53)
MIN_COUNTS = 20


@pytest.fixture(scope="module")
def system():
    from firmware_model.spec.system import load_system

    return load_system()


@pytest.fixture(scope="module")
def tilted():
    from firmware_model.sim import trajectory

    sc = trajectory.load("manipulator_tilted")
    assert sc.hold_s == 0.0  # every period in motion
    return sc


def moved_counts(tr) -> dict[str, list[int]]:
    """Each axis's span of its position reference and measured position (counts) over ``tr``."""
    return {s: [int(np.ptp(tr[f"{s}_j{k}"])) for k in range(1, 7)] for s in ("dsp.theta_ref", "fpga.position")}


def test_cosim_equals_fixed_every_period_and_axis_while_moving(system, tilted):
    fx = arm_loop.run_arm(system, tilted, "rcsmc", "fixed", SECONDS, record_div=1)
    co = arm_loop.run_arm(system, tilted, "rcsmc", "cosim", SECONDS, record_div=1)
    n = round(SECONDS * 20_000)
    assert len(co.t) == n and co.meta["mode"] == "cosim" and co.meta["fpga"].startswith("vhdl")
    assert co.meta["cosim_sims"] == min(ghdl.jobs(), len(system.fpgas))  # a simulation per core
    codes = [k for k, u in fx.units.items() if u == "code"]
    assert len(codes) == 6 * 55 and all(f"fpga.pi.s_q_j{k}" in codes for k in range(1, 7))
    assert first_difference(fx, co) is None, first_difference(fx, co)
    assert all(np.array_equal(fx[c], co[c]) for c in codes)
    moved = moved_counts(co)
    assert all(min(v) >= MIN_COUNTS for v in moved.values()), moved  # all six axes moving
    print(
        f"\narm cosim == fixed: {n} periods, all six axes moving (counts {moved}), {len(codes)} codes each; "
        f"the loop {co.meta['periods_per_s']:.1f} periods/s, the run {co.meta['cosim_wall_s']:.1f} s; "
        f"one edge (37 500 periods) {37_500 / co.meta['periods_per_s'] / 60:.1f} min at this rate"
    )


def test_a_swapped_lane_is_reported_with_period_axis_signal_and_values(system, tilted):
    """The lanes of FPGA 1 fed axes 4 and 5 (J5, J4) the other way round, their results taken
    in the model's order (the cocotb test below): the first difference names the period, one of
    the two axes, the signal and both values.  Both FPGAs in one simulation (sims=1; the
    other tests run one per core)."""
    good = arm_loop.run_arm(system, tilted, "rcsmc", "fixed", 0.005, record_div=1)
    bad = run_cosim_arm(system, tilted, "rcsmc", 0.005, 1, cocotb_module=COCOTB_MODULE, sims=1)
    assert bad.meta["cosim_sims"] == 1
    d = first_difference(good, bad)
    assert d is not None and d["axis"] in (4, 5), d
    name, i = f"{d['signal']}_j{d['axis']}", d["period"]
    assert d["values"] == [int(good[name][i]), int(bad[name][i])] and d["values"][0] != d["values"][1]
    codes = [k for k, u in good.units.items() if u == "code"]
    assert all(np.array_equal(good[c][:i], bad[c][:i]) for c in codes)  # nothing differs before
    print(f"\nswapped lanes: {d}")


def test_a_shared_lane_state_is_reported_with_period_axis_signal_and_values(system, tilted):
    """Both FPGAs' lanes stepping one state in the VHDL (every lane select 0:
    cocotb_tests/arm_cosim_shared.py): the first difference names the period, the axis, an FPGA
    signal and both values, nothing different before."""
    good = arm_loop.run_arm(system, tilted, "pi", "fixed", 0.002, record_div=1)
    # one simulation: the module's step_all patch reaches both FPGAs
    bad = run_cosim_arm(system, tilted, "pi", 0.002, 1, cocotb_module="cocotb_tests.arm_cosim_shared", sims=1)
    d = first_difference(good, bad)
    assert d is not None and 1 <= d["axis"] <= 6 and d["signal"].startswith("fpga."), d
    name, i = f"{d['signal']}_j{d['axis']}", d["period"]
    assert d["values"] == [int(good[name][i]), int(bad[name][i])] and d["values"][0] != d["values"][1]
    codes = [k for k, u in good.units.items() if u == "code"]
    assert all(np.array_equal(good[c][:i], bad[c][:i]) for c in codes)
    print(f"\nshared lane state: {d}")


@pytest.mark.gcc
def test_the_command_runs_fixed_and_cosim_with_the_firmware_c_side_by_side(tmp_path):
    """``--mode fixed,cosim --dsp c``: the six-axis firmware C and both FPGAs in GHDL against the
    model, in the command's modes table (10 ms: every recorded period, 1 kHz)."""
    from firmware_model.cli.hilkit import main
    from firmware_model.sim.trace import Trace

    out = tmp_path / "out"
    argv = ["sim", "manipulator", "--mode", "fixed,cosim", "--dsp", "c", "--duration", "0.01", "--out", str(out)]
    assert main(argv) == 0
    table = json.loads((out / "modes.json").read_text())
    assert table["fixed_equals_cosim"] == {"rcsmc": True} and table["fixed_equals_sil"] is None
    assert "## fixed == cosim" in (out / "modes.md").read_text()
    tr = Trace.load(out / "cosim" / "manipulator_rcsmc.npz")
    assert tr.meta["mode"] == "cosim" and tr.meta["dsp"] == "c" and len(tr.t) == 10
    assert json.loads((out / "manifest.json").read_text())["study"]["dsp"] == "c"


if cocotb is not None:

    @cocotb.test()
    async def cosim_arm(dut):
        """cosim_loop.cosim_arm with FPGA 1's lanes 0 and 1 fed each other's axis."""
        from firmware_model.sim import cosim_loop

        orig = arm_loop.lane_inputs

        def swapped(inputs, axes):
            if axes == (3, 4, 5):
                axes = (4, 3, 5)
            return orig(inputs, axes)

        arm_loop.lane_inputs = swapped
        try:
            await cosim_loop.run_arm_job(dut)
        finally:
            arm_loop.lane_inputs = orig


def test_cosim_equals_fixed_with_the_measured_eso_input(tmp_path, tilted):
    """Every joint's ESO fed its own FPGA lane's i_q (a system whose drive says dsp.eso_input =
    measured): the VHDL FPGAs' i_q ports reach the six axes, cosim == fixed every code."""
    from firmware_model.spec.schema import uniform_spec_path
    from firmware_model.spec.system import default_system_path, load_system

    drive = uniform_spec_path().read_text()  # the manipulator's drive
    assert drive.count('eso_input = "iq_ref"') == 1
    (tmp_path / "drive.toml").write_text(drive.replace('eso_input = "iq_ref"', 'eso_input = "measured"'))
    text = default_system_path().read_text()
    assert text.count('drive = "paper_drive_uniform.toml"') == 1
    (tmp_path / "system.toml").write_text(text.replace('drive = "paper_drive_uniform.toml"', 'drive = "drive.toml"'))
    system = load_system(tmp_path / "system.toml")
    seconds = 0.02
    fx = arm_loop.run_arm(system, tilted, "rcsmc", "fixed", seconds, record_div=1)
    co = arm_loop.run_arm(system, tilted, "rcsmc", "cosim", seconds, record_div=1)
    assert first_difference(fx, co) is None, first_difference(fx, co)
    base = arm_loop.run_arm(load_system(), tilted, "rcsmc", "fixed", seconds, record_div=1)
    assert first_difference(fx, base) is not None  # the input acts
