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
_ARM_DSP = arm_loop.arm_dsp  # the unpatched one (monkeypatch restores it after each test)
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
    _swap_axes(monkeypatch, lambda mode, k: True)  # axes 2 and 3 run each other's gains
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


#: the PI's bound (deg at the motor) on each scenario's first 0.3 s: 0.05 on the paper's (18
#: counts; measured 0.03), 0.1 on the tilted one (36 counts; measured 0.067, wrist2: the joint
#: the paper's path holds, here moving and loaded by the tilted payload's moment)
PI_BOUND_DEG = {"manipulator": 0.05, "manipulator_tilted": 0.1}


@pytest.mark.parametrize("name", ["manipulator", "manipulator_tilted"])
@pytest.mark.parametrize("controller", ["rcsmc", "csmc", "pi"])
def test_fixed_tracks_float(system, name, controller):
    """0.3 s along the first edge, of the paper's cuboid (wrist2 held) and of the tilted one
    (all six moving).  The bounds, per joint: the PI is continuous, so fixed stays within
    PI_BOUND_DEG of float at every motor; the RCSMC and CSMC switch on sgn(sigma), so the
    smallest difference moves the phase of their chattering: the two runs are two orbits in the
    same band around the reference, at most the sum of their widths apart -- each motor within
    three times the float run's own largest tracking error of that joint (measured up to 2.1
    times).  The end effector: its error's max and std within 5 % of float's (measured up to
    3.1 %, the RCSMC's std on the paper's edge), and its error at every sample within what the
    joints' bounds allow: |e_fixed - e_float| <= |x_fixed - x_float| (the triangle inequality)
    <= sum over the joints of the tool's distance from the joint's axis times the joint's angle
    difference -- the distance at most the DH lengths beyond the joint and the TCP's, 1.70 m at
    the base to 0.11 m at wrist3 (the PI: measured 0.8 / 1.2 um against 43 / 86 um; the
    switching controllers: up to 16 um against 2.7-5.8 mm, their joints' bounds being wide)."""
    from firmware_model.sim import trajectory

    scenario = trajectory.load(name)
    fx = arm_loop.run_arm(system, scenario, controller, "fixed", 0.3)
    fl = run_manipulator(system, scenario, controller, 0.3)
    assert np.array_equal(fx.t, fl.t)
    bounds = []
    for k in range(1, 7):
        diff = np.max(np.abs(fx[f"theta_j{k}"] - fl[f"theta_j{k}"]))
        bound = PI_BOUND_DEG[name] if controller == "pi" else 3 * np.max(np.abs(fl[f"theta_err_j{k}"]))
        assert diff <= bound, (k, diff, bound)
        bounds.append(bound)
    for m in (np.max, np.std):
        a, b = m(fx["ee_error"]), m(fl["ee_error"])
        assert abs(a - b) <= 0.05 * b, (m.__name__, a, b)
    arm = system.arm
    lengths = np.abs(arm["dh_a_m"]) + np.abs(arm["dh_d_m"])
    reach = [lengths[k:].sum() + np.linalg.norm(arm["tool_xyz_m"]) for k in range(6)]  # m
    joint_rad = np.deg2rad(bounds) / np.array([j.gear_ratio for j in system.joints])
    ee_bound = 1e3 * float(np.dot(reach, joint_rad))  # mm
    ee_diff = float(np.max(np.abs(fx["ee_error"] - fl["ee_error"])))
    assert ee_diff <= ee_bound, (ee_diff, ee_bound)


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
    assert "fixed_equals_sil_every_period" not in table  # no sil: nothing to compare


def test_the_command_compares_fixed_and_sil_every_period(tmp_path, monkeypatch):
    """--mode fixed,sil: modes.json says whether every code agreed at every PWM period (the two
    modes run again side by side, chunk by chunk), beside the record-rate comparison; a sil
    whose J2 set-point is one count off from period 41 on is reported there with its period
    and axis."""
    import json

    out = tmp_path / "out"
    args = ["sim", "manipulator", "--mode", "fixed,sil", "--controller", "pi", "--duration", "0.01", "--out"]
    assert main([*args, str(out)]) == 0
    table = json.loads((out / "modes.json").read_text())
    assert table["fixed_equals_sil_every_period"] == {"pi": True} and table["fixed_equals_sil"] == {"pi": True}
    assert table["lockstep_sil"]["pi"]["periods"] == table["lockstep_sil"]["pi"]["of"] == 200
    assert "every PWM period" in (out / "modes.md").read_text()

    orig = arm_loop.arm_start

    def off(system, sc, controller, mode, *a, **k):  # the sil's J2 set-point one count off
        run, dsp, arm, ref = orig(system, sc, controller, mode, *a, **k)
        if mode == "sil":
            ref[41:, 1] += 1
        return run, dsp, arm, ref

    monkeypatch.setattr(arm_loop, "arm_start", off)
    out2 = tmp_path / "out2"
    main([*args, str(out2)])
    table = json.loads((out2 / "modes.json").read_text())
    assert table["fixed_equals_sil_every_period"] == {"pi": False} and table["fixed_equals_sil"] == {"pi": False}
    d = table["lockstep_sil"]["pi"]["first_difference"]
    assert d["axis"] == 2 and 41 <= d["period"] < 200, d
    assert table["lockstep_sil"]["pi"]["periods"] == d["period"]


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


#: seconds of the fixed == sil check, on edge A-B of the tilted cuboid (every joint moves from
#: the first period: the scenario has no hold): 0.25 s in CI (5000 PWM periods); on request
#: HILKIT_ARM_SECONDS=1.875 the whole edge A-B (37 500 periods), 16.5 the whole cycle (330 000:
#: every edge but A-E and E-A, where the base and so wrist2 stand, moves all six)
ARM_SECONDS = float(os.environ.get("HILKIT_ARM_SECONDS", "0.25"))
#: the least an axis must move over a compared window, in encoder counts (2^-17 turn: the
#: codes of dsp.theta_ref and fpga.position): 20 counts are 20 changes of every loop's
#: position input, so no axis passes by standing still (the tilted edge's first 50 ms move
#: every reference >= 29 counts, every measured position >= 53)
MIN_COUNTS = 20


@pytest.fixture(scope="module")
def tilted():
    """The paper's cuboid with the tool tilted 30 deg: all six joints move on edge A-B."""
    from firmware_model.sim import trajectory

    return trajectory.load("manipulator_tilted")


def assert_every_axis_moved(moved: dict, least: int = MIN_COUNTS) -> None:
    """Every axis's position reference and measured position spanned ``least`` counts or more."""
    for name, spans in moved.items():
        assert len(spans) == 6 and min(spans) >= least, (name, spans, least)


def test_the_tilted_edge_moves_every_joint_and_the_paper_one_holds_wrist2(system, scenario, tilted):
    """Why the checks run the tilted cuboid: with the tool's axis vertical wrist2 is held over
    the whole cycle (q5 = -90 deg; sampled at 100 Hz); tilted, every joint travels more than a
    degree along A-B, each one way all along it (1 kHz)."""
    from firmware_model.sim.manipulator import plant_of
    from firmware_model.sim.trajectory import joint_path

    q = joint_path(plant_of(system, scenario).arm, scenario, np.arange(0.0, scenario.duration_s, 0.01)).q
    assert np.ptp(q[:, 4]) < 1e-9 and min(np.ptp(q[:, k]) for k in (0, 1, 2, 3, 5)) > 0.1
    edge = joint_path(plant_of(system, tilted).arm, tilted, np.arange(0.0, tilted.edge_times()[0], 0.001)).q
    travel = edge[-1] - edge[0]
    assert np.all(np.abs(np.rad2deg(travel)) > 1.0), np.rad2deg(travel)
    assert np.all(np.diff(edge, axis=0) * np.sign(travel) >= 0)


@pytest.mark.gcc
@pytest.mark.parametrize("controller", ["rcsmc", "csmc", "pi"])
def test_fixed_equals_sil_every_period_and_axis(system, tilted, controller):
    """The six-axis firmware C (one mc_fw_t of six axes, built from the system's generated
    mc_params.h and mc_axes.h) against the bit-true model, in lock-step chunks (nothing kept but
    the first difference): every code of every axis, the plant's state, the FPGA's active
    iq_ref and the inverter's voltages, every PWM period, every axis moving; and sil's compiled
    loop against its numpy reference."""
    import resource

    from firmware_model.analysis.manipulator import lockstep_difference

    res = lockstep_difference(system, tilted, controller, ("fixed", "sil"), ARM_SECONDS)
    n = round(ARM_SECONDS * 20_000)
    assert res["first_difference"] is None, res["first_difference"]
    assert res["periods"] == res["of"] == n
    assert_every_axis_moved(res["moved"])
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        f"\nfixed == sil ({controller}): {n} periods in {res['wall_s']:.1f} s, chunk buffers "
        f"{res['buffer_bytes'] / 1e6:.1f} MB, the process's peak RSS {rss:.0f} MB, moved (counts) {res['moved']}"
    )
    ref = arm_loop.run_arm(system, tilted, controller, "sil", 0.02, record_div=1, engine="numpy")
    assert first_difference(arm_loop.run_arm(system, tilted, controller, "sil", 0.02, record_div=1), ref) is None


def test_the_lockstep_compare_reports_what_the_traces_show(system, tilted, monkeypatch):
    """A fixed run whose J4 set-point is one count higher from period 203 on, against the right
    one: the lock-step compare (chunks of 52 periods) names the same period, axis, signal and
    values as the first difference of the two every-period traces, and stops there."""
    from firmware_model.analysis.manipulator import lockstep_difference

    orig, started = arm_loop.arm_start, []

    def late_step(*a, **k):  # the second run started since
        run, dsp, arm, ref = orig(*a, **k)
        started.append(1)
        if len(started) % 2 == 0:
            ref[203:, 3] += 1
        return run, dsp, arm, ref

    monkeypatch.setattr(arm_loop, "arm_start", late_step)
    good = arm_loop.run_arm(system, tilted, "pi", "fixed", 0.02, record_div=1)
    bad = arm_loop.run_arm(system, tilted, "pi", "fixed", 0.02, record_div=1)
    d = first_difference(good, bad)
    res = lockstep_difference(system, tilted, "pi", ("fixed", "fixed"), 0.02, chunk=52)
    assert d is not None and d["axis"] == 4 and d["period"] >= 203, d
    assert res["first_difference"] == d and res["periods"] == d["period"], (d, res)


def _swap_axes(monkeypatch, which) -> None:
    """The DSPs built (arm_loop.arm_dsp) while ``which(mode, k)`` (k: the k-th built since) run
    axes 2 and 3 (J2, J3) with each other's gains."""
    orig, built = _ARM_DSP, []

    def swapped(mode, sb):
        built.append(mode)
        if not which(mode, len(built) - 1):
            return orig(mode, sb)
        p = list(sb.axes)
        p[1], p[2] = p[2], p[1]
        return orig(mode, dataclasses.replace(sb, axes=tuple(p)))

    monkeypatch.setattr(arm_loop, "arm_dsp", swapped)


def _assert_reported(d: dict, axes: tuple[int, ...], prefix: str) -> None:
    assert d is not None and d["axis"] in axes and d["signal"].startswith(prefix), d
    assert isinstance(d["period"], int) and d["period"] >= 0 and d["values"][0] != d["values"][1], d


@pytest.mark.gcc
def test_a_swapped_axis_in_sil_is_reported(system, tilted, monkeypatch):
    """The C built with J2 and J3's parameter tables swapped (its generated mc_axes.h): the
    fixed == sil lock-step compare names the period, J2 or J3, the signal and both values."""
    from firmware_model.analysis.manipulator import lockstep_difference

    _swap_axes(monkeypatch, lambda mode, k: mode == "sil")
    res = lockstep_difference(system, tilted, "rcsmc", ("fixed", "sil"), 0.02)
    d = res["first_difference"]
    _assert_reported(d, (2, 3), "dsp.")
    assert res["periods"] == d["period"]
    print(f"\nswapped J2/J3 in sil: {d}")


@pytest.mark.gcc
def test_a_sil_shared_state_bug_is_reported(system, tilted, monkeypatch):
    """The C built with axis 1's RCSMC reading axis 0's ESO disturbance (-DMC_FW_SHARED_STATE_BUG):
    the fixed == sil lock-step compare names the period, axis 2 (J2), the signal and both values,
    as the every-period traces' first difference does."""
    from firmware_model.analysis.manipulator import lockstep_difference
    from firmware_model.sim import firmware

    fx = arm_loop.run_arm(system, tilted, "rcsmc", "fixed", 0.02, record_div=1)
    orig = firmware.axes_lib
    monkeypatch.setattr(firmware, "axes_lib", lambda sb, extra_flags=(): orig(sb, ("-DMC_FW_SHARED_STATE_BUG",)))
    res = lockstep_difference(system, tilted, "rcsmc", ("fixed", "sil"), 0.02)
    d = res["first_difference"]
    _assert_reported(d, (2,), "dsp.")
    bad = arm_loop.run_arm(system, tilted, "rcsmc", "sil", 0.02, record_div=1, engine="numpy")
    assert first_difference(fx, bad) == d
    print(f"\nshared ESO state in sil: {d}")
