"""hilkit tune (firmware_model/run/tune.py): reproducible, its constraints hold for what it
reports, the held-out drives are not the training drives, and tuned.toml is a spec that runs
the reported gains."""

from __future__ import annotations

import json

import numpy as np
import pytest

from firmware_model.analysis import experiments
from firmware_model.build import load_spec
from firmware_model.cli.hilkit import main
from firmware_model.control.reference import Gains
from firmware_model.inputs import InputError
from firmware_model.run import open_executor
from firmware_model.run import tune as tn
from firmware_model.spec.schema import uniform_spec_path

SPEC = load_spec(None)
TRAIN = tn.PlantSet(2, {"rs": 0.5, "j": 0.3, "b": 0.5}, 1, 2.0, 5)
HELD = tn.PlantSet(2, {"rs": 0.5, "j": 0.3, "b": 0.5}, 1, 2.0, 6)


def _run(tmp_path, name, controllers=("pi",), budget=5, spec=SPEC):
    out = tmp_path / name
    with open_executor("serial") as ex:
        return tn.tune(spec, list(controllers), budget, TRAIN, HELD, 3, ex, out, log=lambda *_: None), out


def test_the_same_seed_gives_the_same_result(tmp_path):
    a, da = _run(tmp_path, "a")
    b, db = _run(tmp_path, "b")
    assert (da / "tune.json").read_text() == (db / "tune.json").read_text()
    assert (da / "tuned.toml").read_text() == (db / "tuned.toml").read_text()
    assert len(a["controllers"]["pi"]["trials"]) == 5  # the budget, exactly
    assert a["controllers"]["pi"]["trials"][0]["point"] == tn.spec_point(SPEC, "pi")  # the spec's own first
    e = a["controllers"]["pi"]
    assert e["objective_spec"] == e["trials"][0]["objective"] >= e["best"]["objective"]
    assert f"| {e['objective_spec']:.4g} -> {e['best']['objective']:.4g} |" in (da / "tune.md").read_text()


def test_a_candidate_violating_a_constraint_is_never_the_best(tmp_path):
    """A spec whose own PI breaks the margins: that first trial is infeasible and not reported;
    every trial's feasibility is the constraint check's, and the best is the feasible minimum."""
    bad = tn.with_gains(SPEC, {"c4": 6000.0})
    assert not tn.constraints(bad, "pi")["feasible"]
    r, _ = _run(tmp_path, "bad", spec=bad, budget=8)
    e = r["controllers"]["pi"]
    trials = e["trials"]
    assert not trials[0]["feasible"] and trials[0]["objective"] == tn.INFEASIBLE and e["objective_spec"] is None
    for t in trials:
        cons = tn.constraints(tn.with_gains(bad, t["point"]), "pi")
        assert cons["feasible"] == t["feasible"]
        if t["feasible"]:
            assert t["gain_margin"] >= 2 and t["phase_margin_deg"] >= 40 and t["j_min"] <= 0.5 and t["j2_stable"]
    best = e["best"]
    assert best is not None and best["feasible"]
    assert best["objective"] == min(t["objective"] for t in trials if t["feasible"])


def test_held_out_drives_are_disjoint_and_refused_when_equal(tmp_path):
    assert tn.disjoint(TRAIN, HELD)
    assert not np.isin(TRAIN.plants(), HELD.plants()).all()
    with pytest.raises(InputError, match="held-out"), open_executor("serial") as ex:
        tn.tune(SPEC, ["pi"], 1, TRAIN, TRAIN, 1, ex, tmp_path / "same", log=lambda *_: None)


def test_tuned_toml_is_a_spec_running_the_reported_gains(tmp_path):
    r, out = _run(tmp_path, "all", controllers=("rcsmc", "csmc", "pi"), budget=3)
    tuned = load_spec(out / "tuned.toml")
    g = Gains.of(tuned)
    for c in ("rcsmc", "csmc", "pi"):
        for k, v in r["controllers"][c]["best"]["point"].items():
            if k == "w0":
                assert (g.lambda1, g.lambda2) == (v**2, 2 * v)
            elif k == "eso_input":
                assert tuned["dsp"]["eso_input"] == v
            else:
                assert getattr(g, k) == v
    assert set(r["ranking_held_out"]) == {m for ms in tn.METRICS.values() for m in ms}
    for x in r["ranking_held_out"].values():
        assert 0 <= x["ci95"][0] <= x["fraction"] <= x["ci95"][1] <= 1
    md = (out / "tune.md").read_text()
    assert "| rcsmc |" in md and "RCSMC < CSMC < PI over the held-out drives" in md
    assert json.loads((out / "tune.json").read_text())["budget"] == 3


def test_objective_and_wilson_by_hand():
    vals = {m: np.array([tn.NORM[m]] * 2) for ms in tn.METRICS.values() for m in ms}
    vals["restabilized_at_s"] = np.array([tn.T_LOAD + tn.NORM["restabilized_at_s"], np.nan])
    # every metric at the paper's PI figure (1.0) but one drive never re-stabilises (NEVER)
    assert tn.objective(vals) == pytest.approx((6 + (1 + tn.NEVER) / 2) / 7)
    lo, hi = experiments.wilson(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)


def test_cli_writes_the_three_files_and_refuses_bad_options(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["tune", "--controller", "pi", "--budget", "2", "--drives", "2", "--loads", "1", "--out", str(out)]
    assert main([*argv, "--executor", "serial"]) == 0
    assert {p.name for p in out.iterdir()} == {"tuned.toml", "tune.json", "tune.md"}
    for bad in (["--budget", "0"], ["--spread", "load=0.5"], ["--spread", "rs=2"], ["--controller", "lqr"]):
        with pytest.raises(SystemExit) as e:
            main([*argv, *bad])
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert bad[0] in err


#: RCSMC < CSMC < PI per metric with the tuned gains (the default spec) at the hardware
#: rates, as docs/paper_gains.md section 8 reports it
RANKING_TUNED = {
    "step": {"overshoot_pct": True, "settling_time_s": False},
    "load": {"max_drop_rpm": False, "restabilized_at_s": False, "fluctuation_rpm": False},
    "noise": {"max_error_rpm": False, "std_error_rpm": False},
}


def test_the_tuned_spec_is_the_tuners_set_within_its_constraints(tmp_path):
    """The default spec runs the set `hilkit tune --budget 150 --drives 16 --loads 3 --seed 1`
    found from the uniform reading (paper_drive_uniform.toml); each controller meets the
    constraints it was tuned under.  The paper's experiments with it: the ranking pattern of
    docs/paper_gains.md section 8."""
    tuned, uniform = SPEC, load_spec(uniform_spec_path())
    u, t = uniform["gains"], tuned["gains"]
    assert (u["c0"], u["c2"], u["c4"], u["lambda1"], u["alpha"]) == (1000.0, 2000.0, 2000.0, 40000.0, 0.5)
    assert (t["c0"], t["c1"], t["alpha"], t["lambda1"], t["lambda2"]) == (
        2272.0,
        11840.0,
        0.6843,
        1057.0**2,
        2 * 1057.0,
    )
    assert (uniform["dsp"]["eso_input"], tuned["dsp"]["eso_input"]) == ("iq_ref", "measured")
    assert (t["c2"], t["c3"], t["c4"], t["c5"]) == (1288.0, 1374000.0, 1446.0, 458400.0)
    for c in ("rcsmc", "csmc", "pi"):
        cons = tn.constraints(tuned, c)
        assert cons["feasible"], (c, cons)
    for name in ("current_kp", "current_ki", "position_kp", "position_ki"):
        assert t[name] == u[name]  # only the velocity controllers were tuned
    from firmware_model.sim import float_loop

    res = experiments.run_paper(lambda sc, c: float_loop.run_float(tuned, sc, c), tmp_path, log=lambda *_: None)
    assert experiments.ranking_holds(res) == RANKING_TUNED
    assert "| rcsmc |" in (tmp_path / "metrics.md").read_text()
