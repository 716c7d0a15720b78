"""The bench file of ``hilkit board run`` (and of ``hilkit board flash --bench``): its schema and
:func:`load_bench`, which reads it into a checked :class:`Bench`.

Why a file: a bench run is repeated (after every firmware change, on every board); the file
names everything that decides the result, so two runs of one file are comparable.

A bench file is TOML; input paths are relative to the bench file, ``out`` to the current
directory (``examples/bench.toml`` is one).  :data:`SCHEMA` is its every section and key with
the key's domain, default and meaning; sections and keys not listed are refused.

Checked in three rounds, each naming the key to change (:class:`BenchError`,
``FILE: KEY: reason``): every value against its domain (type, finite, range), in the file's
order (:func:`check_document`); then, section by section in the table's order, the defaults
and what depends on other keys, the spec and the files the keys name (:func:`load_bench`);
then, right after identify and before the board is asked to change anything, against what only
the board tells (:func:`check_board`: capture ring, channels, where the rotor rests).
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from firmware_model.inputs import Domain, InputError, Int, Real, Str, checked

from . import image, protocol
from .host import CONTROLLERS
from .transport import Link

if TYPE_CHECKING:
    from firmware_model.spec.params import Params

#: the plants a bench model can put behind the bit-true DSP (hil.emulator.PLANTS' names)
PLANTS = ("ideal", "fpga")
#: the model names of the board's channels, for the comparison
MODEL_NAMES = {"omega": "omega", "omega_ref": "w_ref", "iq_ref": "iq_ref", "theta": "theta"}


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
            alts = (
                ", ".join(self.choices[:-1]) + f" or {self.choices[-1]}" if len(self.choices) > 1 else self.choices[0]
            )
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
SECONDS = protocol.TIMEOUT_S
#: a captured step: long enough for any settling, short enough for the model to simulate
DURATION_MAX_S = 60
DURATION = Real(gt=0, le=DURATION_MAX_S)
RPM_ERR = Real(ge=0, le=1e5)  # far beyond any drive's speed: a limit, not a disabled check


# --- the schema ----------------------------------------------------------------------------


class Key(NamedTuple):
    """A bench-file key.  ``default`` is a value, or a function of the :class:`_Reading` when it
    depends on the file or on keys read before it (in the table's order)."""

    domain: Domain
    default: Any = None
    required: bool = False
    meaning: str = ""


def _default_signals(r: _Reading) -> list[str]:
    return ["omega", "w_ref", "iq_ref"] + (["theta"] if r.v["scenario.mode"] == "position" else [])


#: section -> key -> (domain, default, required, meaning); sections and keys not listed are
#: refused.  Ranges here are the context-free ones; what depends on other keys, the spec or the
#: board is checked by :data:`THEN` and (the board's capture ring and channels) right after identify.
SCHEMA: dict[str, dict[str, Key]] = {
    "bench": {
        "name": Key(NAME, lambda r: r.f.stem, meaning="names the run (no path separators)"),
        "out": Key(
            NAME,
            lambda r: f"bench-out/{r.v['bench.name']}",
            meaning="output folder, replaced by a new run (relative to the current directory)",
        ),
        "spec": Key(NAME, None, meaning="drive spec (default: the paper's)"),
    },
    "board": {
        "link": Key(Link(), required=True, meaning='"rs485:PORT" or "can:INTERFACE:CHANNEL" (python-can)'),
        "node": Key(protocol.NODE, protocol.PROTO.node_default, meaning="the board's node"),
        "timeout_s": Key(protocol.TIMEOUT_S, protocol.PROTO.timeout_s, meaning="per attempt"),
        "retries": Key(protocol.RETRIES, protocol.PROTO.retries, meaning="repeats of a request after a timeout"),
        "baudrate": Key(protocol.BAUDRATE, 115200, meaning="RS485"),
        "rs485_mode": Key(OneOf(("auto", "on", "off")), "auto", meaning="RS485: RTS direction control"),
        "bus_log": Key(OneOf(("asc", "blf")), "asc", meaning="CAN: the format of python-can's can.Logger"),
    },
    # optional: no flash step without it; file, or payload with target / version / name
    "image": {
        "file": Key(NAME, meaning="a hilkit image (hilkit board image)"),
        "payload": Key(NAME, meaning="raw bytes, packed here with target / version / name"),
        "target": Key(OneOf(tuple(image.TARGETS)), "dsp", meaning="with payload"),
        "version": Key(NAME, "0.0.0", meaning="with payload"),
        "name": Key(Str(), "", meaning="with payload: ASCII, at most 32 bytes"),
        "force": Key(BOOL, False, meaning="flash even if the board runs (or has committed) this image"),
        "reset": Key(
            BOOL,
            True,
            meaning="restart the board into a flashed (or committed, not running) image, so the "
            "run tests it; false: it runs after a power cycle",
        ),
    },
    # their keys: hil.flash.check_vendor_section
    "flash": {
        "dsp": Key(TABLE, meaning="the DSP's vendor tool instead of the bootloader (hil.flash)"),
        "fpga": Key(TABLE, meaning="the FPGA's vendor tool instead of the bootloader (hil.flash)"),
    },
    "params": {
        "write": Key(BOOL, True, meaning="false: read and check only"),
    },
    # mode and target, or file
    "scenario": {
        "mode": Key(
            OneOf(("velocity", "position")),
            required=True,
            meaning="velocity (target in rpm) or position (target in turns, relative)",
        ),
        "target": Key(Real(), required=True, meaning="the step's target"),
        "controller": Key(OneOf(tuple(CONTROLLERS)), "rcsmc", meaning="the board's velocity controller"),
        "duration_s": Key(DURATION, 0.03, meaning="captured after the step"),
        "file": Key(
            NAME,
            meaning="a firmware_model scenario (name or path): its kind, its first reference value "
            "(rpm, or degrees -> turns), controller, duration",
        ),
    },
    # pre: the capture_arm field is u32 (the board's ring bounds it further); decimation: u16
    "capture": {
        "channels": Key(
            Names(tuple(protocol.PROTO.channels), "channel"),
            (),
            meaning="extra channels: omega, omega_ref, iq_ref (+ theta, theta_ref for a position step) "
            "are always captured",
        ),
        "pre": Key(Int(ge=1, le=2**31), 100, meaning="samples before the step"),
        "decimation": Key(Int(ge=1, le=0xFFFF), 1, meaning="every N-th velocity-loop sample"),
        # the capture is done duration_s after the step: a wait shorter than that never sees it
        "wait_s": Key(
            SECONDS,
            lambda r: max(10.0, 2.0 * r.v["scenario.duration_s"]),
            meaning="for the capture to finish (default: 10, or twice duration_s)",
        ),
    },
    "compare": {
        "signals": Key(
            Names(tuple(dict.fromkeys(MODEL_NAMES.values())), "signal", nonempty=True),
            _default_signals,
            meaning="model names (the board's omega_ref is w_ref)",
        ),
        "delay": Key(AutoOr(Real()), 0.0, meaning='s, or "auto"; |delay| <= duration_s / 2'),
    },
    # the model the board is compared with: the plant behind the board's firmware
    "model": {
        "plant": Key(
            OneOf(PLANTS),
            "ideal",
            meaning='the board\'s plant: "ideal" (`hilkit board emulate`: ideal current loop, exact '
            'speed) or "fpga" (the bit-true FPGA and the motor: `board emulate --plant fpga`, a bench '
            "board on its motor); the model runs the bit-true DSP on it",
        ),
    },
    # each optional (no default); a run passes when every given one holds
    "limits": {
        "omega_err_max_rpm": Key(RPM_ERR, meaning="max |omega_board - omega_model|"),
        "omega_err_rms_rpm": Key(RPM_ERR, meaning="rms of omega_board - omega_model"),
        "iq_err_max_a": Key(Real(ge=0, le=1e4), meaning="max |iq_ref_board - iq_ref_model|"),
        "overshoot_pct_max": Key(Real(ge=0, le=1000), meaning="of the board's response (omega, or theta for position)"),
        "settling_ms_max": Key(
            Real(ge=0, le=1e3 * DURATION_MAX_S), meaning="into +-settling_band_pct of the target, and staying there"
        ),
        "settling_band_pct": Key(Real(gt=0, le=100), 2.0, meaning="a setting, not a limit"),
        "readout_complete": Key(BOOL, meaning="every sample read out, CRC-32 checked (checked unless false)"),
    },
}
#: a section with a required key is required itself (its absence is refused as the section's)
REQUIRED = tuple(s for s, keys in SCHEMA.items() if any(k.required for k in keys.values()))
#: the limits: every [limits] key but the settling band
LIMITS = tuple(k for k in SCHEMA["limits"] if k != "settling_band_pct")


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


def check_document(f: Path, doc: dict) -> dict:
    """Every section and key known, every value in its :data:`SCHEMA` domain (the [flash.*]
    tools by :func:`hil.flash.check_vendor_section`), in the file's order; returns the checked
    values (a TOML integer for a real is a float).  Shared with ``hilkit board flash --bench``,
    so one bench file is read alike by both."""
    from . import flash

    values: dict[str, dict] = {}
    for s, sec in doc.items():
        if s not in SCHEMA:
            raise BenchError(f, s, f"unknown section (known: {', '.join(SCHEMA)})")
        if not isinstance(sec, dict):
            raise BenchError(f, s, f"must be a table [{s}]")
        values[s] = {}
        for k, v in sec.items():
            if k not in SCHEMA[s]:
                raise BenchError(f, f"{s}.{k}", f"unknown key (known: {', '.join(SCHEMA[s])})")
            values[s][k] = in_domain(f, f"{s}.{k}", v, SCHEMA[s][k].domain)
            if s == "flash":  # the one section of tables: each has its own schema, the tool's
                flash.check_vendor_section(f, k, v)
    return values


@dataclass
class BoardLink:
    """The [board] section of a bench file (a bench file's and an arm bench's): how to reach it."""

    link: str
    node: int
    timeout_s: float
    retries: int
    baudrate: int
    rs485_mode: str
    bus_log: str

    @classmethod
    def of(cls, v: dict) -> dict:
        """The fields from a bench file's values ``{"board.KEY": value}``."""
        return {k: v[f"board.{k}"] for k in cls.__dataclass_fields__}


@dataclass
class Bench(BoardLink):
    """A checked bench file (see the module doc); paths resolved."""

    path: Path
    name: str
    out: Path
    params: Params
    image: image.Image | None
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
    plant: str = "ideal"
    limits: dict = field(default_factory=dict)
    settling_band_pct: float = 2.0
    #: the key that sets duration_s: scenario.duration_s, or scenario.file when the file's is used
    duration_key: str = "scenario.duration_s"
    #: the board's A2L text when the run measures over XCP DAQ (``board run --protocol xcp``)
    xcp_a2l: str | None = None

    @property
    def sample_hz(self) -> int:
        return int(self.params.spec["rates"]["velocity_loop_hz"])

    @property
    def post(self) -> int:
        """Samples from the step on."""
        return max(2, round(self.duration_s * self.sample_hz / self.decimation))

    @property
    def samples(self) -> int:
        """Samples per channel captured."""
        return self.pre + self.post


# --- reading a file: the table walked section by section, then what the keys give together ------


@dataclass
class _Reading:
    """A bench file while it is read."""

    f: Path
    base: Path  # input paths are relative to the bench file
    v: dict[str, Any] = field(default_factory=dict)  # "section.key" -> its value (given, or the default)
    # what the section checks derive
    params: Any = None  # firmware_model.spec.params.Params
    image: image.Image | None = None
    duration_key: str = "scenario.duration_s"
    channels: list[str] = field(default_factory=list)
    limits: dict = field(default_factory=dict)


def load_bench(path: str | Path, out: str | Path | None = None) -> Bench:
    """Read and check a bench file; raises :class:`BenchError` (``FILE: KEY: reason``).  Nothing
    is sent or written here."""
    f = Path(path)
    doc = check_document(f, read_toml(f))
    r = _read(f, doc)
    v = r.v
    return Bench(
        path=f,
        name=v["bench.name"],
        out=_out_dir(f, out, v["bench.out"]),
        params=r.params,
        **BoardLink.of(v),
        image=r.image,
        image_force=v["image.force"],
        image_reset=v["image.reset"],
        flash={"flash": doc.get("flash", {}), "_path": str(f)},
        params_write=v["params.write"],
        mode=v["scenario.mode"],
        target=float(v["scenario.target"]),
        controller=v["scenario.controller"],
        duration_s=v["scenario.duration_s"],
        scenario_file=v["scenario.file"],
        channels=r.channels,
        pre=v["capture.pre"],
        decimation=v["capture.decimation"],
        wait_s=v["capture.wait_s"],
        compare_signals=list(v["compare.signals"]),
        delay=v["compare.delay"],
        plant=v["model.plant"],
        limits=r.limits,
        settling_band_pct=v["limits.settling_band_pct"],
        duration_key=r.duration_key,
    )


def _read(f: Path, doc: dict) -> _Reading:
    """Every :data:`SCHEMA` key's value: given, from a file the section names
    (:data:`DEFAULTS_FROM`), or the default -- or the refusal of a missing required key; each
    section's :data:`THEN` once it is read."""
    for s in REQUIRED:
        if s not in doc:
            raise BenchError(f, s, "missing section")
    r = _Reading(f, f.resolve().parent)
    for s, keys in SCHEMA.items():
        sec = doc.get(s, {})
        given = DEFAULTS_FROM[s](r, sec) if s in DEFAULTS_FROM else {}
        for k, (_, default, required, _) in keys.items():
            if k in sec:
                r.v[f"{s}.{k}"] = sec[k]
            elif k in given:
                r.v[f"{s}.{k}"] = given[k]
            elif required:
                raise BenchError(f, f"{s}.{k}", "missing key")
            else:
                r.v[f"{s}.{k}"] = default(r) if callable(default) else default
        if s in THEN:
            THEN[s](r, sec)
    return r


def _bench(r: _Reading, sec: dict) -> None:
    name = r.v["bench.name"]
    if any(c in name for c in "/\\") or name in (".", ".."):
        raise BenchError(r.f, "bench.name", f"{name!r}: names the output folder bench-out/NAME: no path separators")
    from firmware_model.build import load_params
    from firmware_model.spec.schema import SpecError

    spec_path = r.v["bench.spec"]
    try:
        r.params = load_params(r.base / spec_path if spec_path else None)
    except SpecError as e:
        raise BenchError(r.f, "bench.spec", str(e)) from None
    except OSError as e:
        raise BenchError(r.f, "bench.spec", f"cannot read: {e}") from None


def _image(r: _Reading, sec: dict) -> None:
    r.image = _load_image(r, sec) if sec else None


def _load_image(r: _Reading, sec: dict):
    f = r.f
    has_file, has_payload = "file" in sec, "payload" in sec
    if has_file == has_payload:
        raise BenchError(f, "image", "give exactly one of file (a hilkit image) or payload (raw bytes)")
    if has_file:
        extra = sorted({"target", "version", "name"} & set(sec))
        if extra:
            raise BenchError(f, f"image.{extra[0]}", "only with payload (an image file has its own header)")
        try:
            return image.load(r.base / sec["file"])
        except image.ImageError as e:
            raise BenchError(f, "image.file", str(e)) from None
    p = r.base / sec["payload"]
    try:
        version = image.parse_version(r.v["image.version"])
    except ValueError as e:
        raise BenchError(f, "image.version", str(e)) from None
    name = r.v["image.name"]
    if len(name.encode("ascii", "replace")) > 32 or not name.isascii():
        raise BenchError(f, "image.name", "must be ASCII, at most 32 bytes")
    try:
        payload = p.read_bytes()
    except OSError as e:
        raise BenchError(f, "image.payload", f"{p}: cannot read: {e.strerror or e}") from None
    if not payload:
        raise BenchError(f, "image.payload", f"{p}: empty")
    try:
        return image.Image(r.v["image.target"], version, payload, name)
    except (ValueError, image.ImageError) as e:  # e.g. a payload larger than the format holds
        raise BenchError(f, "image.payload", f"{p}: {e}") from None


def _scenario_defaults(r: _Reading, sec: dict) -> dict:
    """With ``scenario.file``: the scenario's mode, target, controller and duration, as the
    section's values (the bench file's controller and duration_s still override them)."""
    if "file" not in sec:
        return {}
    for k in ("mode", "target"):
        if k in sec:
            raise BenchError(r.f, f"scenario.{k}", "give scenario.file or mode and target, not both")
    mode, target, controller, duration_s = _scenario_file(r.f, r.base, sec["file"])
    if controller not in CONTROLLERS:
        raise BenchError(r.f, "scenario.file", f"controller {controller!r} is not one of {', '.join(CONTROLLERS)}")
    return {"mode": mode, "target": target, "controller": controller, "duration_s": duration_s}


def _scenario_file(f, base: Path, ref: str):
    """(mode, target, controller, duration_s) from a firmware_model scenario file; what the
    run takes from it lies in the bench keys' domains (refusals name scenario.file)."""
    from firmware_model.sim import scenario

    p = base / ref if (base / ref).exists() else Path(ref)
    try:
        sc = scenario.load(p if p.exists() else ref)
    except scenario.ScenarioError as e:
        raise BenchError(f, "scenario.file", str(e)) from None
    if len(sc.reference.t) == 0:
        raise BenchError(f, "scenario.file", f"{sc.path}: the reference has no points")
    unsupported = [
        what
        for what, bad in (
            ("a load profile", len(sc.load.t) and np.any(sc.load.v != 0)),
            ("feedback noise", sc.noise_std_rpm > 0),
            ("a plant perturbation", (sc.rs_scale, sc.j_scale, sc.b_scale) != (1, 1, 1)),
        )
        if bad
    ]
    if unsupported:
        raise BenchError(
            f,
            "scenario.file",
            f"{sc.path}: has {', '.join(unsupported)}: a board run applies "
            f"only the first reference step (load: hilkit board emulate --load-nm)",
        )
    t0, v0 = float(sc.reference.t[0]), float(sc.reference.v[0])
    target = v0 if sc.kind == "velocity" else v0 / 360.0
    for what, v, dom in (
        ("its first reference value", target, SCHEMA["scenario"]["target"].domain),
        ("its duration after the first reference point", sc.duration_s - t0, DURATION),
    ):
        why = dom.check(v)
        if why:
            raise BenchError(f, "scenario.file", f"{sc.path}: {what} {why}")
    return sc.kind, target, sc.controller, sc.duration_s - t0


def _scenario(r: _Reading, sec: dict) -> None:
    from_file = r.v["scenario.file"] is not None
    r.duration_key = "scenario.file" if from_file and "duration_s" not in sec else "scenario.duration_s"
    mode, target, params = r.v["scenario.mode"], r.v["scenario.target"], r.params
    key = "scenario.file" if from_file else "scenario.target"
    if target == 0:
        raise BenchError(r.f, key, "a step of 0 has no edge to trigger on")
    code = target_code(params, mode, target)
    fmt = params.signals["omega" if mode == "velocity" else "position"].fmt
    if abs(code) > fmt.max_code:
        raise BenchError(r.f, key, f"{target:g} {'rpm' if mode == 'velocity' else 'turns'} is outside the {fmt} format")


def _capture(r: _Reading, sec: dict) -> None:
    v = r.v
    need = ["omega", "omega_ref", "iq_ref"] + (["theta", "theta_ref"] if v["scenario.mode"] == "position" else [])
    r.channels = need + [c for c in v["capture.channels"] if c not in need]
    pre, decimation = v["capture.pre"], v["capture.decimation"]
    history_s = pre * decimation / r.params.spec["rates"]["velocity_loop_hz"]
    if history_s > SECONDS.le:  # the run waits for this history before the step: bounded as every wait
        raise BenchError(
            r.f,
            "capture.pre",
            f"{pre} samples at decimation {decimation} are {history_s:g} s of "
            f"history before the step: at most {SECONDS.le:g} s",
        )
    wait_s, duration_s = v["capture.wait_s"], v["scenario.duration_s"]
    if wait_s <= duration_s:
        raise BenchError(
            r.f,
            "capture.wait_s",
            f"{wait_s:g} s is not longer than the {duration_s:g} s captured after the step ({r.duration_key})",
        )


def _compare(r: _Reading, sec: dict) -> None:
    known = {MODEL_NAMES[c] for c in r.channels if c in MODEL_NAMES}
    for s in r.v["compare.signals"]:
        if s not in known:
            raise BenchError(
                r.f, "compare.signals", f"{s!r} is not a compared signal (these are: {', '.join(sorted(known))})"
            )
    delay, duration_s = r.v["compare.delay"], r.v["scenario.duration_s"]
    if delay != "auto" and abs(delay) > duration_s / 2:  # at least half the captured step is compared
        raise BenchError(
            r.f, "compare.delay", f"|{delay:g}| s exceeds half the {duration_s:g} s captured after the step"
        )


def _limits(r: _Reading, sec: dict) -> None:
    r.limits = limits = {k: v for k in LIMITS if (v := r.v[f"limits.{k}"]) is not None}
    for k, sig in (("omega_err_max_rpm", "omega"), ("omega_err_rms_rpm", "omega"), ("iq_err_max_a", "iq_ref")):
        if k in limits and sig not in r.v["compare.signals"]:
            raise BenchError(r.f, f"limits.{k}", f"needs {sig!r} in compare.signals")


#: section -> the values a file the section names gives it (defaults that make its required keys optional)
DEFAULTS_FROM: dict[str, Callable[[_Reading, dict], dict]] = {"scenario": _scenario_defaults}
#: section -> what its values give together, checked (and derived) once the section is read:
#: a file with several faults is refused for the first in the table's order
THEN: dict[str, Callable[[_Reading, dict], None]] = {
    "bench": _bench,
    "image": _image,
    "scenario": _scenario,
    "capture": _capture,
    "compare": _compare,
    "limits": _limits,
}


def _out_dir(f, out, bench_out: str) -> Path:
    """The output folder: replaced only if it is an earlier run's, and creatable (checked now:
    a run must not find out at its end that it cannot keep its results)."""
    key = "--out" if out is not None else "bench.out"
    out_dir = Path(out) if out is not None else Path(bench_out)
    if out_dir.exists() and not (out_dir / "summary.json").is_file():
        raise BenchError(f, key, f"{out_dir} exists and is not a bench run's output (no summary.json): not replaced")
    parent = out_dir.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise BenchError(f, key, f"{out_dir}: cannot be made ({parent} is not a writable folder)")
    return out_dir


def check_board(bench: Bench, ident: dict, theta: int | None = None) -> None:
    """Refuse ``bench`` for what only the board tells: its channels and capture ring (identify)
    and, for a position step, where its rotor is (``theta``, a status read) -- asked before
    anything on the board changes, naming the key the user has to change."""
    f, n_ch, ring = bench.path, len(bench.channels), ident["ring_words"]
    for c in bench.channels:
        if protocol.PROTO.channels[c].id >= ident["n_channels"]:
            key = "scenario.mode" if c in ("omega", "omega_ref", "iq_ref", "theta", "theta_ref") else "capture.channels"
            raise BenchError(
                f,
                key,
                f"the board has {ident['n_channels']} capture channels: no {c!r} (id {protocol.PROTO.channels[c].id})",
            )
    per = ring // n_ch  # samples per channel the ring holds
    if bench.pre + 2 > per:  # the step needs at least 2 samples after the pre-trigger history
        raise BenchError(
            f,
            "capture.pre",
            f"{bench.pre} samples x {n_ch} channels leave no room after the step in "
            f"the board's capture ring ({ring} words): at most {per - 2}",
        )
    if bench.samples > per:
        most = (per - bench.pre) * bench.decimation / bench.sample_hz
        raise BenchError(
            f,
            bench.duration_key,
            f"{bench.duration_s:g} s after the step is {bench.post} samples at decimation "
            f"{bench.decimation}; with capture.pre = {bench.pre} and {n_ch} channels that needs "
            f"{bench.samples * n_ch} words of the board's capture ring ({ring}): at most "
            f"{math.floor(most * 1e6) / 1e6:g} s, or raise capture.decimation",
        )
    if theta is not None:
        fmt = bench.params.signals["position"].fmt
        goal = theta + target_code(bench.params, "position", bench.target)
        if abs(goal) > fmt.max_code:
            raise BenchError(
                f,
                "scenario.target",
                f"from where the rotor rests ({theta * 2.0**-fmt.f:g} turns) "
                f"{bench.target:g} turns reach {goal * 2.0**-fmt.f:g}, outside "
                f"the {fmt} format",
            )


def target_code(params, mode: str, target: float) -> int:
    """A step's target (rpm or turns) as the board's reference code (the range is the caller's)."""
    return round(target * protocol.channel_scale(params, "omega_ref" if mode == "velocity" else "theta_ref")[0])
