"""The EP2C20 budget of issue 4: three current-loop axes in 26 18x18
multipliers, counted by ``bench/bench_fpga_resources.py`` (ghdl --synth +
yosys' coarse cells; the counting rule is in that script's docstring).

Besides the budget itself, the counts that make it hold are pinned, so a
change that undoes a shared multiplier fails here and names the block."""

from __future__ import annotations

import importlib.util
import shutil
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_fpga_resources.py"


@pytest.fixture(scope="module")
def _tools():
    # scripts/setup.sh installs both: a missing one is a broken setup, not a reason to skip
    missing = [t for t in ("ghdl", "yosys") if shutil.which(t) is None]
    assert not missing, f"{', '.join(missing)} not found: run scripts/setup.sh"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_fpga_resources", BENCH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # (dataclasses look their module up)
    spec.loader.exec_module(mod)
    return mod


def test_counting_rule():
    b = _bench()
    assert b._const_width("0101", False) == 3  # 5, unsigned: three bits
    assert b._const_width("0101", True) == 4  # 5 in a signed product: and a sign bit
    assert b._const_width("1000", False) == 0  # 8 = 2**3: wiring
    assert b._const_width("1111", True) == 0  # -1
    assert b._const_width("0110", False) == 2  # 6 = 3 * 2: the factor 2 is wiring
    assert b._signal_width([5, 6, 7, 7, 7]) == 3  # a sign extension
    assert b._signal_width([5, 6, "0", "0"]) == 2  # a zero extension


@pytest.mark.slow
@pytest.mark.ghdl
@pytest.mark.usefixtures("_tools")
def test_three_axes_fit_the_ep2c20_multipliers():
    b = _bench()
    shared = b.synth("mc_current_loop", {"axes_g": 3})
    one = b.synth("mc_current_loop")
    pi = b.synth("mc_current_pi")
    rot = b.synth("mc_park_ipark")
    print(
        f"\nmc_current_loop axes_g=3: {shared.var_blocks} var x var + {shared.const_blocks} x const = "
        f"{shared.var_blocks + shared.const_blocks} of {b.BUDGET_MULT} 18x18 blocks "
        f"(one axis alone {one.var_blocks + one.const_blocks}); {shared.ff_bits} FF bits"
    )
    assert shared.var_blocks + shared.const_blocks <= b.BUDGET_MULT
    # the axes share the chain: the multipliers do not grow with the axes (the banks are registers)
    assert [(m.a, m.b) for m in shared.mults] == [(m.a, m.b) for m in one.mults]
    assert shared.ff_bits > one.ff_bits
    # the PI: one 30x30 multiplier for all its products (mc_mult: four 18x18 digit products);
    # Park and inverse Park: one set of four
    assert len(pi.mults) == 4 and not any(m.const for m in pi.mults) and pi.var_blocks == 4
    assert len(rot.mults) == 4
    # GHDL's one-hot case repaired (firmware_model/verify/synth.py): no latch anywhere
    assert shared.latches == one.latches == pi.latches == rot.latches == 0
