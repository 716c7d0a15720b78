"""The firmware in closed loop (firmware_model/sim/modes.py): fixed (bit-true
model) and sil (the firmware C built by gcc) in lock step on the paper's
three experiments, the fixed loop against the float reference, the trace's
codes and formats, and the CLI (``hilkit sim --mode``).  The cosim mode
(VHDL in GHDL) is cocotb_tests/test_cosim_lockstep.py."""

from __future__ import annotations

import json

import numpy as np
import pytest

from firmware_model.analysis import experiments
from firmware_model.cli import hilkit as cli
from firmware_model.control.reference import Gains
from firmware_model.sim import float_loop as sim
from firmware_model.sim import modes, scenario
from firmware_model.sim.trace import Trace, first_divergence
from firmware_model.spec import schema as spec_mod
from firmware_model.spec.schema import RPM

SPEC = spec_mod.load()


@pytest.fixture(scope="module")
def paper_runs(tmp_path_factory):
    """`hilkit sim paper --mode float,fixed,sil` (the CLI, as a user runs it)."""
    out = tmp_path_factory.mktemp("paper")
    assert cli.main(["sim", "paper", "--mode", "float,fixed,sil", "--out", str(out)]) == 0
    return out


@pytest.mark.slow
@pytest.mark.gcc
def test_fixed_and_sil_lock_step_on_the_papers_experiments(paper_runs):
    """Every signal -- plant, sensor codes, FPGA outputs and state, DSP loop
    state -- identical, every period, for the three experiments x three
    controllers: the Python model and the gcc-built C are the same firmware."""
    n = 0
    for s in ("step", "load", "noise"):
        for c in experiments.CONTROLLERS:
            a = Trace.load(paper_runs / "fixed" / f"{s}_{c}.npz")
            b = Trace.load(paper_runs / "sil" / f"{s}_{c}.npz")
            assert (a.meta["mode"], b.meta["mode"]) == ("fixed", "sil")
            assert len(a.t) == round(scenario.load(s).duration_s * SPEC["rates"]["pwm_hz"])
            assert first_divergence(a, b) is None, f"{s}/{c}: {first_divergence(a, b)}"
            n += 1
    assert n == 9


def test_divergence_report_names_time_signal_and_values():
    tr = Trace(np.arange(4) * 5e-5, {"x": np.arange(4), "y": np.zeros(4)}, {"x": "code", "y": "A"})
    other = Trace(tr.t, {"x": np.array([0, 1, 7, 3]), "y": np.array([0, 0, 0, 1.0])}, dict(tr.units))
    assert first_divergence(tr, tr) is None
    msg = first_divergence(tr, other)
    assert "x" in msg and "period 2" in msg and "0.100 ms" in msg and "7" in msg


@pytest.mark.slow
@pytest.mark.gcc
def test_modes_table_and_metrics_in_every_mode(paper_runs):
    table = (paper_runs / "modes.md").read_text()
    assert "| scenario | metric | controller | float | fixed | sil | paper |" in table
    data = json.loads((paper_runs / "modes.json").read_text())
    assert set(data["metrics"]) == {"float", "fixed", "sil"}
    for mode in ("fixed", "sil"):
        m = json.loads((paper_runs / mode / "metrics.json").read_text())
        assert set(m) == {"step", "load", "noise"} and set(m["step"]) == set(experiments.CONTROLLERS)
        assert (paper_runs / mode / "load.png").stat().st_size > 10_000
    # the firmware is the same in fixed and sil, so are its metrics
    assert data["metrics"]["fixed"] == data["metrics"]["sil"]
    # fixed point keeps the float reference's ranking (whatever the gains make of it), and the
    # paper's RCSMC < CSMC < PI on the step overshoot holds in the fixed-point drive
    assert data["ranking"]["fixed"] == data["ranking"]["float"]
    assert data["ranking"]["fixed"]["step"]["overshoot_pct"] is True


#: the widest gap of the CSMC's chattering between the fixed and the float drive, in switching
#: increments c3 Ts (measured -14..+12 in the tuned set, -4..+2 in the uniform reading's)
CSMC_GAP_INCREMENTS = 14


def _bounds(sp, c: str) -> tuple[float, float]:
    """(rpm, A) the fixed drive may be from the float drive.  A few encoder-speed LSBs (4.6 rpm
    per velocity period) and ADC LSBs (9.8 mA); the CSMC's sgn(sigma) flips on one encoder
    count, so its s1 can be a whole number of increments c3 Ts from the float drive's and, while
    sigma keeps its sign (the load's reaching phase), the proportional term holds that offset
    as a speed error of c3 Ts / c2 per increment (docs/paper_gains.md section 9)."""
    if c != "csmc":
        return 10.0, 0.5
    gn = Gains.of(sp)
    inc = gn.c3 / sp["rates"]["velocity_loop_hz"]  # rad/s^2 per increment
    return 10.0 + CSMC_GAP_INCREMENTS * inc / gn.c2 / RPM, 0.5 + CSMC_GAP_INCREMENTS * inc / gn.g


@pytest.mark.slow
@pytest.mark.parametrize("spec", ["default", "uniform"])
@pytest.mark.parametrize("name", ["step", "load"])
@pytest.mark.parametrize("c", experiments.CONTROLLERS)
def test_fixed_tracks_the_float_reference(spec, name, c):
    """Bit-true and wrong is still wrong: the fixed-point drive follows the float drive within
    a few encoder-speed and ADC LSBs (the CSMC within its switching increments as well: see
    ``_bounds``), with the default spec's gains and the uniform reading's."""
    sp = SPEC if spec == "default" else spec_mod.load(spec_mod.uniform_spec_path())
    sc = scenario.load(name)
    a, b = (modes.run(sp, sc, c, mode=m) for m in ("float", "fixed"))
    np.testing.assert_array_equal(a.t, b.t)
    rpm, amp = _bounds(sp, c)
    assert np.max(np.abs(a["omega"] - b["omega"])) < rpm, c
    assert np.max(np.abs(a["i_q"] - b["i_q"])) < amp, c
    assert np.max(np.abs(a["w_ref"] - b["w_ref"])) <= b.meta["lsb"]["w_ref"]  # the reference's quantisation


def test_the_csmc_bound_is_its_switching_increment():
    """The CSMC's allowance from the spec's gains: the tuned set's increment is 1.02 rpm (45.8 mA),
    the uniform reading's 0.19 rpm."""
    rpm, amp = _bounds(SPEC, "csmc")
    assert 24.0 < rpm < 25.0 and 1.1 < amp < 1.2
    rpm_u, _ = _bounds(spec_mod.load(spec_mod.uniform_spec_path()), "csmc")
    assert 12.0 < rpm_u < 13.5
    assert _bounds(SPEC, "rcsmc") == _bounds(SPEC, "pi") == (10.0, 0.5)


def test_trace_codes_and_formats():
    sc = scenario.load("step")
    tr = modes.run(SPEC, sc, "csmc", mode="fixed")
    fmts = tr.meta["formats"]
    for name in ("adc_a", "enc_count", "fpga.cmp_a", "fpga.omega", "fpga.position", "dsp.iq_ref"):
        s, i, f = fmts[name]
        lo, hi = (-(1 << (i + f)) if s else 0), (1 << (i + f)) - 1
        v = tr[name]
        assert v.dtype.kind == "i" and lo <= v.min() and v.max() <= hi, name
        assert tr.units[name] == "code"
    assert tr.units["omega"] == sim.SIGNALS["omega"]
    # the compares are within the PWM period and move; the speed reaches the reference
    period = 2500
    assert 0 <= tr["fpga.cmp_a"].min() and tr["fpga.cmp_a"].max() <= period and np.ptp(tr["fpga.cmp_a"]) > 100
    assert abs(tr["omega"][-1] - 1000.0) < 10.0
    # the SI signals are the codes: iq_ref (A) is the code the FPGA used
    # (the DSP's output of velocity period k is latched at the start of period k+1; 2 PWM periods each)
    k = (np.arange(len(tr.t)) // 2) * 2 - 1
    iq_code = np.where(k >= 0, tr["dsp.iq_ref"][np.maximum(k, 0)], 0)
    np.testing.assert_array_equal(tr["iq_ref"], iq_code * 2.0 ** -fmts["dsp.iq_ref"][2] * 20.0)


def test_batch_of_fixed_drives_equals_single_runs():
    one = modes.run(SPEC, scenario.load("load"), "rcsmc", mode="fixed")
    many = modes.run(SPEC, scenario.load("load"), "rcsmc", mode="fixed", batch=3)
    for k in range(3):
        assert first_divergence(one, many.drive(k)) is None
    # feedback noise is drawn per drive (Monte Carlo), as in the float simulator
    noisy = modes.run(SPEC, scenario.load("noise"), "rcsmc", mode="fixed", batch=2)
    assert not np.array_equal(noisy["dsp.omega"][:, 0], noisy["dsp.omega"][:, 1])


def test_unknown_mode_and_dsp_refused(capsys):
    with pytest.raises(ValueError, match="mode 'hw'"):
        modes.run(SPEC, scenario.load("step"), "pi", mode="hw")
    with pytest.raises(ValueError, match="DSP implementation 'fpga'"):
        modes.make_dsp("fpga", None)
    with pytest.raises(SystemExit):
        cli.main(["sim", "step", "--mode", "fixed,hw"])
    assert "choose from float, fixed, sil, cosim" in capsys.readouterr().err


def test_float_only_options_refused_in_firmware_modes(tmp_path, capsys):
    assert cli.main(["sim", "step", "--mode", "fixed", "--gains", "paper", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--gains/--continuous" in err[0] and "float-mode options" in err[0]
    assert not any(tmp_path.iterdir())


@pytest.mark.gcc
def test_sim_one_scenario_in_two_modes_writes_both(tmp_path):
    assert cli.main(["sim", "step", "--mode", "fixed,sil", "--controller", "pi", "--out", str(tmp_path)]) == 0
    a, b = Trace.load(tmp_path / "step_pi_fixed.npz"), Trace.load(tmp_path / "step_pi_sil.npz")
    assert first_divergence(a, b) is None
    assert (tmp_path / "step_pi_fixed.csv").is_file() and (tmp_path / "step_sil.png").is_file()


def test_fixed_tracks_the_float_reference_through_the_encoder_wrap(tmp_path):
    """3000 rpm for 40 ms: 1.6 turns, so the absolute count wraps and the
    FPGA's speed and multi-turn position must take the short way round."""
    p = tmp_path / "fast.toml"
    p.write_text(
        '[scenario]\nname = "fast"\nduration_s = 0.04\n\n[reference]\nkind = "velocity"\n'
        'interp = "linear"\npoints = [[0.0, 0.0], [0.01, 3000.0]]\n'
    )
    sc = scenario.load(p)
    a, b = sim.run_float(SPEC, sc, "pi"), modes.run(SPEC, sc, "pi", mode="fixed")
    assert np.any(np.diff(b["enc_count"]) < 0)  # the count wrapped
    assert b["fpga.position"][-1] > 1 << 17  # more than one turn, counted on
    assert np.max(np.abs(a["omega"] - b["omega"])) < 10.0
    assert np.max(np.abs(a["omega_meas"] - b["omega_meas"])) < 10.0


@pytest.mark.gcc
def test_position_move_fixed_and_sil_lock_step_and_track_the_float_loop(tmp_path):
    """The position loop closed bit-true: a smooth quarter turn in 28 ms through
    the DSP's position PI (every second current period), model and C identical
    every period, and the fixed loop within 1 % of the move of the float loop
    (measured 0.22 deg: the 4.6 rpm speed quantum integrated through the move)."""
    p = tmp_path / "move.toml"
    p.write_text(
        '[scenario]\nname = "move"\nduration_s = 0.04\n\n[reference]\nkind = "position"\n'
        'interp = "smooth"\npoints = [[0.002, 0.0], [0.03, 90.0]]\n'
    )
    sc = scenario.load(p)
    fl = sim.run_float(SPEC, sc, "rcsmc")
    fx, sl = modes.run(SPEC, sc, "rcsmc", mode="fixed"), modes.run(SPEC, sc, "rcsmc", mode="sil")
    assert first_divergence(fx, sl) is None, first_divergence(fx, sl)
    assert fx["theta"].max() > 80.0  # it moved
    assert np.max(np.abs(fx["theta"] - fl["theta"])) < 0.01 * 90.0
    tm_fx, tm_fl = experiments.tracking_metrics(fx, sc), experiments.tracking_metrics(fl, sc)
    assert tm_fx["max_error_deg"] == pytest.approx(tm_fl["max_error_deg"], rel=0.05)


def test_trace_csv_keeps_units_with_commas(tmp_path):
    """A code unit names its format, "code (1,1,30)": the CSV header quotes it."""
    tr = Trace(
        np.arange(3) * 1e-4,
        {"iq_ref_code": np.array([1, -2, 3]), "omega": np.ones(3)},
        {"iq_ref_code": "code (1,1,30)", "omega": "rpm"},
        {"mode": "hil"},
    )
    back = Trace.load(tr.save(tmp_path / "cap.csv"))
    assert back.units == tr.units and back.names == tr.names and back.meta == tr.meta
    np.testing.assert_array_equal(back["iq_ref_code"], [1, -2, 3])


def test_batch_refused_for_one_drive_modes(tmp_path, capsys):
    assert cli.main(["sim", "step", "--mode", "sil", "--batch", "2", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--batch: is for the float and fixed modes" in err[0]
    assert not any(tmp_path.iterdir())


@pytest.mark.gcc
def test_the_measured_eso_input_runs_identically_in_fixed_and_sil_on_both_engines():
    """dsp.eso_input = measured (a runtime code: the FPGA's i_q beside the speed) on the load
    experiment: fixed and sil, numpy and compiled, every signal every period identical; the
    DSP's ESO follows the FPGA's i_q (its estimates differ from the iq_ref input's run)."""
    from firmware_model.build import accept
    from firmware_model.dsp._common import retuned

    sc = scenario.load("load")
    p = retuned(accept(SPEC), {"eso_input": 2})
    runs = [
        modes.run(SPEC, sc, "rcsmc", mode=m, params=p, engine=e)
        for m in ("fixed", "sil")
        for e in ("numpy", "compiled")
    ]
    for tr in runs[1:]:
        assert first_divergence(runs[0], tr) is None, (
            tr.meta["mode"],
            tr.meta["engine"],
            first_divergence(runs[0], tr),
        )
    base = modes.run(SPEC, sc, "rcsmc", mode="fixed", params=retuned(accept(SPEC), {"eso_input": 0}))
    assert not np.array_equal(base["dsp.eso.z1"], runs[0]["dsp.eso.z1"])
    assert np.array_equal(base["fpga.i_q"][:1], runs[0]["fpga.i_q"][:1]) and np.ptp(runs[0]["fpga.i_q"]) > 1000


def test_fixed_tracks_the_float_reference_with_the_measured_eso_input(tmp_path):
    """The float reference's measured input is the fixed loop's: the current loop's Park output
    of the samples the velocity step starts with.  With a fast observer (w0 = 5000 rad/s, where
    the input decides stability) the fixed drive follows the float drive on the load test within
    the default input's tolerances (measured: 2.7 rpm), where the float drive with the aligned
    input is tens of rpm away."""
    text = spec_mod.uniform_spec_path().read_text()  # the uniform reading's other gains
    for a, b in {
        "lambda1 = 40000.0  ": "lambda1 = 25000000.0  ",
        "lambda2 = 400.0  ": "lambda2 = 10000.0  ",
        'eso_input = "iq_ref"': 'eso_input = "measured"',
    }.items():
        assert text.count(a) == 1, a
        text = text.replace(a, b)
    (tmp_path / "measured.toml").write_text(text)
    (tmp_path / "aligned.toml").write_text(text.replace('eso_input = "measured"', 'eso_input = "aligned"'))
    sp, al = spec_mod.load(tmp_path / "measured.toml"), spec_mod.load(tmp_path / "aligned.toml")
    sc = scenario.load("load")
    fl, fx = (modes.run(sp, sc, "rcsmc", mode=m) for m in ("float", "fixed"))
    assert np.max(np.abs(fl["omega"] - fx["omega"])) < 10.0
    assert np.max(np.abs(fl["i_q"] - fx["i_q"])) < 0.5
    # the check discriminates: fed another input the float drive is tens of rpm away (measured: 41)
    assert np.max(np.abs(modes.run(al, sc, "rcsmc", mode="float")["omega"] - fl["omega"])) > 20.0
