"""hilkit compare: metrics on synthetic traces with known errors, alignment across
rates and delays, file inputs (npz, CSV), the report files and the CLI."""

from __future__ import annotations

import argparse
import base64
import json
import math
import re

import numpy as np
import pytest

from firmware_model.analysis.compare import compare
from firmware_model.analysis.report import png_name, write_report
from firmware_model.cli.compare import add_parser
from firmware_model.sim.trace import Trace

UNITS = {"omega": "rpm", "iq_ref": "A", "theta": "deg"}


def trace(t: np.ndarray, meta: dict | None = None, **signals: np.ndarray) -> Trace:
    return Trace(
        np.asarray(t, float),
        {k: np.asarray(v, float) for k, v in signals.items()},
        {k: UNITS.get(k, "") for k in signals},
        meta or {},
    )


def staircase(t: np.ndarray, seed: int = 1, hold_s: float = 0.7e-3) -> np.ndarray:
    """A piecewise-constant signal (random level every hold_s), as a controller output looks."""
    levels = np.random.default_rng(seed).normal(0, 100, int(t[-1] / hold_s) + 2)
    return levels[np.floor(t / hold_s + 1e-9).astype(int)]


def run_cli(argv: list[str]) -> int:
    p = argparse.ArgumentParser()
    sub = p.add_subparsers()
    add_parser(sub)
    args = p.parse_args(argv)
    return args.func(args)


T20 = np.arange(200) * 50e-6  # 20 kHz, 10 ms
T10 = np.arange(100) * 100e-6  # 10 kHz, 10 ms


# --- metrics ------------------------------------------------------------------------------


def test_constant_offset_gives_that_error_everywhere():
    a = trace(T10, omega=1000 * np.sin(2 * np.pi * 200 * T10))
    b = trace(T10, omega=a["omega"] + 0.25)
    m = compare(a, b, delay=0).metrics["omega"]
    assert m.max_abs_err == pytest.approx(0.25, abs=1e-12)
    assert m.rms_err == pytest.approx(0.25, abs=1e-12)
    assert m.n_samples == 100
    assert m.sqnr_db == pytest.approx(10 * math.log10(np.sum(a["omega"] ** 2) / (100 * 0.25**2)))
    assert m.unit == "rpm" and m.lsb is None and m.err_lsb is None


def test_identical_traces_are_exact():
    a = trace(T10, omega=staircase(T10), iq_ref=staircase(T10, 2))
    r = compare(a, a, tol=1e-9)
    assert r.delay_s == 0
    for m in r.metrics.values():
        assert m.max_abs_err == 0 and m.rms_err == 0
        assert m.sqnr_db == math.inf
        assert m.first_out_of_tol_s is None
    assert r.out_of_tol == []


def test_error_on_an_all_zero_reference_has_sqnr_minus_inf():
    a = trace(T10, iq_ref=np.zeros(100))
    b = trace(T10, iq_ref=np.full(100, 1e-3))
    m = compare(a, b, delay=0).metrics["iq_ref"]
    assert m.sqnr_db == -math.inf
    assert m.max_abs_err == pytest.approx(1e-3)


def test_step_error_is_found_at_its_instant():
    a = trace(T10, omega=staircase(T10), iq_ref=staircase(T10, 2))
    t_step = T10[37]
    b = trace(T10, omega=a["omega"] + 2.0 * (T10 >= t_step) + 0.1, iq_ref=a["iq_ref"] + 0.5)
    r = compare(a, b, delay=0, tol={"omega": 1.0})
    m = r.metrics["omega"]
    assert m.first_out_of_tol_s == t_step
    assert m.t_max_err == t_step
    assert m.max_abs_err == pytest.approx(2.1)
    assert r.metrics["iq_ref"].tol is None and r.metrics["iq_ref"].first_out_of_tol_s is None
    assert r.out_of_tol == ["omega"]
    # one number applies to every signal
    assert compare(a, b, delay=0, tol=0.3).out_of_tol == ["omega", "iq_ref"]


def test_error_equal_to_the_tolerance_is_within_it():
    a = trace(T10, omega=np.round(staircase(T10)))
    b = trace(T10, omega=a["omega"] + 0.5 * (T10 >= T10[10]) + 0.25 * (T10 >= T10[20]))
    assert compare(a, b, delay=0, tol=0.5).metrics["omega"].first_out_of_tol_s == T10[20]


def test_tolerance_for_an_uncompared_signal_is_refused():
    a = trace(T10, omega=staircase(T10))
    with pytest.raises(ValueError, match="omgea"):
        compare(a, a, tol={"omgea": 1.0})


def test_lsb_metric_from_b_meta():
    a = trace(T10, omega=staircase(T10), iq_ref=staircase(T10, 2))
    lsb = 2.0**-10
    b = trace(T10, {"lsb": {"iq_ref": lsb}}, omega=a["omega"], iq_ref=a["iq_ref"] + 3 * lsb)
    r = compare(a, b, delay=0)
    assert r.metrics["iq_ref"].lsb == lsb
    assert r.metrics["iq_ref"].err_lsb == pytest.approx(3.0)
    assert r.metrics["omega"].err_lsb is None


def test_units_mismatch_is_refused_naming_the_signal():
    a = trace(T10, omega=staircase(T10), iq_ref=staircase(T10, 2))
    b = trace(T10, omega=a["omega"], iq_ref=a["iq_ref"])
    b.units["omega"] = "rad/s"
    with pytest.raises(ValueError, match=r"'omega'.*rpm.*rad/s"):
        compare(a, b)


def test_missing_unit_on_one_side_takes_the_other():
    a = trace(T10, omega=staircase(T10))
    b = trace(T10, omega=a["omega"])
    b.units["omega"] = ""
    assert compare(a, b).metrics["omega"].unit == "rpm"


def test_signals_missing_on_one_side_are_skipped_and_listed():
    a = trace(T10, omega=staircase(T10), theta=T10)
    b = trace(T10, omega=a["omega"], iq_ref=T10)
    r = compare(a, b)
    assert list(r.metrics) == ["omega"]
    assert r.skipped == {"theta": "missing in B", "iq_ref": "missing in A"}
    r = compare(a, b, signals=["theta", "omega", "e"])
    assert list(r.metrics) == ["omega"]
    assert r.skipped == {"theta": "missing in B", "e": "missing in A and B"}
    with pytest.raises(ValueError, match="no signal to compare"):
        compare(a, b, signals=["theta"])


def test_batch_uses_drive_0_unless_told():
    x = staircase(T10)
    a = trace(T10, omega=np.column_stack([x, x + 1.0, x + 2.0]))
    b = trace(T10, omega=x)
    assert compare(a, b, delay=0).metrics["omega"].max_abs_err == 0
    r = compare(a, b, delay=0, drive=2)
    assert r.metrics["omega"].max_abs_err == pytest.approx(2.0) and r.drive == 2
    with pytest.raises(ValueError, match="drive 3"):
        compare(a, b, drive=3)


# --- alignment ----------------------------------------------------------------------------


def test_different_rates_align_on_the_coarser_axis():
    """A at 20 kHz, B at 10 kHz of the same ramp: equal at every common instant.  A
    misalignment of one fine sample would show as 50 us of slope."""
    f = lambda t: 1e4 * t + staircase(t)  # the same function at both rates
    a, b = trace(T20, theta=f(T20)), trace(T10, theta=f(T10))
    r = compare(a, b, delay=0)
    assert r.grid == "b" and r.dt_a_s == pytest.approx(50e-6) and r.dt_b_s == pytest.approx(100e-6)
    np.testing.assert_array_equal(r.t, T10[T10 <= T20[-1] + 1e-12])
    assert r.metrics["theta"].max_abs_err == 0
    # the other way round: A coarse, B fine
    r = compare(b, a, delay=0)
    assert r.grid == "a" and r.metrics["theta"].n_samples == 100 and r.metrics["theta"].max_abs_err == 0


def test_resampling_is_zero_order_hold_over_the_common_span():
    """B's samples fall between A's: each A instant gets B's value at or before it (not an
    interpolation), and only instants inside both spans count."""
    a = trace([0e-3, 1e-3, 2e-3, 3e-3], omega=[0, 1, 2, 3])
    b = trace([0.5e-3, 1.5e-3, 2.5e-3, 3.5e-3], omega=[10, 11, 12, 13])
    r = compare(a, b, delay=0)
    np.testing.assert_allclose(r.t, [1e-3, 2e-3, 3e-3])
    np.testing.assert_array_equal(r.b_values["omega"], [10, 11, 12])
    assert r.metrics["omega"].max_abs_err == 9


@pytest.mark.parametrize("lag", [3, -2])
def test_auto_recovers_a_known_delay(lag: int):
    x = staircase(T10, hold_s=0.35e-3)
    b_x = np.roll(x, lag)  # b[k] = a[k - lag]: B late by lag periods (the wrapped ends fall outside)
    a, b = trace(T10, omega=x, iq_ref=x / 100), trace(T10, omega=b_x, iq_ref=b_x / 100)
    r = compare(a, b)
    assert r.delay_mode == "auto" and r.lead == "omega"  # the larger variance
    assert r.delay_s == pytest.approx(lag * 100e-6)
    assert r.metrics["omega"].max_abs_err == 0 and r.metrics["iq_ref"].max_abs_err == 0
    assert r.metrics["omega"].n_samples == 100 - abs(lag)
    assert compare(a, b, delay=0).metrics["omega"].max_abs_err > 1


def test_auto_delay_across_rates_and_within_the_search_range():
    f = lambda t: staircase(t, hold_s=0.4e-3)
    a = trace(T20, omega=f(T20))
    b = trace(T10, omega=f(T10 - 200e-6))  # B shows A 200 us late
    r = compare(a, b, max_delay_s=1e-3)
    assert r.delay_s == pytest.approx(200e-6)
    assert r.metrics["omega"].max_abs_err == 0
    assert r.warnings == []
    # outside the search range the delay cannot be found, and the edge estimate is flagged
    r = compare(a, b, max_delay_s=100e-6)
    assert r.metrics["omega"].max_abs_err > 0
    assert r.delay_s == pytest.approx(100e-6) and "edge of the search range" in r.warnings[0]


def test_auto_ignores_shifts_that_leave_a_sliver_of_overlap():
    """Shifting B 0.9 ms later leaves one sample, which matches exactly: not evidence."""
    t = np.arange(10) * 100e-6
    r = compare(trace(t, omega=np.arange(10.0)), trace(t, omega=np.full(10, 9.0)))
    assert r.metrics["omega"].n_samples >= 5
    assert r.delay_s != pytest.approx(-900e-6)


def test_given_delay_and_lead():
    x = staircase(T10, hold_s=0.35e-3)
    a = trace(T10, omega=x, iq_ref=np.ones(100))
    b = trace(T10, omega=np.roll(x, 2), iq_ref=np.ones(100))
    r = compare(a, b, delay=200e-6)
    assert r.delay_mode == "given" and r.metrics["omega"].max_abs_err == 0
    # a constant lead cannot tell any shift from another: the smallest (0) is kept
    assert compare(a, b, lead="iq_ref").delay_s == 0
    with pytest.raises(ValueError, match="lead"):
        compare(a, b, lead="theta")


# --- files and report ---------------------------------------------------------------------


def pair() -> tuple[Trace, Trace]:
    """A float-like reference and a fixed-point-like copy with an out-of-tolerance step on omega."""
    a = trace(
        T20,
        {"mode": "float", "scenario": "step", "controller": "rcsmc"},
        omega=staircase(T20),
        iq_ref=staircase(T20, 2) / 50,
        theta=np.zeros(200),
    )
    lsb = 2.0**-8
    b = trace(
        T10,
        {"mode": "fixed", "scenario": "step", "controller": "rcsmc", "lsb": {"iq_ref": lsb}},
        omega=staircase(T10) + 5.0 * (T10 >= 6e-3),
        iq_ref=staircase(T10, 2) / 50 + lsb,
        theta=np.zeros(100),
    )
    return a, b


def test_npz_and_csv_inputs_give_the_same_metrics(tmp_path):
    a, b = pair()
    ref = compare(a, b, tol=1.0)
    for sa, sb in ((".npz", ".csv"), (".csv", ".npz")):
        pa, pb = a.save(tmp_path / f"a{sa}"), b.save(tmp_path / f"b{sb}")
        r = compare(pa, pb, tol=1.0)
        assert r.a_path == str(pa) and r.b_path == str(pb)
        assert r.delay_s == ref.delay_s
        for n, m in ref.metrics.items():
            assert r.metrics[n].max_abs_err == pytest.approx(m.max_abs_err, rel=1e-15)
            assert r.metrics[n].first_out_of_tol_s == pytest.approx(m.first_out_of_tol_s)
            assert r.metrics[n].err_lsb == pytest.approx(m.err_lsb)
    assert ref.metrics["iq_ref"].err_lsb == pytest.approx(1.0)
    assert ref.metrics["omega"].first_out_of_tol_s == pytest.approx(6e-3)


def test_report_files(tmp_path):
    a, b = pair()
    r = compare(a, b, tol={"omega": 1.0, "iq_ref": 0.01})
    index = write_report(r, tmp_path / "rep", "float.npz", "fixed.csv")
    assert index == tmp_path / "rep" / "index.html"
    for n in ("omega", "iq_ref", "theta"):
        assert (tmp_path / "rep" / png_name(n)).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    data = json.loads(
        (tmp_path / "rep" / "compare.json").read_text(),
        parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"),
    )
    assert data["labels"] == {"a": "float.npz", "b": "fixed.csv"}
    assert data["rates_hz"]["a"] == pytest.approx(20e3) and data["rates_hz"]["compared"] == pytest.approx(10e3)
    assert data["delay_s"] == 0 and data["out_of_tol"] == ["omega"]
    assert data["signals"]["theta"]["sqnr_db"] == "inf"
    assert data["signals"]["omega"]["max_abs_err"] == pytest.approx(5.0)
    assert data["signals"]["iq_ref"]["err_lsb"] == pytest.approx(1.0)

    page = index.read_text(encoding="utf-8")
    assert "float.npz" in page and "fixed.csv" in page and "rcsmc" in page and "fixed" in page
    rows = re.findall(r"<tr( class=bad)?><td data-v=\"(\w+)\">", page)
    assert rows == [(" class=bad", "omega"), ("", "iq_ref"), ("", "theta")]
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(images) == 3
    assert base64.b64decode(images[0]) == (tmp_path / "rep" / "omega.png").read_bytes()
    assert not re.search(r"(src|href)=\"(https?:|//)|<link", page)  # self-contained


# --- CLI ----------------------------------------------------------------------------------


def test_cli_writes_report_and_prints_table(tmp_path, capsys):
    a, b = pair()
    pa, pb = a.save(tmp_path / "float.npz"), b.save(tmp_path / "fixed.csv")
    out = tmp_path / "out"
    rc = run_cli(
        [
            "compare",
            str(pa),
            str(pb),
            "--out",
            str(out),
            "--tol",
            "omega=1,iq_ref=0.01",
            "--signals",
            "omega,iq_ref",
            "--delay",
            "auto",
            "--lead",
            "omega",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert f"report: {out / 'index.html'}" in text
    assert re.search(r"^omega\s+rpm\s+5\s", text, re.MULTILINE)
    assert "out of tolerance: omega" in text
    data = json.loads((out / "compare.json").read_text())
    assert data["inputs"] == {"a": str(pa), "b": str(pb)}
    assert list(data["signals"]) == ["omega", "iq_ref"]
    assert data["signals"]["iq_ref"]["tol"] == 0.01 and data["lead"] == "omega"


def test_cli_single_tolerance_and_given_delay(tmp_path):
    a, b = pair()
    pa, pb = a.save(tmp_path / "a.npz"), b.save(tmp_path / "b.npz")
    assert run_cli(["compare", str(pa), str(pb), "--out", str(tmp_path / "o"), "--tol", "0.001", "--delay", "0"]) == 0
    data = json.loads((tmp_path / "o" / "compare.json").read_text())
    assert data["delay_mode"] == "given"
    assert data["out_of_tol"] == ["omega", "iq_ref"]  # theta is exact


def test_cli_missing_file(tmp_path, capsys):
    a, _ = pair()
    pa = a.save(tmp_path / "a.npz")
    missing = tmp_path / "nope.csv"
    assert run_cli(["compare", str(pa), str(missing), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip() == f"hilkit: compare: {missing}: no such file"
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "name,content",
    [
        ("junk.npz", b"not a zip at all"),
        ("junk.csv", b"t [s],omega [rpm]\n0,abc\n"),
        ("empty.csv", b""),
    ],
)
def test_cli_unreadable_file(tmp_path, capsys, name, content):
    bad = tmp_path / name
    bad.write_bytes(content)
    a, _ = pair()
    pa = a.save(tmp_path / "a.npz")
    assert run_cli(["compare", str(pa), str(bad), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.startswith(f"hilkit: compare: {bad}: ")


def test_cli_npz_that_is_not_a_trace(tmp_path, capsys):
    other = tmp_path / "other.npz"
    np.savez(other, x=np.arange(3))
    a, _ = pair()
    pa = a.save(tmp_path / "a.npz")
    assert run_cli(["compare", str(other), str(pa), "--out", str(tmp_path / "o")]) == 2
    assert "not a hilkit trace" in capsys.readouterr().err


def test_cli_units_mismatch_is_bad_input(tmp_path, capsys):
    a, b = pair()
    b.units["omega"] = "rad/s"
    pa, pb = a.save(tmp_path / "a.npz"), b.save(tmp_path / "b.npz")
    assert run_cli(["compare", str(pa), str(pb), "--out", str(tmp_path / "o")]) == 2
    assert "hilkit: compare: signal 'omega': units differ" in capsys.readouterr().err


def test_cli_bad_tolerance_is_a_usage_error(tmp_path):
    with pytest.raises(SystemExit) as e:
        run_cli(["compare", "a.npz", "b.npz", "--out", str(tmp_path), "--tol", "omega=fast"])
    assert e.value.code == 2


def test_skipped_text_groups_by_reason():
    from firmware_model.analysis.compare import skipped_text

    sk = {f"fpga.x{k}": "missing in A" for k in range(10)} | {"sigma": "missing in B"}
    text = skipped_text(sk)
    assert text.startswith("10 missing in A: fpga.x0, fpga.x1") and text.count("fpga.x") == 6
    assert text.endswith("1 missing in B: sigma") and ", ..." in text


# --- bad inputs: non-finite samples and parameters, and the report folder ----------------


def _nan_pair(tmp_path):
    """A reference and a copy whose omega has 100 NaN samples from t = 5 ms and an error of 627 rpm."""
    t = np.arange(200) * 50e-6
    a = trace(t, omega=staircase(t), iq_ref=staircase(t, 2))
    w = a["omega"] + 627.0 * (t >= 2e-3)
    w[100:] = np.nan
    return a.save(tmp_path / "a.npz"), trace(t, omega=w, iq_ref=a["iq_ref"]).save(tmp_path / "b.npz")


def test_cli_refuses_non_finite_samples_of_a_compared_signal_before_any_output(tmp_path, capsys):
    """Today the 100 NaN samples pass within tolerance (NaN > tol is false)."""
    pa, pb = _nan_pair(tmp_path)
    out = tmp_path / "o"
    assert run_cli(["compare", str(pa), str(pb), "--out", str(out), "--tol", "1000"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"hilkit: compare: {pb}: signal omega: 100 non-finite samples, first at t = 0.005 s"
    )
    assert not out.exists()
    # a signal not compared may hold anything
    assert run_cli(["compare", str(pa), str(pb), "--out", str(out), "--signals", "iq_ref"]) == 0
    assert json.loads((out / "compare.json").read_text())["out_of_tol"] == []


def test_non_finite_time_axis_is_refused(tmp_path, capsys):
    t = np.arange(100) * 1e-4
    t[7] = np.inf
    bad = trace(t, omega=np.ones(100)).save(tmp_path / "t.npz")
    good = trace(np.arange(100) * 1e-4, omega=np.ones(100)).save(tmp_path / "g.csv")
    assert run_cli(["compare", str(good), str(bad), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip() == f"hilkit: compare: {bad}: t: 1 non-finite samples, first at sample 7"
    assert not (tmp_path / "o").exists()


def test_api_refuses_non_finite_samples_and_parameters():
    a = trace(T10, omega=staircase(T10))
    w = a["omega"].copy()
    w[3] = -np.inf
    with pytest.raises(ValueError, match=r"^B: signal omega: 1 non-finite samples, first at t = 0.0003 s$"):
        compare(a, trace(T10, omega=w))
    for kw, what in (
        ({"tol": math.nan}, "tol: must be finite"),
        ({"tol": {"omega": -1.0}}, "tol: must be >= 0"),
        ({"delay": math.nan}, "delay: must be finite"),
        ({"delay": 1e9}, "delay: must be <= 3600"),
        ({"max_delay_s": math.inf}, "max_delay_s: must be finite"),
        ({"drive": -1}, "drive: must be >= 0"),
    ):
        with pytest.raises(ValueError, match=what):
            compare(a, a, **kw)


@pytest.mark.parametrize(
    "option,value",
    [
        ("--tol", "nan"),
        ("--tol", "omega=nan"),
        ("--tol", "inf"),
        ("--tol", "-1"),
        ("--tol", "omega=1e300"),
        ("--tol", "=1"),
        ("--delay", "nan"),
        ("--delay", "inf"),
        ("--delay", "-1e9"),
        ("--max-delay", "nan"),
        ("--max-delay", "-1e-3"),
        ("--max-delay", "1e9"),
        ("--drive", "-1"),
        ("--drive", "1.5"),
        ("--drive", "1e12"),
    ],
)
def test_cli_refuses_bad_parameters(tmp_path, option, value):
    """Today `--tol nan` hides a 627 rpm error and `--delay nan` reports 1000 rpm for a trace
    against itself; each is now a usage error (exit 2) before anything is read or written."""
    pa, _ = _nan_pair(tmp_path)
    with pytest.raises(SystemExit) as e:
        run_cli(["compare", str(pa), str(pa), "--out", str(tmp_path / "o"), f"{option}={value}"])
    assert e.value.code == 2
    assert not (tmp_path / "o").exists()


def test_tolerance_zero_asks_for_equality(tmp_path):
    a = trace(T10, omega=staircase(T10))
    b = trace(T10, omega=a["omega"] + 2.0**-20 * (T10 >= T10[40]))
    assert compare(a, b, delay=0, tol=0.0).metrics["omega"].first_out_of_tol_s == T10[40]
    assert compare(a, a, delay=0, tol=0.0).out_of_tol == []


def test_a_failing_report_leaves_no_folder(tmp_path, monkeypatch):
    from firmware_model.analysis import report as report_mod

    a, b = pair()
    r = compare(a, b)

    def broken(*_):
        raise RuntimeError("disk full")

    monkeypatch.setattr(report_mod, "_html", broken)
    with pytest.raises(RuntimeError):
        write_report(r, tmp_path / "new" / "rep")
    assert list(tmp_path.iterdir()) == []  # neither the folder, its parent nor a staging folder
    (tmp_path / "kept").mkdir()
    (tmp_path / "kept" / "notes.txt").write_text("mine")
    with pytest.raises(RuntimeError):
        write_report(r, tmp_path / "kept")
    assert sorted(p.name for p in (tmp_path / "kept").iterdir()) == ["notes.txt"]
    monkeypatch.undo()
    write_report(r, tmp_path / "kept")  # into an existing folder: its other files stay
    assert {"notes.txt", "compare.json", "index.html", "omega.png"} <= {p.name for p in (tmp_path / "kept").iterdir()}
    assert not [p for p in (tmp_path / "kept").iterdir() if p.name.startswith(".")]


def test_cli_out_below_a_file_is_refused_before_reading(tmp_path, capsys):
    a, _ = pair()
    pa = a.save(tmp_path / "a.npz")
    assert run_cli(["compare", str(pa), str(pa), "--out", str(pa / "rep")]) == 2
    assert capsys.readouterr().err.startswith("hilkit: compare: --out: ")
