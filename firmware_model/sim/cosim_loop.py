"""The cocotb side of ``hilkit sim --mode cosim`` (firmware_model/sim/cosim_ghdl.py):
the closed loop of firmware_model.sim.modes.firmware_loop with the DUT
``mc_current_loop`` as the FPGA, one period per handshake.

The job file (``HILKIT_COSIM_JOB``) names the spec, the runtime DSP codes that differ
from the spec's (``retune``), the DSP implementation and the runs; each run starts from reset and saves its trace to its ``out``.
:func:`cosim_arm`: the manipulator's loop (sim.arm_loop) with the FPGAs of the
system in the toplevel (cosim_ghdl's generated wrapper), and those of the other
simulations of a split run through :func:`cosim_arm_peer` (one simulation per
core, lock-stepped a period at a time over a Unix socket).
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


#: seconds a simulation of a split cosim waits for the other (a lane step is milliseconds)
PEER_TIMEOUT_S = 300.0


async def step_lanes(tops: dict, lanes: list) -> dict:
    """One current period of the FPGAs ``tops`` (number -> io.Instance): each steps its
    lanes in lane order, ``lanes[k][l]`` FPGA k's inputs of lane l (lane l of every FPGA in
    the same input cycle: the FPGAs are separate chips); returns number -> (the outputs of
    each lane, the state words of each lane after the period)."""
    res: dict[int, list] = {k: [] for k in tops}
    for lane in range(max(len(lanes[k]) for k in tops)):
        on = [k for k in tops if lane < len(lanes[k])]
        got = await step_all([tops[k] for k in on], [lanes[k][lane] for k in on])
        for k, o in zip(on, got):
            res[k].append(o)
    return {k: (r, [read_state(tops[k], lane) for lane in range(len(r))]) for k, r in res.items()}


async def drive_vhdl(loop, tops: dict, fpgas: tuple[tuple[int, ...], ...], nax: int, peers: list | tuple = ()) -> tuple:
    """:func:`firmware_model.sim.arm_loop.drive_fpgas` with the VHDL: ``tops`` the FPGAs of
    this simulation (number -> io.Instance), ``peers`` the connections to the simulations of
    the others (:func:`cosim_arm_peer`), ``fpgas`` every FPGA's axes.  Every period the peers
    get their FPGAs' lane inputs first, so they simulate while this one does."""
    from firmware_model.sim import arm_loop

    inputs = next(loop)
    ports = [p for p, _ in mc_current_loop.INPUTS if p != "axis"]
    while True:
        lanes = []
        for axes in fpgas:
            ins = arm_loop.lane_inputs(inputs, axes)
            lanes.append([{"axis": lane, **{p: int(v[lane]) for p, v in zip(ports, ins)}} for lane in range(len(axes))])
        for peer, mine in peers:
            peer.send({k: lanes[k] for k in mine})
        res = await step_lanes(tops, lanes)
        for peer, mine in peers:
            res.update(_receive(peer, f"the simulation of FPGAs {list(mine)}"))
        out: dict[str, np.ndarray] = {}
        st: dict[str, np.ndarray] = {}
        for k, axes in enumerate(fpgas):
            outs, states = res[k]
            cols = [np.array([o[p] for o in outs], np.int64) for p, _ in mc_current_loop.OUTPUTS]
            arm_loop.put_lanes(out, st, axes, cols, states, nax)
        try:
            inputs = loop.send((out, st))
        except StopIteration as stop:
            for peer, _ in peers:
                peer.send(None)  # the end: the peers' tests pass
            return stop.value


def _receive(conn, who: str):
    if not conn.poll(PEER_TIMEOUT_S):
        raise AssertionError(f"cosim: {who} sent nothing in {PEER_TIMEOUT_S:.0f} s")
    try:
        return conn.recv()
    except EOFError:
        raise AssertionError(f"cosim: {who} ended before the run did (see its sim.log)") from None


def _listen(path: str, peers: list[tuple[int, ...]]) -> list:
    """(connection, FPGAs) of each peer simulation: they connect to ``path`` and say their number."""
    import socket
    from multiprocessing.connection import Connection

    srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    srv.bind(path)
    srv.listen(len(peers))
    srv.settimeout(PEER_TIMEOUT_S)
    got: dict[int, object] = {}
    try:
        while len(got) < len(peers):
            s, _ = srv.accept()
            s.settimeout(None)
            conn = Connection(s.detach())
            got[_receive(conn, "a peer simulation")] = conn
    except TimeoutError:
        raise AssertionError(f"cosim: {len(peers) - len(got)} peer simulations did not connect to {path}") from None
    finally:
        srv.close()
    return [(got[g], mine) for g, mine in enumerate(peers, 1)]


def _connect(path: str, sim: int):
    """The connection of peer simulation ``sim`` to the first (retried while it starts)."""
    import socket
    from multiprocessing.connection import Connection

    t0 = time.monotonic()
    while True:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            s.connect(path)
            break
        except (FileNotFoundError, ConnectionRefusedError):
            s.close()
            if time.monotonic() - t0 > PEER_TIMEOUT_S:
                raise AssertionError(f"cosim: no simulation listening at {path}") from None
            time.sleep(0.05)
    conn = Connection(s.detach())
    conn.send(sim)
    return conn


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
    groups = [tuple(g) for g in job.get("groups") or [range(len(system.fpgas))]]
    tops = _tops(dut, system, run.params[0], groups[0])
    peers = _listen(job["socket"], groups[1:]) if len(groups) > 1 else []
    await reset(*tops.values())
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        per_period = await drive_vhdl(arm_loop.arm_periods(run, fw, arm, ref), tops, system.fpgas, system.axes, peers)
    finally:
        for conn, _ in peers:
            conn.close()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    rec_div = arm_loop.record_div_of(run, job["record_div"])
    kept = arm_loop.kept_records(per_period, run.n_steps, rec_div)
    # cpu_s: this simulation's process (GHDL and the loop), the peers' not counted
    timing = {
        "wall_s": wall,
        "cpu_s": cpu,
        "periods": run.n_steps,
        "periods_per_s": run.n_steps / wall,
        "sims": len(groups),
    }
    tr = arm_loop.arm_trace(run, job["controller"], "cosim", arm, kept, rec_div, timing)
    tr.save(job["out"])
    dut._log.info("cosim arm %s: %d periods in %.1f s (%.1f periods/s), CPU %.1f s, %d simulations",
                  job["controller"], run.n_steps, wall, run.n_steps / wall, cpu, len(groups))  # fmt: skip


def _tops(dut, system, params, fpgas: tuple[int, ...]) -> dict:
    return {k: Instance(dut, k, mc_current_loop(params, axes=len(system.fpgas[k]))) for k in fpgas}


@cocotb.test()
async def cosim_arm_peer(dut):
    """A peer simulation of a split manipulator cosim (cosim_ghdl.run_cosim_arm): the FPGAs
    of its group (``HILKIT_COSIM_SIM``), stepped a period at a time on the lane inputs the
    first simulation sends, the outputs and states sent back, until it says the end."""
    from firmware_model.build.axes import system_build
    from firmware_model.spec.system import load_system

    job = json.loads(Path(os.environ["HILKIT_COSIM_JOB"]).read_text())
    sim = int(os.environ["HILKIT_COSIM_SIM"])
    system = load_system(job["system"])
    tops = _tops(dut, system, system_build(system).axes[0], tuple(job["groups"][sim]))
    await reset(*tops.values())
    conn = _connect(job["socket"], sim)
    periods, c0 = 0, time.process_time()
    try:
        while (lanes := _receive(conn, "the simulation of the loop")) is not None:
            conn.send(await step_lanes(tops, {int(k): v for k, v in lanes.items()}))
            periods += 1
    finally:
        conn.close()
    dut._log.info("cosim arm peer %d: FPGAs %s, %d periods, CPU %.1f s", sim, job["groups"][sim], periods,
                  time.process_time() - c0)  # fmt: skip
