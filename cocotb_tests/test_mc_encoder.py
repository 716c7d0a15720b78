"""``fpga_vhdl/mc_encoder.vhd`` against ``firmware_model.fpga.mc_encoder`` in GHDL (the
model against what it stands for: tests/fpga/test_mc_encoder.py).

GHDL: the bulk check streams ``HILKIT_VECTORS`` steps (default 1e5) of the
model's stateful sequences, each from reset, sharded over the cores; the
per-vector check (latency 2, one count per clock) and the bench's own
failure modes are the shared ones (block_checks.py); the cocotb test
:func:`enc_reset_cycles` (run inside GHDL, toplevel mc_encoder) drives
counts every clock with resets in the middle of a stream -- also while
counts are in flight -- and checks the first step after each reset
(history filled, omega = 0, position = the count) and every output against
the model.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

try:
    import cocotb
except ImportError:  # pragma: no cover
    cocotb = None

from firmware_model.fpga.mc_encoder import mc_encoder
from firmware_model.verify import ghdl
from firmware_model.verify.harness import drive_cycles

try:
    from . import block_checks as bc
except ImportError:
    import block_checks as bc

pytestmark = pytest.mark.ghdl

BLOCK = "mc_encoder"


# --- GHDL -------------------------------------------------------------------------------


@pytest.mark.slow
def test_mc_encoder_vhdl_equals_model():
    bc.bulk(BLOCK)


def test_mc_encoder_latency_throughput():
    bc.per_vector(BLOCK)


def test_mc_encoder_bench_detects_errors():
    bc.bench_can_fail(BLOCK)


def test_mc_encoder_synthesises(tmp_path):
    bc.synthesises(BLOCK, tmp_path)


def expected_with_resets(model, valid, rst, inputs):
    """What the entity shows, cycle by cycle, for a schedule with resets:
    (out_valid per cycle, outputs per cycle where out_valid).  An input at
    cycle u is a step of the model (from reset after an rst) and appears in
    cycle u + LATENCY unless rst is high in cycles u .. u + LATENCY - 1."""
    n, lat = len(valid), model.LATENCY
    want_valid = np.zeros(n + lat + 1, np.int64)
    want = {p: np.zeros(n + lat + 1, np.int64) for p in model.out_fmts()}
    st = model.reset(1)
    for t in range(n):
        if rst[t]:
            st = model.reset(1)
            continue
        if valid[t]:
            res = model.step(st, *[np.array([inputs[p][t]]) for p, _ in model.INPUTS])
            if not rst[t + 1 : t + lat].any():
                want_valid[t + lat] = 1
                for (p, _), o in zip(model.OUTPUTS, res):
                    want[p][t + lat] = int(o[0])
    return want_valid, want


if cocotb is not None:

    @cocotb.test()
    async def enc_reset_cycles(dut):
        """Counts every clock (bubbles at random), resets in the middle, also
        with counts in flight; each output checked in its cycle."""
        m = mc_encoder()
        rng = np.random.default_rng(int(os.environ.get("HILKIT_SEED", "4")))
        seq = m.sequences(3000, seed=9, steps=300)
        n = 3000
        counts = seq["enc_count"].ravel()[:n]
        valid = (rng.random(n) < 0.8).astype(np.int64)
        valid[:20] = 1
        rst = np.zeros(n + m.LATENCY + 8, np.int64)
        for t in (0, 1, 2, 250, 251, 600, 601, 602, 1200, 1777, 2500):
            rst[t] = 1  # single and multi-cycle resets, mid-stream
        rst[n:] = 0
        valid = np.concatenate([valid, np.zeros(m.LATENCY + 8, np.int64)])
        counts = np.concatenate([counts, np.zeros(m.LATENCY + 8, np.int64)])
        N = len(valid)
        want_valid, want = expected_with_resets(m, valid, rst, {"enc_count": counts})

        seen, sel = await drive_cycles(dut, m, valid, rst, {"enc_count": counts}, want_valid, want)
        # the first step after each reset: omega = 0 and position = the count
        firsts = [
            t
            for t in range(1, N)
            if valid[t]
            and not rst[t]
            and rst[:t].any()
            and not valid[np.flatnonzero(rst[:t])[-1] + 1 : t].any()
            and want_valid[t + m.LATENCY]
        ]
        assert len(firsts) >= 5
        for t in firsts:
            assert seen["omega"][t + m.LATENCY] == 0 and seen["position"][t + m.LATENCY] == counts[t]
        dut._log.info(
            "%d cycles, %d outputs, %d resets, %d first steps checked", N, len(sel), int(rst.sum()), len(firsts)
        )


def test_mc_encoder_reset_and_first_step():
    b = ghdl.build(BLOCK, [])
    r = ghdl.run(b, "cocotb_tests.test_mc_encoder", "reset-cycles", testcase="enc_reset_cycles")
    ghdl.check([r])
    print("\n" + "\n".join(s for s in r.log.read_text(errors="replace").splitlines() if "first steps" in s))
