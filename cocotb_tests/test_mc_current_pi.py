"""``fpga_vhdl/mc_current_pi.vhd`` against ``firmware_model.fpga.mc_current_pi`` in GHDL (the model
against float math: tests/fpga/test_mc_current_pi.py)."""

from __future__ import annotations

import pytest

try:
    from . import block_checks as bc
except ImportError:
    import block_checks as bc

pytestmark = pytest.mark.ghdl

BLOCK = "mc_current_pi"


@pytest.mark.slow
def test_mc_current_pi_vhdl_equals_model():
    bc.bulk(BLOCK)


@pytest.mark.slow
def test_mc_current_pi_latency_throughput():
    bc.per_vector(BLOCK)


@pytest.mark.slow
def test_mc_current_pi_bench_detects_errors():
    bc.bench_can_fail(BLOCK)


def test_mc_current_pi_synthesises(tmp_path):
    bc.synthesises(BLOCK, tmp_path)
