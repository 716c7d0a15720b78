"""The FPGA at the spec's clock in the open flow (issue 17): ``hilkit fpga timing``
(:mod:`firmware_model.verify.fpga_timing`), the latch repair of GHDL's netlist
(:mod:`firmware_model.verify.synth`) and the pinned tool versions.

In the suite (CI): the three-axis top placed and routed at ECP5 speed grade 6, seed 1,
closing at the spec's 100 MHz with the 10 % margin and the resource counts (218 s measured with the other core
running GHDL: README, Tests).  On request (``pytest -m pnr``):
every entity and the top at seeds 1-3, each >= 110 MHz (~12-14 min per seed with the load
average at ~5).  Grade 8 is ``bench/bench_fpga_timing.py``.  A missing tool fails the tests with the install
hint (scripts/setup.sh), never skips them.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from importlib import metadata
from pathlib import Path

import pytest

from firmware_model.verify import fpga_timing as ft
from firmware_model.verify import synth

ROOT = Path(__file__).resolve().parents[1]
UNPIPELINED_CLARKE = Path(__file__).with_name("data") / "mc_clarke_unpipelined.vhd"
#: the EP2C20's budget for three axes: 26 18x18 multipliers, 18 752 logic elements
BUDGET_MULT18, BUDGET_LE = 26, 18752


@pytest.fixture(scope="module")
def _tools():
    missing = ft.environment_ok()
    assert not missing, f"{', '.join(missing)} not found: run scripts/setup.sh"


def _pins() -> dict[str, str]:
    text = (ROOT / "pyproject.toml").read_text()
    return dict(re.findall(r'"(yowasp-[\w-]+)==([\w.]+)"', text))


def test_tool_versions_are_pinned_alike(_tools):
    """pyproject.toml and scripts/setup.sh pin the same versions, and those are installed."""
    pins = _pins()
    assert set(pins) == {ft.YOSYS_PKG, ft.NEXTPNR_PKG}
    setup = (ROOT / "scripts" / "setup.sh").read_text()
    for pkg, ver in pins.items():
        assert f"{pkg}=={ver}" in setup, (pkg, ver)
        assert metadata.version(pkg) == ver, (
            f"{pkg} {metadata.version(pkg)} installed, {ver} pinned: run scripts/setup.sh"
        )


def test_one_hot_case_gets_a_default():
    text = (
        "  always @*\n    case (n1_o)\n      2'b10: n2_o <= a;\n      2'b01: n2_o <= b;\n    endcase\n"
        "  assign n3_o = n4_o * n5_o; // smul\n"
    )
    fixed = synth.fix_verilog(text, signed_products=True)
    assert "      default: n2_o <= 'bx;\n    endcase" in fixed
    assert "assign n3_o = $signed(n4_o) * $signed(n5_o); // smul" in fixed
    assert "$signed" not in synth.fix_verilog(text)


def test_shell_drives_every_port_from_a_register():
    ports = [("input", "clk", 1), ("input", "rst", 1), ("input", "x", 4), ("output", "y", 3)]
    v = ft.shell_verilog("core_m", ports)
    assert "reg [5:0] sh_i" in v and "reg [2:0] sh_o" in v
    assert ".x(sh_i[4:1])" in v and ".y(o[2:0])" in v and ".clk(clk)" in v


def _mult_netlist(ff_params: dict, extra_load: bool = False) -> dict:
    """A module with one MULT18X18D whose P0, P1 feed two flip-flops (clock 2, enable 3)."""
    dirs = {"A0": "input", "P0": "output", "P1": "output"}
    cells = {
        "m": {
            "type": "MULT18X18D",
            "parameters": {},
            "port_directions": dirs,
            "connections": {"A0": [4], "P0": [10], "P1": [11]},
        },
    }
    for k, (d, q) in enumerate(((10, 20), (11, 21))):
        cells[f"r{k}"] = {
            "type": "TRELLIS_FF",
            "parameters": {"CEMUX": "CE", "CLKMUX": "CLK", "GSR": "DISABLED", "LSRMUX": "LSR", **ff_params},
            "port_directions": {"CLK": "input", "CE": "input", "LSR": "input", "DI": "input", "Q": "output"},
            "connections": {"CLK": [2], "CE": [3], "LSR": ["0"], "DI": [d], "Q": [q]},
        }
    if extra_load:
        cells["l"] = {"type": "LUT4", "parameters": {}, "port_directions": {"A": "input"}, "connections": {"A": [11]}}
    return {"modules": {"core": {"ports": {"y": {"direction": "output", "bits": [20, 21]}}, "cells": cells}}}


def test_products_register_is_packed_into_the_multiplier():
    """A register that takes only a product becomes the MULT18X18D's output register (its Q
    the product pin's net, its clock and enable the multiplier's CLK0 / CE0); one with another
    load on a product bit, or with a reset, stays in the fabric."""
    n = _mult_netlist({})
    assert ft.pack_mult_output_registers(n, "core") == 2
    cells = n["modules"]["core"]["cells"]
    m = cells["m"]
    assert set(cells) == {"m"}
    assert m["connections"]["P0"] == [20] and m["connections"]["P1"] == [21]
    assert m["connections"]["CLK0"] == [2] and m["connections"]["CE0"] == [3] and m["connections"]["RST0"] == ["0"]
    assert m["parameters"]["REG_OUTPUT_CLK"] == "CLK0" and m["parameters"]["REG_OUTPUT_CE"] == "CE0"
    for kept in (_mult_netlist({}, extra_load=True), _mult_netlist({"CEMUX": "INV"})):
        assert ft.pack_mult_output_registers(kept, "core") == 0
        assert {"r0", "r1"} <= set(kept["modules"]["core"]["cells"])
        assert "REG_OUTPUT_CLK" not in kept["modules"]["core"]["cells"]["m"]["parameters"]
    reset = _mult_netlist({})
    reset["modules"]["core"]["cells"]["r1"]["connections"]["LSR"] = [5]
    assert ft.pack_mult_output_registers(reset, "core") == 0


@pytest.mark.ghdl
def test_no_latch_in_any_netlist_debian_yosys(tmp_path):
    """Every entity and the three-axis top through Debian's yosys (the resource count's):
    ``proc`` infers no latch from the repaired netlist (it inferred 40 from GHDL's own)."""
    assert shutil.which("yosys"), "yosys not found: run scripts/setup.sh"
    for name, generics in [(e, {}) for e in ft.ENTITIES] + [(ft.TOP, {"axes_g": 3})]:
        v = tmp_path / f"{name}.v"
        synth.ghdl_verilog(name, generics, v)
        out = subprocess.run(
            ["yosys", "-q", "-p", f"read_verilog {v}; hierarchy -top {name}; proc; flatten; tee -o {v}.stat stat"],
            capture_output=True,
            text=True,
            check=False,
        )
        assert out.returncode == 0, out.stderr[-2000:]
        stat = Path(f"{v}.stat").read_text()
        assert "latch" not in stat.lower(), f"{name}: latches in the netlist:\n{stat}"


@pytest.mark.ghdl
@pytest.mark.slow
@pytest.mark.usefixtures("_tools")
def test_unpipelined_block_is_reported_failing_with_its_path(tmp_path):
    """The mc_clarke of before the pipelining (product, rounding and saturation in one
    clock) misses 100 MHz + 10 %, and the report names the path's VHDL signals."""
    res = ft.run_timing(tmp_path, block="mc_clarke", replace={"mc_clarke.vhd": UNPIPELINED_CLARKE})
    row = res["entities"]["mc_clarke"]
    assert not res["passed"]
    assert row["fmax_mhz"] < 100 * (1 + ft.MARGIN) and row["slack_ns"] < 0
    assert row["critical_path"]["signals"][0] == "s_r"  # the sum register, into the product
    assert "NO" in (tmp_path / "timing.txt").read_text()


#: the spec's clock, which the CI test asks the three-axis top to meet (the issue's closure)
SPEC_MHZ = 100
#: placement seeds of the on-request sweep (the issue: >= 110 MHz over three seeds)
SWEEP_SEEDS = (1, 2, 3)


def _check_top_resources(top: dict) -> None:
    # one time-shared chain for the three axes: the multipliers do not grow with the axes
    assert top["mult18"] <= BUDGET_MULT18
    assert top["mult18"] == 16 and top["ebr"] == 4  # the sin/cos table
    assert top["lut4"] < BUDGET_LE and top["ff"] < BUDGET_LE
    assert top["latches"] == 0


@pytest.mark.ghdl
@pytest.mark.slow
@pytest.mark.usefixtures("_tools")
def test_three_axis_top_closes_at_100_mhz_grade_6(top_pnr):
    """In every run of the suite: mc_current_loop with axes_g = 3 synthesised, placed and
    routed at ECP5 grade 6, seed 1 (nextpnr is deterministic for a seed): the spec's 100 MHz
    met with the 10 % margin (>= 110 MHz), no latch, 16 MULT18 (the EP2C20 has 26), the sine
    table's 4 EBR, LUT4 and FF within its 18 752 logic elements.  The flow ran in the
    background from the session's start (tests/conftest.py: it overlaps the single-threaded
    tests)."""
    data = json.loads((top_pnr / "timing.json").read_text())
    assert data["entities"] == {} and set(data["top"]) == set(ft.Timing.KEYS)
    top = data["top"]
    print("\n" + (top_pnr / "timing.txt").read_text().split("\n\ncritical", 1)[0])
    assert top["fmax_mhz"] >= SPEC_MHZ * (1 + ft.MARGIN) and top["slack_ns"] >= 0, top
    _check_top_resources(top)


@pytest.mark.ghdl
@pytest.mark.slow
@pytest.mark.pnr
@pytest.mark.usefixtures("_tools")
@pytest.mark.parametrize("seed", SWEEP_SEEDS)
def test_every_block_and_the_three_axis_top_close_at_grade_6(tmp_path, seed):
    """On request (-m pnr): every entity alone and mc_current_loop (axes_g = 3) post-route at
    ECP5 grade 6 at each seed, >= 110 MHz (the 10 % margin), no latch, the multipliers and
    the logic within the EP2C20's budget."""
    need = SPEC_MHZ * (1 + ft.MARGIN)
    res = ft.run_timing(tmp_path, axes=3, speed=6, seed=seed)
    data = json.loads((tmp_path / "timing.json").read_text())
    assert set(data) == {"top", "entities"} and set(data["entities"]) == set(ft.ENTITIES)
    rows = {**data["entities"], ft.TOP: data["top"]}
    assert all(set(r) == set(ft.Timing.KEYS) for r in rows.values())
    print("\n" + res["report"].split("\n\ncritical", 1)[0])
    slow = {n: r["fmax_mhz"] for n, r in rows.items() if r["fmax_mhz"] < need}
    assert not slow, f"below {need} MHz at grade 6, seed {seed}: {slow}"
    assert all(r["latches"] == 0 for r in rows.values())
    assert res["passed"]
    _check_top_resources(rows[ft.TOP])
    assert rows["mc_park_ipark"]["mult18"] == 4 and rows["mc_svpwm"]["mult18"] == 3
    assert rows["mc_adc_scale"]["mult18"] == 0 and rows["mc_pwm"]["mult18"] == 0
