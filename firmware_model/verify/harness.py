"""The cocotb side of the VHDL checks: tests that run inside GHDL, loaded by
module name (:data:`firmware_model.verify.jobs.COCOTB_MODULE`), shared by
``hilkit verify vhdl`` and the FPGA block benches of ``cocotb_tests/``.

* :func:`mc_stream` -- toplevel ``tb_mc_<block>``: raise ``start``, wait for
  ``done`` (the VHDL bench clocks itself and streams the vector file), write
  the counters to ``mc_stream.json`` in the test directory, check them.
* :func:`mc_per_vector` -- toplevel ``mc_<block>`` (the entity itself):
  cocotb drives the clock and the ports named like the model's arguments,
  one vector per await, and checks latency, throughput (back-to-back input
  gives one result per clock), the valid strobe, held outputs and every
  value against the model (block from ``HILKIT_BLOCK``).
"""

from __future__ import annotations

import json
import os
from typing import TYPE_CHECKING

import cocotb
from cocotb.clock import Clock
from cocotb.triggers import ClockCycles, FallingEdge, ReadOnly, RisingEdge, Timer

# numpy and the models are imported where they are used: the bulk test
# (mc_stream) needs neither, and every streamed simulation starts this module
if TYPE_CHECKING:
    import numpy as np

CLK_NS = 10


@cocotb.test()
async def mc_stream(dut):
    """Start the streaming bench, wait for done, check the counters."""
    want_vectors = int(os.environ["HILKIT_EXPECTED_VECTORS"])
    want_errors = int(os.environ.get("HILKIT_EXPECTED_ERRORS", "0"))
    dut.start.value = 0
    await Timer(1, unit="ns")
    dut.start.value = 1
    await RisingEdge(dut.done)
    await ReadOnly()
    errors = dut.errors.value.to_unsigned()
    checked = dut.vectors_checked.value.to_unsigned()
    with open("mc_stream.json", "w") as fh:
        json.dump({"errors": errors, "checked": checked}, fh)
    dut._log.info("%d vectors checked, %d mismatches", checked, errors)
    assert checked == want_vectors, f"bench checked {checked} vectors, Python wrote {want_vectors}"
    assert errors == want_errors, f"{errors} mismatches (expected {want_errors}); see the reports above"


def _code(handle, fmt) -> int:
    v = handle.value
    return v.to_signed() if fmt.s else v.to_unsigned()


def per_vector_schedule(model, rng: np.random.Generator):
    """(valid per cycle, inputs per cycle): isolated pulses, a burst at the
    full rate (back to back, or every ``II`` cycles), random bubbles, and
    idle cycles to drain.  Inputs change every cycle, also while a block
    with ``II > 1`` is busy."""
    import numpy as np

    ii = model.II
    pulses = np.zeros(40 * ii, dtype=np.int64)
    pulses[[2 * ii, 13 * ii + 1, 25 * ii + 3]] = 1  # single vectors: the latency
    burst = np.zeros(400 * ii, dtype=np.int64)
    burst[::ii] = 1  # full rate: the throughput
    if ii == 1:
        rand = (rng.random(400) < 0.5).astype(np.int64)  # bubbles
    else:
        gaps = ii + rng.integers(0, 2 * ii, 60) * (rng.random(60) < 0.5)
        rand = np.zeros(int(gaps.sum()), dtype=np.int64)
        rand[np.cumsum(gaps) - gaps] = 1
    valid = np.concatenate([pulses, burst, rand, np.zeros(model.LATENCY + 8, dtype=np.int64)])
    if model.STATEFUL:
        seq = model.sequences(len(valid), seed=int(rng.integers(1 << 30)))
        stim = {k: v.ravel() for k, v in seq.items()}
    else:
        stim = model.stimulus(0, seed=int(rng.integers(1 << 30)))
    nc = len(next(iter(stim.values())))
    rnd = model.random_inputs(rng, len(valid))
    if model.STATEFUL:  # the steps of sequences in order at the valid cycles, junk between
        pick = np.minimum(np.cumsum(valid) - 1, nc - 1).clip(0)
        use = valid == 1
    else:  # half corners, half random
        pick = rng.integers(0, nc, len(valid))
        use = rng.random(len(valid)) < 0.5
    inputs = {k: np.where(use, stim[k][pick], rnd[k]) for k in stim}
    return valid, inputs


@cocotb.test()
async def mc_per_vector(dut):
    """Latency, throughput, valid strobe and values, one vector per clock from Python."""
    import numpy as np

    from firmware_model.fpga import BLOCKS

    model = BLOCKS[os.environ["HILKIT_BLOCK"]]()
    rng = np.random.default_rng(int(os.environ.get("HILKIT_SEED", "1")))
    valid, inputs = per_vector_schedule(model, rng)
    in_fmts, out_fmts = model.in_fmts(), model.out_fmts()
    sel = np.flatnonzero(valid == 1)
    expected = model.run({k: v[sel] for k, v in inputs.items()})  # stateful: bubbles hold the state
    lat = model.LATENCY

    Clock(dut.clk, CLK_NS, unit="ns").start()
    dut.rst.value = 1
    dut.in_valid.value = 0
    for port in in_fmts:
        getattr(dut, port).value = 0
    await ClockCycles(dut.clk, 3)
    await FallingEdge(dut.clk)
    dut.rst.value = 0

    n = len(valid)
    seen_valid = np.zeros(n + lat + 1, dtype=np.int64)
    seen = {p: np.zeros(n + lat + 1, dtype=np.int64) for p in out_fmts}
    for t in range(n):
        # cycle t: inputs written here are sampled at the rising edge ending cycle t
        dut.in_valid.value = int(valid[t])
        for port, f in in_fmts.items():
            getattr(dut, port).value = int(inputs[port][t]) & ((1 << f.width) - 1)
        await RisingEdge(dut.clk)
        await ReadOnly()
        # what the outputs show in cycle t + 1
        seen_valid[t + 1] = int(dut.out_valid.value)
        for port, f in out_fmts.items():
            seen[port][t + 1] = _code(getattr(dut, port), f)
        await FallingEdge(dut.clk)

    want_valid = np.zeros_like(seen_valid)
    want_valid[sel + lat] = 1
    bad = np.flatnonzero(want_valid[:n] != seen_valid[:n])
    assert len(bad) == 0, (
        f"out_valid differs from in_valid delayed by the stated latency {lat} at cycles "
        f"{bad[:10].tolist()} (in_valid {valid[:60].tolist()}, out_valid {seen_valid[:60].tolist()})"
    )
    first = int(sel[0])
    ii = model.II
    dut._log.info(
        "latency: input in cycle %d, out_valid in cycle %d: %d cycles (stated %d); "
        "%d inputs every %d cycles gave %d outputs every %d cycles",
        first,
        first + lat,
        lat,
        lat,
        400,
        ii,
        int(np.sum(seen_valid[40 * ii + lat : 440 * ii + lat])),
        ii,
    )
    for port in out_fmts:
        got = seen[port][sel + lat]
        diff = np.flatnonzero(got != expected[port])
        assert len(diff) == 0, (
            f"{port}: {len(diff)} mismatches, first at vector {diff[0]}: "
            f"inputs { {k: int(v[sel][diff[0]]) for k, v in inputs.items()} } "
            f"expected {int(expected[port][diff[0]])} got {int(got[diff[0]])}"
        )
        # outputs hold while out_valid = '0'
        last = np.maximum.accumulate(np.where(want_valid[:n] == 1, np.arange(n), -1))
        held = np.flatnonzero((want_valid[:n] == 0) & (last >= 0))
        assert np.array_equal(seen[port][held], seen[port][last[held]]), f"{port} changed while out_valid = '0'"


async def drive_cycles(dut, model, valid, rst, inputs, want_valid, want) -> tuple[dict, np.ndarray]:
    """Drive ``rst``, ``in_valid`` and the inputs of ``model``'s ports cycle by
    cycle (from a falling edge, clock started here), sample ``out_valid`` and
    every output after each rising edge, and assert them equal to the
    expected ``want_valid`` / ``want`` (arrays over cycles, the output of
    input cycle t expected in cycle t + 1 + latency - 1 as the model counts):
    every out_valid cycle, and every output in the cycles it is valid.
    Returns (the outputs seen per cycle, the cycles with out_valid)."""
    import numpy as np
    from cocotb.clock import Clock
    from cocotb.triggers import FallingEdge, ReadOnly, RisingEdge

    in_fmts, out_fmts = model.in_fmts(), model.out_fmts()
    n = len(valid)
    Clock(dut.clk, 10, unit="ns").start()
    dut.rst.value = 1
    dut.in_valid.value = 0
    for p in in_fmts:
        getattr(dut, p).value = 0
    await FallingEdge(dut.clk)
    seen_valid = np.zeros(n + 1, np.int64)
    seen = {p: np.zeros(n + 1, np.int64) for p in out_fmts}
    for t in range(n):
        dut.rst.value = int(rst[t])
        dut.in_valid.value = int(valid[t])
        for p, f in in_fmts.items():
            getattr(dut, p).value = int(inputs[p][t]) & ((1 << f.width) - 1)
        await RisingEdge(dut.clk)
        await ReadOnly()
        seen_valid[t + 1] = int(dut.out_valid.value)
        if seen_valid[t + 1]:
            for p, f in out_fmts.items():
                seen[p][t + 1] = _code(getattr(dut, p), f)
        await FallingEdge(dut.clk)
    bad = np.flatnonzero(seen_valid[:n] != want_valid[:n])
    assert len(bad) == 0, f"out_valid differs at cycles {bad[:10].tolist()}"
    sel = np.flatnonzero(want_valid[:n] == 1)
    for p in out_fmts:
        diff = np.flatnonzero(seen[p][sel] != want[p][sel])
        assert len(diff) == 0, (
            f"{p}: {len(diff)} mismatches, first in cycle {sel[diff[0]]}: "
            f"expected {want[p][sel[diff[0]]]} got {seen[p][sel[diff[0]]]}"
        )
    return seen, sel
