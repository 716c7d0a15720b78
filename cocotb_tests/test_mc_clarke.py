"""``fpga_vhdl/mc_clarke.vhd`` against ``firmware_model.fpga.mc_clarke`` in GHDL (the model
against float math: tests/fpga/test_mc_clarke.py)."""

from __future__ import annotations

import pytest

try:
    from . import block_checks as bc
except ImportError:
    import block_checks as bc

pytestmark = pytest.mark.ghdl

BLOCK = "mc_clarke"


@pytest.mark.slow
def test_mc_clarke_vhdl_equals_model():
    bc.bulk(BLOCK)


def test_mc_clarke_latency_throughput():
    bc.per_vector(BLOCK)


def test_mc_clarke_bench_detects_errors():
    bc.bench_can_fail(BLOCK)


def test_mc_clarke_synthesises(tmp_path):
    bc.synthesises(BLOCK, tmp_path)
