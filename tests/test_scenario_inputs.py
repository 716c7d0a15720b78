"""Scenario files: every value finite, of its type, in its range and known, or one refusal
``hilkit: scenario error: FILE: KEY: reason`` with exit 2 and nothing written; what a scenario
needs of a spec (a PWM period, a perturbed motor the plant model can step) checked by the run."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.cli import hilkit as cli
from firmware_model.sim import fixed_loop, modes, scenario
from firmware_model.sim.scenario import ScenarioError
from firmware_model.spec import schema as spec_mod

SPEC = spec_mod.load()
OK = "[scenario]\nduration_s = 0.01\n[reference]\npoints = [[0.0, 100.0]]\n"

BAD = [
    # (name, file text, key, reason)
    (
        "unknown key in a section",
        OK + 'kidn = "velocity"\n',
        "reference.kidn",
        "unknown key (known: kind, interp, points)",
    ),
    (
        "unknown key in [noise]",
        OK + "[noise]\nstd = 3.0\n",
        "noise.std",
        "unknown key (known: std_rpm, bandwidth_hz, seed)",
    ),
    (
        "infinite reference",
        "[scenario]\nduration_s = 0.01\n[reference]\npoints = [[0.0, inf]]\n",
        "reference.points[0].rpm",
        "must be finite, got inf",
    ),
    (
        "NaN reference",
        "[scenario]\nduration_s = 0.01\n[reference]\npoints = [[0.0, 1.0], [0.001, nan]]\n",
        "reference.points[1].rpm",
        "must be finite, got nan",
    ),
    (
        "NaN time",
        "[scenario]\nduration_s = 0.01\n[reference]\npoints = [[nan, 100.0]]\n",
        "reference.points[0].t_s",
        "must be finite, got nan",
    ),
    (
        "negative time",
        "[scenario]\nduration_s = 0.01\n[load]\npoints = [[-0.001, 0.5]]\n",
        "load.points[0].t_s",
        "must be >= 0, got -0.001",
    ),
    (
        "time past the longest run",
        "[scenario]\nduration_s = 0.01\n[load]\npoints = [[1e9, 0.5]]\n",
        "load.points[0].t_s",
        "must be <= 60",
    ),
    ("infinite duration", "[scenario]\nduration_s = inf\n", "scenario.duration_s", "must be finite, got inf"),
    ("NaN duration", "[scenario]\nduration_s = nan\n", "scenario.duration_s", "must be finite, got nan"),
    ("huge duration", "[scenario]\nduration_s = 1e6\n", "scenario.duration_s", "must be <= 60, got 1000000.0"),
    ("duration as a string", '[scenario]\nduration_s = "0.03"\n', "scenario.duration_s", "must be a number, got str"),
    (
        "huge speed",
        "[scenario]\nduration_s = 0.01\n[reference]\npoints = [[0.0, 1e7]]\n",
        "reference.points[0].rpm",
        "must be <= 1e+06",
    ),
    (
        "huge angle",
        '[scenario]\nduration_s = 0.01\n[reference]\nkind = "position"\npoints = [[0.0, -1e12]]\n',
        "reference.points[0].degrees",
        "must be >= -3.6e+08",
    ),
    (
        "infinite load",
        "[scenario]\nduration_s = 0.01\n[load]\npoints = [[0.0, -inf]]\n",
        "load.points[0].torque_nm",
        "must be finite, got -inf",
    ),
    (
        "boolean load",
        "[scenario]\nduration_s = 0.01\n[load]\npoints = [[0.0, true]]\n",
        "load.points[0].torque_nm",
        "must be a number, got bool",
    ),
    ("NaN noise", OK + "[noise]\nstd_rpm = nan\n", "noise.std_rpm", "must be finite, got nan"),
    ("negative noise", OK + "[noise]\nstd_rpm = -1.0\n", "noise.std_rpm", "must be >= 0, got -1.0"),
    (
        "vanishing noise band",
        OK + "[noise]\nstd_rpm = 1.0\nbandwidth_hz = 1e-300\n",
        "noise.bandwidth_hz",
        "must be >= 0.001",
    ),
    ("negative seed", OK + "[noise]\nseed = -1\n", "noise.seed", "must be >= 0, got -1"),
    ("fractional seed", OK + "[perturbation]\nseed = 1.5\n", "perturbation.seed", "must be an integer, got float 1.5"),
    ("infinite scale", OK + "[perturbation]\nj_scale = inf\n", "perturbation.j_scale", "must be finite, got inf"),
    ("scale beyond a decade", OK + "[perturbation]\nrs_scale = 1000.0\n", "perturbation.rs_scale", "must be <= 10"),
    ("spread of one", OK + "[perturbation]\nb_spread = 1.0\n", "perturbation.b_spread", "must be < 1, got 1.0"),
    ("section that is no table", "scenario = 3\n", "scenario", "must be a table [scenario], got int 3"),
    ("name with a folder", '[scenario]\nname = "../x"\nduration_s = 0.01\n', "scenario.name", "no '/'"),
    ("name not a string", "[scenario]\nname = 7\nduration_s = 0.01\n", "scenario.name", "got 7"),
    (
        "points not a list",
        '[scenario]\nduration_s = 0.01\n[reference]\npoints = "0,100"\n',
        "reference.points",
        "must be a list of [t_s, rpm] pairs",
    ),
    (
        "a point of three",
        "[scenario]\nduration_s = 0.01\n[reference]\npoints = [[0.0, 1.0, 2.0]]\n",
        "reference.points[0]",
        "must be a [t_s, rpm] pair",
    ),
    (
        "times decreasing",
        "[scenario]\nduration_s = 0.01\n[reference]\npoints = [[0.005, 1.0], [0.001, 2.0]]\n",
        "reference.points[1].t_s",
        "times must not decrease",
    ),
    (
        "interp not a string",
        '[scenario]\nduration_s = 0.01\n[load]\ninterp = ["step"]\n',
        "load.interp",
        "must be one of step, linear, smooth",
    ),
]


@pytest.mark.parametrize("name,text,key,reason", BAD, ids=[b[0] for b in BAD])
def test_bad_scenario_refused_in_one_line_and_nothing_written(name, text, key, reason, tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    out = tmp_path / "out"
    assert cli.main(["sim", str(f), "--out", str(out), "--no-progress"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"hilkit: scenario error: {f}: {key}: "), lines[0]
    assert reason in lines[0]
    assert not out.exists()


def test_the_builtin_scenarios_load_unchanged():
    sc = scenario.load("load")
    assert (sc.duration_s, sc.kind, sc.reference.interp) == (0.045, "velocity", "linear")
    assert sc.reference.v.tolist() == [0.0, 1000.0] and sc.load.t.tolist() == [0.025]
    assert scenario.load("noise").noise_seed == 7 and scenario.load("noise").noise_std_rpm == 50.0
    assert scenario.load("trajectory").reference.v.max() == 360.0


def test_the_limits_themselves_are_accepted(tmp_path):
    f = tmp_path / "edge.toml"
    f.write_text(
        "[scenario]\nduration_s = 60.0\n[reference]\npoints = [[0.0, -1e6], [60.0, 1e6]]\n"
        "[load]\npoints = [[0.0, 1e5]]\n[noise]\nstd_rpm = 1e6\nbandwidth_hz = 1e-3\nseed = 0\n"
        "[perturbation]\nrs_scale = 0.1\nj_scale = 10.0\nb_scale = 0.0\n"
    )
    sc = scenario.load(f)
    assert (sc.duration_s, sc.noise_seed, sc.b_scale) == (60.0, 0, 0.0)


def test_a_duration_below_one_period_is_refused_by_the_run(tmp_path):
    """The spec's PWM period is not known when the file is read: the run refuses it (today the
    fixed loop indexes an empty axis) naming the key, in every loop of the firmware."""
    f = tmp_path / "blink.toml"
    f.write_text("[scenario]\nduration_s = 1e-9\n[reference]\npoints = [[0.0, 100.0]]\n")
    sc = scenario.load(f)
    with pytest.raises(ScenarioError, match=r"scenario\.duration_s: 1e-09 s is shorter than one PWM period"):
        modes.run(SPEC, sc, "pi", mode="fixed")
    with pytest.raises(ScenarioError, match=r"scenario\.duration_s: 1e-09 s is shorter than one PWM period"):
        fixed_loop.run_fixed(SPEC, sc, "pi")
    f.write_text(
        "[scenario]\nduration_s = 4e-5\n[reference]\npoints = [[0.0, 100.0]]\n"
    )  # a PWM period, no velocity one
    with pytest.raises(ScenarioError, match=r"scenario\.duration_s: 4e-05 s is shorter than one velocity-loop period"):
        fixed_loop.run_fixed(SPEC, scenario.load(f), "pi")


def test_a_perturbed_motor_the_plant_cannot_step_is_refused(tmp_path):
    """rs_scale = 10 on a 50 ohm motor: the electrical rate passes the PWM, where the plant model
    (one RK4 step per period) diverges (today: NaN currents in the trace)."""
    spec_file = tmp_path / "hot.toml"
    spec_file.write_text(spec_mod.default_spec_path().read_text().replace("rs_ohm = 1.2 ", "rs_ohm = 50.0 "))
    sp = spec_mod.load(spec_file)
    f = tmp_path / "hot_scenario.toml"
    f.write_text(OK + "[perturbation]\nrs_scale = 10.0\n")
    with pytest.raises(ScenarioError, match=r"perturbation\.rs_scale: the perturbed motor .* electrical rate"):
        modes.run(sp, scenario.load(f), "pi", mode="fixed")
    f.write_text(OK + "[perturbation]\nrs_scale = 1.0\n")
    tr = modes.run(sp, scenario.load(f), "pi", mode="fixed")
    assert all(np.isfinite(tr[n]).all() for n in ("omega", "i_d", "i_q"))
