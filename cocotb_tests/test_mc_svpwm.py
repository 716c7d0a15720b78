"""``fpga_vhdl/mc_svpwm.vhd`` against ``firmware_model.fpga.mc_svpwm`` in GHDL (the model
against the float reference svpwm_one: tests/fpga/test_mc_svpwm.py)."""

from __future__ import annotations

import pytest

try:
    from . import block_checks as bc
except ImportError:
    import block_checks as bc

pytestmark = pytest.mark.ghdl

BLOCK = "mc_svpwm"


@pytest.mark.slow
def test_mc_svpwm_vhdl_equals_model():
    bc.bulk(BLOCK)


def test_mc_svpwm_latency_throughput():
    bc.per_vector(BLOCK)


def test_mc_svpwm_bench_detects_errors():
    bc.bench_can_fail(BLOCK)


def test_mc_svpwm_synthesises(tmp_path):
    bc.synthesises(BLOCK, tmp_path)
