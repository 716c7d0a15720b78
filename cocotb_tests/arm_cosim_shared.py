"""The manipulator's co-simulation with a shared-state bug in the FPGAs (cocotb_tests/test_arm_cosim.py):
every lane step drives the top's lane select with 0, so the VHDL's three lanes of each FPGA
step one state (lane 0's registers) -- the bug of a time-multiplexed chain whose state is not
indexed by its lane.  The cosim == fixed compare must name it."""

from __future__ import annotations

import cocotb


@cocotb.test()
async def cosim_arm(dut):
    """cosim_loop.cosim_arm with every lane select held at 0."""
    from firmware_model.sim import cosim_loop

    orig = cosim_loop.step_all

    async def lane_zero(duts, inputs):
        return await orig(duts, [{**ins, "axis": 0} for ins in inputs])

    cosim_loop.step_all = lane_zero
    try:
        await cosim_loop.run_arm_job(dut)
    finally:
        cosim_loop.step_all = orig
