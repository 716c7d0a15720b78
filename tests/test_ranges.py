"""Range and overflow analysis (firmware_model/analysis/ranges.py, mc_fix.RangeMonitor)
and format proposals (``hilkit ranges``)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.analysis import ranges
from firmware_model.cli import hilkit as cli
from firmware_model.mc_fix import FixFmt, Ovf, RangeMonitor, Rnd, mc_fix_add, mc_fix_resize
from firmware_model.sim import scenario
from firmware_model.spec import schema as spec_mod
from firmware_model.spec.params import derive
from firmware_model.spec.schema import SpecError

SPEC = spec_mod.load()
SHORT = """[scenario]
name = "short"
duration_s = 0.004

[reference]
kind = "velocity"
interp = "step"
points = [[0.0005, 500.0]]
"""


@pytest.fixture()
def short(tmp_path):
    p = tmp_path / "short.toml"
    p.write_text(SHORT)
    return scenario.load(p)


def test_monitor_records_range_before_overflow_by_mode():
    a, b = FixFmt(1, 1, 4), FixFmt(1, 3, 4)
    other = FixFmt(1, 1, 4)  # equal but not the named object: not recorded
    with RangeMonitor({"a": a}) as mon:
        assert mc_fix_resize(np.array([40, -3, 5]), b, a, Rnd.FLOOR, Ovf.SAT).tolist() == [31, -3, 5]
        assert mc_fix_resize(40, b, a, Rnd.FLOOR, Ovf.WRAP) == -24
        mc_fix_add(100, b, 100, b, other, Rnd.FLOOR, Ovf.SAT)
    assert mon.stats == {"a": [-3, 40, 4, 1, 1]}
    mc_fix_resize(99, b, a, Rnd.FLOOR, Ovf.SAT)  # inactive after the block
    assert mon.stats["a"][1] == 40


def test_stat_needed_bits_and_headroom():
    st = ranges.RangeStat("x", FixFmt(1, 3, 4), -17, 40, 10, 0, 0)  # -1.0625 .. 2.5
    assert st.needed_i == 2 and st.headroom_bits == 1 and st.needed_s == 1
    assert ranges.RangeStat("x", FixFmt(1, 3, 4), -16, 15, 1, 0, 0).needed_i == 0  # -1 .. 0.9375
    assert ranges.RangeStat("x", FixFmt(1, 1, 4), 0, 0, 1, 0, 0).exercised is False


def test_measure_reports_every_exercised_signal_and_a_narrow_format_saturating(short):
    params = derive(SPEC)
    stats = ranges.measure(SPEC, [(short, "rcsmc")], params)
    for n in ("i_dq", "v_dq", "omega", "iq_ref", "iq_sum", "omega_ff", "v_pi_sum", "integrator"):
        assert n in stats and stats[n].results > 0 and stats[n].saturated == 0, n
    assert stats["theta_elec"].saturated == 0  # an angle wraps (by design), never saturates
    text = ranges.report(stats, params)
    assert "iq_sum" in text and "headroom" in text and "saturates" not in text
    # the RCSMC's unlimited sum needs ~4 integer bits in a step (feed-forward of the reference step)
    assert stats["iq_sum"].needed_i >= 3 and stats["iq_sum"].headroom_bits >= 5
    narrow = ranges.with_formats(SPEC, {"iq_sum": FixFmt(1, 1, 40)})
    st2 = ranges.measure(narrow, [(short, "rcsmc")])
    assert st2["iq_sum"].saturated > 0 and "<-- saturates" in ranges.report(st2, derive(narrow))


def test_the_compiled_loop_records_the_ranges_the_numpy_models_record(short, tmp_path):
    """The closed-loop kernel traced under a monitor carries one probe per named format, where
    the primitive's result is formed and only where its block steps (the DSP's masked steps):
    every stat -- min, max, results, saturated, wrapped -- equal to the numpy models', for a
    velocity step with each controller and a position move; a narrow format saturates alike."""
    import dataclasses

    params = derive(SPEC)
    move = dataclasses.replace(scenario.load("trajectory"), duration_s=0.03)
    runs = [(short, "rcsmc"), (short, "csmc"), (short, "pi"), (move, "rcsmc")]
    a = ranges.measure(SPEC, runs, params, engine="compiled")
    b = ranges.measure(SPEC, runs, params, engine="numpy")
    assert a == b and len(a) > 15
    assert a["omega_integrator"].results > 0  # the position PI (stepped every other velocity period)
    narrow = ranges.with_formats(SPEC, {"iq_sum": FixFmt(1, 1, 40)})
    c, d = (ranges.measure(narrow, runs[:1], engine=e) for e in ("compiled", "numpy"))
    assert c == d and c["iq_sum"].saturated > 0


def test_propose_shrinks_within_tolerance_and_writes_a_valid_spec(short, tmp_path):
    tol = {"omega": 2.0, "i_q": 0.3}
    prop = ranges.propose(SPEC, [(short, "rcsmc")], tol, signals=["omega_ff", "v_pi_sum"])
    assert prop.errors["omega"] <= 2.0 and prop.errors["i_q"] <= 0.3
    assert set(prop.formats) <= {"omega_ff", "v_pi_sum"} and prop.bits_saved > 0
    for a, b in prop.formats.values():
        assert b.width < a.width and b.s == a.s
    # the current PI's rule (v_pi_sum holds any PI sum) refuses a narrower integer part
    assert "v_pi_sum" in prop.refused and "cannot hold" in prop.refused["v_pi_sum"]
    out = ranges.write_spec(SPEC.path, prop, tmp_path / "proposed.toml")
    new = spec_mod.load(out)
    for n, (_, b) in prop.formats.items():
        assert new.signals[n].fmt == b
    assert "# Fixed-point formats" in out.read_text()  # the comments are kept


def test_propose_refuses_a_tolerance_the_spec_itself_misses(short):
    with pytest.raises(ValueError, match="the spec itself is not within the tolerances"):
        ranges.propose(SPEC, [(short, "pi")], {"omega": 1e-9})
    with pytest.raises(ValueError, match="tolerance signal 'speed'"):
        ranges.propose(SPEC, [(short, "pi")], {"speed": 1.0})


def test_write_spec_refuses_a_proposal_that_does_not_derive(tmp_path):
    bad = ranges.Proposal({"i_err": (FixFmt(1, 2, 16), FixFmt(1, 2, 12))}, {}, 0, {})
    out = tmp_path / "bad.toml"
    with pytest.raises(SpecError, match="formats.signals.i_err: .*i_err must be the exact difference format"):
        ranges.write_spec(SPEC.path, bad, out)
    assert not out.exists()


def test_cli_ranges_report_and_proposal(short, tmp_path, capsys):
    out = tmp_path / "p.toml"
    assert (
        cli.main(["ranges", short.path, "--tol", "omega=2,i_q=0.3", "--signals", "omega_ff", "--write-spec", str(out)])
        == 0
    )
    text = capsys.readouterr().out
    assert "headroom" in text and "omega_ff" in text and "bits saved" in text and out.is_file()
    with pytest.raises(SystemExit):
        cli.main(["ranges", short.path, "--tol", "omega"])
    assert "expected SIGNAL=VALUE" in capsys.readouterr().err
