"""The manipulator's firmware in closed loop: ``hilkit sim manipulator --mode fixed|sil|cosim``.

The paper's system: one DSP runs the position PI and the velocity controller of all six joints,
two FPGAs run three current loops each.  Here, per mode:

=====  =================================================  ======================================
mode   DSP (six axes)                                      FPGAs (``system.fpgas``)
=====  =================================================  ======================================
fixed  the bit-true firmware model of six axes             one mc_current_loop model per FPGA,
       (DspFirmwareModel.of_axes: axis k runs joint k's    ``axes`` = its joints, stepping its
       runtime codes, one build)                           lanes 0, 1, 2 every current period
sil    the firmware C of six axes (one mc_fw_t)            the same models
cosim  the model or the C (``dsp``)                        every FPGA as the VHDL, one GHDL
                                                           simulation (sim.cosim_ghdl.run_cosim_arm)
=====  =================================================  ======================================

The loop is :func:`firmware_model.sim.modes.firmware_periods` -- the drive's own, period for
period -- over a batch of the six axes, with the drives coupled through the arm as the float
reference couples them (firmware_model.sim.manipulator: ``couple`` every PWM period from the
state at its start, pinocchio's M^-1 and C q' + g every position period, ``joint_state``
after the period): the float and the bit-true runs differ in the controllers' arithmetic and
the start (below) only.

The start: at rest at the path's first vertex, held.  The plant's currents are the gravity
torque's (as in the float run); the firmware starts its position motion with that torque held
(``hold``: the velocity controller's integral, or for the RCSMC the ESO's disturbance estimate,
preset so its first iq_ref is the hold current at zero error) -- the brake release with gravity
feed-forward of the float run.  The FPGA's current PI starts from zero (the float run presets
its integrators: the difference is the ~2 V of R i_q the integrator takes ~1 ms to reach).
The encoders are single-turn: the FPGA's multi-turn position starts in turn 0 of each motor's
start angle, so the set-points are given in that frame (the whole turns at the start, which a
drive's homing knows, taken off the motor-side reference).

The trace has the float manipulator trace's signals (sim.manipulator.run_manipulator; ``sigma``
is NaN, the bit-true blocks do not form it) and every integer the firmware holds or exchanges
per axis, ``{code}_j{k}`` (unit ``code``), at the record rate ``record_div``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Generator
from dataclasses import dataclass

import numpy as np

from firmware_model.build import build_hash32
from firmware_model.build.axes import SystemBuild, system_build
from firmware_model.fpga.mc_current_loop import mc_current_loop
from firmware_model.mc_fix import to_code
from firmware_model.plant.drive import PlantParams
from firmware_model.sim import manipulator as manip
from firmware_model.sim.float_loop import SIGNALS, loop_rates
from firmware_model.sim.modes import DrivePlant, code_formats, firmware_periods, firmware_si
from firmware_model.sim.trace import Trace
from firmware_model.sim.trajectory import CuboidScenario, JointPath
from firmware_model.spec.params import Params
from firmware_model.spec.system import System

#: the bit-true modes of the manipulator (float: sim.manipulator)
ARM_MODES = ("fixed", "sil", "cosim")


class ArmPlant(DrivePlant):
    """The six drives behind their sensors and inverters (DrivePlant, one per axis) with the
    arm as their load: :meth:`advance` runs PWM period ``n`` of the coupled mechanics."""

    def __init__(self, system: System, params: Params, plant: manip.Plant, pos_div: int, n_steps: int):
        pps = [PlantParams.of(j.spec) for j in system.joints]
        super().__init__(system.joints[0].spec, params, pps[0], len(pps), pps)
        self.pps, self.pos_div = pps, pos_div
        nax = len(pps)
        par = plant.arm.params
        fric = np.array([par.coulomb_band, *par.viscous, *par.coulomb])
        self.th, self.v, self.tau_d = np.zeros(nax), np.zeros(nax), np.zeros(nax)
        self.minv, self.h = np.zeros((nax, nax)), np.zeros(nax)
        self.cpl = (plant.gear, plant.arm.offset, fric, self.th, self.v, self.tau_d, self.minv, self.h)
        self.load = np.zeros((n_steps, nax))  # each motor's load torque per period (the trace's t_load)
        self._dyn = manip.arm_dynamics(plant.coupled)

    def start(self, theta: np.ndarray, i_q: np.ndarray) -> None:
        """At rest: each rotor at ``theta`` (rad), its q-axis current ``i_q`` (A)."""
        self.x[:] = 0.0
        self.x[:, 3], self.x[:, 1] = theta, i_q
        manip.joint_state(self.x, self.prm, *self.cpl)

    def advance_period(self, n: int) -> None:
        gear, _, _, th, v, tau_d, minv, h = self.cpl
        if n % self.pos_div == 0:
            self._dyn(th, v, minv, h)
        manip.couple(gear, tau_d, minv, h, self.prm, self.x, self.load[n])
        self.advance(self.load[n])
        manip.joint_state(self.x, self.prm, *self.cpl)


def fpga_models(system: System, params: Params) -> list[tuple[mc_current_loop, tuple[int, ...]]]:
    """One current-loop top per FPGA of ``system.fpgas`` (axes = its joints), with its axes."""
    return [(mc_current_loop(params, axes=len(axes)), axes) for axes in system.fpgas]


def lane_inputs(inputs: dict, axes: tuple[int, ...]) -> list[np.ndarray]:
    """An FPGA's inputs (mc_current_loop.INPUTS order), lane l carrying axis ``axes[l]``'s."""
    idx = np.asarray(axes)
    return [inputs[p][idx] for p, _ in mc_current_loop.INPUTS]


def put_lanes(out: dict, st: dict, axes: tuple[int, ...], res, states: list[dict], nax: int) -> None:
    """An FPGA's results into the per-axis arrays: ``res`` its outputs (OUTPUTS order), lane l
    axis ``axes[l]``'s; ``states[l]`` lane l's state words."""
    idx = np.asarray(axes)
    for (p, _), r in zip(mc_current_loop.OUTPUTS, res):
        out.setdefault(p, np.zeros(nax, np.int64))[idx] = r
    for a, words in zip(axes, states):
        for name, w in words.items():
            st.setdefault(name, np.zeros(nax, np.int64))[a] = w


def step_fpgas(fpgas, states: list, inputs: dict, nax: int) -> tuple[dict, dict]:
    """One current-loop period of every FPGA of ``fpgas`` (:func:`fpga_models`) from its
    ``states`` (stepped in place): the inputs per axis, (nax,), its axes in lane order, each
    lane its own state; returns the outputs and the state words per axis."""
    out: dict[str, np.ndarray] = {}
    st: dict[str, np.ndarray] = {}
    for (top, axes), state in zip(fpgas, states):
        ins = lane_inputs(inputs, axes)
        if top.axes > 1:
            ins = [np.arange(len(axes), dtype=np.int64), *ins]
        res = top.step(state, *ins)
        words = [{k: w[lane] for k, w in top.state_words(state, lane).items()} for lane in range(len(axes))]
        put_lanes(out, st, axes, res, words, nax)
    return out, st


def drive_fpgas(loop: Generator[dict, tuple[dict, dict], tuple], fpgas, nax: int) -> tuple:
    """Run ``loop`` (its FPGA inputs per axis, (nax,)) with each FPGA's model stepping its
    lanes (:func:`step_fpgas`)."""
    states = [top.reset(len(axes)) for top, axes in fpgas]
    inputs = next(loop)
    while True:
        out, st = step_fpgas(fpgas, states, inputs, nax)
        try:
            inputs = loop.send((out, st))
        except StopIteration as stop:
            return stop.value


@dataclass
class ArmRun:
    """What a bit-true manipulator run starts from."""

    system: System
    sc: CuboidScenario
    plant: manip.Plant
    path: JointPath
    build: SystemBuild  # the firmware build of every axis
    params: tuple[Params, ...]  # per axis (build.axes)
    rates: dict
    n_steps: int
    ref_rad: np.ndarray  # (n, axes) motor-side position references (rad), held per position period
    turn0: np.ndarray  # (axes,) whole motor turns at the start: the encoders' frame
    hold_a: np.ndarray  # (axes,) the gravity hold current (A)


def arm_run(system: System, sc: CuboidScenario, duration_s: float | None = None, plant=None, path=None) -> ArmRun:
    """The setup of a bit-true run of ``system`` along ``sc`` (refused, SpecError, when its
    axes are not of one build)."""
    sb = system_build(system)
    params = sb.axes
    duration_s = sc.duration_s if duration_s is None else duration_s
    plant = plant or manip.plant_of(system, sc)
    path = path or manip.reference_path(system, sc, plant, duration_s)
    r = loop_rates(system.drive)
    pos_div = r["pwm_hz"] // r["position_loop_hz"]
    n_steps = min(len(path.t) * pos_div, int(round(duration_s * r["pwm_hz"])))
    if n_steps < 1:
        raise ValueError("nothing to simulate: the duration is shorter than one PWM period")
    ref = np.ascontiguousarray(np.repeat(path.q * plant.gear, pos_div, axis=0)[:n_steps])
    turn0 = np.floor(ref[0] / (2 * math.pi))
    hold = plant.arm.gravity(path.q[0]) / plant.gear / plant.kt
    return ArmRun(system, sc, plant, path, sb, params, r, n_steps, ref, turn0, hold)


def arm_start(system: System, sc: CuboidScenario, controller: str, mode: str, duration_s=None, plant=None, path=None):
    """A bit-true run at its start: (run, the DSP of ``mode`` (arm_dsp) with its motion
    started, the arm at rest at the path's first vertex, the set-point codes (n, axes))."""
    run = arm_run(system, sc, duration_s, plant, path)
    r, p0 = run.rates, run.params[0]
    pos_div = r["pwm_hz"] // r["position_loop_hz"]
    pos_fmt, iq_fmt = p0.signals["position"].fmt, p0.signals["iq_ref"].fmt
    dsp = arm_dsp(mode, run.build)
    arm = ArmPlant(system, p0, run.plant, pos_div, run.n_steps)
    arm.start(run.ref_rad[0], run.hold_a)
    ref = np.ascontiguousarray(to_code(run.ref_rad / (2 * math.pi) - run.turn0, pos_fmt))
    hold = to_code(run.hold_a / np.array([p.derived.i_base_a for p in run.params]), iq_fmt)
    err = dsp.motion_start("position", controller, ref[0].copy(), hold)
    if err.any():
        raise ValueError(f"the firmware refused the motion start (errors per axis: {err.tolist()})")
    return run, dsp, arm, ref


def arm_periods(run: ArmRun, dsp, arm: ArmPlant, ref: np.ndarray) -> Generator[dict, tuple[dict, dict], tuple]:
    """The period loop of a started run (modes.firmware_periods over the six axes): yields
    the FPGA inputs of every axis, takes their outputs and state words back."""
    r, nax = run.rates, run.system.axes
    vel_div = r["pwm_hz"] // r["velocity_loop_hz"]
    noise = np.zeros((run.n_steps // vel_div + 2, nax), np.int64)  # the manipulator scenario has none
    w_fmt = run.params[0].signals["omega"].fmt
    return firmware_periods(arm, arm.advance_period, dsp, ref, True, noise, 1, r, w_fmt, run.n_steps)


def record_div_of(run: ArmRun, record_div: int | None) -> int:
    """The trace's record rate: ``record_div`` or the float manipulator trace's."""
    r = run.rates
    return record_div or r["pwm_hz"] // r["position_loop_hz"] * manip.RECORD_PER_POSITION


def kept_records(per_period: tuple, n_steps: int, rec_div: int) -> tuple:
    """Every ``rec_div``-th period of firmware_periods' result."""
    codes, xs, iq, vab = per_period
    idx = slice(0, n_steps, rec_div)
    return {k: v[idx] for k, v in codes.items()}, xs[idx], iq[idx], vab[idx]


def run_arm(
    system: System,
    sc: CuboidScenario,
    controller: str,
    mode: str = "fixed",
    duration_s: float | None = None,
    plant=None,
    path=None,
    record_div: int | None = None,
    engine: str = "compiled",
    dsp: str = "model",
) -> Trace:
    """``system`` along ``sc`` with ``controller`` in ``mode`` (ARM_MODES) for ``duration_s``
    (default: the scenario's), its bit-true models run by ``engine`` (compiled: one kernel,
    sim.compiled_arm; numpy: the models stepped from Python, the reference); the trace at every
    ``record_div``-th PWM period (default: the float manipulator trace's rate).  cosim: the
    FPGAs in GHDL (sim.cosim_ghdl.run_cosim_arm), the DSP ``dsp`` (model or c); ``engine`` does not apply."""
    from firmware_model.sim.modes import ENGINES

    if mode not in ARM_MODES:
        raise ValueError(f"mode {mode!r} (known: {', '.join(ARM_MODES)})")
    if engine not in ENGINES:
        raise ValueError(f"engine {engine!r} (known: {', '.join(ENGINES)})")
    if mode == "cosim":
        from firmware_model.sim.cosim_ghdl import run_cosim_arm

        return run_cosim_arm(system, sc, controller, duration_s, record_div, dsp)
    run, fw, arm, ref = arm_start(system, sc, controller, mode, duration_s, plant, path)
    r, n_steps, nax = run.rates, run.n_steps, system.axes
    rec_div = record_div_of(run, record_div)
    p0 = run.params[0]
    t0 = time.perf_counter()
    if engine == "numpy":
        per_period = drive_fpgas(arm_periods(run, fw, arm, ref), fpga_models(system, p0), nax)
        kept = kept_records(per_period, n_steps, rec_div)
    else:
        kept = compiled_records(arm, fw, p0, r, ref, n_steps, rec_div, p0.signals["omega"].fmt)
    wall = time.perf_counter() - t0
    return arm_trace(run, controller, mode, arm, kept, rec_div, {"wall_s": wall, "periods": n_steps, "engine": engine})


#: PWM periods a compiled run keeps in its chunk buffers (~11 MB of records for six axes)
RUN_CHUNK = 4000
#: the float records of a chunk beside the codes (REC): the plant's state, the FPGA's active
#: iq_ref, the inverter's voltages -- what the trace's SI signals are derived from
PLANT_RECORDS = {
    "XS": ("plant.i_d", "plant.i_q", "plant.omega", "plant.theta"),
    "IQREC": ("fpga.iq_ref_active",),
    "VAB": ("inverter.v_alpha", "inverter.v_beta"),
}


def compiled_chunks(arm: ArmPlant, dsp, params: Params, r: dict, ref: np.ndarray, n_steps: int, chunk: int, w_fmt):
    """The compiled engine's run, ``chunk`` PWM periods at a time (rounded up to whole position
    periods; one kernel call per position period, pinocchio's M^-1 and h between calls):
    (the REC columns, (name, 'i' | 'b'), and a generator of (n0, records) -- the records of
    periods n0 .. n0 + m - 1, {REC: (m, axes, columns) int64, XS: (m, axes, 4), IQREC: (m, axes)
    int64, VAB: (m, axes, 2)}, views of buffers the next chunk reuses)."""
    from firmware_model.sim.compiled_arm import arm_loop_of

    nax, pos_div = arm.x.shape[0], arm.pos_div
    loop = arm_loop_of(params, dsp, r)
    n_rec = len(loop.kernel.records)
    chunk = -(-max(1, chunk) // pos_div) * pos_div  # whole position periods: M^-1 and h refresh on them

    def shapes(m: int) -> dict:
        return {"REC": ((nax, m, n_rec), np.int64), "XS": ((nax, m, 4), float), "IQREC": ((nax, m), np.int64),
                "VAB": ((nax, m, 2), float)}  # fmt: skip

    def chunks():
        st = loop.start(dsp, nax)
        win = {k: np.zeros(sh, t) for k, (sh, t) in shapes(pos_div).items()}
        buf = {k: np.zeros(sh, t) for k, (sh, t) in shapes(min(chunk, n_steps)).items()}
        gear, _, _, th, v, tau_d, minv, h = arm.cpl
        for c0 in range(0, n_steps, chunk):
            c1 = min(n_steps, c0 + chunk)
            for n0 in range(c0, c1, pos_div):
                n1 = min(c1, n0 + pos_div)
                arm._dyn(th, v, minv, h)
                loop.run(st, arm, ref, n0, n1, w_fmt, win)
                for k, a in buf.items():
                    a[:, n0 - c0 : n1 - c0] = win[k][:, : n1 - n0]
            yield c0, {k: np.moveaxis(a[:, : c1 - c0], 0, 1) for k, a in buf.items()}
        loop.finish(st, dsp, n_steps, r["pwm_hz"] // r["velocity_loop_hz"])

    return list(loop.kernel.records), chunks()


def compiled_records(
    arm: ArmPlant, dsp, params: Params, r: dict, ref: np.ndarray, n_steps: int, rec_div: int, w_fmt, keep=None
):
    """The compiled engine's run (:func:`compiled_chunks`); every ``rec_div``-th period's
    records kept, as the numpy path keeps them (``keep``: those of these PWM periods instead,
    ascending: a bench's samples of a long run)."""
    records, chunks = compiled_chunks(arm, dsp, params, r, ref, n_steps, RUN_CHUNK, w_fmt)
    keep = np.arange(0, n_steps, rec_div) if keep is None else np.asarray(keep, np.int64)
    nax = arm.x.shape[0]
    rec = np.zeros((len(keep), nax, len(records)), np.int64)
    xs, iq, vab = np.zeros((len(keep), nax, 4)), np.zeros((len(keep), nax), np.int64), np.zeros((len(keep), nax, 2))
    for c0, got in chunks:
        j0, j1 = np.searchsorted(keep, [c0, c0 + len(got["REC"])])
        w = keep[j0:j1] - c0
        rec[j0:j1], xs[j0:j1], iq[j0:j1], vab[j0:j1] = got["REC"][w], got["XS"][w], got["IQREC"][w], got["VAB"][w]
    codes = {}
    for k, (name, kind) in enumerate(records):
        codes[name] = rec[:, :, k] != 0 if kind == "b" else rec[:, :, k]
    return codes, xs, iq, vab


def arm_chunks(system: System, sc: CuboidScenario, controller: str, mode: str, duration_s=None, chunk=RUN_CHUNK,
               plant=None, path=None):  # fmt: skip
    """A fixed or sil run of the compiled engine chunk by chunk (nothing kept): (its ArmRun,
    the REC columns and the chunks of :func:`compiled_chunks`)."""
    run, fw, arm, ref = arm_start(system, sc, controller, mode, duration_s, plant, path)
    p0 = run.params[0]
    records, chunks = compiled_chunks(arm, fw, p0, run.rates, ref, run.n_steps, chunk, p0.signals["omega"].fmt)
    return run, records, chunks


def arm_dsp(mode: str, sb: SystemBuild):
    """The DSP of every axis of ``sb`` in ``mode``: the bit-true model (fixed) or the firmware C
    built for the system (sil: one mc_fw_t of its axes, its generated headers)."""
    from firmware_model.sim.firmware import DspFirmwareAxesC, DspFirmwareModel

    if mode == "fixed":
        return DspFirmwareModel.of_axes(sb.axes)
    if mode == "sil":
        return DspFirmwareAxesC(sb)
    raise ValueError(f"mode {mode!r}: the DSP of fixed or sil")


def arm_trace(run: ArmRun, controller: str, mode: str, arm: ArmPlant, kept, rec_div: int, timing: dict) -> Trace:
    """The manipulator trace (sim.manipulator's) of a firmware loop's per-period records."""
    codes, xs, iq, vab = kept  # at the record rate
    r, n_steps = run.rates, run.n_steps
    nax = run.system.axes
    idx = np.arange(0, n_steps, rec_div)
    rec = np.full((nax, len(idx), len(SIGNALS)), np.nan)
    for b in range(nax):
        one = {k: v[:, b : b + 1] for k, v in codes.items()}
        si = firmware_si(
            run.params[b], arm.pps[b], controller, one, xs[:, b : b + 1], iq[:, b : b + 1], vab[:, b : b + 1],
            arm.load[idx, b : b + 1],
        )  # fmt: skip
        for k, name in enumerate(SIGNALS):
            if name in si:
                rec[b, :, k] = si[name][:, 0]
    pos_div = r["pwm_hz"] // r["position_loop_hz"]
    tr = manip._trace(
        run.system, run.sc, controller, run.plant, run.path, rec, run.ref_rad, n_steps, rec_div, pos_div,
        1.0 / r["pwm_hz"], r, timing,
    )  # fmt: skip
    fmts = code_formats(run.params[0])
    formats = {}
    for name, v in codes.items():
        for b in range(nax):
            key = f"{name}_j{b + 1}"
            tr.signals[key], tr.units[key] = v[:, b], "code"
            if name in fmts:
                f = fmts[name]
                formats[key] = [f.s, f.i, f.f]
    tr.meta.update(
        mode=mode,
        formats=formats,
        fpgas=[[run.system.joints[a].name for a in axes] for axes in run.system.fpgas],
        turn0=run.turn0.tolist(),
        build_hash32=f"{build_hash32(run.params[0]):08x}",
    )
    return tr
