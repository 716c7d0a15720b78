"""Simulator, scenarios, traces, metrics and design checks."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from firmware_model.analysis import check, experiments
from firmware_model.cli import hilkit as cli
from firmware_model.control import reference as cf
from firmware_model.sim import float_loop as sim
from firmware_model.sim import scenario
from firmware_model.sim.trace import Trace
from firmware_model.spec.schema import ESO_INPUTS, load, uniform_spec_path

#: the uniform reading of the printed gains (docs/paper_gains.md sections 3-7), by name: what
#: these figures are of (the default spec runs the tuned set: tests/test_tune.py)
SPEC = load(uniform_spec_path())
L, R = SPEC["motor"]["lq_h"], SPEC["motor"]["rs_ohm"]
WC = 2 * np.pi * 1000.0
#: A stable sampled design (current loop by pole-zero cancellation at 1 kHz,
#: velocity loop ~300 rad/s, ESO in bandwidth form at 200 rad/s) for tests of
#: the loop machinery itself.
STABLE = dataclasses.replace(
    cf.Gains.of(SPEC),
    current_kp=WC * L,
    current_ki=WC * R,
    c4=600.0,
    c5=600.0**2 / 4,
    c2=600.0,
    c3=3000.0,
    c0=2000.0,
    c1=3000.0,
    lambda1=200.0**2,
    lambda2=400.0,
)


def test_trace_roundtrip_npz_and_csv(tmp_path):
    tr = Trace(
        np.arange(5) * 1e-4,
        {"omega": np.linspace(0, 1, 5), "i_q": np.array([0, 1.5, -2, 3, 9.7])},
        {"omega": "rpm", "i_q": "A"},
        {"scenario": "x", "batch": 1},
    )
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
    assert err.strip() == (
        f"hilkit: scenario error: {bad}: reference.kind: must be 'velocity' or 'position', got 'torque'"
    )
    assert not (tmp_path / "o").exists()
    bad.write_text("[scenario]\nduration_s = -1\n")
    assert cli.main(["sim", str(bad), "--no-progress"]) == 2
    assert "scenario.duration_s: must be > 0, got -1" in capsys.readouterr().err
    bad.write_text('[scenario]\nduration_s = 0.01\n[reference]\ninterp = "cubic"\npoints = [[0.0, 1.0]]\n')
    assert cli.main(["sim", str(bad), "--no-progress"]) == 2
    assert "reference.interp: must be one of step, linear, smooth, got 'cubic'" in capsys.readouterr().err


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


def test_load_metrics_of_a_response_that_never_restabilises_have_no_fluctuation():
    sc = scenario.load("load")
    t0 = float(sc.load.t[0])
    t = np.arange(0, 0.03, 1e-4)
    settled = 1000.0 - np.where(t < t0, 0.0, 40.0 * np.exp(-(t - t0) / 0.002))  # back within 10 rpm
    never = 1000.0 - np.where(t < t0, 0.0, 20.0 + 5.0 * np.sin(2e3 * t))  # 15..25 rpm low to the end
    ref = np.full_like(t, 1000.0)
    ok = experiments.metrics("load", Trace(t, {"omega": settled, "w_ref": ref}, {}, {}), sc)
    bad = experiments.metrics("load", Trace(t, {"omega": never, "w_ref": ref}, {}, {}), sc)
    assert np.isfinite(ok["restabilized_at_s"]) and ok["fluctuation_rpm"] == pytest.approx(
        np.ptp(settled[t >= ok["restabilized_at_s"]])
    )
    assert np.isnan(bad["restabilized_at_s"]) and np.isnan(bad["fluctuation_rpm"])
    assert experiments.strict_metrics(bad)["fluctuation_rpm"] is None  # null in metrics.json
    assert "| load | fluctuation_rpm | rcsmc | never |" in experiments.markdown(
        {"load": {c: bad for c in ("rcsmc", "csmc", "pi")}}
    )


def test_noise_metrics_show_a_bias_the_std_hides():
    sc = scenario.load("noise")
    t = np.arange(0, 0.05, 1e-4)
    rng = np.random.default_rng(4)
    e = -8.0 + rng.normal(0.0, 20.0, t.size)  # the speed 8 rpm above its reference on average
    m = experiments.metrics("noise", Trace(t, {"omega": 1000.0 - e, "w_ref": np.full_like(t, 1000.0)}, {}, {}), sc)
    win = e[t >= experiments.NOISE_WINDOW_S]
    assert m["mean_error_rpm"] == pytest.approx(win.mean()) and m["mean_error_rpm"] < -5
    assert m["rms_error_rpm"] == pytest.approx(np.sqrt(m["mean_error_rpm"] ** 2 + m["std_error_rpm"] ** 2))
    assert m["rms_error_rpm"] > m["std_error_rpm"] and m["max_error_rpm"] == pytest.approx(np.abs(win).max())


def test_closed_loop_tracks_the_step_and_rejects_the_load(tmp_path):
    """With a stable design the loop machinery settles: speed reaches the
    reference, the ESO of the RCSMC estimates the load torque (h = -TL/J)."""
    tr = sim.run_float(SPEC, scenario.load("step"), "pi", gains=STABLE)
    assert abs(tr["omega"][-1] - 1000.0) < 10.0
    assert np.max(np.abs(tr["iq_ref"])) == pytest.approx(SPEC["inverter"]["current_limit_a"])  # it saturated
    long_load = tmp_path / "long_load.toml"
    long_load.write_text(scenario.builtin("load").read_text().replace("duration_s = 0.045", "duration_s = 0.095"))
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


PRINTED = cf.Gains.of(SPEC, printed=True)


def test_check_reports_the_paper_printed_gains_with_numbers():
    assert (PRINTED.c2, PRINTED.c5, PRINTED.lambda2, PRINTED.current_kp) == (300000.0, 30000.0, 4000.0, 200000.0)
    text, warnings = check.report(SPEC, gains=PRINTED)
    e = check.eso(SPEC, PRINTED)
    assert sorted(np.round(e["continuous"].real, 2)) == [-3989.97, -10.03]
    assert "lambda2 = 4000 may be a typo" in text and "lambda2 = 2 w0 = 400" in text
    assert any("current PI (q axis) is unstable at 20000 Hz" in w for w in warnings)
    assert any("velocity PI (eq. 49) is unstable at 10000 Hz" in w for w in warnings)
    assert "c4*Ts = 30" in text and "kp*Ts/L = 2857" in text
    assert "against an IDEAL current loop" in text  # the velocity numbers are the velocity gains' own
    assert check.terminal_limit_cycle(SPEC, PRINTED) == pytest.approx(56.25)


def test_check_reports_the_spec_gains_stable_with_margins_beside_the_printed_ones():
    text, warnings = check.report(SPEC)
    # the one warning is the ESO's: at w0 = 200 rad/s it is slower than the RCSMC loop it serves
    assert len(warnings) == 1 and warnings[0].startswith(
        "ESO: slowest pole 200 rad/s is slower than the crossover of the RCSMC loop it serves (961.3 rad/s)"
    )
    reps = [check.current_loop(SPEC, cf.Gains.of(SPEC)), *check.velocity_loops(SPEC, cf.Gains.of(SPEC))]
    for rep in reps:
        assert rep.stable and rep.gain_margin > 2 and rep.phase_margin_deg > 45, rep
    assert "with the current loop, the encoder-difference speed and one period of delay" in reps[1].notes
    assert "The paper's printed gains ([gains.paper]) beside the spec's" in text
    assert "printed: max |z| = 53.22 UNSTABLE" in text
    assert "current kp*Ts/L 2857 -> 0.3141; c4*Ts 30 -> 0.2; c2*Ts 30 -> 0.2" in text
    assert "ESO poles: printed -3990, -10.03 rad/s -> spec -200, -200 rad/s" in text
    assert "terminal-term limit cycle: printed 537.1 rpm" in text


def test_check_warns_of_an_observer_slower_than_its_loop_and_not_of_a_faster_one():
    fast = dataclasses.replace(cf.Gains.of(SPEC), lambda1=2000.0**2, lambda2=4000.0)
    assert not any(w.startswith("ESO:") for w in check.report(SPEC, gains=fast)[1])
    slow = dataclasses.replace(cf.Gains.of(SPEC), lambda1=500.0**2, lambda2=1000.0)
    assert any("ESO: slowest pole 500 rad/s is slower" in w for w in check.report(SPEC, gains=slow)[1])


def test_check_models_each_eso_input_and_states_the_gain_tolerance():
    """A fast observer (w0 = 5000 rad/s) fed this period's iq_ref is nearly unstable in the
    linearised cascade (the ~0.3 ms misalignment); fed the aligned input it has margins and
    tolerates a lighter plant; fed the measured current (the plant's iq at the velocity
    instant) more still.  Each loop's tolerance is its stability boundary in J."""
    fast = dataclasses.replace(cf.Gains.of(SPEC), lambda1=5000.0**2, lambda2=10000.0)
    reps = {}
    for k, name in enumerate(ESO_INPUTS):
        rcsmc = check.velocity_loops(SPEC, dataclasses.replace(fast, eso_input=k))[2]
        assert rcsmc.notes[0] == f"ESO input: {name} (dsp.eso_input)"
        for other in ESO_INPUTS:
            said = any(n.startswith(f"with eso_input = {other} instead: max |z| = ") for n in rcsmc.notes)
            assert said == (other != name), (name, other)
        reps[name] = rcsmc
    assert reps["iq_ref"].phase_margin_deg < 5 and reps["iq_ref"].gain_margin < 1.1
    assert reps["aligned"].phase_margin_deg > 25 and reps["aligned"].gain_margin > 1.5
    assert reps["measured"].phase_margin_deg > 60 and reps["measured"].gain_margin > 4
    assert 0.45 < reps["measured"].j_min < 0.55 < reps["aligned"].j_min < 0.7 < 0.95 < reps["iq_ref"].j_min < 1.0
    # against an ideal current loop the measured current is the v applied over the last period
    # (one more state, v_prev): one period behind the aligned input with lag 1, y = v
    ts_v = 1.0 / SPEC["rates"]["velocity_loop_hz"]
    ideal = check._lifted(SPEC, fast, True)
    meas = check._velocity_open(ideal, fast.g, ts_v, fast.c0, 0.0, (fast.lambda1, fast.lambda2, 2, 0.5))
    lag1 = check._velocity_open(ideal, fast.g, ts_v, fast.c0, 0.0, (fast.lambda1, fast.lambda2, 1, 1.0))
    assert meas[0].shape[0] == lag1[0].shape[0] + 1 and meas[1][-1, 0] == 1.0
    assert np.max(np.abs(np.linalg.eigvals(check._close(*meas)))) < 1.0
    gn = cf.Gains.of(SPEC)
    ts = 1.0 / SPEC["rates"]["velocity_loop_hz"]
    for rep, (_, kp, ki, eso, _) in zip(check.velocity_loops(SPEC, gn), check.velocity_terms(gn, ts)):
        assert 0.1 < rep.j_min < 1.0 and any(
            n.startswith("gain tolerance: stable for a plant inertia down to J x") for n in rep.notes
        )
        for js, want in ((rep.j_min * 1.01, True), (rep.j_min * 0.99, False)):
            a, b, c = check._velocity_open(check._lifted(SPEC, gn, False, js), gn.g, ts, kp, ki, eso)
            assert (np.max(np.abs(np.linalg.eigvals(check._close(a, b, c)))) < 1.0) == want, (rep.name, js)


def test_check_passes_a_stable_design():
    for rep in (
        check.current_loop(SPEC, STABLE),
        *check.velocity_loops(SPEC, STABLE),
        check.position_loop(SPEC, STABLE),
    ):
        assert rep.stable and rep.gain_margin > 2 and rep.phase_margin_deg > 30, rep


def test_cascade_model_matches_the_textbook_bound_for_an_ideal_current_loop():
    """Velocity P loop against an ideal current loop with one period of delay: the speed is
    w[k+1] = w[k] - c Ts w_meas[k-1], w_meas[k] = (w[k] + w[k-1]) / 2 the mean speed over the
    last period (encoder difference), so z^3 - z^2 + (c Ts / 2)(z + 1) = 0 reaches |z| = 1 at
    c Ts = 2 (sqrt(2) - 1) = 0.828."""
    ts = 1.0 / SPEC["rates"]["velocity_loop_hz"]
    lifted = check._lift(*check._ideal_current(SPEC), 2)
    _, gm, _, _ = check._ss_margins(*check._velocity_open(lifted, STABLE.g, ts, 0.1 / ts, 0.0), ts)
    assert gm * 0.1 == pytest.approx(2 * (np.sqrt(2) - 1), rel=1e-3)  # friction B/J shifts it by ~1e-4


def test_continuous_mode_has_ideal_sensors_and_decimated_records(tmp_path):
    sc = tmp_path / "c.toml"
    sc.write_text(
        "[scenario]\nduration_s = 0.002\n[reference]\npoints = [[0.0, 100.0]]\n[load]\npoints = [[0.001, 0.5]]\n"
    )
    rates = {k: 2_000_000 for k in sim.RATE_KEYS}
    tr = sim.run_float(SPEC, scenario.load(sc), "pi", gains=STABLE, continuous=True, rates=rates, record_div=10)
    assert tr.meta["mode"] == "continuous" and tr.meta["rates_hz"] == rates and len(tr.t) == 400
    assert tr.t[1] == pytest.approx(5e-6)
    assert np.array_equal(tr["omega_meas"][1:], tr["omega"][1:])  # the true speed, sampled this period
    sampled = sim.run_float(SPEC, scenario.load(sc), "pi", gains=STABLE)
    assert not np.array_equal(sampled["omega_meas"], sampled["omega"])  # encoder difference
    with pytest.raises(ValueError, match="velocity_loop_hz = 3000000 Hz is not an integer divisor"):
        sim.run_float(SPEC, scenario.load(sc), "pi", continuous=True, rates={"velocity_loop_hz": 3_000_000})


def test_printed_gains_in_continuous_time_make_csmc_and_pi_one_controller(tmp_path):
    """The paper's hypothesis of a (near) continuous-time simulation: with its gains, the
    integral terms of CSMC (c3 sgn) and PI (c5 e) add < 0.3 A over a whole experiment, so the
    two react to a load step identically (docs/paper_gains.md)."""
    sc = tmp_path / "short_load.toml"
    sc.write_text(
        "[scenario]\nduration_s = 0.0025\n[reference]\npoints = [[0.0, 50.0]]\n[load]\npoints = [[0.0015, 1.2]]\n"
    )
    s = scenario.load(sc)
    drop = {}
    for c in ("csmc", "pi"):
        tr = sim.run_float(SPEC, s, c, gains=PRINTED, continuous=True)
        after = tr.t >= 0.0015
        drop[c] = float(np.max(50.0 - tr["omega"][after]))
    assert drop["csmc"] == pytest.approx(drop["pi"], rel=0.01)
    assert 0.5 < drop["pi"] < 20.0


#: RCSMC < CSMC < PI per metric with the spec's gains at the hardware rates, as
#: docs/paper_gains.md reports it (True where the paper's ranking holds).
RANKING = {
    "step": {"overshoot_pct": True, "settling_time_s": False},
    "load": {"max_drop_rpm": False, "restabilized_at_s": False, "fluctuation_rpm": False},
    "noise": {"max_error_rpm": True, "std_error_rpm": True},
}


def test_paper_experiments_with_the_spec_gains(tmp_path):
    res = experiments.run_paper(
        lambda sc, c: sim.run_float(SPEC, sc, c), tmp_path, log=lambda *_: None, about=experiments.describe(SPEC)
    )
    for f in ("metrics.json", "metrics.md", "step.png", "load.png", "noise.png"):
        assert (tmp_path / f).stat().st_size > 100
    assert json.loads((tmp_path / "metrics.json").read_text())["step"]["rcsmc"]["overshoot_pct"] == pytest.approx(
        res["step"]["rcsmc"]["overshoot_pct"]
    )
    md = (tmp_path / "metrics.md").read_text()
    assert "c2 = 2000" in md and "| noise | std_error_rpm | pi |" in md
    rank = experiments.ranking_holds(res)
    assert rank == RANKING
    # where the ranking holds it is not a tie: each step at least 5 %
    for s, ms in RANKING.items():
        for m, ok in ms.items():
            if ok:
                v = [res[s][c][m] for c in experiments.CONTROLLERS]
                assert v[0] < 0.95 * v[1] and v[1] < 0.95 * v[2], (s, m, v)
    # same order of magnitude as the paper where the noise was calibrated on the PI
    assert res["noise"]["pi"]["std_error_rpm"] == pytest.approx(34, rel=0.1)
    for c in experiments.CONTROLLERS:
        assert 0.3 < res["noise"][c]["std_error_rpm"] / experiments.PAPER["noise"][c]["std_error_rpm"] < 3


def test_sim_cli_writes_trace_and_figure(tmp_path):
    sc = tmp_path / "short.toml"
    sc.write_text('[scenario]\nname = "short"\nduration_s = 0.002\n[reference]\npoints = [[0.0, 100.0]]\n')
    assert cli.main(["sim", str(sc), "--controller", "all", "--out", str(tmp_path), "--no-progress"]) == 0
    for c in ("rcsmc", "csmc", "pi"):
        tr = Trace.load(tmp_path / f"short_{c}.npz")
        assert tr.meta["controller"] == c and len(tr.t) == 40
        assert Trace.load(tmp_path / f"short_{c}.csv").names == tr.names
    assert (tmp_path / "short.png").stat().st_size > 10_000


def test_sim_cli_runs_the_printed_gains_near_continuously(tmp_path):
    sc = tmp_path / "tiny.toml"
    sc.write_text('[scenario]\nname = "tiny"\nduration_s = 0.0005\n[reference]\npoints = [[0.0, 100.0]]\n')
    assert (
        cli.main(
            [
                "sim",
                str(sc),
                "--controller",
                "pi",
                "--gains",
                "paper",
                "--continuous",
                "--out",
                str(tmp_path),
                "--no-progress",
            ]
        )
        == 0
    )
    tr = Trace.load(tmp_path / "tiny_pi.npz")
    assert tr.meta["mode"] == "continuous" and tr.meta["rates_hz"]["velocity_loop_hz"] == sim.CONTINUOUS_HZ
    assert len(tr.t) == 500  # 0.5 ms recorded at 1 MHz


def test_markdown_table_has_the_paper_column():
    res = {"step": {c: {"overshoot_pct": 1.0, "settling_time_s": 0.01} for c in experiments.CONTROLLERS}}
    md = experiments.markdown(res)
    assert "| step | overshoot_pct | rcsmc | 1 | 1.8 |" in md
    assert json.loads(json.dumps(experiments.ranking_holds(res)))["step"]["overshoot_pct"] is False


def test_smooth_profile_moves_point_to_point_at_rest_at_every_point():
    """The quintic 10u^3 - 15u^4 + 6u^5: exact at the points, zero slope and
    curvature there, monotone in a segment, peak rate 15/8 of the mean."""
    prof = scenario.Profile(np.array([0.1, 0.3, 0.4]), np.array([90.0, 30.0, 30.0]), "smooth")
    np.testing.assert_allclose(
        prof(np.array([0.0, 0.05, 0.1, 0.2, 0.3, 0.35, 0.5])),
        [0.0, 45.0, 90.0, 60.0, 30.0, 30.0, 30.0],
        rtol=0,
        atol=1e-12,
    )
    t = np.linspace(0.0, 0.5, 500001)
    v = prof(t)
    d = np.gradient(v, t)
    peak_curv = 5.7735 * 90 / 0.1**2  # 10 sqrt(3)/3 dv/T^2 at u = 1/2 -+ sqrt(3)/6
    for tk in (0.1, 0.3):
        k = np.searchsorted(t, tk)
        assert abs(d[k]) < 1e-5 * d.max() and abs(d[k + 5] - d[k - 5]) / (t[k + 5] - t[k - 5]) < 1e-3 * peak_curv
    assert np.all(np.diff(v[t <= 0.1]) >= 0) and np.all(np.diff(v[(t >= 0.1) & (t <= 0.3)]) <= 0)
    assert d.max() == pytest.approx(15 / 8 * 90 / 0.1, rel=1e-4)


@pytest.mark.slow
def test_trajectory_scenario_tracks_within_the_position_loops_lag(tmp_path):
    """The built-in point-to-point trajectory through the position PI: the
    tracking error stays below the proportional loop's lag at the peak speed,
    v_peak/kp (the integral only shortens it), and decays in the last dwell."""
    sc = scenario.load("trajectory")
    assert sc.kind == "position" and sc.reference.interp == "smooth"
    t = np.linspace(0, sc.duration_s, 200001)
    v_peak = np.max(np.abs(np.gradient(np.deg2rad(sc.reference(t)), t)))  # rad/s
    bound_deg = np.rad2deg(v_peak / SPEC["gains"]["position_kp"])
    assert cli.main(["sim", "trajectory", "--controller", "all", "--out", str(tmp_path)]) == 0
    tm = json.loads((tmp_path / "trajectory_tracking.json").read_text())
    assert set(tm) == set(experiments.CONTROLLERS) and (tmp_path / "trajectory.png").is_file()
    for c, m in tm.items():
        assert 0.3 * bound_deg < m["max_error_deg"] < bound_deg, (c, m, bound_deg)
        assert abs(m["final_error_deg"]) < 0.05 * m["max_error_deg"], (c, m)


def test_drive_spreads_draw_each_drive_once_and_the_batch_runs_those_plants():
    """Monte Carlo: drive k's plant is drawn from (seed, k) -- the same in any batch size and
    within [1 - spread, 1 + spread] -- and a batch run equals, bit for bit, single runs of
    those plants given as the scenario's scales."""
    sc = dataclasses.replace(
        scenario.load("load"), rs_spread=0.3, j_spread=0.25, b_spread=0.5, spread_seed=4, duration_s=0.016
    )
    s8, s3 = sc.plant_scales(8), sc.plant_scales(3)
    for k, spread in (("rs", 0.3), ("j", 0.25), ("b", 0.5)):
        np.testing.assert_array_equal(s8[k][:3], s3[k])
        assert np.all(np.abs(s8[k] - 1.0) <= spread) and np.ptp(s8[k]) > 0
    tr = sim.run_float(SPEC, sc, "pi", batch=3)
    assert tr.meta["plant_scales"]["j"] == s3["j"].tolist()
    for b in range(3):
        one = dataclasses.replace(
            sc,
            rs_spread=0.0,
            j_spread=0.0,
            b_spread=0.0,
            rs_scale=float(s3["rs"][b]),
            j_scale=float(s3["j"][b]),
            b_scale=float(s3["b"][b]),
        )
        np.testing.assert_array_equal(sim.run_float(SPEC, one, "pi")["omega"], tr["omega"][:, b])
    assert not np.array_equal(tr["omega"][:, 0], tr["omega"][:, 1])


def test_spread_errors_name_the_key(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[scenario]\nduration_s = 0.01\n[perturbation]\nj_spread = 1.5\n")
    assert cli.main(["sim", str(bad), "--no-progress"]) == 2
    assert "perturbation.j_spread: must be < 1, got 1.5 (a relative half-width)" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["sim", "load", "--spread", "x=0.1"])
    assert "spread 'x=0.1'" in capsys.readouterr().err


@pytest.mark.slow
def test_paper_monte_carlo_counts_the_ranking_per_drive(tmp_path):
    """`hilkit sim paper --batch N`: with no spread every drive is the nominal one, so each
    metric's ranking fraction is exactly the nominal ranking (1 or 0); with spreads the
    table holds every metric, each controller's mean/min/max over the drives."""
    nominal = experiments.ranking_holds(
        {
            s: {
                c: experiments.metrics(s, sim.run_float(SPEC, scenario.load(s), c), scenario.load(s))
                for c in experiments.CONTROLLERS
            }
            for s in ("step", "load", "noise")
        }
    )
    assert cli.main(["sim", "paper", "--spec", SPEC.path, "--batch", "2", "--out", str(tmp_path / "same")]) == 0
    doc = json.loads((tmp_path / "same" / "montecarlo.json").read_text())
    for s, ms in nominal.items():
        for m, ok in ms.items():
            assert doc["metrics"][s][m]["ranking_holds_fraction"] == (1.0 if ok else 0.0), (s, m)
    assert (
        cli.main(
            ["sim", "paper", "--spec", SPEC.path, "--batch", "8", "--spread", "j=0.3,rs=0.3", "--seed", "2"]
            + ["--out", str(tmp_path / "mc")]
        )
        == 0
    )
    doc = json.loads((tmp_path / "mc" / "montecarlo.json").read_text())
    assert doc["batch"] == 8 and doc["spreads"] == {"j": 0.3, "rs": 0.3} and len(doc["plant_scales"]["j"]) == 8
    od = doc["metrics"]["step"]["overshoot_pct"]
    assert 0.0 <= od["ranking_holds_fraction"] <= 1.0 and od["pi"]["min"] <= od["pi"]["mean"] <= od["pi"]["max"]
    lo, hi = od["ranking_holds_ci95"]
    assert lo <= od["ranking_holds_fraction"] <= hi and hi - lo > 0.2  # 8 drives: a wide interval
    assert od["pi"]["min"] < od["pi"]["max"]  # the drives differ
    assert "| step | overshoot_pct |" in (tmp_path / "mc" / "montecarlo.md").read_text()
