"""``fpga_vhdl/mc_ipark.vhd`` against ``firmware_model.fpga.mc_ipark`` in GHDL (the model
against float math: tests/fpga/test_mc_ipark.py)."""

from __future__ import annotations

import pytest

try:
    from . import block_checks as bc
except ImportError:
    import block_checks as bc

pytestmark = pytest.mark.ghdl

BLOCK = "mc_ipark"


@pytest.mark.slow
def test_mc_ipark_vhdl_equals_model():
    bc.bulk(BLOCK)


def test_mc_ipark_latency_throughput():
    bc.per_vector(BLOCK)


@pytest.mark.slow
def test_mc_ipark_bench_detects_errors():
    bc.bench_can_fail(BLOCK)


def test_mc_ipark_synthesises(tmp_path):
    bc.synthesises(BLOCK, tmp_path)
