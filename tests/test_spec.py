"""Spec validation: every bad spec is refused with one message naming the
file, the key and the reason, exit code 2, and nothing written."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from firmware_model.cli import hilkit as cli
from firmware_model.spec.schema import default_spec_path, load, uniform_spec_path

PAPER = default_spec_path().read_text(encoding="utf-8")


def _sub(pattern: str, repl: str, text: str = PAPER) -> str:
    new, n = re.subn(pattern, repl, text, count=1, flags=re.M)
    assert n == 1, f"mutation {pattern!r} did not apply"
    return new


@pytest.fixture
def root(tmp_path: Path) -> Path:
    """A project root whose generated files hold sentinel text."""
    (tmp_path / "dsp_c/include").mkdir(parents=True)
    (tmp_path / "fpga_vhdl").mkdir()
    (tmp_path / "dsp_c/include/mc_params.h").write_text("old header\n")
    (tmp_path / "fpga_vhdl/mc_params_pkg.vhd").write_text("old package\n")
    return tmp_path


def _tree(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): p.read_text() for p in sorted(root.rglob("*")) if p.is_file()}


BAD = [
    # (name, mutation, key in message, reason in message)
    ("missing key", lambda: _sub(r"^rs_ohm = .*\n", ""), "motor.rs_ohm", "missing key"),
    ("missing section", lambda: _sub(r"^\[sensors\]\n", "[sensorz]\n"), "sensors", "missing section"),
    (
        "wrong type",
        lambda: _sub(r"^pole_pairs = 4", 'pole_pairs = "four"'),
        "motor.pole_pairs",
        "must be an integer, got str 'four'",
    ),
    (
        "bool is not a number",
        lambda: _sub(r"^j_kgm2 = 1.2e-4", "j_kgm2 = true"),
        "motor.j_kgm2",
        "must be a number, got bool",
    ),
    (
        "negative inductance",
        lambda: _sub(r"^ld_h = 3.5e-3", "ld_h = -3.5e-3"),
        "motor.ld_h",
        "must be > 0, got -0.0035",
    ),
    ("zero inductance", lambda: _sub(r"^lq_h = 3.5e-3", "lq_h = 0.0"), "motor.lq_h", "must be > 0, got 0.0"),
    ("alpha outside (0,1)", lambda: _sub(r"^alpha = [0-9.]+", "alpha = 1.0"), "gains.alpha", "must be < 1, got 1.0"),
    (
        "pwm not a divisor of the clock",
        lambda: _sub(r"^pwm_hz = 20_000", "pwm_hz = 30_000"),
        "rates.pwm_hz",
        "fpga_clock_hz / (2 * pwm_hz) to be an integer, but 100000000 / 60000 = 1666.67",
    ),
    (
        "current loop not a divisor of pwm",
        lambda: _sub(r"^current_loop_hz = 20_000", "current_loop_hz = 15_000"),
        "rates.current_loop_hz",
        "15000 Hz is not an integer divisor of rates.pwm_hz = 20000 Hz",
    ),
    (
        "velocity loop not a divisor of current loop",
        lambda: _sub(r"^velocity_loop_hz = 10_000", "velocity_loop_hz = 7_000"),
        "rates.velocity_loop_hz",
        "7000 Hz is not an integer divisor of rates.current_loop_hz = 20000 Hz",
    ),
    (
        "position loop not a divisor of velocity loop",
        lambda: _sub(r"^position_loop_hz = 5_000", "position_loop_hz = 3_000"),
        "rates.position_loop_hz",
        "3000 Hz is not an integer divisor of rates.velocity_loop_hz = 10000 Hz",
    ),
    (
        "format wider than the budget",
        lambda: _sub(r"^integrator     = \{ sif = \[1, 7, 40\]", "integrator     = { sif = [1, 23, 40]"),
        "formats.signals.integrator.sif",
        "width S+I+F = 64 exceeds the 63-bit budget",
    ),
    (
        "format sign bits",
        lambda: _sub(r"^omega          = \{ sif = \[1,", "omega          = { sif = [2,"),
        "formats.signals.omega.sif",
        "sign bits S must be 0 or 1, got 2",
    ),
    (
        "format not three integers",
        lambda: _sub(
            r"sif = \[1, 1, 30\],  one = \"speed_rpm \(mechanical\)\"",
            'sif = [1, 1.5, 30],  one = "speed_rpm (mechanical)"',
        ),
        "formats.signals.omega.sif",
        "must be three integers [S, I, F], got [1, 1.5, 30]",
    ),
    (
        "signal format says nothing of 1.0",
        lambda: _sub(r',  one = "one electrical turn" \}', " }"),
        "formats.signals.theta_elec.one",
        "must say what 1.0 means",
    ),
    (
        "coefficient does not fit",
        lambda: _sub(r"^cur_kp         = \{ sif = \[0, 16, 8\]", "cur_kp         = { sif = [0, 1, 8]"),
        "formats.coefficients.cur_kp",
        "cur_kp = 2.45727724 does not fit format (0,1,8) (range 0 .. 1.99609375",
    ),
    (
        "negative ideal in unsigned format",
        lambda: _sub(r"^adc_offset     = \{ sif = \[0, 12, 0\]", "adc_offset     = { sif = [0, 11, 0]"),
        "formats.coefficients.adc_offset",
        "does not fit format (0,11,0)",
    ),
    (
        "coefficient underflows to zero",
        lambda: _sub(r"^rcsmc_c1_ts    = \{ sif = \[0, 1, 40\]", "rcsmc_c1_ts    = { sif = [0, 1, 10]"),
        "formats.coefficients.rcsmc_c1_ts",
        "quantises to 0 in format (0,1,10)",
    ),
    (
        "table does not fit",
        lambda: _sub(r"^sin_table      = \{ sif = \[1, 1, 16\]", "sin_table      = { sif = [1, 0, 16]"),
        "formats.coefficients.sin_table",
        "does not fit format (1,0,16)",
    ),
    (
        "missing coefficient format",
        lambda: _sub(r"^eso_g_ts .*\n", ""),
        "formats.coefficients.eso_g_ts",
        "missing format",
    ),
    ("missing signal format", lambda: _sub(r"^iq_ref .*\n", ""), "formats.signals.iq_ref", "missing signal format"),
    ("unknown key", lambda: _sub(r"^rs_ohm = 1.2", "rs_ohm = 1.2\nrs_ohms = 1.3"), "motor.rs_ohms", "unknown key"),
    (
        "unknown coefficient",
        lambda: _sub(r"^\[formats.coefficients\]\n", "[formats.coefficients]\ncur_kd = { sif = [0, 8, 8] }\n"),
        "formats.coefficients.cur_kd",
        "unknown coefficient",
    ),
    (
        "reserved word as signal name",
        lambda: _sub(r"^\[formats.signals\]\n", '[formats.signals]\nsignal = { sif = [1, 1, 16], one = "x" }\n'),
        "formats.signals.signal",
        "reserved word in VHDL",
    ),
    (
        "C reserved word",
        lambda: _sub(r"^\[formats.signals\]\n", '[formats.signals]\nvolatile = { sif = [1, 1, 16], one = "x" }\n'),
        "formats.signals.volatile",
        "reserved word in C",
    ),
    (
        "Python reserved word",
        lambda: _sub(r"^\[formats.signals\]\n", '[formats.signals]\nlambda = { sif = [1, 1, 16], one = "x" }\n'),
        "formats.signals.lambda",
        "reserved word in Python",
    ),
    (
        "not a name in all three languages",
        lambda: _sub(r"^\[formats.signals\]\n", '[formats.signals]\ni__q = { sif = [1, 1, 16], one = "x" }\n'),
        "formats.signals.i__q",
        "must be lower_snake_case",
    ),
    (
        "current limit above ADC span",
        lambda: _sub(r"^current_limit_a = 9.7", "current_limit_a = 25.0"),
        "inverter.current_limit_a",
        "exceeds the ADC span",
    ),
    (
        "unknown key in the printed-gains record",
        lambda: _sub(r"^\[gains\.paper\]\n", "[gains.paper]\nc9 = 1.0\n"),
        "gains.paper.c9",
        "unknown key",
    ),
    ("TOML syntax", lambda: _sub(r"^rs_ohm = 1.2", "rs_ohm = = 1.2"), "", "not valid TOML"),
    # formats each within the budget, that a block of the firmware cannot compute with (today: gen
    # writes them, `sim --mode fixed` stops in a traceback)
    (
        "a 63-bit signal over the budget of a product",
        lambda: _sub(r"^omega          = \{ sif = \[1, 1, 30\]", "omega          = { sif = [1, 1, 61]"),
        "formats.signals.omega",
        "mc_fix_mult: full-precision intermediate (1,7,61) is 69 bits, over the 63-bit budget",
    ),
    (
        "a 63-bit signal over the budget of a difference",
        lambda: _sub(r"^eso_z1         = \{ sif = \[1, 1, 40\]", "eso_z1         = { sif = [1, 1, 61]"),
        "formats.signals.eso_z1",
        "mc_eso cannot compute with it: mc_fix_sub",
    ),
    (
        "a resize whose shift leaves the budget",
        lambda: _sub(r"^omega_integrator = \{ sif = \[1, 3, 40\]", "omega_integrator = { sif = [1, 3, 59]"),
        "formats.signals.omega_integrator",
        "mc_pos_pi cannot compute with it: mc_fix_resize",
    ),
    (
        "encoder format of other bits",
        lambda: _sub(r"^theta_mech     = \{ sif = \[0, 0, 17\]", "theta_mech     = { sif = [0, 0, 16]"),
        "formats.signals.theta_mech",
        "must have encoder_bits = 17 fractional bits",
    ),
    (
        "moving average of no power of two",
        lambda: _sub(r"^moving_average_len = 8", "moving_average_len = 3"),
        "dsp.moving_average_len",
        "needs a power of two",
    ),
    (
        "a motor faster than its PWM",
        lambda: _sub(r"^rs_ohm = 1.2", "rs_ohm = 1e6"),
        "motor.ld_h",
        "the electrical rate rs_ohm / ld_h = 2.857e+08 1/s is faster than the PWM",
    ),
    (
        "friction faster than the PWM",
        lambda: _sub(r"^b_nms_per_rad = 1.0e-4", "b_nms_per_rad = 1e3"),
        "motor.b_nms_per_rad",
        "the mechanical rate",
    ),
    ("an absurd motor constant", lambda: _sub(r"^ld_h = 3.5e-3", "ld_h = 1.7e308"), "motor.ld_h", "must be <= 1e+09"),
    # formats the edges of the model read as raw integers or fill with v_limit (today: invalid
    # ADC codes into the FPGA; a v_dq code of 0.95 in (1,-1,16), where the VHDL differs)
    (
        "ADC codes that do not fit",
        lambda: _sub(r"^adc_code       = \{ sif = \[0, 12, 0\]", "adc_code       = { sif = [0, 1, 0]"),
        "formats.signals.adc_code.sif",
        "must be (0, I, 0) with I >= sensors.adc_bits = 12",
    ),
    (
        "compares that are no counts",
        lambda: _sub(r"^pwm_compare    = \{ sif = \[0, 16, 0\]", "pwm_compare    = { sif = [0, 18, -2]"),
        "formats.signals.pwm_compare.sif",
        "must be unsigned with F = 0",
    ),
    (
        "v_dq below the voltage limit",
        lambda: _sub(r"^v_dq           = \{ sif = \[1, 1, 16\]", "v_dq           = { sif = [1, -1, 16]"),
        "formats.signals.v_dq.sif",
        "cannot hold inverter.modulation_limit = 0.95",
    ),
]


@pytest.mark.parametrize("name,mutate,key,reason", BAD, ids=[b[0] for b in BAD])
def test_bad_spec_refused_and_nothing_written(name, mutate, key, reason, root, tmp_path, capsys):
    spec = tmp_path / "bad_drive.toml"
    spec.write_text(mutate(), encoding="utf-8")
    before = _tree(root)
    rc = cli.main(["gen", "--spec", str(spec), "--root", str(root)])
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, f"expected one message, got: {err}"
    assert lines[0].startswith(f"hilkit: spec error: {spec}: ")
    if key:
        assert f": {key}: " in lines[0]
    assert reason in lines[0]
    assert _tree(root) == before  # nothing written, no temporary left behind


def test_missing_file(capsys, tmp_path):
    rc = cli.main(["spec", "show", "--spec", str(tmp_path / "nope.toml")])
    assert rc == 2
    assert "nope.toml: cannot read spec file" in capsys.readouterr().err


def test_paper_spec_loads_with_its_values():
    s = load()
    assert s["inverter"]["current_limit_a"] == 9.7
    # the paper's printed gains are kept verbatim in [gains.paper]; [gains] holds the sampled
    # reading the drive runs with (docs/paper_gains.md)
    pg = s["gains_paper"]
    assert (pg["c0"], pg["c1"], pg["c2"], pg["c3"], pg["c4"], pg["c5"], pg["lambda1"], pg["lambda2"]) == (
        150000.0,
        15000.0,
        300000.0,
        30000.0,
        300000.0,
        30000.0,
        40000.0,
        4000.0,
    )
    assert (pg["current_kp"], pg["current_ki"]) == (200000.0, 25000.0)
    # the default runs the tuned set (docs/paper_gains.md section 8); the uniform reading of the
    # printed gains (sections 3-7) is the named alternative, the same drive otherwise
    g = s["gains"]
    assert (g["c0"], g["c2"], g["lambda2"], g["alpha"], s["dsp"]["eso_input"]) == (
        2272.0,
        1288.0,
        2114.0,
        0.6843,
        "measured",
    )
    u = load(uniform_spec_path())
    gu = u["gains"]
    assert (gu["c0"], gu["c2"], gu["lambda2"], gu["alpha"], u["dsp"]["eso_input"]) == (
        1000.0,
        2000.0,
        400.0,
        0.5,
        "iq_ref",
    )
    tuned = ("c0", "c1", "c2", "c3", "c4", "c5", "lambda1", "lambda2", "alpha")
    assert {k: v for k, v in u["gains"].items() if k not in tuned} == {k: v for k, v in g.items() if k not in tuned}
    assert u["motor"] == s["motor"] and u["rates"] == s["rates"] and u.signals == s.signals
    assert s.signals["i_phase"].fmt.width == 18


def test_spec_show_lists_codes(capsys):
    assert cli.main(["spec", "show"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"cur_limit\s+\(0,1,30\)\s+0\.485\s+520764785", out)
    assert "g = p psi_f / J" in out and "3000" in out


def test_every_subcommand_has_help(capsys):
    for argv in (["--help"], ["gen", "--help"], ["spec", "--help"], ["spec", "show", "--help"]):
        with pytest.raises(SystemExit) as e:
            cli.main(argv)
        assert e.value.code == 0
        assert "usage: hilkit" in capsys.readouterr().out


# --- one loader: every command accepts or refuses a spec for the same reason -------------

SHORT = "[scenario]\nduration_s = 0.002\n[reference]\npoints = [[0.0, 500.0]]\n"

REFUSED_BY_THE_LOADER = [
    # a spec `gen` wrote and `sim --mode fixed` crashed on; one `spec show` refused and `check`
    # crashed on (a LinAlgError); one whose float run was NaN
    ("omega63", lambda: _sub(r"^omega          = \{ sif = \[1, 1, 30\]", "omega          = { sif = [1, 1, 61]")),
    ("psi_tiny", lambda: _sub(r"^psi_f_wb = 0.09", "psi_f_wb = 1e-300")),
    ("l_tiny", lambda: _sub(r"^lq_h = 3.5e-3", "lq_h = 1e-9")),
]


@pytest.mark.parametrize("name,mutate", REFUSED_BY_THE_LOADER, ids=[r[0] for r in REFUSED_BY_THE_LOADER])
def test_every_command_refuses_for_the_same_reason(name, mutate, root, tmp_path, capsys):
    spec = tmp_path / f"{name}.toml"
    spec.write_text(mutate(), encoding="utf-8")
    scen = tmp_path / "short.toml"
    scen.write_text(SHORT)
    before = _tree(root)
    lines = []
    for argv in (
        ["gen", "--root", str(root)],
        ["spec", "show"],
        ["check"],
        ["sim", str(scen), "--mode", "float", "--out", str(tmp_path / "o_float"), "--no-progress"],
        ["sim", str(scen), "--mode", "fixed", "--out", str(tmp_path / "o_fixed"), "--no-progress"],
    ):
        assert cli.main([*argv, "--spec", str(spec)]) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"hilkit: spec error: {spec}: "), (argv, err)
        lines.append(err[0])
    assert len(set(lines)) == 1, lines
    assert _tree(root) == before
    assert not (tmp_path / "o_float").exists() and not (tmp_path / "o_fixed").exists()


ACCEPTED_EXTREMES = [
    # the README's narrow feed-forward (negative I), formats at the 63-bit budget, negative F
    ("omega_ff = sif [1, -2, 14]", r"^omega_ff       = \{ sif = \[1, 3, 36\]", "omega_ff       = { sif = [1, -2, 14]"),
    ("pwm_compare 63 bits", r"^pwm_compare    = \{ sif = \[0, 16, 0\]", "pwm_compare    = { sif = [0, 63, 0]"),
    ("v_pi_sum 63 bits", r"^v_pi_sum       = \{ sif = \[1, 19, 28\]", "v_pi_sum       = { sif = [1, 34, 28]"),
    ("omega at I = -30", r"^omega          = \{ sif = \[1, 1, 30\]", "omega          = { sif = [1, -30, 30]"),
    (
        "pole_pairs code of negative F",
        r"^pole_pairs     = \{ sif = \[0, 8, 0\]",
        "pole_pairs     = { sif = [0, 10, -2]",
    ),
]


#: the extremes the compiled engine is also run on (its int64 arithmetic at the 63-bit budget
#: and a code of negative F), compared with the reference; each one costs a kernel build
COMPILED_EXTREMES = ("v_pi_sum 63 bits", "pole_pairs code of negative F")


@pytest.mark.parametrize("name,pattern,repl", ACCEPTED_EXTREMES, ids=[a[0] for a in ACCEPTED_EXTREMES])
def test_a_spec_gen_accepts_runs_in_fixed_mode(name, pattern, repl, tmp_path):
    """What the loader accepts the bit-true firmware runs (position and velocity), with finite
    signals, on the numpy reference; at two extremes the compiled engine equals it on every
    signal (the C and the VHDL of these specs were checked equal to the model by hand: sil and
    cosim need the spec's generated files in the tree)."""
    from firmware_model.sim import modes, scenario

    spec = tmp_path / "x.toml"
    spec.write_text(_sub(pattern, repl), encoding="utf-8")
    sp = load(spec)
    for text in (SHORT, SHORT.replace("[reference]\n", '[reference]\nkind = "position"\n')):
        (tmp_path / "s.toml").write_text(text)
        sc = scenario.load(tmp_path / "s.toml")
        tr = modes.run(sp, sc, "rcsmc", mode="fixed", engine="numpy")
        assert all(np.isfinite(tr[n]).all() for n in ("omega", "i_q", "iq_ref", "theta"))
        if name in COMPILED_EXTREMES:
            tc = modes.run(sp, sc, "rcsmc", mode="fixed", engine="compiled")
            assert tc.signals.keys() == tr.signals.keys()
            for k in tr.signals:
                assert np.array_equal(tc[k], tr[k]), (name, k)


def test_the_velocity_loop_at_20_khz_is_a_spec_choice(tmp_path):
    """The paper's Note 4: velocity_loop_hz = 20 000 (with inv_g_ts = 1/(g Ts) in a format one
    integer bit wider, docs/paper_gains.md §7b) derives, and the DSP then steps every PWM
    period: its iq_ref word changes between consecutive periods, which at 10 kHz it never does."""
    from firmware_model.sim import modes, scenario

    text = _sub(r"^velocity_loop_hz = 10_000", "velocity_loop_hz = 20_000")
    text = _sub(r"^inv_g_ts       = \{ sif = \[0, 7, 16\] \}", "inv_g_ts       = { sif = [0, 8, 15] }", text)
    spec = tmp_path / "v20.toml"
    spec.write_text(text, encoding="utf-8")
    (tmp_path / "s.toml").write_text(SHORT)
    sc = scenario.load(tmp_path / "s.toml")
    for path in (spec, None):
        sp = load(path) if path else load()
        tr = modes.run(sp, sc, "rcsmc", mode="fixed")
        iq = tr["dsp.iq_ref"]
        odd = np.flatnonzero(np.diff(iq))  # periods n -> n+1 where the DSP's output changed
        assert odd.size > 10, path
        assert tr.meta["rates_hz"]["velocity_loop_hz"] == (20_000 if path else 10_000)
        # at 10 kHz the DSP steps at even periods only: a change always lands on an odd n+1
        assert (odd % 2 == 1).all() != bool(path), path
