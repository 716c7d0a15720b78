"""Spec validation: every bad spec is refused with one message naming the
file, the key and the reason, exit code 2, and nothing written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from firmware_model import cli
from firmware_model.spec import default_spec_path, load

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
    ("wrong type", lambda: _sub(r"^pole_pairs = 4", 'pole_pairs = "four"'), "motor.pole_pairs",
     "must be an integer, got str 'four'"),
    ("bool is not a number", lambda: _sub(r"^j_kgm2 = 1.2e-4", "j_kgm2 = true"), "motor.j_kgm2",
     "must be a number, got bool"),
    ("negative inductance", lambda: _sub(r"^ld_h = 3.5e-3", "ld_h = -3.5e-3"), "motor.ld_h",
     "must be > 0, got -0.0035"),
    ("zero inductance", lambda: _sub(r"^lq_h = 3.5e-3", "lq_h = 0.0"), "motor.lq_h", "must be > 0, got 0.0"),
    ("alpha outside (0,1)", lambda: _sub(r"^alpha = 0.5", "alpha = 1.0"), "gains.alpha", "must be < 1, got 1.0"),
    ("pwm not a divisor of the clock", lambda: _sub(r"^pwm_hz = 20_000", "pwm_hz = 30_000"), "rates.pwm_hz",
     "fpga_clock_hz / (2 * pwm_hz) to be an integer, but 100000000 / 60000 = 1666.67"),
    ("current loop not a divisor of pwm", lambda: _sub(r"^current_loop_hz = 20_000", "current_loop_hz = 15_000"),
     "rates.current_loop_hz", "15000 Hz is not an integer divisor of rates.pwm_hz = 20000 Hz"),
    ("velocity loop not a divisor of current loop",
     lambda: _sub(r"^velocity_loop_hz = 10_000", "velocity_loop_hz = 7_000"),
     "rates.velocity_loop_hz", "7000 Hz is not an integer divisor of rates.current_loop_hz = 20000 Hz"),
    ("position loop not a divisor of velocity loop",
     lambda: _sub(r"^position_loop_hz = 5_000", "position_loop_hz = 3_000"),
     "rates.position_loop_hz", "3000 Hz is not an integer divisor of rates.velocity_loop_hz = 10000 Hz"),
    ("format wider than the budget",
     lambda: _sub(r"^integrator     = \{ sif = \[1, 7, 40\]", "integrator     = { sif = [1, 23, 40]"),
     "formats.signals.integrator.sif", "width S+I+F = 64 exceeds the 63-bit budget"),
    ("format sign bits", lambda: _sub(r"^omega          = \{ sif = \[1,", "omega          = { sif = [2,"),
     "formats.signals.omega.sif", "sign bits S must be 0 or 1, got 2"),
    ("format not three integers", lambda: _sub(r"sif = \[1, 1, 30\],  one = \"speed_rpm \(mechanical\)\"",
                                                'sif = [1, 1.5, 30],  one = "speed_rpm (mechanical)"'),
     "formats.signals.omega.sif", "must be three integers [S, I, F], got [1, 1.5, 30]"),
    ("signal format says nothing of 1.0", lambda: _sub(r',  one = "one electrical turn" \}', " }"),
     "formats.signals.theta_elec.one", "must say what 1.0 means"),
    ("coefficient does not fit", lambda: _sub(r"^cur_kp         = \{ sif = \[0, 16, 8\]", "cur_kp         = { sif = [0, 1, 8]"),
     "formats.coefficients.cur_kp", "cur_kp = 2.45727724 does not fit format (0,1,8) (range 0 .. 1.99609375"),
    ("negative ideal in unsigned format", lambda: _sub(r"^adc_offset     = \{ sif = \[0, 12, 0\]", "adc_offset     = { sif = [0, 11, 0]"),
     "formats.coefficients.adc_offset", "does not fit format (0,11,0)"),
    ("coefficient underflows to zero", lambda: _sub(r"^rcsmc_c1_ts    = \{ sif = \[0, 1, 40\]", "rcsmc_c1_ts    = { sif = [0, 1, 10]"),
     "formats.coefficients.rcsmc_c1_ts", "quantises to 0 in format (0,1,10)"),
    ("table does not fit", lambda: _sub(r"^sin_table      = \{ sif = \[1, 1, 16\]", "sin_table      = { sif = [1, 0, 16]"),
     "formats.coefficients.sin_table", "does not fit format (1,0,16)"),
    ("missing coefficient format", lambda: _sub(r"^eso_g_ts .*\n", ""), "formats.coefficients.eso_g_ts",
     "missing format"),
    ("missing signal format", lambda: _sub(r"^iq_ref .*\n", ""), "formats.signals.iq_ref", "missing signal format"),
    ("unknown key", lambda: _sub(r"^rs_ohm = 1.2", "rs_ohm = 1.2\nrs_ohms = 1.3"), "motor.rs_ohms", "unknown key"),
    ("unknown coefficient", lambda: _sub(r"^\[formats.coefficients\]\n", "[formats.coefficients]\ncur_kd = { sif = [0, 8, 8] }\n"),
     "formats.coefficients.cur_kd", "unknown coefficient"),
    ("reserved word as signal name", lambda: _sub(r"^\[formats.signals\]\n", "[formats.signals]\nsignal = { sif = [1, 1, 16], one = \"x\" }\n"),
     "formats.signals.signal", "reserved word in VHDL"),
    ("C reserved word", lambda: _sub(r"^\[formats.signals\]\n", "[formats.signals]\nvolatile = { sif = [1, 1, 16], one = \"x\" }\n"),
     "formats.signals.volatile", "reserved word in C"),
    ("Python reserved word", lambda: _sub(r"^\[formats.signals\]\n", "[formats.signals]\nlambda = { sif = [1, 1, 16], one = \"x\" }\n"),
     "formats.signals.lambda", "reserved word in Python"),
    ("not a name in all three languages", lambda: _sub(r"^\[formats.signals\]\n", "[formats.signals]\ni__q = { sif = [1, 1, 16], one = \"x\" }\n"),
     "formats.signals.i__q", "must be lower_snake_case"),
    ("current limit above ADC span", lambda: _sub(r"^current_limit_a = 9.7", "current_limit_a = 25.0"),
     "inverter.current_limit_a", "exceeds the ADC span"),
    ("unknown key in the printed-gains record", lambda: _sub(r"^\[gains\.paper\]\n", "[gains.paper]\nc9 = 1.0\n"),
     "gains.paper.c9", "unknown key"),
    ("TOML syntax", lambda: _sub(r"^rs_ohm = 1.2", "rs_ohm = = 1.2"), "", "not valid TOML"),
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
        150000.0, 15000.0, 300000.0, 30000.0, 300000.0, 30000.0, 40000.0, 4000.0)
    assert (pg["current_kp"], pg["current_ki"]) == (200000.0, 25000.0)
    assert (s["gains"]["c0"], s["gains"]["c2"], s["gains"]["lambda2"]) == (1000.0, 2000.0, 400.0)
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
