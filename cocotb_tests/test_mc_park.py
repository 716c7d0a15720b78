"""``fpga_vhdl/mc_park.vhd`` against ``firmware_model.fpga.mc_park`` in GHDL (the model
against float math: tests/fpga/test_mc_park.py)."""

from __future__ import annotations

import pytest

try:
    from . import block_checks as bc
except ImportError:
    import block_checks as bc

pytestmark = pytest.mark.ghdl

BLOCK = "mc_park"


@pytest.mark.slow
def test_mc_park_vhdl_equals_model():
    bc.bulk(BLOCK)


def test_mc_park_latency_throughput():
    bc.per_vector(BLOCK)


@pytest.mark.slow
def test_mc_park_bench_detects_errors():
    bc.bench_can_fail(BLOCK)


def test_mc_park_synthesises(tmp_path):
    bc.synthesises(BLOCK, tmp_path)
