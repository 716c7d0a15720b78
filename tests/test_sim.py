"""Simulator, scenarios, traces, metrics and design checks."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from firmware_model import check, cli, control_float as cf, experiments, scenario, sim
from firmware_model.spec import load
from firmware_model.trace import Trace

SPEC = load()
L, R = SPEC["motor"]["lq_h"], SPEC["motor"]["rs_ohm"]
WC = 2 * np.pi * 1000.0
#: A stable sampled design (current loop by pole-zero cancellation at 1 kHz,
#: velocity loop ~300 rad/s, ESO in bandwidth form at 200 rad/s) for tests of
#: the loop machinery itself.
STABLE = dataclasses.replace(cf.Gains.of(SPEC), current_kp=WC * L, current_ki=WC * R, c4=600.0, c5=600.0 ** 2 / 4,
                             c2=600.0, c3=3000.0, c0=2000.0, c1=3000.0, lambda1=200.0 ** 2, lambda2=400.0)


def test_trace_roundtrip_npz_and_csv(tmp_path):
    tr = Trace(np.arange(5) * 1e-4, {"omega": np.linspace(0, 1, 5), "i_q": np.array([0, 1.5, -2, 3, 9.7])},
               {"omega": "rpm", "i_q": "A"}, {"scenario": "x", "batch": 1})
    for ext in ("npz", "csv"):
        back = Trace.load(tr.save(tmp_path / f"t.{ext}"))
        assert back.units == tr.units and back.meta == tr.meta
        assert np.array_equal(back.t, tr.t)
        for n in tr.names:
            assert np.array_equal(back[n], tr[n])
    assert (tmp_path / "t.csv").read_text().splitlines()[2] == "t [s],omega [rpm],i_q [A]"


def test_scenario_errors_name_file_key_reason(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[scenario]\nduration_s = 0.01\n[reference]\nkind = "torque"\n')
    rc = cli.main(["sim", str(bad), "--out", str(tmp_path / "o"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.strip() == (f"hilkit: scenario error: {bad}: reference.kind: must be 'velocity' or 'position', "
                           "got 'torque'")
    assert not (tmp_path / "o").exists()
    bad.write_text("[scenario]\nduration_s = -1\n")
    assert cli.main(["sim", str(bad), "--no-progress"]) == 2
    assert "scenario.duration_s: must be > 0, got -1" in capsys.readouterr().err


def test_profiles():
    step = scenario.Profile(np.array([0.001, 0.002]), np.array([10.0, 20.0]), "step")
    assert list(step(np.array([0.0, 0.001, 0.0015, 0.003]))) == [0.0, 10.0, 10.0, 20.0]
    ramp = scenario.Profile(np.array([0.0, 0.01]), np.array([0.0, 100.0]), "linear")
    assert ramp(0.005) == pytest.approx(50.0) and ramp(1.0) == 100.0


def test_metrics_on_a_hand_made_response():
    sc = scenario.load("step")
    t = np.arange(0, 0.03, 1e-4)
    w = np.where(t < 0.001, 0.0, 1000.0 * (1 - np.exp(-(t - 0.001) / 0.001)))
    w = np.where((t > 0.006) & (t < 0.0065), 1030.0, w)  # a 3 % overshoot bump ending at 6.5 ms
    tr = Trace(t, {"omega": w, "w_ref": np.where(t < 0.001, 0.0, 1000.0)}, {}, {})
    m = experiments.metrics("step", tr, sc)
    assert m["overshoot_pct"] == pytest.approx(3.0)
    assert m["settling_time_s"] == pytest.approx(0.0065 - 0.001, abs=1.1e-4)


def test_closed_loop_tracks_the_step_and_rejects_the_load(tmp_path):
    """With a stable design the loop machinery settles: speed reaches the
    reference, the ESO of the RCSMC estimates the load torque (h = -TL/J)."""
    tr = sim.run_float(SPEC, scenario.load("step"), "pi", gains=STABLE)
    assert abs(tr["omega"][-1] - 1000.0) < 10.0
    assert np.max(np.abs(tr["iq_ref"])) == pytest.approx(SPEC["inverter"]["current_limit_a"])  # it saturated
    long_load = tmp_path / "long_load.toml"
    long_load.write_text(scenario.builtin("load").read_text().replace("duration_s = 0.03", "duration_s = 0.08"))
    ld = sim.run_float(SPEC, scenario.load(long_load), "rcsmc", gains=STABLE)
    m = SPEC["motor"]
    h = -(1.2 + m["b_nms_per_rad"] * ld["omega"][-1] * 2 * np.pi / 60) / m["j_kgm2"]  # eq. (12), iq = iq_ref
    assert ld["eso_z2"][-1] == pytest.approx(h, rel=0.01)
    assert abs(ld["omega"][-1] - 1000.0) < 10.0


def test_batch_of_drives_matches_single_runs():
    sc = scenario.load("step")
    one = sim.run_float(SPEC, sc, "csmc", gains=STABLE)
    many = sim.run_float(SPEC, sc, "csmc", gains=STABLE, batch=sim.PARALLEL_FROM)  # the parallel kernel
    for k in (0, sim.PARALLEL_FROM - 1):
        assert np.array_equal(many["omega"][:, k], one["omega"])  # same compiled step, same floats


def test_check_reports_the_paper_gains_with_numbers():
    text, warnings = check.report(SPEC)
    e = check.eso(SPEC, cf.Gains.of(SPEC))
    assert sorted(np.round(e["continuous"].real, 2)) == [-3989.97, -10.03]
    assert "lambda2 = 4000 may be a typo" in text and "lambda2 = 2 w0 = 400" in text
    assert any("velocity PI (eq. 49) is unstable at 10000 Hz" in w for w in warnings)
    assert "c4*Ts = 30" in text
    assert check.terminal_limit_cycle(SPEC, cf.Gains.of(SPEC)) == pytest.approx(56.25)


def test_check_passes_a_stable_design():
    for rep in (check.current_loop(SPEC, STABLE), *check.velocity_loops(SPEC, STABLE),
                check.position_loop(SPEC, STABLE)):
        assert rep.stable and rep.gain_margin > 2 and rep.phase_margin_deg > 30, rep


def test_sim_cli_writes_trace_and_figure(tmp_path):
    sc = tmp_path / "short.toml"
    sc.write_text('[scenario]\nname = "short"\nduration_s = 0.002\n[reference]\npoints = [[0.0, 100.0]]\n')
    assert cli.main(["sim", str(sc), "--controller", "all", "--out", str(tmp_path), "--no-progress"]) == 0
    for c in ("rcsmc", "csmc", "pi"):
        tr = Trace.load(tmp_path / f"short_{c}.npz")
        assert tr.meta["controller"] == c and len(tr.t) == 40
        assert Trace.load(tmp_path / f"short_{c}.csv").names == tr.names
    assert (tmp_path / "short.png").stat().st_size > 10_000


def test_markdown_table_has_the_paper_column():
    res = {"step": {c: {"overshoot_pct": 1.0, "settling_time_s": 0.01} for c in experiments.CONTROLLERS}}
    md = experiments.markdown(res)
    assert "| step | overshoot_pct | rcsmc | 1 | 1.8 |" in md
    assert json.loads(json.dumps(experiments.ranking_holds(res)))["step"]["overshoot_pct"] is False
