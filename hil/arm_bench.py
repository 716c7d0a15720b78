"""``hilkit board run ARM_BENCH.toml``: the manipulator's bench run -- a board of a system
spec's axes (``hilkit board emulate --spec paper_manipulator.toml``, or the bench's six-axis
board) moves the arm along part of the cuboid's first edge, and the board's captures of every
axis are compared with the bit-true model's replay (``firmware_model.sim.arm_loop.run_arm``,
fixed) within the bench limits, as the one-axis bench (:mod:`hil.bench`) compares its step.

A bench file with an ``[arm]`` section is an arm bench (:func:`is_arm_bench`); its sections and
keys are :data:`SCHEMA` (unknown ones refused, every value checked, ``FILE: KEY: reason``).

The run, in order: identify (the board must run the system's build with its axes) -> write and
read back each axis's parameter set (its joint's) -> check that the arm rests at the path's
first vertex A (every axis's position within ``[arm] rest_tol_deg`` of A's) -> start every axis
holding A with its gravity torque (``motion_start`` with ``hold``: the brakes release once all
move) -> hold ``settle_s`` of board time -> arm a capture of theta, theta_ref and iq_ref of
every axis, triggered by axis 0's theta_ref leaving A -> a set-point (``motion_set``) of every
axis to the joint angles of the point ``fraction`` along the edge A -> B -> read the capture
out -> set-points back to A, hold, stop (the brakes hold the arm there) -> the model's replay:
``run_arm`` from rest at A, held as long as the board held it (from the last motion start to
the trigger, in position periods), then the step -> per axis theta (motor degrees) and
iq_ref (A) compared (``firmware_model.analysis.compare``, t = 0 at the trigger) -> limits.

Every axis starts in one request (``motion_start_axes``: the brakes release in the next period,
and every axis's position loop runs in one phase, as in ``run_arm``), and its set-points go in
one request (``motion_set_axes``: the board steps every axis in one period).  The model's path
steps at a position period; the board's set-point lands at a velocity period: when that is not
the first of a position period, the board's theta_ref shows the step one sample before the
position loop takes it (the model's theta_ref one sample later: not compared).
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

from . import bench_file, protocol
from .bench import Check, _discard, _first_missing, _keep, _Progress, _wait_board_time, open_logged
from .bench_file import BOOL, DURATION, NAME, BenchError, Key, OneOf, in_domain, read_toml
from .host import CONTROLLERS, BoardTimeout

if TYPE_CHECKING:
    from firmware_model.sim.arm_loop import ArmRun
    from firmware_model.sim.trajectory import CuboidScenario
    from firmware_model.spec.system import System

#: the channels captured of every axis
ARM_CHANNELS = ("theta", "theta_ref", "iq_ref")

SCHEMA: dict[str, dict[str, Key]] = {
    "bench": {
        "name": Key(NAME, None, meaning="names the run (default: the file's stem)"),
        "out": Key(NAME, None, meaning="output folder (default: bench-out/NAME)"),
        "spec": Key(NAME, required=True, meaning="the system spec (a [system] section: its axes, its build)"),
    },
    "board": bench_file.SCHEMA["board"],  # the link as a bench file names it
    "arm": {
        "fraction": Key(
            Real(gt=0, le=1), required=True, meaning="how far along the first edge (A -> B) the tool steps"
        ),
        "controller": Key(OneOf(tuple(CONTROLLERS)), "rcsmc", meaning="every axis's velocity controller"),
        "settle_s": Key(Real(gt=0, le=10), 0.005, meaning="board time held at A after the brakes release"),
        "duration_s": Key(DURATION, 0.01, meaning="captured after the step"),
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
    fraction: float
    controller: str
    settle_s: float
    duration_s: float
    rest_tol_deg: float
    pre: int
    wait_s: float
    limits: dict

    @property
    def axes(self) -> int:
        return self.system.axes


def load_arm_bench(path: str | Path, out: str | Path | None = None) -> ArmBench:
    """Read and check an arm bench file (:class:`~hil.bench_file.BenchError` naming the key)."""
    from firmware_model.sim import trajectory
    from firmware_model.spec.schema import SpecError
    from firmware_model.spec.system import load_system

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
    for s, keys in SCHEMA.items():
        for k, key in keys.items():
            if f"{s}.{k}" not in v:
                if key.required:
                    raise BenchError(f, f"{s}.{k}", "missing key")
                v[f"{s}.{k}"] = key.default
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
        fraction=float(v["arm.fraction"]),
        controller=v["arm.controller"],
        settle_s=float(v["arm.settle_s"]),
        duration_s=float(v["arm.duration_s"]),
        rest_tol_deg=float(v["arm.rest_tol_deg"]),
        pre=int(v["capture.pre"]),
        wait_s=float(v["capture.wait_s"]),
        limits=limits,
    )


@dataclass
class ArmMove:
    """What the board is sent and the model replays: codes per axis at A and at the target T."""

    run: ArmRun  # at A
    q_a: np.ndarray  # joint angles (rad) at A and at T
    q_t: np.ndarray
    x_t: np.ndarray  # the tool at T (m)
    code_a: np.ndarray  # position codes (the FPGAs' frame: turn0 of A)
    code_t: np.ndarray
    hold: np.ndarray  # iq_ref codes of the gravity hold at A


def arm_move(bench: ArmBench) -> ArmMove:
    """A, T (``fraction`` along A -> B, the tool's orientation kept: IK from A) and their codes."""
    from firmware_model.mc_fix import to_code
    from firmware_model.sim import arm_loop
    from firmware_model.sim.trajectory import IK_TOL

    system, sc = bench.system, bench.sc
    r = arm_loop.loop_rates(system.drive)
    run = arm_loop.arm_run(system, sc, 1.0 / r["position_loop_hz"])
    a, b = sc.order[0], sc.order[1]
    x_t = sc.vertices[a] + bench.fraction * (sc.vertices[b] - sc.vertices[a])
    q_a = run.path.q[0]
    q_t, ok, _ = run.plant.arm.ik(x_t, sc.tool_rot, q_a, tol=IK_TOL, iters=200)
    if not ok:
        raise BenchError(bench.path, "arm.fraction", f"the point {bench.fraction:g} along {a} -> {b} is out of reach")
    p0 = run.params[0]
    pos_fmt, iq_fmt = p0.signals["position"].fmt, p0.signals["iq_ref"].fmt
    gear = run.plant.gear
    code_a = to_code(q_a * gear / (2 * math.pi) - run.turn0, pos_fmt)
    code_t = to_code(q_t * gear / (2 * math.pi) - run.turn0, pos_fmt)
    hold = to_code(run.hold_a / np.array([p.derived.i_base_a for p in run.params]), iq_fmt)
    return ArmMove(run, q_a, np.asarray(q_t), x_t, np.asarray(code_a), np.asarray(code_t), np.asarray(hold))


def model_replay(bench: ArmBench, mv: ArmMove, hold_periods: int, n_after: int):
    """``run_arm`` (fixed) from rest at A, held ``hold_periods`` position periods, then the step to
    T, ``n_after`` velocity periods on; every velocity period recorded."""
    from firmware_model.sim import arm_loop
    from firmware_model.sim.trajectory import JointPath

    r = mv.run.rates
    vel_per_pos = r["velocity_loop_hz"] // r["position_loop_hz"]
    n_pos = hold_periods + -(-n_after // vel_per_pos) + 1
    q = np.repeat(mv.q_a[None, :], n_pos, axis=0)
    q[hold_periods:] = mv.q_t
    x = np.repeat(bench.sc.vertices[bench.sc.order[0]][None, :], n_pos, axis=0)
    x[hold_periods:] = mv.x_t
    t = np.arange(n_pos) / r["position_loop_hz"]
    path = JointPath(t, q, np.zeros_like(q), x, np.zeros_like(x))
    vel_div = r["pwm_hz"] // r["velocity_loop_hz"]
    return arm_loop.run_arm(
        bench.system,
        bench.sc,
        bench.controller,
        "fixed",
        n_pos / r["position_loop_hz"],
        plant=mv.run.plant,
        path=path,
        record_div=vel_div,
    )


def _si(params, name: str, code: np.ndarray) -> np.ndarray:
    """Codes of a position (-> motor degrees) or iq_ref (-> A) word in ``params``' formats."""
    fmt = params.signals["position" if name.startswith("theta") else "iq_ref"].fmt
    v = code.astype(float) * float(fmt.lsb)
    return v * 360.0 if name.startswith("theta") else v * params.spec["base"]["current_a"]


def compared_traces(bench: ArmBench, mv: ArmMove, cap, model, k_step_model: int):
    """The board's capture and the model's replay as two traces of the same names (theta_j{k},
    theta_ref_j{k} in motor degrees, iq_ref_j{k} in A), t = 0 at the trigger / the model's step."""
    from firmware_model.sim.trace import Trace

    params = mv.run.params
    hz = cap.sample_hz
    tb = (np.arange(cap.words.shape[0]) - cap.pre_trigger) / hz
    sig_b, sig_m, units = {}, {}, {}
    nm = len(model.t)
    tm = (np.arange(nm) - k_step_model) / hz
    for k, ch in enumerate(cap.channels):
        c, axis = protocol.channel_axis(ch)
        key = f"{c.name}_j{axis + 1}"
        sig_b[key] = _si(params[axis], c.name, cap.words[:, k].astype(np.int64) << c.shift)
        # the model's word as the board keeps it (code >> shift, floor): compared at its resolution
        kept = np.asarray(model[f"dsp.{c.name}_j{axis + 1}"], np.int64) >> c.shift << c.shift
        sig_m[key] = _si(params[axis], c.name, kept)
        units[key] = "deg" if c.name.startswith("theta") else "A"
    meta = {"bench": str(bench.path), "controller": bench.controller}
    return Trace(tb, sig_b, dict(units), {**meta, "source": "hil arm board"}), Trace(
        tm, sig_m, dict(units), {**meta, "source": "model: arm_loop.run_arm (fixed)"}
    )


def _start_all(h, bench: ArmBench, codes: np.ndarray, hold: np.ndarray) -> None:
    h.start_axes("position", codes[: bench.axes], bench.controller, hold[: bench.axes])  # one period, as run_arm


def _set_all(h, bench: ArmBench, codes: np.ndarray) -> None:
    h.set_points(codes[: bench.axes])  # every axis in the same period, as the model steps them


def run_arm_bench(bench: ArmBench, quiet: bool = False) -> int:
    """The arm bench run (module doc); 0 every limit holds, 1 one failed; link and board errors
    raise after the output so far was kept in ``OUT.partial``."""
    from firmware_model.analysis.compare import _jsonable, compare
    from firmware_model.analysis.report import write_report
    from firmware_model.build import build_hash32
    from firmware_model.build.axes import system_build
    from firmware_model.mc_fix import to_real

    prog = _Progress(6, quiet)
    parent = bench.out.absolute().parent
    made = _first_missing(parent)
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{bench.out.name}.", suffix=".running", dir=parent))
    summary: dict = {"bench": str(bench.path), "name": bench.name, "link": bench.link, "fraction": bench.fraction}
    checks: list[Check] = []
    t, close, h, summary["bus_log"] = open_logged(bench, tmp)
    acted = False
    try:
        sb = system_build(bench.system)
        ident = h.identify()
        prog.step(f"{bench.link}: {ident['n_axes']} axes, build hash {ident['build_hash32']:#010x}")
        if ident["n_axes"] != bench.axes or ident["build_hash32"] != sb.build_hash32:
            raise BenchError(
                bench.path,
                "bench.spec",
                f"the board runs {ident['n_axes']} axes of build {ident['build_hash32']:#010x}, the system "
                f"{bench.axes} of {sb.build_hash32:#010x}",
            )
        n_ch = len(ARM_CHANNELS) * bench.axes
        n_samples = bench.pre + round(bench.duration_s * ident["sample_hz"])
        if n_samples * n_ch > ident["ring_words"]:
            raise BenchError(
                bench.path,
                "arm.duration_s",
                f"{n_samples} samples x {n_ch} channels do not fit the board's ring of {ident['ring_words']} words",
            )
        mv = arm_move(bench)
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
        acted = True
        for a, p in enumerate(sb.axes):
            h.write_param_set(p, axis=a)
            hsh, codes = h.read_params(axis=a)
            if hsh != build_hash32(p) or codes != [c.code for c in p.coefs.values()]:
                checks.append(Check(f"parameters axis {a}", False, True, False))
        prog.step(f"wrote and read back the parameter sets of {bench.axes} axes")
        _start_all(h, bench, mv.code_a, mv.hold)
        t_release = max(e["t_us"] for e in h.read_log() if e["name"] == "motion_start")
        _wait_board_time(h, bench.settle_s, timeout_s=bench.wait_s)
        chans = [f"{c}@{a}" if a else c for a in range(bench.axes) for c in ARM_CHANNELS]
        d0 = int(mv.code_t[0] - mv.code_a[0])
        level = int(mv.code_a[0] + d0 // 2)
        h.arm(chans, "theta_ref", level, "rising" if d0 > 0 else "falling", bench.pre, n_samples)
        _wait_board_time(h, (bench.pre + 2) / ident["sample_hz"], timeout_s=bench.wait_s)
        _set_all(h, bench, mv.code_t)
        prog.step(
            f"held A {bench.settle_s * 1e3:g} ms, step {bench.fraction:g} along {bench.sc.order[0]} -> "
            f"{bench.sc.order[1]} ({bench.controller}): motor steps "
            + ", ".join(f"{(x * float(pos_fmt.lsb) * 360):.1f}" for x in mv.code_t - mv.code_a)
            + " deg"
        )
        complete = False
        try:
            st = h.wait_capture(bench.wait_s)
            t0 = time.monotonic()
            cap = h.read_capture(st)
            complete = cap.words.shape == (n_samples, n_ch)
            prog.say(f"  read out {st['n_bytes']} bytes in {time.monotonic() - t0:.3f} s, CRC-32 {cap.crc32:#010x} ok")
        finally:
            _set_all(h, bench, mv.code_a)  # back to A, then the brakes
            _wait_board_time(h, bench.settle_s, timeout_s=bench.wait_s)
            for a in range(bench.axes):
                h.stop(axis=a)
            prog.say("  back at A, every axis stopped (the brakes hold the arm)")
        checks.append(Check("readout_complete", complete, True, complete))
        # the model held A as long as the board: last motion start -> trigger, in position periods
        r = mv.run.rates
        vel_per_pos = r["velocity_loop_hz"] // r["position_loop_hz"]
        held = (st["trigger_t_us"] - t_release) * ident["sample_hz"] / 1e6
        k_step = round(held)  # the board's step period from its start (the model's time axis)
        hold_periods = max(1, -(-k_step // vel_per_pos))  # the position loop takes it there
        model = model_replay(bench, mv, hold_periods, n_samples)
        board_tr, model_tr = compared_traces(bench, mv, cap, model, k_step)
        for tr, nm in ((board_tr, "board"), (model_tr, "model")):
            tr.save(tmp / f"{nm}.npz")
            tr.save(tmp / f"{nm}.csv")
        signals = [f"{c}_j{a + 1}" for a in range(bench.axes) for c in ("theta", "iq_ref")]
        res = compare(model_tr, board_tr, signals=signals, delay=0.0)
        write_report(res, tmp, "model (run_arm, fixed)", "board")
        mt = res.metrics
        th = max(mt[f"theta_j{a + 1}"].max_abs_err for a in range(bench.axes))
        iq = max(mt[f"iq_ref_j{a + 1}"].max_abs_err for a in range(bench.axes))
        summary.update(
            identify=ident,
            held_periods=held,
            model_hold_position_periods=hold_periods,
            compare={n: {"max_abs_err": x.max_abs_err, "rms_err": x.rms_err, "unit": x.unit} for n, x in mt.items()},
            step_deg=[float(to_real(int(x), pos_fmt)) * 360.0 for x in mv.code_t - mv.code_a],
        )
        prog.step(
            f"model: run_arm fixed (held {hold_periods} position periods); max theta err {th:.4g} deg, iq {iq:.4g} A"
        )
        for k, val, unit in (("theta_err_max_deg", th, "deg"), ("iq_err_max_a", iq, "A")):
            if k in bench.limits:
                checks.append(Check(k, float(val), bench.limits[k], bool(val <= bench.limits[k]), unit))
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
