"""The manipulator (sim/trajectory.py, sim/manipulator.py, analysis/manipulator.py, spec/system.py):
the cuboid path and its IK, the coupled loop, the command and its refusals."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from firmware_model.cli.hilkit import main
from firmware_model.sim import manipulator as mp
from firmware_model.sim import trajectory as tj
from firmware_model.sim.trajectory import QUINTIC_PEAKS, JointPath
from firmware_model.spec.schema import SpecError, uniform_spec_path
from firmware_model.spec.schema import load as load_drive
from firmware_model.spec.system import default_system_path, load_system

SYSTEM = default_system_path()
SCENARIO = tj.builtin()


@pytest.fixture(scope="module")
def plant(system, scenario):
    return mp.plant_of(system, scenario)


def test_the_drive_spec_is_a_one_axis_system_unchanged():
    drive = load_drive()
    sys1 = load_system(drive.path)
    assert sys1.axes == 1 and sys1.arm is None
    assert sys1.joints[0].spec.values == drive.values and sys1.drive.values == drive.values


def test_each_axis_is_the_drive_with_its_joints_motor(system):
    drive = load_drive(uniform_spec_path())  # the manipulator's drive: the uniform reading
    for j in system.joints:
        v = j.spec.values
        assert {k: v[k] for k in v if k != "motor"} == {k: drive.values[k] for k in v if k != "motor"}
        assert v["motor"]["j_kgm2"] != drive["motor"]["j_kgm2"]
        assert {k: x for k, x in v["motor"].items() if k != "j_kgm2"} == {
            k: x for k, x in drive["motor"].items() if k != "j_kgm2"
        }


def test_the_path_passes_every_vertex_in_order(scenario):
    knots = scenario.hold_s + np.concatenate(([0.0], np.cumsum(scenario.edge_times())))
    x, xd, xdd = scenario.cartesian(knots)
    for k, name in enumerate(scenario.order):
        assert (x[k] == scenario.vertices[name]).all(), name
        assert (xd[k] == 0).all() and (xdd[k] == 0).all()


def test_velocity_and_acceleration_are_continuous_at_the_vertices_and_within_the_limits(scenario):
    """Either side of a vertex, at rest there, a bounded jerk j gives |v| <= j d^2 / 2 and
    |a| <= j d at a distance d in time (the jerk steps at the vertex, its only discontinuity)."""
    te = scenario.edge_times()
    knots = scenario.hold_s + np.cumsum(te)[:-1]
    d = 1e-4
    for side in (-d, d):
        _, xd, xdd = scenario.cartesian(knots + side)
        assert np.linalg.norm(xd, axis=1).max() <= scenario.jerk_m_s3 * d * d / 2
        assert np.linalg.norm(xdd, axis=1).max() <= scenario.jerk_m_s3 * d
    t = np.linspace(0, scenario.duration_s, 200_001)
    _, xd, xdd = scenario.cartesian(t)
    assert np.linalg.norm(xd, axis=1).max() <= scenario.speed_m_s * (1 + 1e-12)
    assert np.linalg.norm(xdd, axis=1).max() <= scenario.acceleration_m_s2 * (1 + 1e-12)
    # the peaks of the shape, at the limiting edge: 15/8 L/T is the speed limit itself
    lengths = [
        np.linalg.norm(scenario.vertices[b] - scenario.vertices[a]) for a, b in zip(scenario.order, scenario.order[1:])
    ]
    assert max(QUINTIC_PEAKS[0] * L / T for L, T in zip(lengths, te)) == pytest.approx(scenario.speed_m_s, rel=1e-12)


def _fk_of_ik(system, sc) -> tuple[float, float]:
    """The worst position (m) and orientation (rad) distance of FK(IK(x)) from x over every
    position-loop sample of ``sc``; checks the joint speeds against the tool's twist too."""
    arm = mp.plant_of(system, sc).arm
    hz = system.drive["rates"]["position_loop_hz"]
    t = np.arange(int(sc.duration_s * hz) + 1) / hz
    jp = tj.joint_path(arm, sc, t)
    worst_p = worst_r = 0.0
    for q, x in zip(jp.q, jp.x):
        p, r = arm.fk(q)
        worst_p = max(worst_p, float(np.linalg.norm(p - x)))
        worst_r = max(worst_r, float(np.linalg.norm(pin.log3(sc.tool_rot @ r.T))))
    k = len(t) // 3
    twist = arm.jacobian(jp.q[k]) @ jp.qd[k]
    np.testing.assert_allclose(twist, np.concatenate((jp.xd[k], np.zeros(3))), atol=1e-12)
    return worst_p, worst_r


def test_fk_of_ik_is_the_path_at_every_sample_of_a_fast_cycle(system, scenario):
    """Every position-loop sample of a whole cycle of the same cuboid at 2 m/s (a short
    cycle: ~10^4 samples) within 1e-9 m and 1e-9 rad."""
    sc = dataclasses.replace(scenario, speed_m_s=2.0, acceleration_m_s2=40.0, jerk_m_s3=2000.0, hold_s=0.0)
    worst_p, worst_r = _fk_of_ik(system, sc)
    assert worst_p < 1e-9 and worst_r < 1e-9


@pytest.mark.slow
def test_fk_of_ik_is_the_path_at_every_sample_of_the_paper_cycle(system, scenario):
    """The built-in scenario's cycle itself, every one of its 8.3e4 position-loop samples."""
    worst_p, worst_r = _fk_of_ik(system, scenario)
    assert worst_p < 1e-9 and worst_r < 1e-9


def _joint2_move(plant, system, duration, move=0.25, t_move=0.4):
    """A path moving joint 2 (the shoulder) alone: a quintic of ``move`` rad over ``t_move`` s
    from the scenario's first vertex, the other joints held."""
    hz = system.drive["rates"]["position_loop_hz"]
    t = np.arange(int(duration * hz)) / hz
    sc = tj.load("manipulator")
    q0 = tj.check_reach(plant.arm, sc)
    u = np.clip((t - 0.05) / t_move, 0, 1)
    q = np.tile(q0, (len(t), 1))
    qd = np.zeros_like(q)
    q[:, 1] += move * u**3 * (10 - 15 * u + 6 * u * u)
    qd[:, 1] = move * 30 * u * u * (1 - u) ** 2 / t_move
    x = plant.arm.fk_positions(q)
    return sc, JointPath(t, q, qd, x, np.zeros_like(x))


def test_coupling_is_real_and_the_closed_loop_rejects_it(system, plant):
    """Joint 2 moving alone changes the load joint 3's motor sees (gravity and the inertia
    coupling of the forearm), measured against the same arm held still; joint 3's loop keeps
    its motor within a small error while its motor torque follows that load."""
    dur = 0.7
    sc, moving = _joint2_move(plant, system, dur)
    _, still = _joint2_move(plant, system, dur, move=0.0)
    a = mp.run_manipulator(system, sc, "rcsmc", dur, plant, moving)
    b = mp.run_manipulator(system, sc, "rcsmc", dur, plant, still)

    # 20 ms means: the load also carries the rigid arm's answer to each motor's torque ripple
    def mean20(y):
        return np.convolve(y, np.ones(20) / 20, mode="valid")

    dload = mean20(a["t_load_j3"]) - mean20(b["t_load_j3"])
    assert np.max(np.abs(dload)) > 0.05  # N*m at the motor: 5 N*m at the joint
    still = mean20(b["t_load_j3"])
    assert np.ptp(still) < 0.1 * np.max(np.abs(dload))
    # rejected: joint 3 stays put (motor within 0.5 deg = 0.005 deg at the joint) while its
    # motor torque takes the load's change; joint 2 moved 0.25 rad = 1447 deg at its motor
    assert np.max(np.abs(a["theta_err_j3"])) < 0.5
    assert np.ptp(a["theta_j2"]) > 1000
    late = a.t > 0.6
    assert np.max(np.abs(a["theta_err_j3"][late])) < 0.2  # its chatter band (the held wrist 2 chatters as much)
    late20 = a.t[19:] > 0.6
    np.testing.assert_allclose(
        mean20(a["t_e_j3"])[late20], mean20(a["t_load_j3"])[late20], atol=0.05 * np.max(np.abs(a["t_load_j3"]))
    )


@pytest.mark.slow
def test_short_run_writes_metrics_with_the_issues_keys(tmp_path):
    out = tmp_path / "m"
    assert (
        main(["sim", "manipulator", "--controller", "all", "--duration", "0.25", "--out", str(out), "--no-progress"])
        == 0
    )
    doc = json.loads((out / "metrics.json").read_text())
    assert list(doc) == ["rcsmc", "csmc", "pi"]
    for r in doc.values():
        assert set(r) == {"end_effector", "joints"}
        assert set(r["end_effector"]) == {"max_error_mm", "std_error_mm", "rms_error_mm"}
        assert len(r["joints"]) == 6
        for j in r["joints"]:
            assert set(j) == {
                "max_position_error_deg",
                "std_position_error_deg",
                "max_velocity_error_rpm",
                "std_velocity_error_rpm",
                "peak_current_a",
            }
            assert all(np.isfinite(v) and v >= 0 for v in j.values())
    md = (out / "metrics.md").read_text()
    assert "0.11" in md and "0.04" in md
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["command"][:3] == ["hilkit", "sim", "manipulator"] and manifest["study"]["controllers"] == list(doc)
    names = {p.name for p in out.iterdir()}
    assert {"manipulator_end_effector.png", "manipulator_rcsmc.npz", "manipulator_pi_joints.png"} <= names
    from firmware_model.sim.trace import Trace

    tr = Trace.load(out / "manipulator_csmc.npz")
    assert tr.t[-1] < 0.25 and {"ee_error", "ee_x", "omega_j6", "q_ref_j1"} <= set(tr.names)


# --- bad input: one line, exit 2, nothing written ----------------------------------------


def _edit(src: Path, dst: Path, old: str, new: str) -> Path:
    text = src.read_text()
    assert old in text, old
    text = text.replace(old, new, 1)
    if src.parent != dst.parent:  # the system's drive is found beside it or in the package
        text = text.replace(
            'drive = "paper_drive_uniform.toml"', f'drive = "{SYSTEM.parent / "paper_drive_uniform.toml"}"'
        )
    dst.write_text(text)
    return dst


GEAR = "gear_ratio = 101.0"
SYSTEM_CASES = {
    "gear ratio zero": (GEAR, "gear_ratio = 0.0", r"joint\[1\]\.gear_ratio: must be > 0"),
    "gear ratio negative": (GEAR, "gear_ratio = -101.0", r"joint\[1\]\.gear_ratio: must be > 0"),
    "gear ratio nan": (GEAR, "gear_ratio = nan", r"joint\[1\]\.gear_ratio: must be finite"),
    "gear ratio inf": (GEAR, "gear_ratio = inf", r"joint\[1\]\.gear_ratio: must be finite"),
    "gear ratio huge": (GEAR, "gear_ratio = 1e300", r"joint\[1\]\.gear_ratio: must be <="),
    "payload negative": ("mass_kg = 6.0", "mass_kg = -6.0", r"arm\.payload\.mass_kg: must be >= 0"),
    "wrong joint count": ("axes = 6", "axes = 5", r"joint: 6 \[\[joint\]\] tables for system\.axes = 5"),
    "joint without motor": (
        "[joint.motor]\nj_kgm2 = 2.0e-4",
        "",
        r"joint\[1\]\.motor: missing \[joint\.motor\]",
    ),
    "motor inertia negative": ("j_kgm2 = 2.0e-4", "j_kgm2 = -2.0e-4", r"joint\[1\]\.motor\.j_kgm2: must be > 0"),
    "friction negative": ("coulomb_nm = 3.0", "coulomb_nm = -3.0", r"joint\[1\]\.coulomb_nm: must be >= 0"),
    "unknown key": ("[system]\n", "[system]\ncolour = 1\n", r"system\.colour: unknown key"),
    "four axes on one FPGA": (
        'fpgas = [["base", "shoulder", "elbow"], ["wrist1", "wrist2", "wrist3"]]',
        'fpgas = [["base", "shoulder", "elbow", "wrist1"], ["wrist2", "wrist3"]]',
        r"system\.fpgas\[0\]: 4 axes on one FPGA: it runs at most 3",
    ),
    "a joint on two FPGAs": (
        'fpgas = [["base", "shoulder", "elbow"], ["wrist1", "wrist2", "wrist3"]]',
        'fpgas = [["base", "shoulder", "elbow"], ["wrist1", "wrist2", "base"]]',
        r"system\.fpgas\[1\]: joint 'base' is on two FPGAs",
    ),
    "a joint on no FPGA": (
        'fpgas = [["base", "shoulder", "elbow"], ["wrist1", "wrist2", "wrist3"]]',
        'fpgas = [["base", "shoulder", "elbow"], ["wrist1", "wrist2"]]',
        r"system\.fpgas: joints on no FPGA: wrist3",
    ),
    "an FPGA of an unknown joint": (
        'fpgas = [["base", "shoulder", "elbow"], ["wrist1", "wrist2", "wrist3"]]',
        'fpgas = [["base", "shoulder", "elbow"], ["wrist1", "wrist2", "wrist4"]]',
        r"system\.fpgas\[1\]: 'wrist4' is no joint",
    ),
    "FPGAs not a list": (
        'fpgas = [["base", "shoulder", "elbow"], ["wrist1", "wrist2", "wrist3"]]',
        "fpgas = 2",
        r"system\.fpgas: must be a list of FPGAs",
    ),
    "a system format that does not exist": (
        "inv_g_ts = { sif = [0, 9, 14] }",
        "inv_g_tz = { sif = [0, 9, 14] }",
        r"formats\.coefficients\.inv_g_tz: unknown key",
    ),
}
SCENARIO_CASES = {
    "vertex out of reach": (
        "H = [601.0, -8.0, 751.0]",
        "H = [1801.0, -8.0, 751.0]",
        r"path\.vertices_mm\.H: .*out of the arm's reach",
    ),
    "speed limit zero": ("speed_m_s = 0.25", "speed_m_s = 0.0", r"limits\.speed_m_s: must be > 0"),
    "acceleration negative": (
        "acceleration_m_s2 = 1.2",
        "acceleration_m_s2 = -1.2",
        r"limits\.acceleration_m_s2: must be > 0",
    ),
    "jerk nan": ("jerk_m_s3 = 10.0", "jerk_m_s3 = nan", r"limits\.jerk_m_s3: must be finite"),
    "payload negative": ("mass_kg = 6.0", "mass_kg = -1.0", r"payload\.mass_kg: must be >= 0"),
    "cycles zero": ("cycles = 1", "cycles = 0", r"scenario\.cycles: must be >= 1"),
    "open path": ('"H", "E", "A"]', '"H", "E"]', r"path\.order: a cycle must end where it starts"),
    "unknown vertex": ('"H", "E", "A"]', '"H", "X", "A"]', r"path\.order\[9\]: 'X' is not a vertex"),
}


def _refused(capsys, argv, out: Path, pattern: str, kind: str):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and err.startswith(f"hilkit: {kind}: "), err
    assert re.search(pattern, err), err
    assert not out.exists()


@pytest.mark.parametrize("case", sorted(SYSTEM_CASES))
def test_bad_system_spec_is_refused_before_anything_runs(case, tmp_path, capsys):
    old, new, pattern = SYSTEM_CASES[case]
    spec = _edit(SYSTEM, tmp_path / "sys.toml", old, new)
    out = tmp_path / "out"
    _refused(
        capsys,
        ["sim", "manipulator", "--spec", str(spec), "--out", str(out)],
        out,
        f"{re.escape(str(spec))}: {pattern}",
        "spec error",
    )


@pytest.mark.parametrize("case", sorted(SCENARIO_CASES))
def test_bad_manipulator_scenario_is_refused_before_anything_runs(case, tmp_path, capsys):
    old, new, pattern = SCENARIO_CASES[case]
    sc = _edit(SCENARIO, tmp_path / "cuboid.toml", old, new)
    out = tmp_path / "out"
    _refused(capsys, ["sim", str(sc), "--out", str(out)], out, f"{re.escape(str(sc))}: {pattern}", "scenario error")


def test_a_drive_spec_is_no_manipulator(tmp_path, capsys):
    out = tmp_path / "out"
    drive = SYSTEM.parent / "paper_drive.toml"
    _refused(
        capsys,
        ["sim", "manipulator", "--spec", str(drive), "--out", str(out)],
        out,
        "arm: a manipulator run needs a 6-axis",
        "spec error",
    )


@pytest.mark.parametrize(
    "extra, named",
    [
        (["--mode", "fast"], "--mode"),
        (["--batch", "4"], "--batch"),
        (["--gains", "paper"], "--gains/--continuous"),
        (["--duration", "0"], "--duration"),
        (["--duration", "nan"], "--duration"),
        (["--cycles", "-1"], "--cycles"),
        (["--executor", "serial"], "--executor/--workers"),
    ],
)
def test_manipulator_options_refused(extra, named, tmp_path, capsys):
    out = tmp_path / "out"
    try:
        code = main(["sim", "manipulator", "--out", str(out), *extra])
    except SystemExit as e:  # argparse's refusal of an option's value
        code = e.code
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and named in err, err
    assert not out.exists()


def test_cycles_and_duration_belong_to_the_manipulator(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["sim", "step", "--duration", "0.01", "--out", str(out)]) == 2
    assert "--duration" in capsys.readouterr().err and not out.exists()


def test_the_built_in_manipulator_scenarios_load_by_name_and_a_misspelt_one_is_refused(tmp_path, capsys):
    """Every file of data/manipulator/ is a built-in name (the tilted cuboid the bit-true checks
    run); a name that is none is one line naming both lists, nothing written."""
    assert tj.builtins() == ("manipulator", "manipulator_tilted")
    for name in tj.builtins():
        a, b = tj.load(name), tj.load(tj.builtin(name))
        assert tj.is_manipulator(name) and a.path == b.path and np.array_equal(a.tool_rot, b.tool_rot)
    sc = tj.load("manipulator_tilted")
    assert sc.hold_s == 0.0 and sc.vertices.keys() == tj.load("manipulator").vertices.keys()
    assert np.isclose(np.degrees(np.arccos(-sc.tool_rot[2, 2])), 30.0)  # the tool's axis off the vertical
    out = tmp_path / "out"
    _refused(capsys, ["sim", "manipulator_tiltd", "--out", str(out)], out,
             r"manipulator_tiltd\.toml: cannot read .*; built-in: .*; manipulator: manipulator, manipulator_tilted$",
             "scenario error")  # fmt: skip


def test_an_arm_without_reach_names_the_vertex(system):
    sc = tj.load("manipulator")
    far = dataclasses.replace(sc, vertices={**sc.vertices, "C": np.array([0.0, 0.0, 2.5])})
    with pytest.raises(tj.ScenarioError) as e:
        mp.plant_of(system, far)
    assert e.value.key == "path.vertices_mm.C"


def test_each_velocity_loop_is_designed_for_the_least_inertia_its_motor_sees(system, scenario, plant):
    """The spec's chosen j_kgm2: the smallest along the path (every 10 ms of a cycle) of the
    joint's inertia with the other joints free, 1 / (N^2 (A^-1)_ii), rounded down to 2
    digits: at most it, within 10 %."""
    t = np.arange(0, scenario.duration_s, 0.01)
    jp = tj.joint_path(plant.arm, scenario, t)
    free = np.array([1 / np.diag(np.linalg.inv(plant.coupled.mass(q))) / plant.gear**2 for q in jp.q]).min(axis=0)
    spec_j = np.array([j.spec["motor"]["j_kgm2"] for j in system.joints])
    assert (spec_j <= free).all() and (spec_j > 0.9 * free).all(), (spec_j, free)


def _free_arm(tmp_path: Path, rate_scale: int) -> Path:
    """A system whose motors make (next to) no torque (psi_f 1e-9 Wb: 4e-9 N*m/A) and nothing
    rubs (motor, joint): the arm falls and swings freely; ``rate_scale`` multiplies every loop
    rate."""
    drive = (SYSTEM.parent / "paper_drive_uniform.toml").read_text()
    for old, new in (
        ("psi_f_wb = 0.09 ", "psi_f_wb = 1e-9 "),
        ("b_nms_per_rad = 1.0e-4 ", "b_nms_per_rad = 0.0 "),
        ("pwm_hz = 20_000 ", f"pwm_hz = {20_000 * rate_scale} "),
        ("current_loop_hz = 20_000", f"current_loop_hz = {20_000 * rate_scale}"),
        ("velocity_loop_hz = 10_000", f"velocity_loop_hz = {10_000 * rate_scale}"),
        ("position_loop_hz = 5_000", f"position_loop_hz = {5_000 * rate_scale}"),
    ):
        assert old in drive, old
        drive = drive.replace(old, new)
    (tmp_path / f"free{rate_scale}.toml").write_text(drive)
    text = SYSTEM.read_text().replace('drive = "paper_drive_uniform.toml"', f'drive = "free{rate_scale}.toml"')
    text = re.sub(r"viscous_nms_per_rad = [0-9.]+", "viscous_nms_per_rad = 0.0", text)
    text = re.sub(r"coulomb_nm = [0-9.]+", "coulomb_nm = 0.0", text)
    path = tmp_path / f"sys{rate_scale}.toml"
    path.write_text(text)
    return path


@pytest.mark.slow
def test_the_coupled_loop_conserves_the_free_arms_energy_to_its_order(tmp_path, scenario):
    """1 s of the coupled loop with no drive torque and no friction, from rest at vertex A:
    the arm falls and swings (kinetic energy ~10^2 J); the loop holds M^-1 and C v + g over
    each position period and the accelerations over each PWM period, a first-order scheme, so
    the energy drift is below 0.1 % of the kinetic energy exchanged and halves (ratio > 1.6)
    when every rate doubles."""
    drift = {}
    for k in (1, 2):
        system = load_system(_free_arm(tmp_path, k))
        plant = mp.plant_of(system, scenario)
        hz = system.drive["rates"]["position_loop_hz"]
        t = np.arange(hz) / hz
        q0 = tj.check_reach(plant.arm, scenario)
        held = JointPath(t, np.tile(q0, (hz, 1)), np.zeros((hz, 6)), np.zeros((hz, 3)), np.zeros((hz, 3)))
        tr = mp.run_manipulator(system, scenario, "pi", 1.0, plant, held)
        q = np.column_stack([np.deg2rad(tr[f"q_j{j}"]) for j in range(1, 7)])
        v = np.column_stack([tr[f"omega_j{j}"] * (2 * np.pi / 60) / plant.gear[j - 1] for j in range(1, 7)])
        e = np.array([plant.coupled.energy(a, b) for a, b in zip(q, v)])
        ke = e - np.array([plant.coupled.energy(a, np.zeros(6)) for a in q])
        assert np.ptp(ke) > 10.0  # it fell
        drift[k] = (abs(e[-1] - e[0]), np.ptp(ke))
    assert drift[1][0] < 1e-3 * drift[1][1]  # measured 4e-4 (0.08 J of 203 J)
    assert drift[1][0] / drift[2][0] > 1.6


def test_a_joints_gains_override_the_drives_for_that_axis_only(tmp_path):
    spec = _edit(
        SYSTEM,
        tmp_path / "sys.toml",
        "[joint.motor]\nj_kgm2 = 5.5e-4",
        "[joint.motor]\nj_kgm2 = 5.5e-4\n[joint.gains]\nc2 = 1500.0",
    )
    system = load_system(spec)
    gains = [j.spec["gains"]["c2"] for j in system.joints]
    assert gains == [2000.0, 1500.0, 2000.0, 2000.0, 2000.0, 2000.0]
    bad = _edit(
        SYSTEM,
        tmp_path / "bad.toml",
        "[joint.motor]\nj_kgm2 = 5.5e-4",
        "[joint.motor]\nj_kgm2 = 5.5e-4\n[joint.gains]\nc9 = 1.0",
    )
    with pytest.raises(SpecError) as e:
        load_system(bad)
    assert e.value.key == "joint[2].gains.c9"
