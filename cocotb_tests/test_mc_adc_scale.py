"""``fpga_vhdl/mc_adc_scale.vhd`` against ``firmware_model.fpga.mc_adc_scale`` in GHDL (the model
against float math: tests/fpga/test_mc_adc_scale.py)."""

from __future__ import annotations

import pytest

try:
    from . import block_checks as bc
except ImportError:
    import block_checks as bc

pytestmark = pytest.mark.ghdl

BLOCK = "mc_adc_scale"


@pytest.mark.slow
def test_mc_adc_scale_vhdl_equals_model():
    bc.bulk(BLOCK)


def test_mc_adc_scale_latency_throughput():
    bc.per_vector(BLOCK)


def test_mc_adc_scale_bench_detects_errors():
    bc.bench_can_fail(BLOCK)


def test_mc_adc_scale_synthesises(tmp_path):
    bc.synthesises(BLOCK, tmp_path)
