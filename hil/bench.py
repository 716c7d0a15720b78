"""``hilkit board run BENCH.toml``: one bench run, flash to report, from a bench file.

The run: open the link (every byte or frame logged) -> identify -> flash the image unless the
board already runs it or has it committed -> write and read back the spec's parameter set
(refused on a build-hash mismatch) -> park the rotor (hold 0 rpm, stop) -> arm a capture
triggered by the step -> start the step -> read the capture out -> simulate the same step with
the bit-true model (:func:`firmware_model.fixed_loop.run_fixed`, ideal current loop) ->
:func:`firmware_model.compare.compare` (model = A, board = B) and its report -> limits.

Why a file: a bench run is repeated (after every firmware change, on every board); the file
names everything that decides the result, so two runs of one file are comparable.

Bench file (TOML; input paths relative to the bench file, ``out`` to the current directory)::

    [bench]                      # optional
    name = "emulated-rs485"      # names the run (default: the file's stem)
    out = "bench-out/NAME"       # output folder (default); replaced by a new run
    spec = "drive.toml"          # drive spec (default: the paper's)

    [board]                      # required
    link = "rs485:/tmp/hil-rs485"   # or "can:INTERFACE:CHANNEL" (python-can)
    node = 1
    timeout_s = 0.2              # per attempt
    retries = 3
    baudrate = 115200            # RS485
    rs485_mode = "auto"          # auto | on | off (RTS direction control)
    bus_log = "asc"              # CAN: asc | blf (python-can's can.Logger)

    [image]                      # optional: no flash step without it
    file = "fw.hkimg"            # a hilkit image (hilkit board image), or:
    payload = "fw.bin"           # raw bytes packed here with target / version / name
    target = "dsp"
    version = "0.2.0"
    name = "mc_fw 0.2.0"
    force = false                # flash even if the board runs (or has committed) this image
    reset = true                 # restart the board into a flashed (or committed, not running)
                                 # image, so the run tests it; false: it runs after a power cycle

    [flash.dsp]                  # optional vendor tool instead of the bootloader (hil.flash)

    [params]
    write = true                 # false: read and check only

    [scenario]                   # required: mode + target, or file
    mode = "velocity"            # velocity (target in rpm) | position (target in turns, relative)
    target = 1000.0
    controller = "rcsmc"         # rcsmc | csmc | pi
    duration_s = 0.03            # captured after the step
    file = "step"                # a firmware_model scenario (name or path): its kind, its first
                                 # reference value (rpm, or degrees -> turns), controller, duration

    [capture]
    channels = []                # extra channels; omega, omega_ref, iq_ref (+ theta, theta_ref
                                 # for a position step) are always captured
    pre = 100                    # samples before the step
    decimation = 1
    wait_s = 10.0

    [compare]
    signals = ["omega", "w_ref", "iq_ref"]   # model names (the board's omega_ref is w_ref)
    delay = 0.0                  # s, or "auto" (both traces have the step at t = 0)

    [limits]                     # each optional; a run passes when every given one holds
    omega_err_max_rpm = 12.0     # max |omega_board - omega_model|
    omega_err_rms_rpm = 1.5
    iq_err_max_a = 0.5
    overshoot_pct_max = 2.0      # of the board's response (omega, or theta for position)
    settling_ms_max = 5.0        # into +-settling_band_pct of the target, and staying there
    settling_band_pct = 2.0      # (a setting, not a limit)
    readout_complete = true      # every sample read out, CRC-32 checked

Exit codes: 0 every limit holds; 1 a limit (or the parameter check) failed; 2 bad bench file
(``hilkit: bench error: FILE: KEY: reason``, checked before anything is sent or written);
3 link or board error.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import protocol as P
from .host import CONTROLLERS, BoardTimeout
from .transport import BACKENDS, CanTransport, Rs485Transport

#: the model names of the board's channels, for the comparison
MODEL_NAMES = {"omega": "omega", "omega_ref": "w_ref", "iq_ref": "iq_ref", "theta": "theta"}
LIMITS = ("omega_err_max_rpm", "omega_err_rms_rpm", "iq_err_max_a", "overshoot_pct_max", "settling_ms_max",
          "readout_complete")
FLASH_KEYS = {"tool", "exe", "config", "cable", "mode", "args", "suffix"}

_T = {str: "a string", int: "an integer", float: "a number", bool: "true or false", list: "a list"}

#: section -> key -> type (tables: None); sections and keys not listed are refused
SCHEMA: dict[str, dict[str, type | None]] = {
    "bench": {"name": str, "out": str, "spec": str},
    "board": {"link": str, "node": int, "timeout_s": float, "retries": int, "baudrate": int, "rs485_mode": str,
              "bus_log": str},
    "image": {"file": str, "payload": str, "target": str, "version": str, "name": str, "force": bool, "reset": bool},
    "flash": {"dsp": None, "fpga": None},
    "params": {"write": bool},
    "scenario": {"mode": str, "target": float, "controller": str, "duration_s": float, "file": str},
    "capture": {"channels": list, "pre": int, "decimation": int, "wait_s": float},
    "compare": {"signals": list, "delay": None},
    "limits": {"omega_err_max_rpm": float, "omega_err_rms_rpm": float, "iq_err_max_a": float,
               "overshoot_pct_max": float, "settling_ms_max": float, "settling_band_pct": float,
               "readout_complete": bool},
}
REQUIRED = ("board", "scenario")


class BenchError(ValueError):
    """A bench file that cannot be run: ``FILE: KEY: reason``."""

    def __init__(self, file, key: str, reason: str):
        self.file, self.key, self.reason = str(file), key, reason
        super().__init__(f"{self.file}: {key}: {reason}" if key else f"{self.file}: {reason}")


@dataclass
class Bench:
    """A checked bench file (see the module doc); paths resolved."""

    path: Path
    name: str
    out: Path
    params: object  # firmware_model.params.Params
    link: str
    node: int
    timeout_s: float
    retries: int
    baudrate: int
    rs485_mode: str
    bus_log: str
    image: object | None  # hil.image.Image
    image_force: bool
    image_reset: bool
    flash: dict  # {"flash": {...}, "_path": ...} for hil.flash.vendor_*
    params_write: bool
    mode: str
    target: float  # rpm or turns
    controller: str
    duration_s: float
    scenario_file: str | None
    channels: list[str]
    pre: int
    decimation: int
    wait_s: float
    compare_signals: list[str]
    delay: str | float
    limits: dict = field(default_factory=dict)
    settling_band_pct: float = 2.0

    @property
    def sample_hz(self) -> int:
        return int(self.params.spec["rates"]["velocity_loop_hz"])

    @property
    def post(self) -> int:
        """Samples from the step on."""
        return max(2, round(self.duration_s * self.sample_hz / self.decimation))


def _get(f, sec: dict, section: str, key: str, default=None, required: bool = False):
    want = SCHEMA[section][key]
    where = f"{section}.{key}"
    if key not in sec:
        if required:
            raise BenchError(f, where, "missing key")
        return default
    v = sec[key]
    ok = isinstance(v, want) and not (want in (int, float) and isinstance(v, bool))
    if want is float and isinstance(v, int) and not isinstance(v, bool):
        ok, v = True, float(v)
    if not ok:
        raise BenchError(f, where, f"must be {_T[want]}, got {v!r}")
    return v


def _positive(f, where: str, v, ge: float = 0.0, strict: bool = True):
    if v is not None and not (v > ge if strict else v >= ge):
        raise BenchError(f, where, f"must be {'>' if strict else '>='} {ge:g}, got {v!r}")
    return v


def _check_link(f, link: str, node: int) -> None:
    kind, sep, chan = link.partition(":")
    if not sep or kind not in BACKENDS:
        raise BenchError(f, "board.link", f"{link!r}: expected rs485:PORT or can:INTERFACE:CHANNEL")
    if not chan:
        raise BenchError(f, "board.link", f"{link!r}: no {'port' if kind == 'rs485' else 'interface'} after {kind}:")
    if kind == "can":
        from can.interfaces import BACKENDS as CAN_BACKENDS

        iface = chan.partition(":")[0]
        if iface not in CAN_BACKENDS:
            raise BenchError(f, "board.link", f"{link!r}: python-can has no interface {iface!r} "
                                              f"(known: {', '.join(sorted(CAN_BACKENDS))})")
    if not 0 <= node <= 0x7F:
        raise BenchError(f, "board.node", f"must be 0..127, got {node}")


def _load_image(f, base: Path, sec: dict):
    from . import image as I

    if not sec:
        return None
    has_file, has_payload = "file" in sec, "payload" in sec
    if has_file == has_payload:
        raise BenchError(f, "image", "give exactly one of file (a hilkit image) or payload (raw bytes)")
    if has_file:
        extra = sorted({"target", "version", "name"} & set(sec))
        if extra:
            raise BenchError(f, f"image.{extra[0]}", "only with payload (an image file has its own header)")
        p = base / _get(f, sec, "image", "file")
        try:
            return I.load(p)
        except I.ImageError as e:
            raise BenchError(f, "image.file", str(e)) from None
    p = base / _get(f, sec, "image", "payload")
    target = _get(f, sec, "image", "target", "dsp")
    if target not in I.TARGETS:
        raise BenchError(f, "image.target", f"must be one of {', '.join(I.TARGETS)}, got {target!r}")
    try:
        version = I.parse_version(_get(f, sec, "image", "version", "0.0.0"))
    except ValueError as e:
        raise BenchError(f, "image.version", str(e)) from None
    try:
        payload = p.read_bytes()
    except OSError as e:
        raise BenchError(f, "image.payload", f"{p}: cannot read: {e.strerror or e}") from None
    if not payload:
        raise BenchError(f, "image.payload", f"{p}: empty")
    name = _get(f, sec, "image", "name", "")
    if len(name.encode("ascii", "replace")) > 32 or not name.isascii():
        raise BenchError(f, "image.name", "must be ASCII, at most 32 bytes")
    return I.Image(target, version, payload, name)


def _scenario_file(f, base: Path, ref: str):
    """(mode, target, controller, duration_s) from a firmware_model scenario file."""
    from firmware_model import scenario as S

    p = base / ref if (base / ref).exists() else Path(ref)
    try:
        sc = S.load(p if p.exists() else ref)
    except S.ScenarioError as e:
        raise BenchError(f, "scenario.file", str(e)) from None
    if len(sc.reference.t) == 0:
        raise BenchError(f, "scenario.file", f"{sc.path}: the reference has no points")
    unsupported = [what for what, bad in (("a load profile", len(sc.load.t) and np.any(sc.load.v != 0)),
                                          ("feedback noise", sc.noise_std_rpm > 0),
                                          ("a plant perturbation", (sc.rs_scale, sc.j_scale, sc.b_scale) != (1, 1, 1)))
                   if bad]
    if unsupported:
        raise BenchError(f, "scenario.file", f"{sc.path}: has {', '.join(unsupported)}: a board run applies "
                                             f"only the first reference step (load: hilkit board emulate --load-nm)")
    t0, v0 = float(sc.reference.t[0]), float(sc.reference.v[0])
    target = v0 if sc.kind == "velocity" else v0 / 360.0
    return sc.kind, target, sc.controller, max(sc.duration_s - t0, 0.0)


def load_bench(path: str | Path, out: str | Path | None = None) -> Bench:
    """Read and check a bench file; raises :class:`BenchError` (``FILE: KEY: reason``).  Nothing
    is sent or written here."""
    f = Path(path)
    try:
        doc = tomllib.loads(f.read_text(encoding="utf-8"))
    except OSError as e:
        raise BenchError(f, "", f"cannot read: {e.strerror or e}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise BenchError(f, "", f"not valid TOML: {e}") from None
    for s, v in doc.items():
        if s not in SCHEMA:
            raise BenchError(f, s, f"unknown section (known: {', '.join(SCHEMA)})")
        if not isinstance(v, dict):
            raise BenchError(f, s, "must be a table [" + s + "]")
        for k in v:
            if k not in SCHEMA[s]:
                raise BenchError(f, f"{s}.{k}", f"unknown key (known: {', '.join(SCHEMA[s])})")
    for s in REQUIRED:
        if s not in doc:
            raise BenchError(f, s, "missing section")
    base = f.resolve().parent
    bench_sec = doc.get("bench", {})
    name = _get(f, bench_sec, "bench", "name", f.stem)
    # spec
    from firmware_model.params import load_params
    from firmware_model.spec import SpecError

    spec_path = _get(f, bench_sec, "bench", "spec")
    try:
        params = load_params(base / spec_path if spec_path else None)
    except SpecError as e:
        raise BenchError(f, "bench.spec", str(e)) from None
    except OSError as e:
        raise BenchError(f, "bench.spec", f"cannot read: {e}") from None
    # board
    b = doc["board"]
    link = _get(f, b, "board", "link", required=True)
    node = _get(f, b, "board", "node", P.PROTO.node_default)
    _check_link(f, link, node)
    timeout_s = _positive(f, "board.timeout_s", _get(f, b, "board", "timeout_s", P.PROTO.timeout_s))
    retries = _positive(f, "board.retries", _get(f, b, "board", "retries", P.PROTO.retries), strict=False)
    baudrate = _positive(f, "board.baudrate", _get(f, b, "board", "baudrate", 115200))
    rs485_mode = _get(f, b, "board", "rs485_mode", "auto")
    if rs485_mode not in ("auto", "on", "off"):
        raise BenchError(f, "board.rs485_mode", f"must be auto, on or off, got {rs485_mode!r}")
    bus_log = _get(f, b, "board", "bus_log", "asc")
    if bus_log not in ("asc", "blf"):
        raise BenchError(f, "board.bus_log", f"must be asc or blf, got {bus_log!r}")
    # image and vendor tools
    img_sec = doc.get("image", {})
    image = _load_image(f, base, img_sec)
    image_force = _get(f, img_sec, "image", "force", False)
    image_reset = _get(f, img_sec, "image", "reset", True)
    for tgt, sec in doc.get("flash", {}).items():
        if not isinstance(sec, dict):
            raise BenchError(f, f"flash.{tgt}", "must be a table")
        for k in sec:
            if k not in FLASH_KEYS:
                raise BenchError(f, f"flash.{tgt}.{k}", f"unknown key (known: {', '.join(sorted(FLASH_KEYS))})")
    flash = {"flash": doc.get("flash", {}), "_path": str(f)}
    params_write = _get(f, doc.get("params", {}), "params", "write", True)
    # scenario
    sc = doc["scenario"]
    scen_file = _get(f, sc, "scenario", "file")
    if scen_file is not None:
        for k in ("mode", "target"):
            if k in sc:
                raise BenchError(f, f"scenario.{k}", "give scenario.file or mode and target, not both")
        mode, target, controller, duration_s = _scenario_file(f, base, scen_file)
        controller = _get(f, sc, "scenario", "controller", controller)
        duration_s = _get(f, sc, "scenario", "duration_s", duration_s)
    else:
        mode = _get(f, sc, "scenario", "mode", required=True)
        target = _get(f, sc, "scenario", "target", required=True)
        controller = _get(f, sc, "scenario", "controller", "rcsmc")
        duration_s = _get(f, sc, "scenario", "duration_s", 0.03)
    if mode not in ("velocity", "position"):
        raise BenchError(f, "scenario.mode", f"must be velocity or position, got {mode!r}")
    if controller not in CONTROLLERS:
        raise BenchError(f, "scenario.controller", f"must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
    _positive(f, "scenario.duration_s", duration_s)
    if target == 0:
        raise BenchError(f, "scenario.target", "a step of 0 has no edge to trigger on")
    code = _target_code(params, mode, target)
    fmt = params.signals["omega" if mode == "velocity" else "position"].fmt
    if abs(code) > fmt.max_code:
        raise BenchError(f, "scenario.target", f"{target:g} {'rpm' if mode == 'velocity' else 'turns'} is "
                                               f"outside the {fmt} format")
    # capture
    cap = doc.get("capture", {})
    extra = _get(f, cap, "capture", "channels", [])
    for c in extra:
        if c not in P.PROTO.channels:
            raise BenchError(f, "capture.channels", f"unknown channel {c!r} (known: {', '.join(P.PROTO.channels)})")
    need = ["omega", "omega_ref", "iq_ref"] + (["theta", "theta_ref"] if mode == "position" else [])
    channels = need + [c for c in extra if c not in need]
    pre = _positive(f, "capture.pre", _get(f, cap, "capture", "pre", 100), ge=1, strict=False)
    decimation = _positive(f, "capture.decimation", _get(f, cap, "capture", "decimation", 1), ge=1, strict=False)
    wait_s = _positive(f, "capture.wait_s", _get(f, cap, "capture", "wait_s", 10.0))
    # compare
    cmp = doc.get("compare", {})
    signals = _get(f, cmp, "compare", "signals", ["omega", "w_ref", "iq_ref"] + (["theta"] if mode == "position"
                                                                                 else []))
    known = {MODEL_NAMES[c] for c in channels if c in MODEL_NAMES}
    for s in signals:
        if s not in known:
            raise BenchError(f, "compare.signals", f"{s!r} is not a compared signal (these are: "
                                                   f"{', '.join(sorted(known))})")
    delay = cmp.get("delay", 0.0)
    if not (delay == "auto" or (isinstance(delay, (int, float)) and not isinstance(delay, bool))):
        raise BenchError(f, "compare.delay", f"must be \"auto\" or seconds, got {delay!r}")
    # limits
    lim_sec = doc.get("limits", {})
    limits = {}
    for k in LIMITS:
        v = _get(f, lim_sec, "limits", k)
        if v is not None:
            if k != "readout_complete":
                _positive(f, f"limits.{k}", v, strict=False)
            limits[k] = v
    for k, sig in (("omega_err_max_rpm", "omega"), ("omega_err_rms_rpm", "omega"), ("iq_err_max_a", "iq_ref")):
        if k in limits and sig not in signals:
            raise BenchError(f, f"limits.{k}", f"needs {sig!r} in compare.signals")
    band = _positive(f, "limits.settling_band_pct", _get(f, lim_sec, "limits", "settling_band_pct", 2.0))
    # output folder: replaced only if it is an earlier run's
    out_dir = Path(out) if out is not None else Path(_get(f, bench_sec, "bench", "out", f"bench-out/{name}"))
    if out_dir.exists() and not (out_dir / "summary.json").is_file():
        raise BenchError(f, "bench.out", f"{out_dir} exists and is not a bench run's output (no summary.json): "
                                         f"not replaced")
    bench = Bench(path=f, name=name, out=out_dir, params=params, link=link, node=node, timeout_s=timeout_s,
                  retries=retries, baudrate=baudrate, rs485_mode=rs485_mode, bus_log=bus_log, image=image,
                  image_force=image_force, image_reset=image_reset, flash=flash, params_write=params_write, mode=mode, target=float(target),
                  controller=controller, duration_s=duration_s, scenario_file=scen_file, channels=channels,
                  pre=pre, decimation=decimation, wait_s=wait_s, compare_signals=list(signals), delay=delay,
                  limits=limits, settling_band_pct=band)
    return bench


def _target_code(params, mode: str, target: float) -> int:
    if mode == "velocity":
        return round(target / params.spec["base"]["speed_rpm"] * 2 ** params.signals["omega"].fmt.f)
    return round(target * 2 ** params.signals["position"].fmt.f)


# --- bus logs ------------------------------------------------------------------------------

class ByteLog:
    """The RS485 raw byte log (``bus-rs485.log``), a text file::

        # hilkit rs485 byte log v1
        # link: rs485:/tmp/hil-rs485
        # start: 2026-12-13T09:28:23.123456+00:00 (t = 0; t in seconds since, time.monotonic)
        # columns: t_s dir hex  (TX host -> board, RX board -> host; the bytes as on the wire, COBS frames
        #          ending in 00)
        0.000412 TX 0601010101...00
        0.001930 RX 0b01...00

    One line per write or per non-empty read (a frame may span several lines)."""

    def __init__(self, path: Path, link: str):
        import datetime

        self.f = open(path, "w", encoding="ascii")  # noqa: SIM115 -- open for the whole run, closed by close()
        self.t0 = time.monotonic()
        now = datetime.datetime.now(datetime.UTC).isoformat()
        self.f.write(f"# hilkit rs485 byte log v1\n# link: {link}\n# start: {now} (t = 0; t in seconds since, "
                     f"time.monotonic)\n# columns: t_s dir hex (TX host -> board, RX board -> host; bytes as on "
                     f"the wire, COBS frames ending in 00)\n")
        self.n = {"TX": 0, "RX": 0}

    def write(self, direction: str, data: bytes) -> None:
        if data and not self.f.closed:
            self.n[direction] += len(data)
            self.f.write(f"{time.monotonic() - self.t0:.6f} {direction} {data.hex()}\n")

    def close(self) -> None:
        self.f.close()


class _TapSerial:
    """A pyserial port whose reads and writes go to a :class:`ByteLog` too."""

    def __init__(self, ser, log: ByteLog):
        self._ser, self._log = ser, log

    def write(self, data):
        self._log.write("TX", bytes(data))
        return self._ser.write(data)

    def read(self, n=1):
        data = self._ser.read(n)
        self._log.write("RX", data)
        return data

    def __getattr__(self, name):
        return getattr(self._ser, name)


class LoggedRs485Transport(Rs485Transport):
    """:class:`~hil.transport.Rs485Transport` logging every byte (survives reconnects)."""

    def __init__(self, channel: str, log: ByteLog, **config):
        self._log = log
        super().__init__(channel, **config)

    def _open(self) -> None:
        super()._open()
        self.ser = _TapSerial(self.ser, self._log)


class _TapBus:
    """A python-can bus whose sent and received frames go to a ``can.Logger`` too."""

    def __init__(self, bus, logger, channel: str):
        self._bus, self._logger, self._channel = bus, logger, channel
        self.n = {"tx": 0, "rx": 0}

    def send(self, msg, timeout=None):
        self._bus.send(msg, timeout)
        m = _copy_msg(msg)
        m.timestamp, m.is_rx, m.channel = time.time(), False, self._channel
        self._logger.on_message_received(m)
        self.n["tx"] += 1

    def recv(self, timeout=None):
        msg = self._bus.recv(timeout)
        if msg is not None:
            m = _copy_msg(msg)
            m.is_rx, m.channel = True, self._channel
            if not m.timestamp:
                m.timestamp = time.time()
            self._logger.on_message_received(m)
            self.n["rx"] += 1
        return msg

    def __getattr__(self, name):
        return getattr(self._bus, name)


def _copy_msg(msg):
    import can

    return can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                       is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame, dlc=msg.dlc,
                       data=bytes(msg.data), is_rx=msg.is_rx)


class LoggedCanTransport(CanTransport):
    """:class:`~hil.transport.CanTransport` logging every frame to a ``can.Logger``."""

    def __init__(self, channel: str, logger, **config):
        self._logger = logger
        self.tap_counts = {"tx": 0, "rx": 0}
        super().__init__(channel, **config)

    def _open(self) -> None:
        super()._open()
        self.bus = _TapBus(self.bus, self._logger, self.channel)
        self.bus.n = self.tap_counts


# --- the run -------------------------------------------------------------------------------

@dataclass
class Check:
    name: str
    value: object
    limit: object
    ok: bool
    unit: str = ""

    def line(self) -> str:
        v = f"{self.value:.4g}" if isinstance(self.value, float) else str(self.value)
        lim = f"<= {self.limit:g}" if isinstance(self.limit, (int, float)) and not isinstance(self.limit, bool) \
            else f"== {self.limit}"
        return f"  {'PASS' if self.ok else 'FAIL'}  {self.name:20s} {v:>10s} {self.unit:4s} (limit {lim})"


def step_response(t: np.ndarray, y: np.ndarray, target: float, band_pct: float) -> tuple[float, float | None]:
    """(overshoot in % of |target|, settling time in s: from t = 0 into +-band_pct of the target for
    good; None when the capture ends outside the band).  Samples at t >= 0 only."""
    s = t >= 0
    t, y = t[s], y[s] * math.copysign(1.0, target)
    a = abs(target)
    over = max(0.0, float(np.max(y)) - a) / a * 100.0
    out = np.flatnonzero(np.abs(y - a) > band_pct / 100.0 * a)
    if out.size == 0:
        return over, 0.0
    if out[-1] == len(y) - 1:
        return over, None
    return over, float(t[out[-1] + 1])


def board_compare_trace(tr, bench: Bench, theta0_turns: float = 0.0):
    """The board trace in the model's names and units (omega_ref -> w_ref; theta in degrees
    relative to where the step started)."""
    from firmware_model.trace import Trace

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


def model_trace(bench: Bench, target_code: int):
    """The same step in :func:`firmware_model.fixed_loop.run_fixed` (bit-true controller, ideal
    current loop, rigid rotor), from rest, the step at t = 0 with the board's quantised target."""
    from firmware_model.fixed_loop import run_fixed
    from firmware_model.scenario import Profile, Scenario

    p = bench.params
    if bench.mode == "velocity":
        ref = target_code * 2.0 ** -p.signals["omega"].fmt.f * p.spec["base"]["speed_rpm"]  # rpm
    else:
        ref = target_code * 2.0 ** -p.signals["position"].fmt.f * 360.0  # degrees
    empty = Profile(np.zeros(0), np.zeros(0), "step")
    n = bench.post * bench.decimation
    sc = Scenario(name=f"bench {bench.name}", path=str(bench.path), duration_s=n / bench.sample_hz,
                  controller=bench.controller, kind=bench.mode, reference=Profile(np.array([0.0]), np.array([ref]), "step"),
                  load=empty, noise_std_rpm=0.0, noise_bandwidth_hz=1000.0, noise_seed=1, rs_scale=1.0, j_scale=1.0,
                  b_scale=1.0)
    tr = run_fixed(p.spec, sc, bench.controller, current="ideal", params=p)
    tr.meta.update({"source": "model: firmware_model.fixed_loop.run_fixed (ideal current loop)"})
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
    base = bench.params.spec["base"]["speed_rpm"] * 2.0 ** -bench.params.signals["omega"].fmt.f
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


def run(bench: Bench, quiet: bool = False, force_flash: bool = False) -> int:
    """Run ``bench`` (see the module doc); returns the exit code.  Link and board errors raise
    (:class:`~hil.host.BoardTimeout`, :class:`~hil.host.BoardError`, :class:`~hil.transport.TransportError`,
    :class:`~hil.flash.FlashError`) after the partial output was kept in ``OUT.partial``."""
    import can

    from firmware_model.compare import compare, write_report

    from . import flash as F
    from .host import Board, BoardError, HashMismatch, capture_to_trace

    prog = _Progress(6, quiet)
    out = bench.out
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    params = bench.params
    summary: dict = {"bench": str(bench.path), "name": bench.name, "link": bench.link, "node": bench.node,
                     "mode": bench.mode, "target": bench.target, "controller": bench.controller,
                     "spec_hash32": f"{params.spec_hash32:#010x}", "build_hash32": f"{params.build_hash32:#010x}"}
    checks: list[Check] = []
    kind = bench.link.partition(":")[0]
    chan = bench.link.partition(":")[2]
    logger = bytelog = None
    try:
        if kind == "can":
            logger = can.Logger(str(tmp / f"bus-can.{bench.bus_log}"))
            t = LoggedCanTransport(chan, logger, node=bench.node)
            summary["bus_log"] = f"bus-can.{bench.bus_log}"
        else:
            bytelog = ByteLog(tmp / "bus-rs485.log", bench.link)
            t = LoggedRs485Transport(chan, bytelog, baudrate=bench.baudrate, rs485=bench.rs485_mode)
            summary["bus_log"] = "bus-rs485.log"
    except BaseException:  # the link did not open: nothing to keep
        for lg in (logger, bytelog):
            if lg is not None:
                (lg.stop if lg is logger else lg.close)()
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    h = Board(t, node=bench.node, timeout=bench.timeout_s, retries=bench.retries)
    failed_early = None
    try:
        ident = h.identify()
        prog.step(f"{bench.link} node {bench.node}: firmware {ident['fw_major']}.{ident['fw_minor']}."
                  f"{ident['fw_patch']}, spec hash {ident['spec_hash32']:#010x}, "
                  f"build hash {ident['build_hash32']:#010x} "
                  f"(round trip {h.last_rtt_s * 1e3:.2f} ms)")
        summary["identify"] = ident
        # --- image
        summary["flash"] = _flash(h, bench, force_flash, prog, F)
        # --- parameters
        if bench.params_write:
            try:
                n = h.write_param_set(params)
                prog.step(f"wrote {n} parameters (build hash {params.build_hash32:#010x})")
            except HashMismatch as e:
                prog.step(f"parameter write refused: {e}")
                failed_early = f"parameters: {e}"
        else:
            prog.step("parameters: check only (params.write = false)")
        if failed_early is None:
            hsh, codes = h.read_params()
            want = [c.code for c in params.coefs.values()]
            bad = [c.name for c, code in zip(params.coefs.values(), codes) if code != c.code]
            same = hsh == params.build_hash32 and codes == want
            summary["params"] = {"board_hash": f"{hsh:#010x}", "equal": same, "different": bad}
            prog.say(f"  read back: board build hash {hsh:#010x}, {'equal' if same else f'DIFFERENT: {bad}'}")
            if not same:
                failed_early = f"parameters differ from the spec's ({len(bad)} codes, hash {hsh:#010x})"
        if failed_early:
            checks.append(Check("parameters", False, True, False))
            return _finish(bench, tmp, summary, checks, prog, t, logger, bytelog, h, failed_early)
        # --- motion and capture
        length = bench.pre + bench.post
        if length * len(bench.channels) > ident["ring_words"]:
            raise BenchError(bench.path, "scenario.duration_s",
                             f"{length} samples x {len(bench.channels)} channels exceed the board's capture ring "
                             f"({ident['ring_words']} words): shorten it or raise capture.decimation")
        w_rest = _park(h, bench)
        theta0 = h.status()["theta"]
        code = _target_code(params, bench.mode, bench.target)
        if bench.mode == "position":
            code += theta0  # relative to where the rotor rests
        sign = 1 if bench.target > 0 else -1
        level = code // 2 if bench.mode == "velocity" else sign  # omega_ref: half the step, or its first code
        n = h.arm(bench.channels, trigger="omega_ref", level_code=level, edge="rising" if sign > 0 else "falling",
                  pre_trigger=bench.pre, length=length, decimation=bench.decimation)
        _wait_board_time(h, (bench.pre + 2) * bench.decimation / bench.sample_hz)  # the pre-trigger history
        h.start(bench.mode, code, bench.controller)
        prog.step(f"{bench.mode} step to {bench.target:g} {'rpm' if bench.mode == 'velocity' else 'turn'} "
                  f"({bench.controller}, rotor at rest: {w_rest:.2g} rpm); capture {n} samples x "
                  f"{len(bench.channels)} channels ({', '.join(bench.channels)})")
        complete, cap, why = False, None, ""
        try:
            st = h.wait_capture(bench.wait_s)
            t0 = time.monotonic()
            cap = h.read_capture(st)
            dt = time.monotonic() - t0
            complete = cap.words.shape == (length, len(bench.channels))
            why = "" if complete else f"{cap.words.shape[0]} of {length} samples"
            prog.say(f"  read out {st['n_bytes']} bytes in {dt:.3f} s, CRC-32 {cap.crc32:#010x} ok")
        except (BoardError, BoardTimeout) as e:
            why = str(e)
            prog.say(f"  read-out failed: {e}")
        finally:
            h.stop()
        summary["readout"] = {"complete": complete, "reason": why}
        if bench.limits.get("readout_complete", True) or not complete:
            checks.append(Check("readout_complete", complete, True, complete))
        if cap is None:
            return _finish(bench, tmp, summary, checks, prog, t, logger, bytelog, h, f"capture: {why}")
        tr = capture_to_trace(cap, params, {"link": bench.link, "bench": str(bench.path), "mode": bench.mode,
                                            "controller": bench.controller, "target_code": code})
        k_step = int(np.flatnonzero(np.asarray(tr["omega_ref"]) != 0)[0]) if np.any(tr["omega_ref"] != 0) else -1
        if k_step != bench.pre:  # the step sample is t = 0 on both traces
            prog.say(f"  note: the step is at sample {k_step}, not the trigger sample {bench.pre}")
            if k_step >= 0:
                tr.t = tr.t - tr.t[k_step]
        tr.save(tmp / "board.npz")
        tr.save(tmp / "board.csv")
        # --- model and comparison
        m = model_trace(bench, code - (theta0 if bench.mode == "position" else 0))
        m.save(tmp / "model.npz")
        m.save(tmp / "model.csv")
        theta0_turns = theta0 * 2.0 ** -params.signals["position"].fmt.f
        b = board_compare_trace(tr, bench, theta0_turns)
        r = compare(m, b, signals=bench.compare_signals, delay=bench.delay)
        r.a_path, r.b_path = "model.npz", "board.npz"
        write_report(r, tmp, "model (run_fixed, ideal current loop)", "board")
        mt = r.metrics
        summary["compare"] = {n: {"max_abs_err": x.max_abs_err, "rms_err": x.rms_err, "unit": x.unit,
                                  "t_max_err_s": x.t_max_err} for n, x in mt.items()}
        summary["compare_delay_s"] = r.delay_s
        prog.step("model: fixed_loop.run_fixed, ideal current loop; compare: " + ", ".join(
            f"{n} max {x.max_abs_err:.4g} {x.unit} (rms {x.rms_err:.3g})" for n, x in mt.items()))
        # --- limits
        if bench.mode == "velocity":
            y, target = np.asarray(b["omega"]), bench.target
        else:
            y, target = np.asarray(b["theta"]) / 360.0, (code - theta0) * 2.0 ** -params.signals["position"].fmt.f
        over, settle = step_response(b.t, y, target, bench.settling_band_pct)
        m_over, m_settle = step_response(m.t, np.asarray(m["omega"] if bench.mode == "velocity" else m["theta"] / 360.0),
                                         target, bench.settling_band_pct)
        summary["response"] = {"board": {"overshoot_pct": over, "settling_s": settle},
                               "model": {"overshoot_pct": m_over, "settling_s": m_settle},
                               "settling_band_pct": bench.settling_band_pct}
        lim = bench.limits
        for k, val, unit in (("omega_err_max_rpm", mt.get("omega") and mt["omega"].max_abs_err, "rpm"),
                             ("omega_err_rms_rpm", mt.get("omega") and mt["omega"].rms_err, "rpm"),
                             ("iq_err_max_a", mt.get("iq_ref") and mt["iq_ref"].max_abs_err, "A"),
                             ("overshoot_pct_max", over, "%"),
                             ("settling_ms_max", None if settle is None else settle * 1e3, "ms")):
            if k in lim:
                checks.append(Check(k, math.inf if val is None else float(val), lim[k],
                                    val is not None and val <= lim[k], unit))
        return _finish(bench, tmp, summary, checks, prog, t, logger, bytelog, h, None)
    except BaseException as e:
        _close(t, logger, bytelog)
        if isinstance(e, BenchError):  # found out on the board: nothing kept
            shutil.rmtree(tmp, ignore_errors=True)
        raise


def _flash(h, bench: Bench, force: bool, prog: _Progress, F) -> dict:
    """Flash ``bench.image`` unless the board runs it, or has it committed; then (``reset``,
    the default) restart the board into it and check that it runs it."""
    img = bench.image
    if img is None:
        prog.step("image: none in the bench file, not flashed")
        return {"skipped": True, "reason": "no [image]"}
    force = force or bench.image_force
    if F.vendor_section(bench.flash, img.target):
        cmd = F.vendor_flash(bench.flash, img)
        prog.step(f"flashed {img} with {' '.join(cmd)}")
        return {"skipped": False, "tool": cmd}
    if not force:
        st = h.request("flash_status")
        if st["state"] == 3 and (st["crc32"], st["length"], st["version"]) == (img.crc32, img.length, img.version):
            note = (f"board has {img.version_str} (CRC-32 {img.crc32:#010x}) committed in bank "
                    f"{'AB'[st['bank']]}, runs after the next reset: not flashed again")
            prog.step(f"image: {note}")
            return {"skipped": True, "reason": note, **_reset_into(h, bench, img, prog, F)}
    last = [0.0]

    def progress(done, total):
        now = time.monotonic()
        if not prog.quiet and (done == total or now - last[0] > 0.5):
            last[0] = now
            print(f"\r  {done}/{total} blocks ({100 * done / max(total, 1):5.1f} %)", end="" if done < total else "\n",
                  file=sys.stderr, flush=True)

    r = F.flash_with_resume(h, img, progress=progress, skip_same=not force)
    if r.skipped:
        prog.step(f"image: {r.notes[-1]}")
        return {"skipped": True, "reason": r.notes[-1]}
    prog.step(f"flashed {img} to bank {'AB'[r.bank]}: {r.blocks_sent}/{r.blocks_total} blocks in {r.seconds:.2f} s; "
              f"committed (record seq {r.seq}), runs after the next reset")
    return {"skipped": False, "bank": r.bank, "seq": r.seq, "blocks_sent": r.blocks_sent, "seconds": r.seconds,
            "notes": r.notes, **_reset_into(h, bench, img, prog, F)}


def _reset_into(h, bench: Bench, img, prog: _Progress, F) -> dict:
    """Restart the board into the committed ``img`` (``[image] reset``); a board that comes
    back running another image is a :class:`~hil.flash.FlashError`."""
    if not bench.image_reset:
        return {"reset": False}
    ident = h.reset()
    if ident["image_crc32"] != img.crc32:
        raise F.FlashError(f"after its reset the board runs the image of CRC-32 {ident['image_crc32']:#010x}, "
                           f"not the flashed {img.version_str} ({img.crc32:#010x})")
    prog.step(f"reset: the board runs {img.version_str} from bank {'AB'[ident['image_bank']]}")
    return {"reset": True, "running_bank": ident["image_bank"]}


def _close(t, logger, bytelog) -> None:
    t.close()
    if logger is not None:
        logger.stop()
    if bytelog is not None:
        bytelog.close()


def _finish(bench: Bench, tmp: Path, summary: dict, checks: list[Check], prog: _Progress, t, logger, bytelog, h,
            error: str | None) -> int:
    """Board log, summary.json, the summary on stdout; the finished folder replaces ``bench.out``."""
    try:
        log = h.read_log()
        (tmp / "board-log.txt").write_text("".join(f"{e['seq']:6d} {e['t_us'] / 1e6:12.6f} s  {e['text']}\n"
                                                   for e in log), encoding="utf-8")
    except Exception as e:  # noqa: BLE001 -- the log is a convenience: its loss must not hide the result
        prog.say(f"  board log not read: {e}")
    summary["link_stats"] = {**h.stats, **t.stats}
    _close(t, logger, bytelog)
    ok = error is None and all(c.ok for c in checks)
    summary["checks"] = [dataclasses.asdict(c) for c in checks]
    summary["error"] = error
    summary["result"] = "pass" if ok else "fail"
    from firmware_model.compare import _jsonable

    (tmp / "summary.json").write_text(json.dumps(_jsonable(summary), indent=2) + "\n", encoding="utf-8")
    if bench.out.exists():
        shutil.rmtree(bench.out)
    tmp.rename(bench.out)
    prog.step(f"wrote {bench.out}/: " + ", ".join(sorted(p.name for p in bench.out.iterdir()
                                                        if not p.name.endswith(".png"))) + ", *.png")
    print(f"bench {bench.name}: {'PASS' if ok else 'FAIL'}" + (f" ({error})" if error else ""))
    for c in checks:
        print(c.line())
    return 0 if ok else 1
