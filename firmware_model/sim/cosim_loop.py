"""The cocotb side of ``hilkit sim --mode cosim`` (firmware_model/sim/cosim_ghdl.py):
the closed loop of firmware_model.sim.modes.firmware_loop with the DUT
``mc_current_loop`` as the FPGA, one period per handshake.

The job file (``HILKIT_COSIM_JOB``) names the spec, the runtime DSP codes that differ
from the spec's (``retune``), the DSP implementation and the runs; each run starts from reset and saves its trace to its ``out``.
:func:`cosim_arm`: the manipulator's loop (sim.arm_loop) with every FPGA of the
system, the toplevel cosim_ghdl's generated wrapper.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import cocotb
import numpy as np

from firmware_model.build import accept, load_spec
from firmware_model.dsp._common import retuned
from firmware_model.fpga.mc_current_loop import mc_current_loop
from firmware_model.sim import scenario as scenario_mod
from firmware_model.sim.modes import firmware_loop, make_dsp
from firmware_model.verify.mc_current_loop_io import Instance, read_state, reset, step, step_all


@cocotb.test()
async def cosim(dut):
    job = json.loads(Path(os.environ["HILKIT_COSIM_JOB"]).read_text())
    spec = load_spec(job["spec"])
    params = retuned(accept(spec), job.get("retune", {}))  # the run's runtime DSP codes
    for run in job["runs"]:
        t0 = time.perf_counter()
        await reset(dut)  # (starts the clock once)
        sc = scenario_mod.load(run["scenario"])
        loop = firmware_loop(spec, sc, run["controller"], make_dsp(job["dsp"], params, 1), params, 1)
        inputs = next(loop)
        while True:
            out = await step(dut, {k: int(v[0]) for k, v in inputs.items()})
            st = read_state(dut)
            try:
                inputs = loop.send(
                    (
                        {k: np.array([v], np.int64) for k, v in out.items()},
                        {k: np.array([v], np.int64) for k, v in st.items()},
                    )
                )
            except StopIteration as stop:
                trace = stop.value
                break
        trace.meta["loop_wall_s"] = time.perf_counter() - t0
        trace.save(run["out"])
        dut._log.info(
            "cosim %s/%s: %d periods in %.1f s", sc.name, run["controller"], len(trace.t), trace.meta["loop_wall_s"]
        )


async def drive_vhdl(loop, tops: list, fpgas: tuple[tuple[int, ...], ...], nax: int) -> tuple:
    """:func:`firmware_model.sim.arm_loop.drive_fpgas` with the VHDL: ``tops`` the FPGAs'
    io.Instance, ``fpgas`` their axes; every current period each FPGA steps its lanes in lane
    order (lane l of every FPGA in the same input cycle: the FPGAs are separate chips)."""
    from firmware_model.sim import arm_loop

    inputs = next(loop)
    ports = [p for p, _ in tops[0].model.INPUTS if p != "axis"]
    while True:
        res: list[list[dict[str, int]]] = [[] for _ in tops]
        ins = [arm_loop.lane_inputs(inputs, axes) for axes in fpgas]
        for lane in range(max(len(a) for a in fpgas)):
            on = [k for k, axes in enumerate(fpgas) if lane < len(axes)]
            got = await step_all(
                [tops[k] for k in on],
                [{"axis": lane, **{p: int(v[lane]) for p, v in zip(ports, ins[k])}} for k in on],
            )
            for k, o in zip(on, got):
                res[k].append(o)
        out: dict[str, np.ndarray] = {}
        st: dict[str, np.ndarray] = {}
        for top, axes, r in zip(tops, fpgas, res):
            cols = [np.array([o[p] for o in r], np.int64) for p, _ in top.model.OUTPUTS]
            arm_loop.put_lanes(out, st, axes, cols, [read_state(top, lane) for lane in range(len(axes))], nax)
        try:
            inputs = loop.send((out, st))
        except StopIteration as stop:
            return stop.value


@cocotb.test()
async def cosim_arm(dut):
    """The manipulator (sim.arm_loop) with the FPGAs of the wrapper ``mc_arm_fpgas``
    (cosim_ghdl.fpgas_vhdl); the job: cosim_ghdl.run_cosim_arm's."""
    await run_arm_job(dut)


async def run_arm_job(dut) -> None:
    """The job of ``HILKIT_COSIM_JOB`` on ``dut`` (a cocotb test's, or a bench's that alters
    the loop first): its trace saved to the job's ``out``."""
    import dataclasses

    from firmware_model.sim import arm_loop, trajectory
    from firmware_model.spec.system import load_system

    job = json.loads(Path(os.environ["HILKIT_COSIM_JOB"]).read_text())
    system = load_system(job["system"])
    sc = dataclasses.replace(trajectory.load(job["scenario"]), **job["scenario_fields"])
    run, fw, arm, ref = arm_loop.arm_start(
        system, sc, job["controller"], "fixed" if job["dsp"] == "model" else "sil", job["duration_s"]
    )
    p0 = run.params[0]
    tops = [Instance(dut, k, mc_current_loop(p0, axes=len(axes))) for k, axes in enumerate(system.fpgas)]
    await reset(*tops)
    t0 = time.perf_counter()
    per_period = await drive_vhdl(arm_loop.arm_periods(run, fw, arm, ref), tops, system.fpgas, system.axes)
    wall = time.perf_counter() - t0
    rec_div = arm_loop.record_div_of(run, job["record_div"])
    kept = arm_loop.kept_records(per_period, run.n_steps, rec_div)
    timing = {"wall_s": wall, "periods": run.n_steps, "periods_per_s": run.n_steps / wall}
    tr = arm_loop.arm_trace(run, job["controller"], "cosim", arm, kept, rec_div, timing)
    tr.save(job["out"])
    dut._log.info("cosim arm %s: %d periods in %.1f s (%.1f periods/s)", job["controller"], run.n_steps, wall,
                  run.n_steps / wall)  # fmt: skip
