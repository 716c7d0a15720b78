"""``hilkit board run ARM_BENCH.toml``: the manipulator's bench run -- a board of a system
spec's axes (``hilkit board emulate --spec paper_manipulator.toml``, or the bench's six-axis
board) moves the arm, and the board's captures of every axis are compared with the bit-true
model's replay (``firmware_model.sim.arm_loop``'s compiled fixed loop) within the bench limits,
as the one-axis bench (:mod:`hil.bench`) compares its step.

A bench file with an ``[arm]`` section is an arm bench (:func:`is_arm_bench`); its sections and
keys are :data:`SCHEMA` (unknown ones refused, every value checked, a key of the other motion
refused, ``FILE: KEY: reason``).  ``[arm] motion``:

- ``"step"``: a set-point of every axis to the joint angles of the point ``fraction`` along
  the cuboid's first edge A -> B; the capture (every velocity period) triggers on axis 0's
  theta_ref leaving A and runs ``duration_s`` on.
- ``"cuboid"``: the scenario's path from A along the cuboid's edges, ``path_s`` of it (default:
  the whole cycle, every edge), streamed as set-points of every axis every ``setpoint_ms`` of
  board time (``motion_set_axes``: one request, every axis in one period); the capture starts
  when armed (immediate trigger) and keeps every D-th velocity period, D the least that fits
  the board's ring with 10 % spare.

The run, in order: identify (the board must run the system's build with its axes; the
capture must fit its ring) -> the flash step of the one-axis bench (``[image]``, ``[flash]``:
:func:`hil.bench.flash_step`) -> write and read back each axis's parameter set (its joint's)
-> check that the arm rests at A (every axis within ``rest_tol_deg`` of A's position) -> start
every axis holding A with its gravity torque (``motion_start_axes`` with the holds: the brakes
release in the next period) -> hold ``settle_s`` of board time -> arm the capture of theta,
theta_ref and iq_ref of every axis -> the motion -> read the capture out -> set-points back to
A, hold, stop (the brakes hold the arm there) -> the model's replay -> per axis theta (motor
degrees) and iq_ref (A) compared (``firmware_model.analysis.compare``) -> limits -> the board's
log, and a CAN run's bus log read through the DBC (:mod:`hil.dbc`), as the one-axis bench.

The replay.  ``motion_set_axes`` answers the board time its set-points took effect at (the
control period they first act in), and the log the motion start's, so the model replays the
board's run exactly: from rest at A at the release (the period of the motion start), each
set-point from the position period its position loop first reads it in (the first one at or
after the period it landed in: every axis's position loop runs in the phase of the common
start), every captured sample compared with the model's word of the same period.  The board's
theta_ref shows a set-point that lands within a position period one sample before the
position loop takes it (the model's one sample later: not compared).
"""

from __future__ import annotations

import dataclasses
import json
import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from firmware_model.inputs import Int, Real

from . import bench_file, image, protocol
from .bench import (
    Check,
    _discard,
    _first_missing,
    _keep,
    _Progress,
    _wait_board_time,
    board_log,
    decode_bus_log,
    flash_step,
    open_logged,
)
from .bench_file import BOOL, DURATION, NAME, BenchError, Key, OneOf, in_domain, read_toml
from .host import CONTROLLERS, BoardTimeout

if TYPE_CHECKING:
    from firmware_model.build.axes import SystemBuild
    from firmware_model.sim.arm_loop import ArmRun
    from firmware_model.sim.trajectory import CuboidScenario
    from firmware_model.spec.system import System

    from .host import Board

#: the channels captured of every axis
ARM_CHANNELS = ("theta", "theta_ref", "iq_ref")
MOTIONS = ("step", "cuboid")
#: the [arm] keys of one motion only (given with the other: refused)
ONLY = {"step": ("fraction", "duration_s"), "cuboid": ("path_s", "setpoint_ms")}
#: the cuboid's capture window beyond path_s: a host that streams late still ends inside it
SPARE = 0.1

SCHEMA: dict[str, dict[str, Key]] = {
    "bench": {
        "name": Key(NAME, None, meaning="names the run (default: the file's stem)"),
        "out": Key(NAME, None, meaning="output folder (default: bench-out/NAME)"),
        "spec": Key(NAME, required=True, meaning="the system spec (a [system] section: its axes, its build)"),
        "plots": Key(BOOL, True, meaning="index.html with a PNG per compared signal (false: compare.json only)"),
    },
    "board": bench_file.SCHEMA["board"],  # the link as a bench file names it
    "image": bench_file.SCHEMA["image"],  # the flash step, as the one-axis bench's
    "flash": bench_file.SCHEMA["flash"],
    "arm": {
        "motion": Key(OneOf(MOTIONS), "step", meaning="step: to a point of edge A -> B; cuboid: along the edges"),
        "fraction": Key(Real(gt=0, le=1), None, meaning="step (required): how far along A -> B the tool steps"),
        "controller": Key(OneOf(tuple(CONTROLLERS)), "rcsmc", meaning="every axis's velocity controller"),
        "settle_s": Key(Real(gt=0, le=10), 0.005, meaning="board time held at A after the brakes release"),
        "duration_s": Key(DURATION, 0.01, meaning="step: captured after the step"),
        "path_s": Key(Real(gt=0, le=3600), None, meaning="cuboid: board seconds of the path from A (default: all)"),
        "setpoint_ms": Key(Real(ge=0.2, le=1000), 5.0, meaning="cuboid: board time between streamed set-points"),
        "rest_tol_deg": Key(Real(gt=0, le=360), 1.0, meaning="motor degrees: the arm must rest at A within it"),
        "scenario": Key(NAME, "manipulator", meaning="the cuboid scenario (built-in name or path): vertices, payload"),
    },
    "capture": {
        "pre": Key(Int(ge=1, le=10_000), 20, meaning="samples before the trigger"),
        "wait_s": Key(Real(gt=0, le=3600), 120.0, meaning="wall seconds for the capture"),
    },
    "limits": {
        "theta_err_max_deg": Key(
            Real(ge=0, le=1e6), meaning="max |theta_board - theta_model|, motor degrees, any axis"
        ),
        "iq_err_max_a": Key(Real(ge=0, le=1e4), meaning="max |iq_ref_board - iq_ref_model|, any axis"),
        "readout_complete": Key(BOOL, True, meaning="every sample read out, CRC-32 checked"),
    },
}


def is_arm_bench(path: str | Path) -> bool:
    """Whether bench file ``path`` is an arm bench (an ``[arm]`` section); unreadable: no."""
    try:
        return "arm" in read_toml(Path(path))
    except BenchError:
        return False


@dataclass
class ArmBench(bench_file.BoardLink):
    """A checked arm bench file."""

    path: Path
    name: str
    out: Path
    system: System
    sc: CuboidScenario
    image: image.Image | None
    image_force: bool
    image_reset: bool
    flash: dict  # {"flash": {...}, "_path": ...} for hil.flash.vendor_*
    motion: str
    fraction: float | None
    controller: str
    settle_s: float
    duration_s: float
    path_s: float | None  # cuboid: resolved (the whole cycle when not given)
    setpoint_s: float
    rest_tol_deg: float
    pre: int
    wait_s: float
    limits: dict
    plots: bool = True

    @property
    def axes(self) -> int:
        return self.system.axes


def load_arm_bench(path: str | Path, out: str | Path | None = None) -> ArmBench:
    """Read and check an arm bench file (:class:`~hil.bench_file.BenchError` naming the key)."""
    from firmware_model.sim import trajectory
    from firmware_model.spec.schema import SpecError
    from firmware_model.spec.system import load_system

    from . import flash

    f = Path(path)
    doc = read_toml(f)
    v: dict = {}
    for s, sec in doc.items():
        if s not in SCHEMA:
            raise BenchError(f, s, f"unknown section of an arm bench (known: {', '.join(SCHEMA)})")
        if not isinstance(sec, dict):
            raise BenchError(f, s, f"must be a table [{s}]")
        for k, x in sec.items():
            if k not in SCHEMA[s]:
                raise BenchError(f, f"{s}.{k}", f"unknown key (known: {', '.join(SCHEMA[s])})")
            v[f"{s}.{k}"] = in_domain(f, f"{s}.{k}", x, SCHEMA[s][k].domain)
            if s == "flash":  # each tool's table has its own schema
                flash.check_vendor_section(f, k, x)
    for s, keys in SCHEMA.items():
        for k, key in keys.items():
            if f"{s}.{k}" not in v:
                if key.required:
                    raise BenchError(f, f"{s}.{k}", "missing key")
                v[f"{s}.{k}"] = key.default
    motion, given = v["arm.motion"], doc.get("arm", {})
    for other, only in ONLY.items():
        for k in only:
            if other != motion and k in given:
                raise BenchError(f, f"arm.{k}", f'only with motion = "{other}" (this bench: "{motion}")')
    if motion == "step" and v["arm.fraction"] is None:
        raise BenchError(f, "arm.fraction", 'missing key (motion = "step": how far along A -> B)')
    base = f.resolve().parent
    try:
        system = load_system(base / v["bench.spec"])
    except SpecError as e:
        raise BenchError(f, "bench.spec", str(e)) from None
    if system.arm is None:
        raise BenchError(f, "bench.spec", f"{v['bench.spec']}: a system spec with an [arm] (this one has none)")
    name = v["arm.scenario"]
    try:
        sc = trajectory.load(trajectory.builtin(name) if name == trajectory.BUILTIN else base / name)
    except (SpecError, OSError) as e:
        raise BenchError(f, "arm.scenario", str(e)) from None
    path_s = None
    if motion == "cuboid":
        whole = sc.cycles * sc.cycle_s
        path_s = whole if v["arm.path_s"] is None else float(v["arm.path_s"])
        if path_s > whole + 1e-9:
            raise BenchError(f, "arm.path_s", f"{path_s:g} s: the path of {sc.name} is {whole:g} s long")
    image_sec = doc.get("image", {})
    img = bench_file._load_image(bench_file._Reading(f, base, v), image_sec) if image_sec else None
    name = v["bench.name"] or f.stem
    if any(c in name for c in "/\\") or name in (".", ".."):
        raise BenchError(f, "bench.name", f"{name!r}: no path separators")
    limits = {k: v[f"limits.{k}"] for k in SCHEMA["limits"] if v[f"limits.{k}"] is not None}
    return ArmBench(
        path=f,
        name=name,
        out=Path(out) if out is not None else Path(v["bench.out"] or f"bench-out/{name}"),
        system=system,
        sc=sc,
        **bench_file.BoardLink.of(v),
        image=img,
        image_force=v["image.force"],
        image_reset=v["image.reset"],
        flash={"flash": doc.get("flash", {}), "_path": str(f)},
        motion=motion,
        fraction=None if v["arm.fraction"] is None else float(v["arm.fraction"]),
        controller=v["arm.controller"],
        settle_s=float(v["arm.settle_s"]),
        duration_s=float(v["arm.duration_s"]),
        path_s=path_s,
        setpoint_s=float(v["arm.setpoint_ms"]) / 1e3,
        rest_tol_deg=float(v["arm.rest_tol_deg"]),
        pre=int(v["capture.pre"]),
        wait_s=float(v["capture.wait_s"]),
        limits=limits,
        plots=v["bench.plots"],
    )


@dataclass
class ArmMove:
    """What the board is sent and the model replays: A, and the set-points after it (joint
    angles, the tool, position codes in the FPGAs' frame: turn0 of A) with their board time
    from the motion's start."""

    run: ArmRun  # at A (cuboid: along the path)
    q_a: np.ndarray  # joint angles (rad) at A
    code_a: np.ndarray
    hold: np.ndarray  # iq_ref codes of the gravity hold at A
    q: np.ndarray  # (n, axes) the set-points' joint angles (rad)
    x: np.ndarray  # (n, 3) the tool at each (m)
    codes: np.ndarray  # (n, axes)
    t_s: np.ndarray  # (n,) each one's time along the path (s; the step's: 0)


def _codes(run: ArmRun, q: np.ndarray) -> np.ndarray:
    """Position codes of joint angles ``q`` (rad) as ``arm_run`` makes its set-points (motor
    turns from turn0, the same float operations: the replay's codes are the board's)."""
    from firmware_model.mc_fix import to_code

    return np.asarray(to_code(q * run.plant.gear / (2 * math.pi) - run.turn0, run.params[0].signals["position"].fmt))


def arm_move(bench: ArmBench) -> ArmMove:
    """A and the set-points of ``bench``'s motion: the step's T (``fraction`` along A -> B, the
    tool's orientation kept: IK from A), or the cuboid path's every ``setpoint_s`` (the
    scenario's hold at A left out: the bench holds ``settle_s``)."""
    from firmware_model.mc_fix import to_code
    from firmware_model.sim import arm_loop
    from firmware_model.sim.trajectory import IK_TOL

    system, sc = bench.system, bench.sc
    r = arm_loop.loop_rates(system.drive)
    pos_hz = r["position_loop_hz"]
    t_s: np.ndarray
    if bench.motion == "step":
        run = arm_loop.arm_run(system, sc, 1.0 / pos_hz)
        a, b = sc.order[0], sc.order[1]
        x = (sc.vertices[a] + bench.fraction * (sc.vertices[b] - sc.vertices[a]))[None, :]
        q_t, ok, _ = run.plant.arm.ik(x[0], sc.tool_rot, run.path.q[0], tol=IK_TOL, iters=200)
        if not ok:
            raise BenchError(
                bench.path, "arm.fraction", f"the point {bench.fraction:g} along {a} -> {b} is out of reach"
            )
        q, t_s = np.asarray(q_t)[None, :], np.zeros(1)
    else:
        assert bench.path_s is not None
        run = arm_loop.arm_run(system, sc, sc.hold_s + bench.path_s + 1.0 / pos_hz)
        n = max(1, math.floor(bench.path_s / bench.setpoint_s + 1e-9))
        t_s = np.arange(1, n + 1) * bench.setpoint_s
        if t_s[-1] < bench.path_s - 1e-9:
            t_s = np.append(t_s, bench.path_s)  # the path's end is a set-point
        idx = np.minimum(np.round((sc.hold_s + t_s) * pos_hz).astype(np.int64), len(run.path.t) - 1)
        q, x = run.path.q[idx], run.path.x[idx]
    p0 = run.params[0]
    q_a = run.path.q[0]
    hold = to_code(run.hold_a / np.array([p.derived.i_base_a for p in run.params]), p0.signals["iq_ref"].fmt)
    return ArmMove(run, q_a, _codes(run, q_a), np.asarray(hold), q, x, _codes(run, q), t_s)


def model_codes(bench: ArmBench, mv: ArmMove, landed: list[tuple[int, int]], keep_m: np.ndarray) -> dict:
    """The compiled fixed loop (``run_arm``'s) from rest at A at the release (velocity period 0),
    set-point ``i`` of ``mv`` from the first position period at or after velocity period ``m``
    for each ``(m, i)`` of ``landed``; the DSP's words ``{name: (len(keep_m), axes)}`` at the
    velocity periods ``keep_m`` (ascending, >= 0)."""
    from firmware_model.sim import arm_loop
    from firmware_model.sim.trajectory import JointPath

    r = mv.run.rates
    vel_per_pos = r["velocity_loop_hz"] // r["position_loop_hz"]
    vel_div = r["pwm_hz"] // r["velocity_loop_hz"]
    n_pos = -(-(int(keep_m[-1]) + 1) // vel_per_pos) + 1
    q = np.repeat(mv.q_a[None, :], n_pos, axis=0)
    x = np.repeat(bench.sc.vertices[bench.sc.order[0]][None, :], n_pos, axis=0)
    for m, i in landed:
        p = max(1, -(-m // vel_per_pos))  # the position loop reads it there
        q[p:], x[p:] = mv.q[i], mv.x[i]
    t = np.arange(n_pos) / r["position_loop_hz"]
    path = JointPath(t, q, np.zeros_like(q), x, np.zeros_like(x))
    system = bench.system
    run, fw, arm, ref = arm_loop.arm_start(
        system, bench.sc, bench.controller, "fixed", n_pos / r["position_loop_hz"], plant=mv.run.plant, path=path
    )
    p0 = run.params[0]
    codes, _, _, _ = arm_loop.compiled_records(
        arm, fw, p0, r, ref, run.n_steps, vel_div, p0.signals["omega"].fmt, keep=keep_m * vel_div
    )
    return codes


def _si(params, name: str, code: np.ndarray) -> np.ndarray:
    """Codes of a position (-> motor degrees) or iq_ref (-> A) word in ``params``' formats."""
    fmt = params.signals["position" if name.startswith("theta") else "iq_ref"].fmt
    v = code.astype(float) * float(fmt.lsb)
    return v * 360.0 if name.startswith("theta") else v * params.spec["base"]["current_a"]


def compared_traces(bench: ArmBench, mv: ArmMove, cap, codes: dict, rows: np.ndarray, hz: float):
    """The board's capture (its samples ``rows``) and the model's words of the same periods
    (``codes``, :func:`model_codes`) as two traces of the same names (theta_j{k},
    theta_ref_j{k} in motor degrees, iq_ref_j{k} in A), t = 0 at the trigger."""
    from firmware_model.sim.trace import Trace

    params = mv.run.params
    t = (rows - cap.pre_trigger) * cap.decimation / hz
    sig_b, sig_m, units = {}, {}, {}
    for k, ch in enumerate(cap.channels):
        c, axis = protocol.channel_axis(ch)
        key = f"{c.name}_j{axis + 1}"
        sig_b[key] = _si(params[axis], c.name, cap.words[rows, k].astype(np.int64) << c.shift)
        # the model's word as the board keeps it (code >> shift, floor): compared at its resolution
        kept = np.asarray(codes[f"dsp.{c.name}"][:, axis], np.int64) >> c.shift << c.shift
        sig_m[key] = _si(params[axis], c.name, kept)
        units[key] = "deg" if c.name.startswith("theta") else "A"
    meta = {"bench": str(bench.path), "controller": bench.controller, "motion": bench.motion}
    return Trace(t, sig_b, dict(units), {**meta, "source": "hil arm board"}), Trace(
        t, sig_m, dict(units), {**meta, "source": "model: arm_loop (fixed, compiled)"}
    )


@dataclass
class _FlashContext:
    """What :func:`hil.bench.flash_step` reads of a run, for an arm bench."""

    bench: ArmBench
    host: Board
    prog: _Progress
    force_flash: bool
    sb: SystemBuild

    def check_ident(self, ident: dict) -> None:
        check_ident(self.bench, self.sb, ident)


def check_ident(bench: ArmBench, sb: SystemBuild, ident: dict) -> None:
    """The board must run the system's build with its axes."""
    if ident["n_axes"] != bench.axes or ident["build_hash32"] != sb.build_hash32:
        raise BenchError(
            bench.path,
            "bench.spec",
            f"the board runs {ident['n_axes']} axes of build {ident['build_hash32']:#010x}, the system "
            f"{bench.axes} of {sb.build_hash32:#010x}",
        )


def capture_plan(bench: ArmBench, ident: dict) -> tuple[int, int]:
    """(samples, decimation) of the motion's capture, refused when the board's ring cannot hold it."""
    n_ch = len(ARM_CHANNELS) * bench.axes
    per = ident["ring_words"] // n_ch
    hz = ident["sample_hz"]
    if bench.motion == "step":
        n = bench.pre + round(bench.duration_s * hz)
        if n > per:
            raise BenchError(
                bench.path,
                "arm.duration_s",
                f"{n} samples x {n_ch} channels do not fit the board's ring of {ident['ring_words']} words",
            )
        return n, 1
    assert bench.path_s is not None
    window = math.ceil(((1 + SPARE) * bench.path_s + bench.settle_s) * hz)
    dec = -(-window // per)
    if dec > 0xFFFF:
        raise BenchError(bench.path, "arm.path_s", f"{bench.path_s:g} s needs decimation {dec} (at most 65535)")
    n = -(-window // dec)
    if bench.pre >= n:
        raise BenchError(bench.path, "capture.pre", f"{bench.pre} samples: the capture has {n}")
    return n, dec


def _until(h, t_us: float, deadline: float) -> None:
    """Wait until the board's clock reaches ``t_us``."""
    while True:
        now = h.status()["t_us"]
        if now >= t_us:
            return
        if time.monotonic() > deadline:
            raise BoardTimeout(f"the board's clock did not reach {t_us / 1e6:.6f} s in time")
        time.sleep(min(0.002, (t_us - now) / 4e6))


def _stream(h, bench: ArmBench, mv: ArmMove, prog: _Progress) -> list[tuple[int, int]]:
    """The cuboid's set-points, each when due by the board's clock; a host behind it sends the
    latest one due (those skipped are not sent: the replay has what was).  Returns (landing
    time in us, set-point index) of each sent."""
    sc = bench.sc
    knots = np.cumsum(np.tile(sc.edge_times(), sc.cycles))  # path time at each vertex after A
    names = list(sc.order[1:]) * sc.cycles
    t0 = h.status()["t_us"]
    due = t0 + (mv.t_s - mv.t_s[0]) * 1e6
    deadline = time.monotonic() + bench.wait_s
    sent: list[tuple[int, int]] = []
    edge, i, n = 0, 0, len(mv.codes)
    while i < n:
        if sent and sent[-1][0] >= due[i]:  # behind: on to the latest due by the last landing
            i = max(i, int(np.searchsorted(due, sent[-1][0], side="right")) - 1)
        else:
            _until(h, due[i], deadline)
        sent.append((h.set_points(mv.codes[i][: bench.axes]), i))
        while edge < len(knots) and mv.t_s[i] >= knots[edge] - 1e-9:
            prog.say(f"  set-point at {names[edge]} ({mv.t_s[i]:.3f} s along the path, {len(sent)} sent)")
            edge += 1
        i += 1
    return sent


def run_arm_bench(bench: ArmBench, quiet: bool = False, force_flash: bool = False) -> int:
    """The arm bench run (module doc); 0 every limit holds, 1 one failed; link and board errors
    raise after the output so far was kept in ``OUT.partial``."""
    from firmware_model.analysis.compare import _jsonable, compare
    from firmware_model.analysis.report import write_report
    from firmware_model.build import build_hash32
    from firmware_model.build.axes import system_build
    from firmware_model.mc_fix import to_real

    prog = _Progress(7, quiet)
    parent = bench.out.absolute().parent
    made = _first_missing(parent)
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{bench.out.name}.", suffix=".running", dir=parent))
    summary: dict = {"bench": str(bench.path), "name": bench.name, "link": bench.link, "motion": bench.motion}
    checks: list[Check] = []
    t, close, h, summary["bus_log"] = open_logged(bench, tmp)
    acted = False
    try:
        sb = system_build(bench.system)
        ident = h.identify()
        check_ident(bench, sb, ident)
        n_samples, dec = capture_plan(bench, ident)
        hz = ident["sample_hz"]
        prog.step(f"{bench.link}: {ident['n_axes']} axes, build hash {ident['build_hash32']:#010x}")
        mv = arm_move(bench)
        acted = True  # the flash step may act
        summary["flash"] = flash_step(_FlashContext(bench, h, prog, force_flash, sb))
        p0 = mv.run.params[0]
        pos_fmt = p0.signals["position"].fmt
        theta = np.array([h.status(axis=a)["theta"] for a in range(bench.axes)])
        off = np.abs((theta - mv.code_a) * float(pos_fmt.lsb) * 360.0)
        if off.max() > bench.rest_tol_deg:
            raise BenchError(
                bench.path,
                "arm.rest_tol_deg",
                f"the arm does not rest at {bench.sc.order[0]}: axis {int(off.argmax())} is "
                f"{off.max():.3g} motor degrees from it (an emulated board starts there)",
            )
        for a, p in enumerate(sb.axes):
            h.write_param_set(p, axis=a)
            hsh, codes = h.read_params(axis=a)
            if hsh != build_hash32(p) or codes != [c.code for c in p.coefs.values()]:
                checks.append(Check(f"parameters axis {a}", False, True, False))
        prog.step(f"wrote and read back the parameter sets of {bench.axes} axes")
        h.start_axes("position", mv.code_a, bench.controller, mv.hold)  # one period, as the model
        t_release = max(e["t_us"] for e in h.read_log() if e["name"] == "motion_start")
        _wait_board_time(h, bench.settle_s, timeout_s=bench.wait_s)
        chans = [f"{c}@{a}" if a else c for a in range(bench.axes) for c in ARM_CHANNELS]
        complete = False
        try:
            if bench.motion == "step":
                d0 = int(mv.codes[0, 0] - mv.code_a[0])
                level = int(mv.code_a[0] + d0 // 2)
                h.arm(chans, "theta_ref", level, "rising" if d0 > 0 else "falling", bench.pre, n_samples)
                _wait_board_time(h, (bench.pre + 2) / hz, timeout_s=bench.wait_s)
                sent = [(h.set_points(mv.codes[0]), 0)]
                prog.step(
                    f"held A {bench.settle_s * 1e3:g} ms, step {bench.fraction:g} along {bench.sc.order[0]} -> "
                    f"{bench.sc.order[1]} ({bench.controller}): motor steps "
                    + ", ".join(f"{(x * float(pos_fmt.lsb) * 360):.1f}" for x in mv.codes[0] - mv.code_a)
                    + " deg"
                )
            else:
                h.arm(chans, "theta_ref", 0, "immediate", bench.pre, n_samples, dec)
                t0 = time.monotonic()
                sent = _stream(h, bench, mv, prog)
                prog.step(
                    f"held A {bench.settle_s * 1e3:g} ms, then {bench.path_s:g} s of the cuboid's path "
                    f"({bench.controller}): {len(sent)} of {len(mv.codes)} set-points (every "
                    f"{bench.setpoint_s * 1e3:g} ms) in "
                    f"{time.monotonic() - t0:.2f} s, captured every {dec} periods"
                )
            st = h.wait_capture(bench.wait_s)
            t0 = time.monotonic()
            cap = h.read_capture(st)
            complete = cap.words.shape == (n_samples, len(chans))
            prog.say(f"  read out {st['n_bytes']} bytes in {time.monotonic() - t0:.3f} s, CRC-32 {cap.crc32:#010x} ok")
        finally:
            h.set_points(mv.code_a)  # back to A, then the brakes
            _wait_board_time(h, bench.settle_s, timeout_s=bench.wait_s)
            for a in range(bench.axes):
                h.stop(axis=a)
            prog.say("  back at A, every axis stopped (the brakes hold the arm)")
        checks.append(Check("readout_complete", complete, True, complete))
        # the model: from the release on, periods counted as the board's (its clock, us)
        m_of = [round((x - t_release) * hz / 1e6) for x, _ in sent]
        m_trig = round((st["trigger_t_us"] - t_release) * hz / 1e6)
        m_rows = m_trig + (np.arange(cap.words.shape[0]) - cap.pre_trigger) * cap.decimation
        rows = np.flatnonzero(m_rows >= 0)  # a sample before the release has no model
        model = model_codes(bench, mv, [(m, i) for m, (_, i) in zip(m_of, sent)], m_rows[rows])
        board_tr, model_tr = compared_traces(bench, mv, cap, model, rows, hz)
        for tr, nm in ((board_tr, "board"), (model_tr, "model")):
            tr.save(tmp / f"{nm}.npz")
            tr.save(tmp / f"{nm}.csv")
        signals = [f"{c}_j{a + 1}" for a in range(bench.axes) for c in ("theta", "iq_ref")]
        res = compare(model_tr, board_tr, signals=signals, delay=0.0)
        labels = ("model (arm loop, fixed)", "board")
        if bench.plots:
            write_report(res, tmp, *labels)
        else:  # the figures take seconds each on a loaded machine
            (tmp / "compare.json").write_text(json.dumps(res.to_dict(*labels), indent=2) + "\n", encoding="utf-8")
        mt = res.metrics
        th = max(mt[f"theta_j{a + 1}"].max_abs_err for a in range(bench.axes))
        iq = max(mt[f"iq_ref_j{a + 1}"].max_abs_err for a in range(bench.axes))
        summary.update(
            identify=ident,
            setpoints=len(sent),
            setpoints_due=len(mv.codes),
            setpoint_periods=m_of,
            decimation=cap.decimation,
            samples_compared=len(rows),
            compare={n: {"max_abs_err": x.max_abs_err, "rms_err": x.rms_err, "unit": x.unit} for n, x in mt.items()},
            move_deg=[float(to_real(int(x), pos_fmt)) * 360.0 for x in mv.codes[-1] - mv.code_a],
        )
        if bench.path_s is not None:  # the cuboid
            # the whole path inside the capture: its last set-point before the last sample
            inside = bool(m_of[-1] <= m_rows[-1])
            checks.append(Check("path_captured", inside, True, inside))
            knots = np.cumsum(np.tile(bench.sc.edge_times(), bench.sc.cycles))
            summary["edges"] = int(np.sum(knots <= bench.path_s + 1e-9))
        prog.step(f"model: the fixed arm loop from the release; max theta err {th:.4g} deg, iq {iq:.4g} A")
        for k, val, unit in (("theta_err_max_deg", th, "deg"), ("iq_err_max_a", iq, "A")):
            if k in bench.limits:
                checks.append(Check(k, float(val), bench.limits[k], bool(val <= bench.limits[k]), unit))
        board_log(h, tmp, prog)
        summary["link_stats"] = {**h.stats, **t.stats}
    except BaseException as e:
        t.close()
        close()
        if isinstance(e, BenchError) or not acted:
            _discard(tmp, made)
        else:
            _keep(tmp, bench.out.with_name(bench.out.name + ".partial"))
        raise
    t.close()
    close()
    decode_bus_log(tmp, summary, bench.node)
    ok = all(x.ok for x in checks)
    summary["checks"] = [dataclasses.asdict(x) for x in checks]
    summary["result"] = "pass" if ok else "fail"
    (tmp / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2) + "\n", encoding="utf-8")
    _keep(tmp, bench.out)
    prog.step(f"wrote {bench.out}/")
    print(f"bench {bench.name}: {'PASS' if ok else 'FAIL'}")
    for x in checks:
        print(x.line())
    return 0 if ok else 1


__all__ = ["SCHEMA", "ArmBench", "BoardTimeout", "is_arm_bench", "load_arm_bench", "run_arm_bench"]
