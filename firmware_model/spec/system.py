"""The system spec: several drives behind one set of rates, and (for a manipulator) the arm
they move.  One TOML file::

    [system]
    name = "paper_manipulator"
    description = "..."
    drive = "paper_drive.toml"     # the drive spec every axis starts from: rates, FPGA clock,
                                   # inverter, sensors, gains, formats (shared); a path relative
                                   # to this file, or a spec shipped with hilkit
    axes = 6
    fpgas = [["base", "shoulder", "elbow"], ["wrist1", "wrist2", "wrist3"]]
                                   # optional: the current loops' FPGAs, each the joints it
                                   # runs in its time-multiplexed order (lanes 0, 1, 2); at most
                                   # FPGA_AXES per FPGA; default consecutive groups of FPGA_AXES

    [arm]                          # the rigid-body model (plant/arm.py), its source cited
    source = "..."
    base_xyz_m = [0, 0, 0]
    tool_xyz_m = [0, 0, 0.019]     # the TCP in the flange frame
    dh_d_m, dh_a_m, dh_alpha_rad, dh_offset_rad = [...]  (one per axis)
    link_mass_kg = [...]; link_com_m = [[x, y, z], ...]; link_inertia_kgm2 = [[ixx, iyy, izz], ...]
    coulomb_band_rad_s = 1e-3
    [arm.payload]
    mass_kg = 6.0; com_m = [...]; inertia_kgm2 = [...]

    [formats.coefficients]         # optional: formats where the system's build differs from the
    inv_g_ts = { sif = [0, 9, 14] }  # drive's (one build runs every axis: each joint's codes
                                   # must fit), merged over the drive's [formats] for every axis

    [[joint]]                      # one per axis, base to wrist
    name = "base"
    gear_ratio = 101.0             # motor turns per joint turn
    viscous_nms_per_rad = 2.0      # joint friction (at the joint side of the gear)
    coulomb_nm = 3.0
    rotor_inertia_kgm2 = 4.0e-5    # the motor's rotor (and gear input) inertia
    [joint.motor]                  # the joint's motor: keys of the drive spec's [motor]
    j_kgm2 = 3.9e-4                # (missing ones are the drive spec's)
    [joint.gains]                  # optional: keys of [gains] where this joint's differ

A drive spec alone (no ``[system]``) is a one-axis system without an arm: :func:`load_system`
accepts every drive spec :func:`~firmware_model.spec.schema.load` accepts, unchanged.  Every
refusal is one :class:`~firmware_model.spec.schema.SpecError` naming the system file, the key
(``joint[3].gear_ratio``) and the reason, before anything runs; an axis's drive spec (the
drive's, with the joint's motor and gains) is validated by the drive spec's own rules.
"""

from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from firmware_model.inputs import Int, Real, Str
from firmware_model.spec.schema import SCHEMA, Spec, SpecError, validate

#: a length in the arm's geometry: metres, within 10 m (no manipulator is larger)
LENGTH = Real(ge=-10, le=10)
ANGLE = Real(ge=-2 * math.pi, le=2 * math.pi)
MASS = Real(gt=0, le=1e4)
INERTIA = Real(ge=0, le=1e4)

#: [system] keys
SYSTEM = {
    "name": Str(nonempty=True),
    "description": Str(),
    "drive": Str(nonempty=True),
    "axes": Int(ge=1, le=64),
}
#: optional [system] keys
SYSTEM_OPTIONAL = ("fpgas",)
#: axes one FPGA runs: the paper's two EP2C20 each run three current loops (mc_current_loop with
#: axes_g = 3 time-shares one chain; the resource count and the timing flow are of three)
FPGA_AXES = 3
#: [[joint]] scalar keys (plus the tables motor and gains)
JOINT = {
    "name": Str(nonempty=True),
    "gear_ratio": Real(gt=0, le=1e4),
    "viscous_nms_per_rad": Real(ge=0, le=1e6),
    "coulomb_nm": Real(ge=0, le=1e6),
    "rotor_inertia_kgm2": Real(gt=0, le=1e3),
}
#: [arm] per-axis lists -> their element domain
ARM_LISTS = {
    "dh_d_m": LENGTH,
    "dh_a_m": LENGTH,
    "dh_alpha_rad": ANGLE,
    "dh_offset_rad": ANGLE,
    "link_mass_kg": MASS,
}
ARM_VECTORS = {"link_com_m": LENGTH, "link_inertia_kgm2": INERTIA}
ARM_KEYS = (
    "source",
    "base_xyz_m",
    "tool_xyz_m",
    *ARM_LISTS,
    *ARM_VECTORS,
    "coulomb_band_rad_s",
    "payload",
)
PAYLOAD = {"mass_kg": Real(ge=0, le=1e4), "com_m": LENGTH, "inertia_kgm2": INERTIA}
#: the arm models a 6-axis serial manipulator
ARM_AXES = 6


@dataclass(frozen=True)
class Joint:
    name: str
    gear_ratio: float
    viscous_nms_per_rad: float
    coulomb_nm: float
    rotor_inertia_kgm2: float
    spec: Spec  # the axis's drive spec: the system's drive with this joint's motor and gains


@dataclass(frozen=True)
class System:
    """A validated system: its drive (the drive spec with the system's ``[formats]`` over it),
    its axes' drive specs (``joints``) and, for a manipulator, the arm (``arm``: the plain
    values of ``[arm]``, lists as given)."""

    path: str
    name: str
    drive: Spec
    joints: tuple[Joint, ...]
    arm: dict[str, Any] | None
    #: the FPGAs, each its axes (indices into ``joints``) in lane order
    fpgas: tuple[tuple[int, ...], ...] = ()

    @property
    def axes(self) -> int:
        return len(self.joints)


def default_system_path() -> Path:
    return Path(str(resources.files("firmware_model") / "data" / "paper_manipulator.toml"))


def _read(p: Path) -> dict:
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise SpecError(p, "", f"cannot read spec file ({e.strerror})") from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise SpecError(p, "", f"not UTF-8 text ({e.reason} at byte {e.start})") from None
    except tomllib.TOMLDecodeError as e:
        raise SpecError(p, "", f"not valid TOML: {e}") from None


def _check(file, key: str, v: Any, domain) -> Any:
    why = domain.check(v)
    if why:
        raise SpecError(file, key, why)
    return float(v) if isinstance(domain, Real) else v


def _table(file, key: str, v: Any, known) -> dict:
    if not isinstance(v, dict):
        raise SpecError(file, key, f"must be a table, got {type(v).__name__} {v!r}")
    for k in v:
        if k not in known:
            raise SpecError(file, f"{key}.{k}", f"unknown key (known: {', '.join(known)})")
    return v


def _vector(file, key: str, v: Any, n: int, domain) -> list[float]:
    if not isinstance(v, list) or len(v) != n:
        raise SpecError(file, key, f"must be a list of {n} numbers, got {v!r}")
    return [_check(file, f"{key}[{k}]", x, domain) for k, x in enumerate(v)]


def drive_system(drive: Spec) -> System:
    """A validated drive spec as a one-axis system (no gear, no arm): the system its firmware
    build is of."""
    joint = Joint(drive["drive"]["name"], 1.0, 0.0, 0.0, drive["motor"]["j_kgm2"], drive)
    return System(str(drive.path), drive["drive"]["name"], drive, (joint,), None, ((0,),))


def load_system(path: str | Path | None = None) -> System:
    """Read and validate a system spec (the paper's manipulator when ``path`` is None); a
    drive spec alone is a one-axis system."""
    p = Path(path) if path is not None else default_system_path()
    doc = _read(p)
    if "system" not in doc:  # a drive spec: one axis, no arm
        return drive_system(validate(doc, p))
    for s in doc:
        if s not in ("system", "arm", "joint", "formats"):
            raise SpecError(p, s, "unknown section (known: system, arm, joint, formats)")
    sy = _table(p, "system", doc["system"], (*SYSTEM, *SYSTEM_OPTIONAL))
    for k, dom in SYSTEM.items():
        if k not in sy:
            raise SpecError(p, f"system.{k}", "missing key")
        _check(p, f"system.{k}", sy[k], dom)
    drive_path = _drive_path(p, sy["drive"])
    try:
        drive_doc = _read(drive_path)
        drive = validate(drive_doc, drive_path)
    except SpecError as e:
        raise SpecError(p, "system.drive", f"{drive_path}: {': '.join(x for x in (e.key, e.reason) if x)}") from None
    n = sy["axes"]
    if "formats" in doc:  # the system's build: its formats over the drive's, for every axis
        over = _table(p, "formats", doc["formats"], ("signals", "coefficients"))
        drive_doc = copy.deepcopy(drive_doc)
        base = drive_doc.setdefault("formats", {})
        for sub, table in over.items():
            known = base.get(sub, {})
            _table(p, f"formats.{sub}", table, list(known))
            base[sub] = {**known, **table}
        try:
            merged = validate(drive_doc, drive_path)
        except SpecError as e:
            raise SpecError(p, e.key, e.reason) from None
        # the drive of this system's build: what mc_params.h of its firmware is generated from
        drive = Spec(f"{p}#drive", merged.values, merged.signals, merged.coef_fmts)
    joints_doc = doc.get("joint", [])
    if not isinstance(joints_doc, list) or not all(isinstance(j, dict) for j in joints_doc):
        raise SpecError(p, "joint", "must be an array of tables [[joint]]")
    if len(joints_doc) != n:
        raise SpecError(p, "joint", f"{len(joints_doc)} [[joint]] tables for system.axes = {n}: one per axis")
    joints = tuple(_joint(p, k, j, drive_doc, drive_path) for k, j in enumerate(joints_doc))
    arm = None
    if "arm" in doc:
        if n != ARM_AXES:
            raise SpecError(p, "system.axes", f"{n} axes: the arm ([arm]) is a {ARM_AXES}-axis serial manipulator")
        arm = _arm(p, doc["arm"], n)
    return System(str(p), sy["name"], drive, joints, arm, _fpgas(p, sy.get("fpgas"), joints))


def _fpgas(p: Path, v: Any, joints: tuple[Joint, ...]) -> tuple[tuple[int, ...], ...]:
    """``system.fpgas``: every joint on exactly one FPGA, at most FPGA_AXES on one; default the
    joints in consecutive groups of FPGA_AXES."""
    n = len(joints)
    if v is None:
        return tuple(tuple(range(a, min(n, a + FPGA_AXES))) for a in range(0, n, FPGA_AXES))
    names = [j.name for j in joints]
    if not isinstance(v, list) or not v or not all(isinstance(f, list) and f for f in v):
        raise SpecError(p, "system.fpgas", f"must be a list of FPGAs, each a non-empty list of joint names, got {v!r}")
    out, seen = [], set()
    for i, f in enumerate(v):
        if len(f) > FPGA_AXES:
            raise SpecError(p, f"system.fpgas[{i}]", f"{len(f)} axes on one FPGA: it runs at most {FPGA_AXES}")
        axes = []
        for name in f:
            if name not in names:
                raise SpecError(p, f"system.fpgas[{i}]", f"{name!r} is no joint (joints: {', '.join(names)})")
            if name in seen:
                raise SpecError(p, f"system.fpgas[{i}]", f"joint {name!r} is on two FPGAs")
            seen.add(name)
            axes.append(names.index(name))
        out.append(tuple(axes))
    missing = [x for x in names if x not in seen]
    if missing:
        raise SpecError(p, "system.fpgas", f"joints on no FPGA: {', '.join(missing)}")
    return tuple(out)


def _drive_path(p: Path, name: str) -> Path:
    q = Path(name)
    if not q.is_absolute():
        local = p.parent / q
        q = local if local.exists() else Path(str(resources.files("firmware_model") / "data" / name))
    return q


def _joint(p: Path, k: int, j: dict, drive_doc: dict, drive_path: Path) -> Joint:
    key = f"joint[{k + 1}]"
    _table(p, key, j, (*JOINT, "motor", "gains"))
    vals = {}
    for name, dom in JOINT.items():
        if name not in j:
            raise SpecError(p, f"{key}.{name}", "missing key")
        vals[name] = _check(p, f"{key}.{name}", j[name], dom)
    if "motor" not in j:
        raise SpecError(p, f"{key}.motor", "missing [joint.motor]: every joint needs its motor")
    doc = copy.deepcopy(drive_doc)
    for sub in ("motor", "gains"):
        if sub in j:
            over = _table(p, f"{key}.{sub}", j[sub], [x for x in SCHEMA[sub]])
            doc[sub] = {**doc.get(sub, {}), **over}
    try:
        spec = validate(doc, drive_path)
    except SpecError as e:
        sect = e.key.split(".")[0]
        where = f"{key}.{e.key}" if sect in ("motor", "gains") else f"{key} (drive {drive_path}: {e.key})"
        raise SpecError(p, where, e.reason) from None
    return Joint(
        vals["name"],
        vals["gear_ratio"],
        vals["viscous_nms_per_rad"],
        vals["coulomb_nm"],
        vals["rotor_inertia_kgm2"],
        Spec(f"{p}#{key}", spec.values, spec.signals, spec.coef_fmts),
    )


def _arm(p: Path, a: Any, n: int) -> dict[str, Any]:
    _table(p, "arm", a, ARM_KEYS)
    out: dict[str, Any] = {}
    for k in ARM_KEYS:
        if k not in a:
            raise SpecError(p, f"arm.{k}", "missing key")
    out["source"] = _check(p, "arm.source", a["source"], Str(nonempty=True))
    for k in ("base_xyz_m", "tool_xyz_m"):
        out[k] = _vector(p, f"arm.{k}", a[k], 3, LENGTH)
    for k, dom in ARM_LISTS.items():
        out[k] = _vector(p, f"arm.{k}", a[k], n, dom)
    for k, dom in ARM_VECTORS.items():
        v = a[k]
        if not isinstance(v, list) or len(v) != n:
            raise SpecError(p, f"arm.{k}", f"must be {n} lists of 3 numbers (one per link), got {v!r}")
        out[k] = [_vector(p, f"arm.{k}[{i}]", row, 3, dom) for i, row in enumerate(v)]
    out["coulomb_band_rad_s"] = _check(p, "arm.coulomb_band_rad_s", a["coulomb_band_rad_s"], Real(gt=0, le=10))
    pl = _table(p, "arm.payload", a["payload"], PAYLOAD)
    for k in PAYLOAD:
        if k not in pl:
            raise SpecError(p, f"arm.payload.{k}", "missing key")
    out["payload"] = {
        "mass_kg": _check(p, "arm.payload.mass_kg", pl["mass_kg"], PAYLOAD["mass_kg"]),
        "com_m": _vector(p, "arm.payload.com_m", pl["com_m"], 3, LENGTH),
        "inertia_kgm2": _vector(p, "arm.payload.inertia_kgm2", pl["inertia_kgm2"], 3, INERTIA),
    }
    return out
