"""``cosim`` mode: the FPGA current loop as the VHDL (``fpga_vhdl/mc_current_loop.vhd``)
in GHDL through cocotb, in the loop of :func:`firmware_model.sim.modes.firmware_loop`.

The loop runs inside the simulator's Python (:mod:`firmware_model.sim.cosim_loop`);
this side writes a job file, runs the simulations (the runs split over the
cores, one GHDL process each; see ``HILKIT_SIM_JOBS``) and reads the traces
back.  Needs GHDL and the VHDL sources (:mod:`firmware_model.verify.sources`).
"""

from __future__ import annotations

import json
import time

from firmware_model.sim.scenario import Scenario
from firmware_model.sim.trace import Trace
from firmware_model.spec.params import Params
from firmware_model.spec.schema import Spec
from firmware_model.verify import ghdl
from firmware_model.verify.vhdl import check_package_current

#: the cocotb module (inside the simulator) with the closed loop
COCOTB_MODULE = "firmware_model.sim.cosim_loop"
TOPLEVEL = "mc_current_loop"


def run_cosim(
    spec: Spec,
    runs: list[tuple[Scenario, str]],
    params: Params,
    dsp: str = "model",
    backend: str | None = None,
    shards: int | None = None,
) -> list[Trace]:
    """Each (scenario, controller) of ``runs`` with the VHDL current loop;
    ``dsp`` "model" or "c".  Returns the traces in the order of ``runs``."""
    check_package_current(params)
    t0 = time.perf_counter()
    b = ghdl.build(TOPLEVEL, [], backend=backend)
    shards = max(1, min(shards or ghdl.jobs(), len(runs)))
    work = ghdl.build_root() / "cosim"
    work.mkdir(parents=True, exist_ok=True)
    outs = [work / f"run{k}_{sc.name}_{ctl}.npz" for k, (sc, ctl) in enumerate(runs)]
    for o in outs:
        o.unlink(missing_ok=True)
    jobs = []
    for s in range(shards):
        mine = [k for k in range(len(runs)) if k % shards == s]
        job = {
            "spec": str(spec.path),
            "dsp": dsp,
            "runs": [{"scenario": runs[k][0].path, "controller": runs[k][1], "out": str(outs[k])} for k in mine],
        }
        path = work / f"job{s}.json"
        path.write_text(json.dumps(job, indent=1))
        jobs.append({"name": f"cosim{s}", "extra_env": {"HILKIT_COSIM_JOB": str(path)}, "testcase": "cosim"})
    results = ghdl.run_many(b, COCOTB_MODULE, jobs)
    ghdl.check(results)
    traces = []
    for k, o in enumerate(outs):
        if not o.is_file():
            raise RuntimeError(f"cosim run {runs[k][0].name}/{runs[k][1]} wrote no trace ({o}); see {results[0].log}")
        tr = Trace.load(o)
        tr.meta.update(mode="cosim", dsp=dsp, fpga=f"vhdl (ghdl {b.backend})", cosim_wall_s=time.perf_counter() - t0)
        traces.append(tr)
    return traces
