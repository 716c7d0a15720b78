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
    wait_s = 10.0                # for the capture to finish (default: 10, or twice duration_s)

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

Every key is checked against its domain in :data:`SCHEMA` (type, finite, range), then against the
other keys and the spec (:func:`load_bench`), then against the board's identify
(:func:`check_board`: capture ring, channels, where the rotor rests) before the board is asked to
change anything.

Exit codes: 0 every limit holds; 1 a limit (or the parameter check) failed; 2 bad bench file
(``hilkit: bench error: FILE: KEY: reason``, found before anything is written or the board is asked
to change anything -- at most identify and status were read); 3 link or board error (the board
may have acted; the output so far is kept in ``OUT.partial``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from firmware_model.inputs import Domain, InputError, Int, Real, Str, checked

from . import image as I
from . import protocol as P
from .host import CONTROLLERS, BoardTimeout
from .logged import ByteLog, LoggedCanTransport, LoggedRs485Transport
from .transport import Link

#: the model names of the board's channels, for the comparison
MODEL_NAMES = {"omega": "omega", "omega_ref": "w_ref", "iq_ref": "iq_ref", "theta": "theta"}
LIMITS = ("omega_err_max_rpm", "omega_err_rms_rpm", "iq_err_max_a", "overshoot_pct_max", "settling_ms_max",
          "readout_complete")


# --- the domains a bench file's values must lie in (firmware_model.inputs' protocol: check(v) -> reason) --

def _what(v) -> str:
    return f"{type(v).__name__} {v!r}"


@dataclass(frozen=True)
class Bool(Domain):
    def check(self, v) -> str | None:
        return None if isinstance(v, bool) else f"must be true or false, got {_what(v)}"


@dataclass(frozen=True)
class OneOf(Domain):
    """One of a few names."""

    choices: tuple[str, ...]

    def check(self, v) -> str | None:
        if not isinstance(v, str):
            return f"must be a string, got {_what(v)}"
        if v not in self.choices:
            alts = ", ".join(self.choices[:-1]) + f" or {self.choices[-1]}" if len(self.choices) > 1 else self.choices[0]
            return f"must be {alts}, got {v!r}"
        return None


@dataclass(frozen=True)
class Names(Domain):
    """A list of distinct names, each one of ``choices`` (``None``: any non-empty string)."""

    choices: tuple[str, ...] | None = None
    noun: str = "name"
    nonempty: bool = False

    def check(self, v) -> str | None:
        if not isinstance(v, list):
            return f"must be a list of {self.noun}s, got {_what(v)}"
        if self.nonempty and not v:
            return f"must name at least one {self.noun}"
        for x in v:
            if not isinstance(x, str) or not x:
                return f"must be a list of {self.noun}s (strings), got {_what(x)} in it"
            if self.choices is not None and x not in self.choices:
                return f"unknown {self.noun} {x!r} (known: {', '.join(self.choices)})"
        dup = next((x for k, x in enumerate(v) if x in v[:k]), None)
        return None if dup is None or self.choices is None else f"{dup!r} named twice"


@dataclass(frozen=True)
class AutoOr(Domain):
    """``"auto"`` or a value of ``domain``."""

    domain: Real

    def check(self, v) -> str | None:
        if v == "auto":
            return None
        why = self.domain.check(v)
        return None if why is None else f'must be "auto" or seconds: {why}'


@dataclass(frozen=True)
class Table(Domain):
    def check(self, v) -> str | None:
        return None if isinstance(v, dict) else f"must be a table, got {_what(v)}"


BOOL, TABLE, NAME = Bool(), Table(), Str(nonempty=True)
#: per attempt and for the capture: bounded, as the command line's --timeout / --wait
SECONDS = P.TIMEOUT_S
#: a captured step: long enough for any settling, short enough for the model to simulate
DURATION = Real(gt=0, le=60)
RPM_ERR = Real(ge=0, le=1e5)  # far beyond any drive's speed: a limit, not a disabled check

#: section -> key -> domain; sections and keys not listed are refused.  Ranges here are the
#: context-free ones; what depends on other keys, the spec or the board is checked in
#: load_bench and (the board's capture ring and channels) right after identify.
SCHEMA: dict[str, dict[str, object]] = {
    "bench": {"name": NAME, "out": NAME, "spec": NAME},
    "board": {"link": Link(), "node": P.NODE, "timeout_s": P.TIMEOUT_S, "retries": P.RETRIES,
              "baudrate": P.BAUDRATE, "rs485_mode": OneOf(("auto", "on", "off")),
              "bus_log": OneOf(("asc", "blf"))},
    "image": {"file": NAME, "payload": NAME, "target": OneOf(tuple(I.TARGETS)), "version": NAME, "name": Str(),
              "force": BOOL, "reset": BOOL},
    "flash": {"dsp": TABLE, "fpga": TABLE},  # their keys: hil.flash.check_vendor_section
    "params": {"write": BOOL},
    "scenario": {"mode": OneOf(("velocity", "position")), "target": Real(), "controller": OneOf(tuple(CONTROLLERS)),
                 "duration_s": DURATION, "file": NAME},
    # pre: the capture_arm field is u32 (the board's ring bounds it further); decimation: u16
    "capture": {"channels": Names(tuple(P.PROTO.channels), "channel"), "pre": Int(ge=1, le=2**31),
                "decimation": Int(ge=1, le=0xFFFF), "wait_s": SECONDS},
    "compare": {"signals": Names(tuple(dict.fromkeys(MODEL_NAMES.values())), "signal", nonempty=True),
                "delay": AutoOr(Real())},  # |delay| <= duration_s / 2, below
    "limits": {"omega_err_max_rpm": RPM_ERR, "omega_err_rms_rpm": RPM_ERR, "iq_err_max_a": Real(ge=0, le=1e4),
               "overshoot_pct_max": Real(ge=0, le=1000), "settling_ms_max": Real(ge=0, le=1e3 * DURATION.le),
               "settling_band_pct": Real(gt=0, le=100), "readout_complete": BOOL},
}
REQUIRED = ("board", "scenario")


class BenchError(InputError):
    """A bench file that cannot be run: ``FILE: KEY: reason`` (exit 2, nothing written, the
    board not asked to change anything)."""

    def __init__(self, file, key: str, reason: str):
        super().__init__(file, key, reason)


def in_domain(f, key: str, v, domain):
    """:func:`firmware_model.inputs.checked`, refusing as a :class:`BenchError` (its exit code
    and message)."""
    try:
        return checked(f, key, v, domain)
    except InputError as e:
        raise BenchError(e.file, e.key, e.reason) from None


def read_toml(f: Path) -> dict:
    """The TOML document of bench file ``f``, or :class:`BenchError`."""
    try:
        return tomllib.loads(f.read_text(encoding="utf-8"))
    except OSError as e:
        raise BenchError(f, "", f"cannot read: {e.strerror or e}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise BenchError(f, "", f"not valid TOML: {e}") from None


def check_document(f: Path, doc: dict) -> None:
    """Every section and key known, every value in its :data:`SCHEMA` domain (the [flash.*]
    tools by :func:`hil.flash.check_vendor_section`), in the file's order.  Shared with
    ``hilkit board flash --bench``, so one bench file is read alike by both."""
    from . import flash as F

    for s, sec in doc.items():
        if s not in SCHEMA:
            raise BenchError(f, s, f"unknown section (known: {', '.join(SCHEMA)})")
        if not isinstance(sec, dict):
            raise BenchError(f, s, f"must be a table [{s}]")
        for k, v in sec.items():
            if k not in SCHEMA[s]:
                raise BenchError(f, f"{s}.{k}", f"unknown key (known: {', '.join(SCHEMA[s])})")
            in_domain(f, f"{s}.{k}", v, SCHEMA[s][k])
            if s == "flash":
                F.check_vendor_section(f, k, v)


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
    #: the key that sets duration_s: scenario.duration_s, or scenario.file when the file's is used
    duration_key: str = "scenario.duration_s"

    @property
    def sample_hz(self) -> int:
        return int(self.params.spec["rates"]["velocity_loop_hz"])

    @property
    def post(self) -> int:
        """Samples from the step on."""
        return max(2, round(self.duration_s * self.sample_hz / self.decimation))


def _get(f, sec: dict, section: str, key: str, default=None, required: bool = False):
    """``sec[key]`` in its domain (an integer becomes a float for a real), the default, or the
    refusal of a missing required key."""
    if key not in sec:
        if required:
            raise BenchError(f, f"{section}.{key}", "missing key")
        return default
    return in_domain(f, f"{section}.{key}", sec[key], SCHEMA[section][key])


def _load_image(f, base: Path, sec: dict):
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
    try:
        version = I.parse_version(_get(f, sec, "image", "version", "0.0.0"))
    except ValueError as e:
        raise BenchError(f, "image.version", str(e)) from None
    name = _get(f, sec, "image", "name", "")
    if len(name.encode("ascii", "replace")) > 32 or not name.isascii():
        raise BenchError(f, "image.name", "must be ASCII, at most 32 bytes")
    try:
        payload = p.read_bytes()
    except OSError as e:
        raise BenchError(f, "image.payload", f"{p}: cannot read: {e.strerror or e}") from None
    if not payload:
        raise BenchError(f, "image.payload", f"{p}: empty")
    try:
        return I.Image(target, version, payload, name)
    except (ValueError, I.ImageError) as e:  # e.g. a payload larger than the format holds
        raise BenchError(f, "image.payload", f"{p}: {e}") from None


def _scenario_file(f, base: Path, ref: str):
    """(mode, target, controller, duration_s) from a firmware_model scenario file; what the
    run takes from it lies in the bench keys' domains (refusals name scenario.file)."""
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
    for what, v, dom in (("its first reference value", target, SCHEMA["scenario"]["target"]),
                         ("its duration after the first reference point", sc.duration_s - t0, DURATION)):
        why = dom.check(v)
        if why:
            raise BenchError(f, "scenario.file", f"{sc.path}: {what} {why}")
    return sc.kind, target, sc.controller, sc.duration_s - t0


def _out_dir(f, out, bench_sec: dict, name: str) -> Path:
    """The output folder: replaced only if it is an earlier run's, and creatable (checked now:
    a run must not find out at its end that it cannot keep its results)."""
    key = "--out" if out is not None else "bench.out"
    out_dir = Path(out) if out is not None else Path(_get(f, bench_sec, "bench", "out", f"bench-out/{name}"))
    if out_dir.exists() and not (out_dir / "summary.json").is_file():
        raise BenchError(f, key, f"{out_dir} exists and is not a bench run's output (no summary.json): not replaced")
    parent = out_dir.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise BenchError(f, key, f"{out_dir}: cannot be made ({parent} is not a writable folder)")
    return out_dir


def load_bench(path: str | Path, out: str | Path | None = None) -> Bench:
    """Read and check a bench file; raises :class:`BenchError` (``FILE: KEY: reason``).  Nothing
    is sent or written here."""
    f = Path(path)
    doc = read_toml(f)
    check_document(f, doc)
    for s in REQUIRED:
        if s not in doc:
            raise BenchError(f, s, "missing section")
    base = f.resolve().parent
    bench_sec = doc.get("bench", {})
    name = _get(f, bench_sec, "bench", "name", f.stem)
    if any(c in name for c in "/\\") or name in (".", ".."):
        raise BenchError(f, "bench.name", f"{name!r}: names the output folder bench-out/NAME: no path separators")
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
    timeout_s = _get(f, b, "board", "timeout_s", P.PROTO.timeout_s)
    retries = _get(f, b, "board", "retries", P.PROTO.retries)
    baudrate = _get(f, b, "board", "baudrate", 115200)
    rs485_mode = _get(f, b, "board", "rs485_mode", "auto")
    bus_log = _get(f, b, "board", "bus_log", "asc")
    # image and vendor tools (their sections checked with the document)
    img_sec = doc.get("image", {})
    image = _load_image(f, base, img_sec)
    image_force = _get(f, img_sec, "image", "force", False)
    image_reset = _get(f, img_sec, "image", "reset", True)
    flash = {"flash": doc.get("flash", {}), "_path": str(f)}
    params_write = _get(f, doc.get("params", {}), "params", "write", True)
    # scenario
    sc = doc["scenario"]
    scen_file = _get(f, sc, "scenario", "file")
    duration_key = "scenario.duration_s"
    if scen_file is not None:
        for k in ("mode", "target"):
            if k in sc:
                raise BenchError(f, f"scenario.{k}", "give scenario.file or mode and target, not both")
        mode, target, controller, duration_s = _scenario_file(f, base, scen_file)
        if controller not in CONTROLLERS:
            raise BenchError(f, "scenario.file", f"controller {controller!r} is not one of {', '.join(CONTROLLERS)}")
        controller = _get(f, sc, "scenario", "controller", controller)
        if "duration_s" not in sc:
            duration_key = "scenario.file"
        duration_s = _get(f, sc, "scenario", "duration_s", duration_s)
    else:
        mode = _get(f, sc, "scenario", "mode", required=True)
        target = _get(f, sc, "scenario", "target", required=True)
        controller = _get(f, sc, "scenario", "controller", "rcsmc")
        duration_s = _get(f, sc, "scenario", "duration_s", 0.03)
    target_key = "scenario.file" if scen_file is not None else "scenario.target"
    if target == 0:
        raise BenchError(f, target_key, "a step of 0 has no edge to trigger on")
    code = _target_code(params, mode, target)
    fmt = params.signals["omega" if mode == "velocity" else "position"].fmt
    if abs(code) > fmt.max_code:
        raise BenchError(f, target_key, f"{target:g} {'rpm' if mode == 'velocity' else 'turns'} is "
                                        f"outside the {fmt} format")
    # capture
    cap = doc.get("capture", {})
    extra = _get(f, cap, "capture", "channels", [])
    need = ["omega", "omega_ref", "iq_ref"] + (["theta", "theta_ref"] if mode == "position" else [])
    channels = need + [c for c in extra if c not in need]
    pre = _get(f, cap, "capture", "pre", 100)
    decimation = _get(f, cap, "capture", "decimation", 1)
    history_s = pre * decimation / params.spec["rates"]["velocity_loop_hz"]
    if history_s > SECONDS.le:  # the run waits for this history before the step: bounded as every wait
        raise BenchError(f, "capture.pre", f"{pre} samples at decimation {decimation} are {history_s:g} s of history "
                                           f"before the step: at most {SECONDS.le:g} s")
    # the capture is done duration_s after the step: a wait shorter than that never sees it
    wait_s = _get(f, cap, "capture", "wait_s", max(10.0, 2.0 * duration_s))
    if wait_s <= duration_s:
        raise BenchError(f, "capture.wait_s", f"{wait_s:g} s is not longer than the {duration_s:g} s captured after "
                                              f"the step ({duration_key})")
    # compare
    cmp = doc.get("compare", {})
    signals = _get(f, cmp, "compare", "signals", ["omega", "w_ref", "iq_ref"] + (["theta"] if mode == "position"
                                                                                 else []))
    known = {MODEL_NAMES[c] for c in channels if c in MODEL_NAMES}
    for s in signals:
        if s not in known:
            raise BenchError(f, "compare.signals", f"{s!r} is not a compared signal (these are: "
                                                   f"{', '.join(sorted(known))})")
    delay = _get(f, cmp, "compare", "delay", 0.0)
    if delay != "auto" and abs(delay) > duration_s / 2:  # at least half the captured step is compared
        raise BenchError(f, "compare.delay", f"|{delay:g}| s exceeds half the {duration_s:g} s captured after the step")
    # limits
    lim_sec = doc.get("limits", {})
    limits = {k: v for k in LIMITS if (v := _get(f, lim_sec, "limits", k)) is not None}
    for k, sig in (("omega_err_max_rpm", "omega"), ("omega_err_rms_rpm", "omega"), ("iq_err_max_a", "iq_ref")):
        if k in limits and sig not in signals:
            raise BenchError(f, f"limits.{k}", f"needs {sig!r} in compare.signals")
    band = _get(f, lim_sec, "limits", "settling_band_pct", 2.0)
    out_dir = _out_dir(f, out, bench_sec, name)
    return Bench(path=f, name=name, out=out_dir, params=params, link=link, node=node, timeout_s=timeout_s,
                 retries=retries, baudrate=baudrate, rs485_mode=rs485_mode, bus_log=bus_log, image=image,
                 image_force=image_force, image_reset=image_reset, flash=flash, params_write=params_write, mode=mode,
                 target=float(target), controller=controller, duration_s=duration_s, scenario_file=scen_file,
                 channels=channels, pre=pre, decimation=decimation, wait_s=wait_s, compare_signals=list(signals),
                 delay=delay, limits=limits, settling_band_pct=band, duration_key=duration_key)


def check_board(bench: Bench, ident: dict, theta: int | None = None) -> None:
    """Refuse ``bench`` for what only the board tells: its channels and capture ring (identify)
    and, for a position step, where its rotor is (``theta``, a status read) -- asked before
    anything on the board changes, naming the key the user has to change."""
    f, n_ch, ring = bench.path, len(bench.channels), ident["ring_words"]
    for c in bench.channels:
        if P.PROTO.channels[c].id >= ident["n_channels"]:
            key = "scenario.mode" if c in ("omega", "omega_ref", "iq_ref", "theta", "theta_ref") else "capture.channels"
            raise BenchError(f, key, f"the board has {ident['n_channels']} capture channels: no {c!r} "
                                     f"(id {P.PROTO.channels[c].id})")
    per = ring // n_ch  # samples per channel the ring holds
    if bench.pre + 2 > per:  # the step needs at least 2 samples after the pre-trigger history
        raise BenchError(f, "capture.pre", f"{bench.pre} samples x {n_ch} channels leave no room after the step in "
                                           f"the board's capture ring ({ring} words): at most {per - 2}")
    if bench.pre + bench.post > per:
        most = (per - bench.pre) * bench.decimation / bench.sample_hz
        raise BenchError(f, bench.duration_key,
                         f"{bench.duration_s:g} s after the step is {bench.post} samples at decimation "
                         f"{bench.decimation}; with capture.pre = {bench.pre} and {n_ch} channels that needs "
                         f"{(bench.pre + bench.post) * n_ch} words of the board's capture ring ({ring}): at most "
                         f"{math.floor(most * 1e6) / 1e6:g} s, or raise capture.decimation")
    if theta is not None:
        fmt = bench.params.signals["position"].fmt
        goal = theta + _target_code(bench.params, "position", bench.target)
        if abs(goal) > fmt.max_code:
            raise BenchError(f, "scenario.target", f"from where the rotor rests ({theta * 2.0 ** -fmt.f:g} turns) "
                                                   f"{bench.target:g} turns reach {goal * 2.0 ** -fmt.f:g}, outside "
                                                   f"the {fmt} format")


def _target_code(params, mode: str, target: float) -> int:
    """A step's target (rpm or turns) as the board's reference code (the range is the caller's)."""
    return round(target * P.channel_scale(params, "omega_ref" if mode == "velocity" else "theta_ref")[0])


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
    # the run writes into a hidden staging folder beside OUT: a refusal (even one found after
    # identify) leaves the tree as it was, a link or board error keeps it as OUT.partial, a
    # finished run becomes OUT
    made = _first_missing(bench.out.absolute().parent)
    bench.out.absolute().parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{bench.out.name}.", suffix=".running", dir=bench.out.absolute().parent))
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
        _discard(tmp, made)
        raise
    h = Board(t, node=bench.node, timeout=bench.timeout_s, retries=bench.retries)
    failed_early = None
    try:
        ident = h.identify()
        # what only the board can refuse, before it is asked to change anything (identify and
        # status only read)
        check_board(bench, ident, h.status()["theta"] if bench.mode == "position" else None)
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
        length = bench.pre + bench.post  # fits the board's ring: check_board
        w_rest = _park(h, bench)
        theta0 = h.status()["theta"]
        code = _target_code(params, bench.mode, bench.target)
        if bench.mode == "position":
            code += theta0  # relative to where the rotor rests
        sign = 1 if bench.target > 0 else -1
        level = code // 2 if bench.mode == "velocity" else sign  # omega_ref: half the step, or its first code
        n = h.arm(bench.channels, trigger="omega_ref", level_code=level, edge="rising" if sign > 0 else "falling",
                  pre_trigger=bench.pre, length=length, decimation=bench.decimation)
        history_s = (bench.pre + 2) * bench.decimation / bench.sample_hz  # the pre-trigger history
        _wait_board_time(h, history_s, timeout_s=10.0 + 2.0 * history_s)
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
        if isinstance(e, BenchError):  # refused after identify, before the board acted: nothing kept
            _discard(tmp, made)
        elif tmp.exists():  # the board may have acted: keep what there is
            _keep(tmp, bench.out.with_name(bench.out.name + ".partial"))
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
    try:  # the image now running was checked against the one before it: its sizes may differ
        check_board(bench, ident)
    except BenchError as e:
        raise F.FlashError(f"the board was flashed and reset, and the image it now runs does not fit the bench "
                           f"file: {e.key}: {e.reason}") from None
    prog.step(f"reset: the board runs {img.version_str} from bank {'AB'[ident['image_bank']]}")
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
    _keep(tmp, bench.out)
    stale = bench.out.with_name(bench.out.name + ".partial")  # an earlier failed run's
    if stale.exists():
        shutil.rmtree(stale)
    prog.step(f"wrote {bench.out}/: " + ", ".join(sorted(p.name for p in bench.out.iterdir()
                                                        if not p.name.endswith(".png"))) + ", *.png")
    print(f"bench {bench.name}: {'PASS' if ok else 'FAIL'}" + (f" ({error})" if error else ""))
    for c in checks:
        print(c.line())
    return 0 if ok else 1
