"""The manipulator in ``cosim`` (sim.arm_loop, cosim_ghdl.run_cosim_arm): both FPGAs as the
VHDL in GHDL (one lock-stepped simulation per core; all in one with ``sims=1``) against the
bit-true model (fixed), every code of every axis,
every PWM period, with the arm moving; a swapped lane reported; the command's modes table.

The runs start from the scenario with its hold shortened to 10 ms (the arm at rest at A either
way: only the time before the motion changes), so that every period after the first 200 is
in motion (five joints move on edge A-B, wrist2 does not).  HILKIT_ARM_COSIM_SECONDS sets the
length: 0.05 s in CI (1000 periods, 800 moving); on request 0.11 (2000 moving periods) or
1.885 (the whole edge A-B: 37 500 moving periods), e.g.
``HILKIT_ARM_COSIM_SECONDS=0.11 .venv/bin/python -m pytest cocotb_tests/test_arm_cosim.py -k equals``.
"""

from __future__ import annotations

import dataclasses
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
#: the hold before the motion (s) of these runs
HOLD_S = 0.01
SECONDS = float(os.environ.get("HILKIT_ARM_COSIM_SECONDS", "0.05"))


@pytest.fixture(scope="module")
def system():
    from firmware_model.spec.system import load_system

    return load_system()


@pytest.fixture(scope="module")
def short_hold():
    from firmware_model.sim import trajectory

    return dataclasses.replace(trajectory.load("manipulator"), hold_s=HOLD_S)


def test_cosim_equals_fixed_every_period_and_axis_while_moving(system, short_hold):
    fx = arm_loop.run_arm(system, short_hold, "rcsmc", "fixed", SECONDS, record_div=1)
    co = arm_loop.run_arm(system, short_hold, "rcsmc", "cosim", SECONDS, record_div=1)
    n = round(SECONDS * 20_000)
    assert len(co.t) == n and co.meta["mode"] == "cosim" and co.meta["fpga"].startswith("vhdl")
    assert co.meta["cosim_sims"] == min(ghdl.jobs(), len(system.fpgas))  # a simulation per core
    codes = [k for k, u in fx.units.items() if u == "code"]
    assert len(codes) == 6 * 55 and all(f"fpga.pi.s_q_j{k}" in codes for k in range(1, 7))
    assert first_difference(fx, co) is None, first_difference(fx, co)
    assert all(np.array_equal(fx[c], co[c]) for c in codes)
    moving = fx.t >= HOLD_S
    turning = [k for k in range(1, 7) if np.ptp(fx[f"q_ref_j{k}"][moving]) > 1e-9]
    assert turning == [1, 2, 3, 4, 6], turning  # edge A-B holds the wrist2
    assert all(np.ptp(co[f"fpga.enc.position_j{k}"][moving]) > 0 for k in turning)
    print(
        f"\narm cosim == fixed: {n} periods ({int(moving.sum())} moving), {len(codes)} codes each; "
        f"the loop {co.meta['periods_per_s']:.1f} periods/s, the run {co.meta['cosim_wall_s']:.1f} s; "
        f"one edge (37 500 periods) {37_500 / co.meta['periods_per_s'] / 60:.1f} min at this rate"
    )


def test_a_swapped_lane_is_reported_with_period_axis_signal_and_values(system, short_hold):
    """The lanes of FPGA 1 fed axes 4 and 5 (J5, J4) the other way round, their results taken
    in the model's order (the cocotb test below): the first difference names the period, one of
    the two axes, the signal and both values.  Both FPGAs in one simulation (sims=1; the
    other tests run one per core)."""
    good = arm_loop.run_arm(system, short_hold, "rcsmc", "fixed", 0.005, record_div=1)
    bad = run_cosim_arm(system, short_hold, "rcsmc", 0.005, 1, cocotb_module=COCOTB_MODULE, sims=1)
    assert bad.meta["cosim_sims"] == 1
    d = first_difference(good, bad)
    assert d is not None and d["axis"] in (4, 5), d
    name, i = f"{d['signal']}_j{d['axis']}", d["period"]
    assert d["values"] == [int(good[name][i]), int(bad[name][i])] and d["values"][0] != d["values"][1]
    codes = [k for k, u in good.units.items() if u == "code"]
    assert all(np.array_equal(good[c][:i], bad[c][:i]) for c in codes)  # nothing differs before
    print(f"\nswapped lanes: {d}")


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
