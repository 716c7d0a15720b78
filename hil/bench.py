"""``hilkit board run BENCH.toml``: one bench run, flash to report, from a bench file
(:mod:`hil.bench_file`: its schema and checks).

The run: open the link (every byte or frame logged, :mod:`hil.logged`) -> identify -> flash the
image unless the board already runs it or has it committed -> write and read back the spec's
parameter set (refused on a build-hash mismatch) -> park the rotor (hold 0 rpm, stop) -> arm a
capture triggered by the step (or, ``xcp_a2l`` set, start an XCP DAQ recording of the same
channels) -> start the step -> read the capture out (stop the DAQ) -> simulate the same step
with the bench's model of the board (the bit-true DSP on the plant the bench file names: [model] plant) ->
:func:`firmware_model.analysis.compare.compare` (model = A, board = B) and its report -> limits.

Exit codes: 0 every limit holds; 1 a limit (or the parameter check) failed; 2 bad bench file
(``hilkit: bench error: FILE: KEY: reason``, found before anything is written or the board is asked
to change anything -- at most identify and status were read); 3 link or board error (the board
may have acted; the output so far is kept in ``OUT.partial``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from firmware_model.analysis.experiments import step_response
from firmware_model.build import build_hash32
from firmware_model.mc_fix import to_real

from . import flash, protocol
from .bench_file import MODEL_NAMES, Bench, BenchError, check_board, target_code
from .host import Board, BoardError, BoardTimeout, Capture, HashMismatch, capture_to_trace, channels_to_trace
from .logged import ByteLog, LoggedCanTransport, LoggedRs485Transport

if TYPE_CHECKING:
    from firmware_model.sim.trace import Trace

    from .transport import Transport

# --- what the run computes and how it waits ------------------------------------------------


@dataclass
class Check:
    name: str
    value: object
    limit: object
    ok: bool
    unit: str = ""

    def line(self) -> str:
        v = f"{self.value:.4g}" if isinstance(self.value, float) else str(self.value)
        lim = (
            f"<= {self.limit:g}"
            if isinstance(self.limit, (int, float)) and not isinstance(self.limit, bool)
            else f"== {self.limit}"
        )
        return f"  {'PASS' if self.ok else 'FAIL'}  {self.name:20s} {v:>10s} {self.unit:4s} (limit {lim})"


def board_compare_trace(tr, bench: Bench, theta0_turns: float = 0.0):
    """The board trace in the model's names and units (omega_ref -> w_ref; theta in degrees
    relative to where the step started)."""
    from firmware_model.sim.trace import Trace

    sig, units = {}, {}
    for c, m in MODEL_NAMES.items():
        if c in tr:
            v = np.asarray(tr[c], float)
            if c == "theta":
                v, units[m] = (v - theta0_turns) * 360.0, "deg"
            else:
                units[m] = tr.units[c]
            sig[m] = v
    return Trace(tr.t, sig, units, {**tr.meta, "source": "hil board (bench run)"})


def _ideal_plant_states(bench: Bench, target_code: int, n: int) -> list[dict[str, np.ndarray]]:
    """The loop state after each of the first ``n`` velocity steps: the bit-true DSP on the
    emulated board's own ideal-current plant (hil.emulator.IdealCurrentPlant), in the board's
    order -- measure, step the firmware, hold its iq_ref over the period."""
    from firmware_model.sim.firmware import DspFirmwareModel

    from .emulator import IdealCurrentPlant

    p = bench.params
    dsp, plant = DspFirmwareModel(p), IdealCurrentPlant(p)
    dsp.motion_start(bench.mode, bench.controller, target_code)
    out = []
    for _ in range(n):
        th, w = plant.measure()
        iq = dsp.control_step(th, w, plant.i_q())
        out.append(dsp.loop_state())
        plant.step(int(iq[0]))
    return out


def _fpga_plant_states(bench: Bench, target_code: int, n: int) -> list[dict[str, np.ndarray]]:
    """The same from the simulator's fixed mode (the bit-true DSP and FPGA, the float motor and
    inverter): the loop that hil.emulator.FpgaPlant runs behind the board's firmware."""
    from firmware_model.sim import modes
    from firmware_model.sim.scenario import Profile, Scenario

    p = bench.params
    if bench.mode == "velocity":
        ref = float(to_real(target_code, p.signals["omega"].fmt)) * p.spec["base"]["speed_rpm"]  # rpm
    else:
        ref = float(to_real(target_code, p.signals["position"].fmt)) * 360.0  # degrees
    empty = Profile(np.zeros(0), np.zeros(0), "step")
    rates = p.spec["rates"]
    vel_div = rates["pwm_hz"] // rates["velocity_loop_hz"]
    sc = Scenario(
        name=f"bench {bench.name}",
        path=str(bench.path),
        duration_s=n / bench.sample_hz,
        controller=bench.controller,
        kind=bench.mode,
        reference=Profile(np.array([0.0]), np.array([ref]), "step"),
        load=empty,
        noise_std_rpm=0.0,
        noise_bandwidth_hz=1000.0,
        noise_seed=1,
        rs_scale=1.0,
        j_scale=1.0,
        b_scale=1.0,
    )
    tr = modes.run(p.spec, sc, bench.controller, mode="fixed", params=p)
    # the DSP's words after velocity step k: PWM period k * vel_div's row
    return [{name: tr[f"dsp.{name}"][k * vel_div : k * vel_div + 1] for name in _STATE_OF.values()} for k in range(n)]


#: the bench's model of each board plant (bench file [model] plant)
MODEL_PLANTS = {"ideal": _ideal_plant_states, "fpga": _fpga_plant_states}
#: capture channel -> the loop-state word it records (mc_fw_channel_code)
_STATE_OF = {c: c.replace("eso_", "eso.") for c in protocol.PROTO.channels}


def model_trace(bench: Bench, target_code: int):
    """The same step in the bench's model of the board (:data:`MODEL_PLANTS`, ``[model] plant``):
    the bit-true DSP from rest, the step at t = 0 with the board's quantised target, sampled as
    the board's capture samples it (every ``decimation``-th step, each channel's low ``shift``
    bits dropped) and scaled by the same code (host.capture_to_trace), so a board that runs
    this plant compares equal (with decimation 1: above it the board's trigger sample may be
    any of the step's first ``decimation`` periods, which the host does not learn)."""
    p = bench.params
    n = bench.post * bench.decimation
    states = MODEL_PLANTS[bench.plant](bench, target_code, n)[:: bench.decimation]
    chans = list(MODEL_NAMES)
    words = np.array(
        [[int(s[_STATE_OF[ch]][0]) >> protocol.channel_axis(ch)[0].shift for ch in chans] for s in states], np.int64
    )
    cap = Capture(
        chans, np.clip(words, -(2**31), 2**31 - 1).astype(np.int32), 0, bench.decimation, bench.sample_hz, 0, 0
    )
    tr = board_compare_trace(capture_to_trace(cap, p), bench)
    tr.meta.update(
        {"source": f"model: the bit-true DSP on the {bench.plant} plant (hil.bench.MODEL_PLANTS)", "plant": bench.plant}
    )
    return tr


class _Progress:
    def __init__(self, n: int, quiet: bool):
        self.k, self.n, self.quiet = 0, n, quiet
        self.t0 = time.monotonic()

    def step(self, text: str) -> None:
        self.k += 1
        self.say(f"[{self.k}/{self.n}] {text}")

    def say(self, text: str) -> None:
        if not self.quiet:
            print(f"{time.monotonic() - self.t0:7.2f} s  {text}", flush=True)


def _park(h, bench: Bench, timeout_s: float = 10.0) -> float:
    """Hold 0 rpm until the rotor rests (|omega| < 0.5 rpm, five polls in a row), then stop:
    the model starts from rest, and the trigger needs omega_ref = 0 before the step.  Returns
    the last |omega| in rpm."""
    h.start("velocity", 0, bench.controller)
    base = bench.params.spec["base"]["speed_rpm"] * float(to_real(1, bench.params.signals["omega"].fmt))
    deadline, calm, w = time.monotonic() + timeout_s, 0, math.inf
    while time.monotonic() < deadline and calm < 5:
        w = abs(h.status()["omega"]) * base
        calm = calm + 1 if w < 0.5 else 0
        time.sleep(0.005)
    h.stop()
    return w


def _wait_board_time(h, seconds: float, timeout_s: float = 10.0) -> None:
    """Wait until ``seconds`` of the board's own time have passed (its clock, not ours: an
    emulated board may run slower than wall time)."""
    t_end = h.status()["t_us"] + seconds * 1e6
    deadline = time.monotonic() + timeout_s
    while h.status()["t_us"] < t_end:
        if time.monotonic() > deadline:
            raise BoardTimeout(f"the board's clock did not advance {seconds:g} s in {timeout_s:g} s")
        time.sleep(min(0.005, seconds / 4))


# --- the run: one context, a list of steps ---------------------------------------------------


@dataclass
class _Run:
    """What the steps of one run share: set up by :func:`run`, filled in step by step."""

    bench: Bench
    prog: _Progress
    force_flash: bool
    tmp: Path  # the staging folder: becomes OUT, or OUT.partial
    made: Path | None  # the outermost folder made for it (removed again by a discard)
    summary: dict
    checks: list[Check] = field(default_factory=list)
    t: Transport | None = None  # the logged link
    close_log: Callable[[], None] | None = None
    h: Board | None = None  # None: nothing was sent yet
    error: str | None = None  # set by a step that ends the run early (failed)
    step_code: int = 0  # the step's reference code (position: relative to where the rotor rests)
    code: int = 0  # the code the board was sent (position: absolute)
    theta0: int = 0  # where the rotor rested (position code)
    cap: Capture | None = None
    xcp: Any = None  # the XCP session (hil.xcp_host.XcpBoard) of a run measuring over DAQ
    daq: Any = None  # its DaqRecording
    daq_codes: dict | None = None  # channel -> codes, pre samples before the step's
    # traces: the capture in the board's names, it in the model's names and units, and the model's
    board: Trace | None = None
    compared: Trace | None = None
    model: Trace | None = None
    metrics: dict = field(default_factory=dict)  # the comparison's, per signal
    response: tuple = ()  # the board's (overshoot %, settling s)

    @property
    def host(self) -> Board:
        """``h`` in the steps after :func:`_open_link` (which sets it, or raises)."""
        assert self.h is not None, "the link is not open"
        return self.h

    def check_ident(self, ident: dict) -> None:
        """What the board runs after a reset into a flashed image must still fit the bench file
        (:func:`_reset_into`; an arm bench checks its axes and build)."""
        check_board(self.bench, ident)

    def end(self, error: str, *checks: Check) -> None:
        """End the run early as failed (exit 1): ``error`` in its summary, ``checks`` with the others."""
        self.checks += checks
        self.error = error


def open_logged(b, folder: Path) -> tuple[Transport, Callable[[], None], Board, str]:
    """The link of bench ``b`` (its ``link``, ``node``, ``bus_log``, ``baudrate``,
    ``rs485_mode``, ``timeout_s``, ``retries``), its every byte (RS485) or frame (CAN) logged
    into ``folder``: (transport, closing the log, the host, the log's file name)."""
    import can

    kind, _, chan = b.link.partition(":")
    t: Transport
    if kind == "can":
        logger = can.Logger(str(folder / f"bus-can.{b.bus_log}"))
        close, name = logger.stop, f"bus-can.{b.bus_log}"
        t = LoggedCanTransport(chan, logger, node=b.node)
    else:
        bytelog = ByteLog(folder / "bus-rs485.log", b.link)
        close, name = bytelog.close, "bus-rs485.log"
        t = LoggedRs485Transport(chan, bytelog, baudrate=b.baudrate, rs485=b.rs485_mode)
    return t, close, Board(t, node=b.node, timeout=b.timeout_s, retries=b.retries), name


def _open_link(c: _Run) -> None:
    """The link, its every byte (RS485) or frame (CAN) logged into the run's folder."""
    c.t, c.close_log, c.h, c.summary["bus_log"] = open_logged(c.bench, c.tmp)


def _identify(c: _Run) -> None:
    """Identify, then what only the board can refuse, before it is asked to change anything
    (identify and status only read)."""
    b, h = c.bench, c.host
    ident = h.identify()
    check_board(b, ident, h.status()["theta"] if b.mode == "position" else None)
    c.prog.step(
        f"{b.link} node {b.node}: firmware {ident['fw_major']}.{ident['fw_minor']}.{ident['fw_patch']}, "
        f"spec hash {ident['spec_hash32']:#010x}, build hash {ident['build_hash32']:#010x} "
        f"(round trip {h.last_rtt_s * 1e3:.2f} ms)"
    )
    c.summary["identify"] = ident


def _flash_image(c: _Run) -> None:
    c.summary["flash"] = flash_step(c)


def _write_params(c: _Run) -> None:
    """The spec's parameter set; the board refuses it on a build-hash mismatch."""
    params = c.bench.params
    if not c.bench.params_write:
        c.prog.step("parameters: check only (params.write = false)")
        return
    try:
        n = c.host.write_param_set(params)
    except HashMismatch as e:
        c.prog.step(f"parameter write refused: {e}")
        c.end(f"parameters: {e}", Check("parameters", False, True, False))
        return
    c.prog.step(f"wrote {n} parameters (build hash {build_hash32(params):#010x})")


def _read_back_params(c: _Run) -> None:
    params = c.bench.params
    hsh, codes = c.host.read_params()
    want = [x.code for x in params.coefs.values()]
    bad = [x.name for x, code in zip(params.coefs.values(), codes) if code != x.code]
    same = hsh == build_hash32(params) and codes == want
    c.summary["params"] = {"board_hash": f"{hsh:#010x}", "equal": same, "different": bad}
    c.prog.say(f"  read back: board build hash {hsh:#010x}, {'equal' if same else f'DIFFERENT: {bad}'}")
    if not same:
        c.end(
            f"parameters differ from the spec's ({len(bad)} codes, hash {hsh:#010x})",
            Check("parameters", False, True, False),
        )


def _start_step(c: _Run) -> None:
    """Park the rotor, arm a capture the step triggers, start the step."""
    b, h = c.bench, c.host
    w_rest = _park(h, b)
    c.theta0 = h.status()["theta"]
    c.step_code = target_code(b.params, b.mode, b.target)
    c.code = c.step_code + (c.theta0 if b.mode == "position" else 0)
    sign = 1 if b.target > 0 else -1
    level = c.code // 2 if b.mode == "velocity" else sign  # omega_ref: half the step, or its first code
    if b.xcp_a2l is not None:
        n = _start_daq(c)
        if c.error is not None:
            return
    else:
        n = h.arm(
            b.channels,
            trigger="omega_ref",
            level_code=level,
            edge="rising" if sign > 0 else "falling",
            pre_trigger=b.pre,
            length=b.samples,
            decimation=b.decimation,
        )  # fits the board's ring: check_board
    history_s = (b.pre + 2) * b.decimation / b.sample_hz  # the pre-trigger history
    _wait_board_time(h, history_s, timeout_s=10.0 + 2.0 * history_s)
    h.start(b.mode, c.code, b.controller)
    c.prog.step(
        f"{b.mode} step to {b.target:g} {'rpm' if b.mode == 'velocity' else 'turn'} "
        f"({b.controller}, rotor at rest: {w_rest:.2g} rpm); {'XCP DAQ of' if c.daq else 'capture'} {n} samples x "
        f"{len(b.channels)} channels ({', '.join(b.channels)})"
    )


def _start_daq(c: _Run) -> int:
    """An XCP session on the bench's link (CAN, or SxI on RS485 beside the bench protocol; the
    A2L's EPK checked) and a DAQ list of the channels' A2L MEASUREMENTs at the velocity-loop
    event, every ``decimation``-th period, from now on: DAQ has no trigger, the step is found in
    the samples (:func:`_read_out_daq`)."""
    from .xcp_host import DaqRecording, EpkMismatch, XcpBoard, channel_measurement

    b = c.bench
    assert b.xcp_a2l is not None
    # on RS485 XCP on SxI shares the bench protocol's port, as the board shares the link; on CAN
    # pyxcp's frames join the run's bus log
    xb = XcpBoard(b.link, b.xcp_a2l, node=b.node, timeout=b.timeout_s, shared=c.t)
    try:
        c.xcp = xb.__enter__()
    except EpkMismatch as e:
        c.end(f"xcp: {e}", Check("xcp_epk", False, True, False))
        return 0
    names = [channel_measurement(xb.meas, ch) for ch in b.channels]
    assert None not in names  # board run --protocol xcp checked the A2L against the channels
    c.daq = DaqRecording(xb, [n for n in names if n is not None], prescaler=b.decimation)
    c.daq.start()
    c.summary["measured"] = "xcp daq"
    return b.samples


def _read_out(c: _Run) -> None:
    """Wait for the capture and read it out (CRC-32 checked); the motion stops in any case."""
    if c.daq is not None:
        _read_out_daq(c)
        return
    b, h = c.bench, c.host
    complete, why = False, ""
    try:
        st = h.wait_capture(b.wait_s)
        t0 = time.monotonic()
        c.cap = h.read_capture(st)
        dt = time.monotonic() - t0
        complete = c.cap.words.shape == (b.samples, len(b.channels))
        why = "" if complete else f"{c.cap.words.shape[0]} of {b.samples} samples"
        c.prog.say(f"  read out {st['n_bytes']} bytes in {dt:.3f} s, CRC-32 {c.cap.crc32:#010x} ok")
    except (BoardError, BoardTimeout) as e:
        why = str(e)
        c.prog.say(f"  read-out failed: {e}")
    finally:
        h.stop()
    c.summary["readout"] = {"complete": complete, "reason": why}
    if b.limits.get("readout_complete", True) or not complete:
        c.checks.append(Check("readout_complete", complete, True, complete))
    if c.cap is None:
        c.end(f"capture: {why}")


def _read_out_daq(c: _Run) -> None:
    """Wait for the step's samples, stop the DAQ and the motion; the recording cut to ``pre``
    samples before the step's first (omega_ref no longer 0) and ``post`` from it, complete when
    no DTO was dropped and the DTO CTR steps by the prescaler throughout."""
    b, h = c.bench, c.host
    try:
        _wait_board_time(h, (b.post + 2) * b.decimation / b.sample_hz, timeout_s=b.wait_s)
        c.daq.stop()
    finally:
        h.stop()
    time.sleep(0.05)  # the last DTOs on their way to pyxcp's queue
    got, dropped = c.daq.samples()
    lost = c.daq.losses()  # against the slave's count of DTOs sent (None: the A2L has no count)
    ref = b.channels.index("omega_ref")
    steps = [k for k, g in enumerate(got) if g.codes[ref] != 0]
    k0 = steps[0] - b.pre if steps else -1
    window = got[k0 : k0 + b.samples] if k0 >= 0 else []
    ctr = np.array([g.ctr for g in window], dtype=np.int64)
    gaps = int(np.count_nonzero(np.diff(ctr) % 256 != b.decimation % 256))
    complete = len(window) == b.samples and gaps == 0 and dropped == 0 and not lost["dtos_lost"]
    why = (
        ""
        if complete
        else f"{len(window)} of {b.samples} samples around the step, {gaps} counter gaps, {dropped} DTOs dropped, "
        f"{lost['dtos_lost']} lost on the link"
    )
    c.prog.say(
        f"  DAQ: {len(got)} samples received, {dropped} DTOs dropped, {lost['dtos_lost']} lost on the link, "
        f"{gaps} counter gaps in the window"
    )
    c.summary["readout"] = {
        "complete": complete,
        "reason": why,
        "daq_samples": len(got),
        "dtos_dropped": dropped,
        "dtos_sent": lost["dtos_sent"],
        "dtos_lost": lost["dtos_lost"],
        "dtos_copied": lost["dtos_copied"],
    }
    if b.limits.get("readout_complete", True) or not complete:
        c.checks.append(Check("readout_complete", complete, True, complete))
    if not complete:
        c.end(f"daq: {why}")
        return
    c.daq_codes = {ch: np.array([g.codes[i] for g in window], dtype=np.int64) for i, ch in enumerate(b.channels)}


def _board_trace(c: _Run) -> None:
    """The capture (or the DAQ recording) as a trace, t = 0 at the step sample on both traces:
    board.npz, board.csv, board.mf4."""
    b = c.bench
    meta = {"link": b.link, "bench": str(b.path), "mode": b.mode, "controller": b.controller, "target_code": c.code}
    if c.daq_codes is not None:
        t = (np.arange(b.samples) - b.pre) * b.decimation / b.sample_hz
        meta = {"source": "xcp daq", "pre_trigger": b.pre, "decimation": b.decimation, "sample_hz": b.sample_hz, **meta}
        tr = channels_to_trace(t, c.daq_codes, b.params, meta)
    else:
        assert c.cap is not None  # else _read_out ended the run
        tr = capture_to_trace(c.cap, b.params, meta)
    k_step = int(np.flatnonzero(np.asarray(tr["omega_ref"]) != 0)[0]) if np.any(tr["omega_ref"] != 0) else -1
    if k_step != b.pre:
        c.prog.say(f"  note: the step is at sample {k_step}, not the trigger sample {b.pre}")
        if k_step >= 0:
            tr.t = tr.t - tr.t[k_step]
    tr.save(c.tmp / "board.npz")
    tr.save(c.tmp / "board.csv")
    tr.save(c.tmp / "board.mf4")
    c.board = tr


def _compare(c: _Run) -> None:
    """The same step in the model (model.npz, model.csv, model.mf4), compared with the board's (report)."""
    from firmware_model.analysis.compare import compare
    from firmware_model.analysis.report import write_report

    b = c.bench
    c.model = model_trace(b, c.step_code)
    c.model.save(c.tmp / "model.npz")
    c.model.save(c.tmp / "model.csv")
    c.model.save(c.tmp / "model.mf4")
    c.compared = board_compare_trace(c.board, b, float(to_real(c.theta0, b.params.signals["position"].fmt)))
    r = compare(c.model, c.compared, signals=b.compare_signals, delay=b.delay)
    r.a_path, r.b_path = "model.npz", "board.npz"
    write_report(r, c.tmp, f"model (bit-true DSP, {b.plant} plant)", "board")
    c.metrics = mt = r.metrics
    c.summary["compare"] = {
        n: {"max_abs_err": x.max_abs_err, "rms_err": x.rms_err, "unit": x.unit, "t_max_err_s": x.t_max_err}
        for n, x in mt.items()
    }
    c.summary["compare_delay_s"] = r.delay_s
    c.prog.step(
        f"model: bit-true DSP, {b.plant} plant; compare: "
        + ", ".join(f"{n} max {x.max_abs_err:.4g} {x.unit} (rms {x.rms_err:.3g})" for n, x in mt.items())
    )


def _settled(response: tuple[float, float]) -> tuple[float, float | None]:
    """A step response with "never settled" as None (null in summary.json, an infinite limit value)."""
    over, settle = response
    return over, (settle if math.isfinite(settle) else None)


def _step_response(c: _Run) -> None:
    """Overshoot and settling of the board's and the model's step (omega, or theta in turns)."""
    b, m = c.bench, c.model
    assert m is not None and c.compared is not None  # set by _compare
    if b.mode == "velocity":
        y, target = np.asarray(c.compared["omega"]), b.target
    else:
        y, target = (
            np.asarray(c.compared["theta"]) / 360.0,
            float(to_real(c.step_code, b.params.signals["position"].fmt)),
        )
    band = b.settling_band_pct / 100.0 * abs(target)
    c.response = over, settle = _settled(step_response(c.compared.t, y, target, band))
    m_over, m_settle = _settled(
        step_response(m.t, np.asarray(m["omega"] if b.mode == "velocity" else m["theta"] / 360.0), target, band)
    )
    c.summary["response"] = {
        "board": {"overshoot_pct": over, "settling_s": settle},
        "model": {"overshoot_pct": m_over, "settling_s": m_settle},
        "settling_band_pct": b.settling_band_pct,
    }


def _check_limits(c: _Run) -> None:
    lim, mt, (over, settle) = c.bench.limits, c.metrics, c.response
    for k, val, unit in (
        ("omega_err_max_rpm", mt.get("omega") and mt["omega"].max_abs_err, "rpm"),
        ("omega_err_rms_rpm", mt.get("omega") and mt["omega"].rms_err, "rpm"),
        ("iq_err_max_a", mt.get("iq_ref") and mt["iq_ref"].max_abs_err, "A"),
        ("overshoot_pct_max", over, "%"),
        ("settling_ms_max", None if settle is None else settle * 1e3, "ms"),
    ):
        if k in lim:
            c.checks.append(
                Check(k, math.inf if val is None else float(val), lim[k], val is not None and val <= lim[k], unit)
            )


#: the run, in order; a step that sets the context's error ends it (the output is still written)
STEPS: tuple[Callable[[_Run], None], ...] = (
    _open_link,
    _identify,
    _flash_image,
    _write_params,
    _read_back_params,
    _start_step,
    _read_out,
    _board_trace,
    _compare,
    _step_response,
    _check_limits,
)


def run(bench: Bench, quiet: bool = False, force_flash: bool = False) -> int:
    """Run ``bench`` (see the module doc); returns the exit code.  Link and board errors raise
    (:class:`~hil.host.BoardTimeout`, :class:`~hil.host.BoardError`, :class:`~hil.transport.TransportError`,
    :class:`~hil.flash.FlashError`) after the partial output was kept in ``OUT.partial``."""
    c = _stage(bench, quiet, force_flash)
    try:
        for step in STEPS:
            step(c)
            if c.error is not None:
                break
        return _finish(c)
    except BaseException as e:
        _close(c)
        # the link did not open, or a refusal after identify, before the board acted: nothing kept
        if c.h is None or isinstance(e, BenchError):
            _discard(c.tmp, c.made)
        elif c.tmp.exists():  # the board may have acted: keep what there is
            _keep(c.tmp, bench.out.with_name(bench.out.name + ".partial"))
        raise


def _stage(bench: Bench, quiet: bool, force_flash: bool) -> _Run:
    """The run's context.  The run writes into a hidden staging folder beside OUT: a refusal (even
    one found after identify) leaves the tree as it was, a link or board error keeps it as
    OUT.partial, a finished run becomes OUT."""
    prog = _Progress(6, quiet)  # identify, image, parameters, step, compare, output
    parent = bench.out.absolute().parent
    made = _first_missing(parent)
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{bench.out.name}.", suffix=".running", dir=parent))
    p = bench.params
    summary = {
        "bench": str(bench.path),
        "name": bench.name,
        "link": bench.link,
        "node": bench.node,
        "mode": bench.mode,
        "target": bench.target,
        "controller": bench.controller,
        "spec_hash32": f"{p.spec_hash32:#010x}",
        "build_hash32": f"{build_hash32(p):#010x}",
    }
    return _Run(bench, prog, force_flash, tmp, made, summary)


class FlashContext(Protocol):
    """What :func:`flash_step` reads of a run (a bench's :class:`_Run`, an arm bench's)."""

    bench: Any  # image, image_force, image_reset, flash
    prog: _Progress
    force_flash: bool

    @property
    def host(self) -> Board: ...

    def check_ident(self, ident: dict) -> None: ...


def flash_step(c: FlashContext) -> dict:
    """Flash ``bench.image`` unless the board runs it, or has it committed; then (``reset``,
    the default) restart the board into it and check that it runs it."""
    b, h, prog, img = c.bench, c.host, c.prog, c.bench.image
    if img is None:
        prog.step("image: none in the bench file, not flashed")
        return {"skipped": True, "reason": "no [image]"}
    force = c.force_flash or b.image_force
    if flash.vendor_section(b.flash, img.target):
        cmd = flash.vendor_flash(b.flash, img)
        prog.step(f"flashed {img} with {' '.join(cmd)}")
        return {"skipped": False, "tool": cmd}
    if not force:
        st = h.request("flash_status")
        if st["state"] == 3 and (st["crc32"], st["length"], st["version"]) == (img.crc32, img.length, img.version):
            note = (
                f"board has {img.version_str} (CRC-32 {img.crc32:#010x}) committed in bank "
                f"{'AB'[st['bank']]}, runs after the next reset: not flashed again"
            )
            prog.step(f"image: {note}")
            return {"skipped": True, "reason": note, **_reset_into(c, img)}
    r = flash.flash_with_resume(h, img, progress=flash.progress_line(not prog.quiet), skip_same=not force)
    if r.skipped:
        prog.step(f"image: {r.notes[-1]}")
        return {"skipped": True, "reason": r.notes[-1]}
    prog.step(
        f"flashed {img} to bank {'AB'[r.bank]}: {r.blocks_sent}/{r.blocks_total} blocks in {r.seconds:.2f} s; "
        f"committed (record seq {r.seq}), runs after the next reset"
    )
    return {
        "skipped": False,
        "bank": r.bank,
        "seq": r.seq,
        "blocks_sent": r.blocks_sent,
        "seconds": r.seconds,
        "notes": r.notes,
        **_reset_into(c, img),
    }


def _reset_into(c: FlashContext, img) -> dict:
    """Restart the board into the committed ``img`` (``[image] reset``); a board that comes
    back running another image is a :class:`~hil.flash.FlashError`."""
    if not c.bench.image_reset:
        return {"reset": False}
    ident = c.host.reset()
    if ident["image_crc32"] != img.crc32:
        raise flash.FlashError(
            f"after its reset the board runs the image of CRC-32 {ident['image_crc32']:#010x}, "
            f"not the flashed {img.version_str} ({img.crc32:#010x})"
        )
    try:  # the image now running was checked against the one before it: its sizes may differ
        c.check_ident(ident)
    except BenchError as e:
        raise flash.FlashError(
            f"the board was flashed and reset, and the image it now runs does not fit the bench "
            f"file: {e.key}: {e.reason}"
        ) from None
    c.prog.step(f"reset: the board runs {img.version_str} from bank {'AB'[ident['image_bank']]}")
    return {"reset": True, "running_bank": ident["image_bank"]}


def _first_missing(d: Path) -> Path | None:
    """The outermost folder of ``d`` (``d`` included) that does not exist yet, or None."""
    first = None
    while not d.exists():
        first, d = d, d.parent
    return first


def _discard(tmp: Path, made: Path | None) -> None:
    """Remove the staging folder and the folders the run made for it: as if it never ran."""
    shutil.rmtree(tmp, ignore_errors=True)
    d = tmp.parent
    while made is not None and d != made.parent:
        try:
            d.rmdir()  # only if empty: something else may have put files there meanwhile
        except OSError:
            break
        d = d.parent


def _keep(tmp: Path, dest: Path) -> None:
    """The staging folder becomes ``dest`` (a finished run's OUT, or OUT.partial), replacing it."""
    if dest.exists():
        shutil.rmtree(dest)
    tmp.rename(dest)


def _close(c: _Run) -> None:
    if c.xcp is not None:
        xb, c.xcp = c.xcp, None
        xb.__exit__(None, None, None)
    if c.t is not None:
        c.t.close()
    if c.close_log is not None:
        c.close_log()


def board_log(h: Board, folder: Path, prog: _Progress) -> None:
    """board-log.txt: the board's event log (its loss must not hide the result)."""
    try:
        log = h.read_log()
        (folder / "board-log.txt").write_text(
            "".join(f"{e['seq']:6d} {e['t_us'] / 1e6:12.6f} s  {e['text']}\n" for e in log), encoding="utf-8"
        )
    except Exception as e:  # noqa: BLE001 -- the log is a convenience: its loss must not hide the result
        prog.say(f"  board log not read: {e}")


def decode_bus_log(folder: Path, summary: dict, node: int) -> None:
    """A CAN run's bus log read through the protocol's DBC (:mod:`hil.dbc`) into
    bus-can-decoded.txt, named in ``summary``; an RS485 run's is left as it is."""
    if summary.get("bus_log", "").startswith("bus-can."):
        from . import dbc

        decoded = dbc.decode_log(folder / summary["bus_log"], dbc.database((node,)))
        (folder / "bus-can-decoded.txt").write_text("\n".join(decoded) + "\n", encoding="utf-8")
        summary["bus_decoded"] = "bus-can-decoded.txt"


def _finish(c: _Run) -> int:
    """Board log, summary.json, the summary on stdout; the finished folder replaces ``bench.out``."""
    b, summary = c.bench, c.summary
    board_log(c.host, c.tmp, c.prog)
    assert c.t is not None  # opened with h by _open_link
    summary["link_stats"] = {**c.host.stats, **c.t.stats}
    _close(c)
    decode_bus_log(c.tmp, summary, b.node)
    ok = c.error is None and all(x.ok for x in c.checks)
    summary["checks"] = [dataclasses.asdict(x) for x in c.checks]
    summary["error"] = c.error
    summary["result"] = "pass" if ok else "fail"
    from firmware_model.analysis.compare import _jsonable

    (c.tmp / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2) + "\n", encoding="utf-8")
    _keep(c.tmp, b.out)
    stale = b.out.with_name(b.out.name + ".partial")  # an earlier failed run's
    if stale.exists():
        shutil.rmtree(stale)
    c.prog.step(
        f"wrote {b.out}/: "
        + ", ".join(sorted(p.name for p in b.out.iterdir() if not p.name.endswith(".png")))
        + ", *.png"
    )
    print(f"bench {b.name}: {'PASS' if ok else 'FAIL'}" + (f" ({c.error})" if c.error else ""))
    for x in c.checks:
        print(x.line())
    return 0 if ok else 1
