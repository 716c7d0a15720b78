"""The cocotb side of ``hilkit sim --mode cosim`` (firmware_model/sim/cosim_ghdl.py):
the closed loop of firmware_model.sim.modes.firmware_loop with the DUT
``mc_current_loop`` as the FPGA, one period per handshake.

The job file (``HILKIT_COSIM_JOB``) names the spec, the DSP implementation
and the runs; each run starts from reset and saves its trace to its ``out``.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import cocotb
import numpy as np

from firmware_model.build import accept, load_spec
from firmware_model.sim import scenario as scenario_mod
from firmware_model.sim.modes import firmware_loop, make_dsp
from firmware_model.verify.mc_current_loop_io import read_state, reset, step


@cocotb.test()
async def cosim(dut):
    job = json.loads(Path(os.environ["HILKIT_COSIM_JOB"]).read_text())
    spec = load_spec(job["spec"])
    params = accept(spec)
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
