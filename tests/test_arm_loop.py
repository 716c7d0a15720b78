"""The manipulator's firmware in the loop (sim/arm_loop.py, sim/compiled_arm.py): the compiled
engine against the numpy reference, code for code every period; fixed against float; the
FPGA assignment; the first-difference report; the six-axis refusals."""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path

import numpy as np
import pytest

from firmware_model.analysis.manipulator import first_difference
from firmware_model.build.axes import system_build
from firmware_model.cli.hilkit import main
from firmware_model.fpga.mc_current_loop import mc_current_loop
from firmware_model.sim import arm_loop
from firmware_model.sim.manipulator import run_manipulator
from firmware_model.spec.schema import SpecError
from firmware_model.spec.system import default_system_path, load_system

SYSTEM = default_system_path()
FPGAS = 'fpgas = [["base", "shoulder", "elbow"], ["wrist1", "wrist2", "wrist3"]]'


def _codes(tr):
    return [k for k, u in tr.units.items() if u == "code"]


def _edit(tmp_path: Path, old: str, new: str) -> Path:
    text = SYSTEM.read_text()
    assert old in text
    p = tmp_path / "sys.toml"
    p.write_text(text.replace(old, new))
    return p


@pytest.mark.parametrize("controller", ["rcsmc", "pi"])
def test_compiled_equals_the_numpy_reference_every_period(system, scenario, controller):
    """200 PWM periods (10 ms, 40 position periods: both FPGAs, every DSP axis and the arm's
    coupling), every code and every SI signal of every axis, every period."""
    a = arm_loop.run_arm(system, scenario, controller, "fixed", 0.01, record_div=1, engine="compiled")
    b = arm_loop.run_arm(system, scenario, controller, "fixed", 0.01, record_div=1, engine="numpy")
    assert len(a.t) == 200 and len(_codes(a)) == 6 * 55  # 55 codes per axis
    assert a.names == b.names
    for name in a.names:
        assert np.array_equal(a[name], b[name], equal_nan=True), name
    assert first_difference(a, b) is None


def test_the_axes_run_their_own_coefficient_sets(system):
    params = system_build(system).axes
    from firmware_model.sim.firmware import DspFirmwareModel

    fw = DspFirmwareModel.of_axes(params)
    assert fw.batch == 6 and len(set(fw.set_of.tolist())) == 6
    for k, p in enumerate(params):
        assert fw.param_table()[k].tolist() == [c.code for c in p.coefs.values()]


def test_a_swapped_pair_of_axes_is_reported_with_period_axis_signal_and_values(system, scenario, monkeypatch):
    good = arm_loop.run_arm(system, scenario, "rcsmc", "fixed", 0.005, record_div=1)
    orig = arm_loop.arm_dsp

    def swapped(mode, sb):  # axes 2 and 3 run each other's gains
        p = list(sb.axes)
        p[1], p[2] = p[2], p[1]
        return orig(mode, dataclasses.replace(sb, axes=tuple(p)))

    monkeypatch.setattr(arm_loop, "arm_dsp", swapped)
    bad = arm_loop.run_arm(system, scenario, "rcsmc", "fixed", 0.005, record_div=1)
    d = first_difference(good, bad)
    assert d is not None and d["axis"] in (2, 3), d
    name = f"{d['signal']}_j{d['axis']}"
    i = d["period"]
    assert d["values"] == [int(good[name][i]), int(bad[name][i])] and d["values"][0] != d["values"][1]
    assert all(np.array_equal(good[n][:i], bad[n][:i]) for n in _codes(good))  # nothing differs before


def test_a_shared_fpga_lane_state_is_reported(system, scenario, monkeypatch):
    """A current loop whose lanes share one state (every lane stepping lane 0's) is caught."""
    good = arm_loop.run_arm(system, scenario, "pi", "fixed", 0.005, record_div=1, engine="numpy")
    step = mc_current_loop.step

    def shared(self, state, *inputs):
        if self.axes == 1:
            return step(self, state, *inputs)
        res = step(self, state, np.zeros_like(inputs[0]), *inputs[1:])
        return (*res[:-1], np.asarray(inputs[0]).copy())

    monkeypatch.setattr(mc_current_loop, "step", shared)
    bad = arm_loop.run_arm(system, scenario, "pi", "fixed", 0.005, record_div=1, engine="numpy")
    d = first_difference(good, bad)
    assert d is not None and d["period"] == 0 and d["signal"].startswith("fpga."), d


def test_the_fpga_assignment_moves_no_code(system, scenario, tmp_path):
    """Each lane has its own state: putting the joints on the FPGAs otherwise changes nothing
    the firmware computes (the numpy reference steps each FPGA's three-axis model)."""
    other = load_system(
        _edit(tmp_path, FPGAS, 'fpgas = [["wrist3", "base"], ["elbow", "wrist1"], ["shoulder", "wrist2"]]')
    )
    assert other.fpgas == ((5, 0), (2, 3), (1, 4))
    a = arm_loop.run_arm(system, scenario, "csmc", "fixed", 0.005, record_div=1, engine="numpy")
    b = arm_loop.run_arm(other, scenario, "csmc", "fixed", 0.005, record_div=1, engine="numpy")
    assert first_difference(a, b) is None
    assert b.meta["fpgas"] == [["wrist3", "base"], ["elbow", "wrist1"], ["shoulder", "wrist2"]]


@pytest.mark.parametrize("controller", ["rcsmc", "csmc", "pi"])
def test_fixed_tracks_float(system, scenario, controller):
    """0.3 s along the first edge.  The bounds: the PI is continuous, so fixed stays within
    0.05 deg of float at every motor (18 encoder counts; measured 0.03); the RCSMC and CSMC
    switch on sgn(sigma), so the smallest difference moves the phase of their chattering: the
    two runs are two orbits in the same band around the reference, at most the sum of their
    widths apart -- each motor within three times the float run's own largest tracking error
    of that joint (measured up to 2.1 times).  The end effector's max and std error: within
    5 % of float's (measured 0.4 %)."""
    fx = arm_loop.run_arm(system, scenario, controller, "fixed", 0.3)
    fl = run_manipulator(system, scenario, controller, 0.3)
    assert np.array_equal(fx.t, fl.t)
    for k in range(1, 7):
        diff = np.max(np.abs(fx[f"theta_j{k}"] - fl[f"theta_j{k}"]))
        bound = 0.05 if controller == "pi" else 3 * np.max(np.abs(fl[f"theta_err_j{k}"]))
        assert diff <= bound, (k, diff, bound)
    for m in (np.max, np.std):
        a, b = m(fx["ee_error"]), m(fl["ee_error"])
        assert abs(a - b) <= 0.05 * b, (m.__name__, a, b)


def test_the_hold_starts_every_axis_at_its_gravity_current(system, scenario):
    """The first iq_ref of every axis is its hold current's code: no drop at brake release."""
    run = arm_loop.arm_run(system, scenario, 0.001)
    tr = arm_loop.run_arm(system, scenario, "rcsmc", "fixed", 0.001, record_div=1)
    p0 = run.params[0]
    for k in range(6):
        want = run.hold_a[k] / p0.derived.i_base_a
        code = tr[f"dsp.iq_ref_j{k + 1}"][0]
        assert abs(code * 2.0 ** -p0.signals["iq_ref"].fmt.f - want) < 1e-3 * max(1.0, abs(want)), k
    assert np.max(np.abs(tr["ee_error"])) < 0.01  # mm, within 1 ms


def test_a_system_whose_axes_are_of_two_builds_is_refused(tmp_path, scenario):
    spec = _edit(tmp_path, "[joint.motor]\nj_kgm2 = 5.5e-4", "[joint.motor]\nj_kgm2 = 5.5e-4\npole_pairs = 5")
    with pytest.raises(
        SpecError, match=r"joint\[2\]: joint 'shoulder' differs from the drive .* \(FPGA \(build-time\) codes: "
    ):
        arm_loop.run_arm(load_system(spec), scenario, "pi", "fixed", 0.001)


def test_a_system_format_too_narrow_for_a_joint_is_refused_by_fixed(tmp_path, capsys):
    spec = _edit(tmp_path, "inv_g_ts = { sif = [0, 9, 14] }", "inv_g_ts = { sif = [0, 8, 14] }")
    out = tmp_path / "out"
    code = main(["sim", "manipulator", "--mode", "fixed", "--spec", str(spec), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert re.search(r"joint\[2\]: formats\.coefficients\.inv_g_ts: inv_g_ts = 479\.9\d* does not fit", err), err
    assert not out.exists()


def test_the_command_writes_every_mode_side_by_side(tmp_path):
    out = tmp_path / "out"
    assert main(["sim", "manipulator", "--mode", "float,fixed", "--duration", "0.05", "--out", str(out)]) == 0
    import json

    table = json.loads((out / "modes.json").read_text())
    assert set(table["metrics"]) == {"float", "fixed"}
    assert (out / "fixed" / "manipulator_rcsmc.npz").exists() and (out / "float" / "metrics.json").exists()
    assert "| rcsmc |" in (out / "modes.md").read_text()
    assert len(table["vs_float"]["fixed"]["rcsmc"]["theta_max_diff_deg"]) == 6


@pytest.mark.parametrize("eso_input", [1, pytest.param(2, marks=pytest.mark.gcc)])
def test_axes_whose_blocks_branch_otherwise_get_a_program_each(system, scenario, monkeypatch, eso_input):
    """Axis 3 with the aligned or the measured ESO input (its blocks take another branch): the
    kernel traces two programs, and still equals the numpy reference every period; measured,
    also the six-axis firmware C (axis 3 reads its FPGA's i_q)."""
    from firmware_model.dsp._common import retuned
    from firmware_model.sim import compiled_arm

    orig = arm_loop.arm_dsp

    def aligned(mode, sb):
        p = list(sb.axes)
        p[2] = retuned(p[2], {"eso_input": eso_input})
        return orig(mode, dataclasses.replace(sb, axes=tuple(p)))

    monkeypatch.setattr(arm_loop, "arm_dsp", aligned)
    a = arm_loop.run_arm(system, scenario, "rcsmc", "fixed", 0.005, record_div=1, engine="compiled")
    b = arm_loop.run_arm(system, scenario, "rcsmc", "fixed", 0.005, record_div=1, engine="numpy")
    assert first_difference(a, b) is None
    if eso_input == 2:
        sil = arm_loop.run_arm(system, scenario, "rcsmc", "sil", 0.005, record_div=1)
        assert first_difference(a, sil) is None
    loops = [lp for lp in compiled_arm._LOOPS.values() if lp.kernel.prog_of.max() == 1]
    assert loops and loops[0].kernel.prog_of.tolist() == [0, 0, 1, 0, 0, 0]
    assert "elif PROG[SET[b]] == 1:" in loops[0].kernel.source
    assert np.any(a["dsp.eso.u_j3"] != 0)  # the aligned input's state moves on axis 3


#: seconds of the fixed == sil check: 0.25 s in CI (5000 PWM periods: the 0.1 s hold and 0.15 s
#: of the first edge); HILKIT_ARM_SECONDS=2.0 on request covers the cuboid's whole first edge
#: (A to B ends at 1.975 s: the hold and 1.875 s of motion)
ARM_SECONDS = float(os.environ.get("HILKIT_ARM_SECONDS", "0.25"))


@pytest.mark.gcc
@pytest.mark.parametrize("controller", ["rcsmc", "csmc", "pi"])
def test_fixed_equals_sil_every_period_and_axis(system, scenario, controller):
    """The six-axis firmware C (one mc_fw_t of six axes, built from the system's generated
    mc_params.h and mc_axes.h) against the bit-true model: every code of every axis, every PWM
    period; the compiled loops and the numpy reference alike."""
    fx = arm_loop.run_arm(system, scenario, controller, "fixed", ARM_SECONDS, record_div=1)
    sil = arm_loop.run_arm(system, scenario, controller, "sil", ARM_SECONDS, record_div=1)
    assert len(fx.t) == round(ARM_SECONDS * 20_000)
    assert first_difference(fx, sil) is None
    assert all(np.array_equal(fx[n], sil[n]) for n in _codes(fx))
    moving = [k for k in range(1, 7) if np.ptp(fx[f"q_ref_j{k}"]) > 1e-9]  # edge A-B holds the wrist2
    assert len(moving) == 5 and all(np.ptp(fx[f"dsp.theta_ref_j{k}"]) > 0 for k in moving)
    ref = arm_loop.run_arm(system, scenario, controller, "sil", 0.02, record_div=1, engine="numpy")
    assert first_difference(arm_loop.run_arm(system, scenario, controller, "sil", 0.02, record_div=1), ref) is None


@pytest.mark.gcc
def test_a_sil_shared_state_bug_is_reported(system, scenario, monkeypatch):
    """The C built with axis 1's RCSMC reading axis 0's ESO disturbance (-DMC_FW_SHARED_STATE_BUG):
    the fixed == sil check names the period, axis 2 (J2) and the signal."""
    from firmware_model.sim import firmware

    fx = arm_loop.run_arm(system, scenario, "rcsmc", "fixed", 0.02, record_div=1)
    orig = firmware.axes_lib
    monkeypatch.setattr(firmware, "axes_lib", lambda sb, extra_flags=(): orig(sb, ("-DMC_FW_SHARED_STATE_BUG",)))
    bad = arm_loop.run_arm(system, scenario, "rcsmc", "sil", 0.02, record_div=1, engine="numpy")
    d = first_difference(fx, bad)
    assert d is not None and d["axis"] == 2, d
    assert d["signal"].startswith("dsp.") and d["values"][0] != d["values"][1]
