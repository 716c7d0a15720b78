"""``fpga_vhdl/mc_sincos.vhd`` against ``firmware_model.fpga.mc_sincos`` in GHDL (the model
against float math: tests/fpga/test_mc_sincos.py).

GHDL checks (see :mod:`cocotb_tests.block_checks`): bulk streaming of
``HILKIT_VECTORS`` angles (every one of the 2**16 angle codes, then random),
per-vector latency/throughput, the bench's own failure detection, synthesis.
"""

from __future__ import annotations

import pytest

try:
    from . import block_checks as bc
except ImportError:
    import block_checks as bc

pytestmark = pytest.mark.ghdl

BLOCK = "mc_sincos"


@pytest.mark.slow
def test_mc_sincos_vhdl_equals_model():
    bc.bulk(BLOCK)


def test_mc_sincos_latency_throughput():
    bc.per_vector(BLOCK)


@pytest.mark.slow
def test_mc_sincos_bench_detects_errors():
    bc.bench_can_fail(BLOCK)


def test_mc_sincos_synthesises(tmp_path):
    bc.synthesises(BLOCK, tmp_path)
