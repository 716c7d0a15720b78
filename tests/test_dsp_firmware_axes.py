"""The DSP firmware of N axes (mc_fw.c with MC_AXES from a system's generated mc_axes.h): ONE
mc_fw_t of six axes (DspFirmwareAxesC) against six bit-true models, one per joint
(DspFirmwareModel of the joint's Params) -- iq_ref and every loop-state word of every axis equal
(``==``) after every velocity period, closed over a plant per axis with random position
set-points and every axis running each of the three controllers; a swapped pair of axis
coefficient sets and a shared-state bug are each caught and named (period / axis / word / both
values); an axis index outside the build is refused with nothing changed; the axes of a system
must be of one build.

``$HILKIT_SIL_STEPS`` (default 3000) velocity periods for the six-axis run.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from firmware_model.build import build_hash32
from firmware_model.build.axes import firmware_headers, load_system_build, render_axes_c, replicated
from firmware_model.cli.hilkit import main
from firmware_model.dsp._common import retuned, sig
from firmware_model.sim.firmware import (
    ERR_BAD_ARGUMENT,
    ERR_OK,
    DspFirmwareAxesC,
    DspFirmwareModel,
    axes_lib,
)
from firmware_model.spec.params import default_params
from firmware_model.spec.schema import SpecError, uniform_spec_path
from firmware_model.spec.system import default_system_path
from firmware_model.verify import gcc
from firmware_model.verify.cbridge import DSP_SOURCES

pytestmark = pytest.mark.gcc

DATA = Path(__file__).with_name("data")
SIX = DATA / "six_axes.toml"
N_STEPS = int(os.environ.get("HILKIT_SIL_STEPS", "3000"))
CONTROLLERS = ("rcsmc", "csmc", "pi")


@pytest.fixture(scope="module")
def six():
    return load_system_build(SIX)


def first_mismatch(k: int, names: list[str], c: np.ndarray, m: np.ndarray) -> str | None:
    """'period k axis a word <name>: C <x> != model <y>' of the first differing word (axis order,
    then word order), or None."""
    diff = np.argwhere(c != m)
    if not len(diff):
        return None
    a, j = diff[0]
    return f"period {k} axis {a} word {names[j]}: C {c[a, j]} != model {m[a, j]} ({len(diff)} words differ)"


class Plant:
    """One rigid motor per axis (float): omega' = g_a iq, theta' = omega, with the axis's own g
    (its joint's design inertia); measurements rounded to codes, a few LSB of noise on omega and
    on the measured current i_q (the last iq_ref in i_dq)."""

    def __init__(self, sb, seed: int):
        p = sb.drive
        self.ts = p.derived.ts_velocity_s
        self.w_base, self.i_base = p.derived.w_base_rad_s, p.derived.i_base_a
        self.g = np.array([q.derived.g for q in sb.axes])
        self.th_fmt, self.w_fmt, self.iq_fmt = sig(p, "position"), sig(p, "omega"), sig(p, "iq_ref")
        self.rng = np.random.default_rng(seed)
        self.w = np.zeros(len(self.g))  # rad/s
        self.th = np.zeros(len(self.g))  # turns
        self.i_fmt, self.iq = sig(p, "i_dq"), np.zeros(len(self.g))  # A

    def measure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = np.round(self.w / self.w_base * 2.0**self.w_fmt.f) + self.rng.integers(-3, 4, len(self.g))
        th = np.floor(self.th * 2.0**self.th_fmt.f)
        return (
            np.clip(th, self.th_fmt.min_code, self.th_fmt.max_code).astype(np.int64),
            np.clip(w, -self.w_fmt.max_code, self.w_fmt.max_code).astype(np.int64),
            self.i_q(),
        )

    def i_q(self) -> np.ndarray:
        i = np.round(self.iq / self.i_base * 2.0**self.i_fmt.f) + self.rng.integers(-3, 4, len(self.g))
        return np.clip(i, self.i_fmt.min_code, self.i_fmt.max_code).astype(np.int64)

    def step(self, iq_ref: np.ndarray) -> None:
        iq = self.iq = iq_ref / 2.0**self.iq_fmt.f * self.i_base
        self.w = np.clip(self.w + self.g * iq * self.ts, -self.w_base, self.w_base)
        self.th += self.w * self.ts / (2 * math.pi)


def run_lockstep(sb, fw: DspFirmwareAxesC, n: int, seed: int, schedule=None) -> tuple[str | None, dict]:
    """Step ``fw`` (one firmware, every axis) and one model per joint in lock step for ``n``
    periods: three segments, axis a running controller ``schedule(a, segment)`` (default: each
    controller once per axis), position set-points drawn per axis every 250 periods.  Returns
    (the first mismatch or None, what the run exercised)."""
    schedule = schedule or (lambda a, s: CONTROLLERS[(a + s) % 3])
    axes = sb.system.axes
    models = [DspFirmwareModel(p, 1) for p in sb.axes]
    plant = Plant(sb, seed)
    rng = np.random.default_rng(seed + 1)
    th_fmt = sig(sb.drive, "position")
    names = models[0].names
    seen: dict = {"controllers": set(), "sat": set(), "iq_nonzero": np.zeros(axes, dtype=bool)}
    seg = max(1, n // 3)
    for k in range(n):
        if k % seg == 0 and k // seg < 3:  # a new segment: every axis restarts with its controller
            for a in range(axes):
                c = schedule(a, k // seg)
                target = int(plant.measure()[0][a])
                em = models[a].motion_start("position", c, target)[0]
                ec = fw.motion_start_axis(a, "position", c, target)
                if em != ec:
                    return f"period {k} axis {a}: motion_start C {ec} != model {em}", seen
                seen["controllers"].add((a, c))
        if k % 250 == 125:  # streamed set-points: up to a tenth of a motor turn away
            theta = plant.measure()[0]
            ref = np.clip(
                theta + rng.integers(-(2**th_fmt.f) // 10, 2**th_fmt.f // 10, axes), th_fmt.min_code, th_fmt.max_code
            )
            ec = fw.set_reference(ref, 0)
            em = np.array([m.set_reference(ref[a], 0)[0] for a, m in enumerate(models)])
            if not np.array_equal(ec, em):
                return f"period {k}: set_reference C {ec.tolist()} != model {em.tolist()}", seen
        theta, omega, i_q = plant.measure()
        iq_c = fw.control_step(theta, omega, i_q)
        iq_m = np.array([m.control_step(theta[a], omega[a], i_q[a])[0] for a, m in enumerate(models)])
        wc = fw.loop_words()
        wm = np.concatenate([m.loop_words() for m in models])
        msg = first_mismatch(k, names, wc, wm)
        if msg is None and not np.array_equal(iq_c, iq_m):
            a = int(np.flatnonzero(iq_c != iq_m)[0])
            msg = f"period {k} axis {a} iq_ref: C {iq_c[a]} != model {iq_m[a]}"
        if msg:
            return msg, seen
        seen["sat"].update(wc[:, names.index("sat")].tolist())
        seen["iq_nonzero"] |= iq_c != 0
        plant.step(iq_c)
    return None, seen


def test_committed_header_is_one_axis_of_the_default_spec():
    sb = load_system_build()
    fw = DspFirmwareAxesC(sb, lib=None)
    assert fw.axes == 1 and int(fw.lib.mc_fw_emu_axes()) == 1
    p = default_params()
    # the power-on table is mc_params.h's defaults, in the parameter table's order
    assert fw.param_table()[0].tolist() == [c.code for c in p.coefs.values()]
    text = (Path(__file__).resolve().parents[1] / "dsp_c/include/mc_axes.h").read_text()
    assert text == render_axes_c(sb)
    assert re.search(r"#define MC_AXES 1u\b", text)
    assert f"#define MC_AXES_BUILD_HASH32 0x{build_hash32(p):08x}u" in text


@pytest.mark.parametrize("system", [SIX, default_system_path()], ids=lambda p: p.stem)
def test_six_axes_equal_six_models_every_word_every_period(system):
    six = load_system_build(system)
    fw = DspFirmwareAxesC(six)
    assert fw.axes == 6
    # each axis starts from its own joint's codes, and the six sets differ
    tables = fw.param_table()
    assert tables.tolist() == [[c.code for c in p.coefs.values()] for p in six.axes]
    assert len({tuple(r) for r in fw.coefs().tolist()}) == 6
    msg, seen = run_lockstep(six, fw, N_STEPS, seed=18)
    assert msg is None, msg
    # the run exercised every controller on every axis, moved every axis and hit the limit
    assert seen["controllers"] == {(a, c) for a in range(6) for c in CONTROLLERS}
    assert seen["iq_nonzero"].all()
    assert seen["sat"] == {-1, 0, 1}


def test_six_axes_with_the_measured_eso_input(six):
    """Every axis's ESO fed its own FPGA's i_q (eso_input measured in every joint's table, the
    generated mc_axes.h): the firmware's axis a reads i_q[a], every word equals its model's."""
    meas = dataclasses.replace(six, axes=tuple(retuned(p, {"eso_input": 2}) for p in six.axes))
    fw = DspFirmwareAxesC(meas)
    assert (fw.param_table()[:, list(six.drive.coefs).index("eso_input")] == 2).all()
    msg, _ = run_lockstep(meas, fw, 600, seed=9, schedule=lambda a, s: "rcsmc")
    assert msg is None, msg


def test_swapped_axis_coefficient_sets_are_caught(six):
    """Axes 1 and 2 built with each other's tables: the first period they differ is named."""
    a = list(six.axes)
    a[1], a[2] = a[2], a[1]
    swapped = dataclasses.replace(six, axes=tuple(a))
    fw = DspFirmwareAxesC(swapped)
    msg, _ = run_lockstep(six, fw, 600, seed=5)
    assert msg is not None
    m = re.match(r"period (\d+) axis (\d+) word (\S+): C (-?\d+) != model (-?\d+)", msg)
    assert m, msg
    assert int(m.group(2)) in (1, 2) and m.group(4) != m.group(5)


def test_shared_state_bug_is_caught(six):
    """A build where axis 1's RCSMC reads axis 0's ESO estimate (-DMC_FW_SHARED_STATE_BUG): the
    cross-check names axis 1; the same run on the correct build passes."""
    rcsmc = lambda a, s: "rcsmc"  # noqa: E731
    good, _ = run_lockstep(six, DspFirmwareAxesC(six), 400, seed=7, schedule=rcsmc)
    assert good is None, good
    bug = DspFirmwareAxesC(six, lib=axes_lib(six, ("-DMC_FW_SHARED_STATE_BUG",)))
    msg, _ = run_lockstep(six, bug, 400, seed=7, schedule=rcsmc)
    assert msg is not None
    assert re.match(r"period \d+ axis 1 word \S+: C -?\d+ != model -?\d+", msg), msg


@pytest.mark.parametrize("axis", [6, 7, 255, 2**31, -1])
def test_bad_axis_index_refused_nothing_changed(six, axis):
    fw = DspFirmwareAxesC(six)
    th, w = sig(six.drive, "position"), sig(six.drive, "omega")
    assert fw.motion_start_axis(3, "velocity", "pi", w.max_code // 8) == ERR_OK
    for _ in range(5):
        fw.control_step(np.arange(6) * 1000, np.full(6, 12345))
    before = (fw.loop_words(), fw.param_table(), fw.coefs())
    codes = [c.code for c in six.axes[0].coefs.values()]
    assert fw.motion_start_axis(axis, "position", "rcsmc", th.max_code // 2) == ERR_BAD_ARGUMENT
    assert fw.motion_stop_axis(axis) == ERR_BAD_ARGUMENT
    assert fw.set_reference_axis(axis, 0, 0) == ERR_BAD_ARGUMENT
    assert fw.write_params_axis(axis, codes) == ERR_BAD_ARGUMENT
    assert fw.loop_words_axis(axis) is None
    after = (fw.loop_words(), fw.param_table(), fw.coefs())
    assert all(np.array_equal(x, y) for x, y in zip(before, after))


def test_param_write_and_motion_act_on_their_axis_only(six):
    fw = DspFirmwareAxesC(six)
    tables, coefs = fw.param_table(), fw.coefs()
    new = [c.code for c in six.axes[5].coefs.values()]  # axis 5's set written to axis 2
    assert fw.write_params_axis(2, new) == ERR_OK
    t2, c2 = fw.param_table(), fw.coefs()
    assert t2[2].tolist() == new and c2[2].tolist() == coefs[5].tolist()
    others = [a for a in range(6) if a != 2]
    assert np.array_equal(t2[others], tables[others]) and np.array_equal(c2[others], coefs[others])
    # a motion of axis 4 makes a write to axis 4 busy, not one to axis 0; the one-axis entry
    # points (the protocol's) act on axis 0
    assert fw.motion_start_axis(4, "velocity", "rcsmc", 1000) == ERR_OK
    assert fw.write_params_axis(4, new) != ERR_OK
    assert fw.write_params_axis(0, new) == ERR_OK
    words = np.zeros(len(fw.names), dtype=np.int64)
    assert fw.lib.mc_fw_emu_loop_state(fw.h, words.ctypes.data, len(words)) == len(words)
    assert np.array_equal(words, fw.loop_words()[0])
    assert fw.loop_words()[4, fw.names.index("omega_ref")] == 1000
    assert (fw.loop_words()[[0, 1, 2, 3, 5], fw.names.index("omega_ref")] == 0).all()


def _system(tmp_path: Path, joint_a2_motor: str) -> Path:
    """six_axes.toml with a line added to joint a2's (joint[3]) [joint.motor]."""
    text = SIX.read_text().replace(
        "[joint.motor]\nj_kgm2 = 1.0e-4", f"[joint.motor]\nj_kgm2 = 1.0e-4\n{joint_a2_motor}"
    )
    assert joint_a2_motor in text
    out = tmp_path / "system.toml"
    out.write_text(text)
    return out


def test_axes_of_another_build_refused_naming_joint_and_key(tmp_path, capsys):
    """A joint whose motor changes an FPGA code (pole_pairs) is another build: refused by the
    library and by hilkit gen (one line, exit 2, nothing written)."""
    path = _system(tmp_path, "pole_pairs = 5")
    with pytest.raises(SpecError) as e:
        load_system_build(path)
    assert e.value.key == "joint[3]" and "'a2'" in e.value.reason and "pole_pairs" in e.value.reason
    root = tmp_path / "root"
    (root / "dsp_c/include").mkdir(parents=True)
    (root / "fpga_vhdl").mkdir()
    assert main(["gen", "--spec", str(path), "--root", str(root)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "joint[3]" in err[0] and "pole_pairs" in err[0], err
    assert not list((root / "dsp_c/include").iterdir())


def test_gen_writes_the_axes_of_a_system(tmp_path, capsys):
    root = tmp_path / "root"
    (root / "dsp_c/include").mkdir(parents=True)
    (root / "fpga_vhdl").mkdir()
    assert main(["gen", "--spec", str(SIX), "--root", str(root)]) == 0
    text = (root / "dsp_c/include/mc_axes.h").read_text()
    assert re.search(r"#define MC_AXES 6u\b", text) and text.count("/* axis ") == 6
    # mc_params.h of the system's drive, as `hilkit gen` writes it for the drive alone (the
    # joints are of its build)
    drive = tmp_path / "drive"
    (drive / "dsp_c/include").mkdir(parents=True)
    (drive / "fpga_vhdl").mkdir()
    assert main(["gen", "--spec", str(uniform_spec_path()), "--root", str(drive)]) == 0
    header = (root / "dsp_c/include/mc_params.h").read_text()
    assert header == (drive / "dsp_c/include/mc_params.h").read_text()
    assert main(["gen", "--check", "--spec", str(SIX), "--root", str(root)]) == 0


def test_six_axis_loops_clean_under_sanitizers():
    """The six-axis control period under UBSan + ASan (no out-of-bounds axis, no overflow): the
    host bench runner of bench/bench_dsp.py, every controller, every axis moving."""
    root = gcc.generated_include(firmware_headers(replicated(None, 6)))
    srcs = [
        gcc.HOST / "mc_fw_axes_bench.c",
        gcc.DSP_C / "bsp" / "mc_fw_hal_mute.c",
        *(gcc.DSP_C / "src" / f"{b}.c" for b in ("mc_fw", "mc_proto", "mc_boot", "mc_xcp")),
        *DSP_SOURCES,
    ]
    exe = gcc.build_exe(srcs, "mc_fw_axes_bench6", include_root=root, sanitize=True)
    for controller in range(3):
        r = subprocess.run([str(exe), str(controller), "1000"], capture_output=True, text=True)
        assert r.returncode == 0 and not r.stderr, r.stderr[-2000:]


def test_the_axis_step_bench_runner_builds_and_runs_clean():
    """bench/bench_dsp.py's one-axis runner (position PI, RCSMC, ESO on pseudo-random inputs)
    builds against the blocks' headers as they are, and runs under UBSan + ASan."""
    exe = gcc.build_exe([gcc.HOST / "mc_axis_bench.c", *DSP_SOURCES], "mc_axis_bench", sanitize=True)
    r = subprocess.run([str(exe), "1000"], capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr and re.fullmatch(r"-?\d+\n", r.stdout), r.stderr[-2000:]


def test_more_axes_than_one_dsp_runs_refused(tmp_path, capsys):
    text = SIX.read_text().replace("axes = 6", "axes = 7")
    joint = text[text.index("[[joint]]") : text.index("[[joint]]", text.index("[[joint]]") + 1)]
    path = tmp_path / "seven.toml"
    path.write_text(text + "\n" + joint.replace('name = "a0"', 'name = "a6"'))
    with pytest.raises(SpecError) as e:
        load_system_build(path)
    assert e.value.key == "system.axes" and "1 .. 6" in e.value.reason
    assert main(["gen", "--check", "--spec", str(path), "--root", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "system.axes" in err[0], err
