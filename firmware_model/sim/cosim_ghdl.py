"""``cosim`` mode: the FPGA current loop as the VHDL (``fpga_vhdl/mc_current_loop.vhd``)
in GHDL through cocotb, in the loop of :func:`firmware_model.sim.modes.firmware_loop`
(the drive: :func:`run_cosim`) or of :func:`firmware_model.sim.arm_loop.arm_periods` (the
manipulator, every FPGA of the system, one lock-stepped simulation per core: :func:`run_cosim_arm`).

The loop runs inside the simulator's Python (:mod:`firmware_model.sim.cosim_loop`);
this side writes a job file, runs the simulations (the runs split over the
cores, one GHDL process each; see ``HILKIT_SIM_JOBS``) and reads the traces
back.  Needs GHDL and the VHDL sources (:mod:`firmware_model.verify.sources`).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from firmware_model.build import accept
from firmware_model.dsp._common import dsp_coef_names
from firmware_model.sim.scenario import Scenario
from firmware_model.sim.trace import Trace
from firmware_model.sim.trajectory import CuboidScenario
from firmware_model.spec.params import Params
from firmware_model.spec.schema import Spec
from firmware_model.spec.system import System
from firmware_model.verify import gcc, ghdl
from firmware_model.verify.mc_current_loop_io import CLK_NS
from firmware_model.verify.sources import FPGA_VHDL

#: the cocotb module (inside the simulator) with the closed loop
COCOTB_MODULE = "firmware_model.sim.cosim_loop"
TOPLEVEL = "mc_current_loop"
#: the DSP of a cosim run: the bit-true model or the firmware C
DSPS = ("model", "c")


def runtime_codes(params: Params) -> dict[str, int]:
    """The DSP coefficient codes of ``params`` that differ from those of its spec."""
    base = accept(params.spec)
    return {n: params.coefs[n].code for n in dsp_coef_names(params) if params.coefs[n].code != base.coefs[n].code}


def _abs(path: str) -> str:
    """A file's path for the simulator (its own working directory); a built-in name as it is."""
    return str(Path(path).resolve()) if Path(path).is_file() else path


def params_package(params: Params) -> dict[str, Path]:
    """The ``generated`` sources of a GHDL build (:func:`~firmware_model.verify.ghdl.build`) of
    ``params``'s build: none when its ``mc_params_pkg.vhd`` is the committed one (the default
    spec), else its own rendered into the content-addressed build cache (as sil compiles a
    spec's own mc_params.h: :func:`firmware_model.sim.firmware.firmware_include`)."""
    from firmware_model.build.codegen import VHDL_PACKAGE, render_vhdl

    text = render_vhdl(params)
    committed = FPGA_VHDL / VHDL_PACKAGE.name
    if committed.is_file() and committed.read_text(encoding="utf-8") == text:
        return {}
    return {VHDL_PACKAGE.name: gcc.header_dir({VHDL_PACKAGE.name: text}, "vhdl") / VHDL_PACKAGE.name}


def run_cosim(
    spec: Spec,
    runs: list[tuple[Scenario, str]],
    params: Params,
    dsp: str = "model",
    backend: str | None = None,
    shards: int | None = None,
) -> list[Trace]:
    """Each (scenario, controller) of ``runs`` with the VHDL current loop;
    ``dsp`` "model" or "c".  The VHDL is built with the spec's own ``mc_params_pkg``
    (:func:`params_package`).  Returns the traces in the order of ``runs``."""
    t0 = time.perf_counter()
    b = ghdl.build(TOPLEVEL, [], backend=backend, generated=params_package(accept(spec)))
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
            "spec": str(Path(spec.path).resolve()),  # the simulator runs in its own directory
            "dsp": dsp,
            # the runtime DSP codes of ``params`` where they differ from the spec's (a retuned
            # set, as sil's firmware takes them by a parameter write)
            "retune": runtime_codes(params),
            "runs": [{"scenario": _abs(runs[k][0].path), "controller": runs[k][1], "out": str(outs[k])} for k in mine],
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


# --- the manipulator: both FPGAs in one simulation ---------------------------------------------

#: the simulation-only wrapper of the manipulator's FPGAs (generated: one instance per FPGA)
ARM_TOPLEVEL = "mc_arm_fpgas"


def fpgas_vhdl(system: System, params: Params, only: tuple[int, ...] | None = None, name: str = ARM_TOPLEVEL) -> str:
    """The wrapper entity ``name``: one ``mc_current_loop`` per FPGA of ``system.fpgas`` (or
    of those numbered in ``only``; instance ``u_f{k}``, ``axes_g`` = its axis count) on one
    reset and its own clock ``clk`` (mc_current_loop_io.CLK_NS), its ports ``f{k}_<port>``
    (widths: the model's formats; mc_current_loop_io.Instance drives them)."""
    from firmware_model.fpga.mc_current_loop import mc_current_loop

    # inputs default to reset and zero: no metavalue before cocotb first drives them
    ports, insts = ["    rst : in std_logic := '1';"], []
    for k, axes in enumerate(system.fpgas):
        if only is not None and k not in only:
            continue
        m = mc_current_loop(params, axes=len(axes))
        maps = ["clk => clk", "rst => rst"]
        sides = [("in", {"in_valid": None, **m.in_fmts()}), ("out", {"out_valid": None, **m.out_fmts()})]
        for d, fmts in sides:
            for p, f in fmts.items():
                kind = "std_logic" if f is None else f"std_logic_vector({f.width - 1} downto 0)"
                init = "" if d == "out" else " := '0'" if f is None else " := (others => '0')"
                ports.append(f"    f{k}_{p} : {d} {kind}{init};")
                maps.append(f"{p} => f{k}_{p}")
        insts.append(
            f"  u_f{k}: entity work.mc_current_loop generic map (axes_g => {len(axes)})\n"
            f"    port map ({', '.join(maps)});"
        )
    ports[-1] = ports[-1].rstrip(";")
    fpgas = "; ".join(
        f"FPGA {k}: " + ", ".join(system.joints[a].name for a in axes)
        for k, axes in enumerate(system.fpgas)
        if only is None or k in only
    )
    return "\n".join(
        [
            f"-- {name}: the manipulator's FPGAs in one simulation ({fpgas}).",
            "-- GENERATED by firmware_model/sim/cosim_ghdl.py (fpgas_vhdl) for the co-simulation; do not edit.",
            "library ieee;",
            "use ieee.std_logic_1164.all;",
            "",
            f"entity {name} is",
            "  port (",
            *ports,
            "  );",
            f"end entity {name};",
            "",
            f"architecture sim of {name} is",
            "  signal clk : std_logic := '0';",
            "begin",
            "  -- the clock in the simulator, not from cocotb: no callback per edge",
            f"  clk <= not clk after {CLK_NS // 2} ns;",
            *insts,
            "end architecture sim;",
            "",
        ]
    )


def scalar_fields(sc: CuboidScenario) -> dict:
    """The scenario's numbers and names (what a run may have replaced: cycles, the hold, the
    limits), for the simulation to load the same scenario."""
    import dataclasses

    vals = {f.name: getattr(sc, f.name) for f in dataclasses.fields(sc) if f.name not in ("name", "path")}
    return {k: v for k, v in vals.items() if isinstance(v, (int, float, str))}


def sim_groups(system: System, sims: int | None = None) -> list[tuple[int, ...]]:
    """The FPGAs of each simulation of a manipulator cosim: ``sims`` (default
    ``ghdl.jobs()``, the cores; at most one per FPGA) lock-stepped simulations, the FPGAs
    dealt round-robin.  The FPGAs are separate chips, so each simulation steps its own
    and the first runs the loop (cosim_loop.run_arm_job); GHDL is single-threaded and the
    FPGAs' simulation is most of a period's time."""
    n = max(1, min(sims or ghdl.jobs(), len(system.fpgas)))
    return [tuple(range(g, len(system.fpgas), n)) for g in range(n)]


def run_cosim_arm(
    system: System,
    sc: CuboidScenario,
    controller: str,
    duration_s: float | None = None,
    record_div: int | None = None,
    dsp: str = "model",
    backend: str | None = None,
    cocotb_module: str = COCOTB_MODULE,
    sims: int | None = None,
) -> Trace:
    """The manipulator in ``cosim`` (sim.arm_loop): every FPGA of ``system`` as the VHDL in
    :func:`sim_groups` lock-stepped simulations (``sims``; one simulation of all:
    ``sims=1``), each of a generated wrapper (:func:`fpgas_vhdl`) with its FPGAs; the loop
    runs inside the first (cosim_loop.cosim_arm, the test of ``cocotb_module``) with the DSP
    ``dsp`` (model or c), the others step their FPGAs on its word (cosim_loop.cosim_arm_peer,
    over a Unix socket).  The simulation sets the run up itself (sim.arm_loop.arm_start) from
    the system's and the scenario's files and ``sc``'s :func:`scalar_fields`."""
    from firmware_model.build.axes import system_build

    if dsp not in DSPS:
        raise ValueError(f"dsp {dsp!r} (known: {', '.join(DSPS)})")
    sb = system_build(system)
    t0 = time.perf_counter()
    work = ghdl.build_root() / "cosim"
    work.mkdir(parents=True, exist_ok=True)
    pkg = params_package(sb.drive)  # the build the system's axes share
    groups = sim_groups(system, sims)
    builds = []
    for g, only in enumerate(groups):
        name = ARM_TOPLEVEL if len(groups) == 1 else f"{ARM_TOPLEVEL}_s{g}"
        top = work / f"{name}.vhd"
        text = fpgas_vhdl(system, sb.axes[0], None if len(groups) == 1 else only, name)
        if not top.is_file() or top.read_text() != text:
            top.write_text(text)
        builds.append(ghdl.build(name, [top], backend=backend, generated=pkg))
    out = work / f"arm_{sc.name}_{controller}.npz"
    out.unlink(missing_ok=True)
    # a short path in the temporary directory: a Unix socket's is at most ~100 bytes
    sock = Path(tempfile.gettempdir()) / f"hilkit-cosim-{os.getpid()}-{uuid.uuid4().hex[:8]}.sock"
    job = {
        "system": str(system.path),
        "scenario": str(sc.path),
        "scenario_fields": scalar_fields(sc),
        "controller": controller,
        "duration_s": duration_s,
        "record_div": record_div,
        "dsp": dsp,
        "out": str(out),
        "groups": [list(g) for g in groups],
        "socket": str(sock),
    }
    path = work / "arm_job.json"
    path.write_text(json.dumps(job, indent=1))
    runs = [
        (b, cocotb_module if g == 0 else COCOTB_MODULE, f"arm-{controller}-s{g}",
         {"HILKIT_COSIM_JOB": str(path), "HILKIT_COSIM_SIM": str(g)}, "cosim_arm" if g == 0 else "cosim_arm_peer")
        for g, b in enumerate(builds)
    ]  # fmt: skip
    try:
        # every simulation at once (they wait on each other), whatever HILKIT_SIM_JOBS says
        with ThreadPoolExecutor(max_workers=len(runs)) as pool:
            results = list(pool.map(lambda r: ghdl.run(r[0], r[1], r[2], extra_env=r[3], testcase=r[4]), runs))
    finally:
        sock.unlink(missing_ok=True)
    ghdl.check(results)
    if not out.is_file():
        raise RuntimeError(f"cosim of the manipulator ({controller}) wrote no trace ({out}); see {results[0].log}")
    tr = Trace.load(out)
    names = ARM_TOPLEVEL if len(groups) == 1 else f"{len(groups)} lock-stepped simulations of {ARM_TOPLEVEL}_s*"
    tr.meta.update(dsp=dsp, fpga=f"vhdl (ghdl {builds[0].backend}, {names})", cosim_wall_s=time.perf_counter() - t0)
    tr.meta["ghdl_build_s"] = sum(b.seconds for b in builds)
    tr.meta["cosim_sims"] = len(groups)
    return tr
