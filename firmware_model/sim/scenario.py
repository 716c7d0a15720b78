"""Scenario files (TOML): what a simulation run does -- reference profile,
load profile, feedback noise, parameter perturbations, duration.

Example::

    [scenario]
    name = "load"
    duration_s = 0.03
    controller = "rcsmc"          # rcsmc | csmc | pi (sim --controller overrides)

    [reference]
    kind = "velocity"             # velocity (rpm) | position (degrees, mechanical)
    interp = "step"               # step: hold each point's value; linear: ramps between points;
                                  # smooth: quintic (minimum-jerk) moves, at rest at every point
    points = [[0.0, 1000.0]]      # [t_s, value]; before the first point the value is 0

    [load]
    points = [[0.0125, 1.2]]      # [t_s, torque_nm], held (step)

    [noise]                        # band-limited white noise on the velocity feedback
    std_rpm = 0.0
    bandwidth_hz = 1000.0
    seed = 1

    [perturbation]                 # plant parameters relative to the spec
    rs_scale = 1.0
    j_scale = 1.0
    b_scale = 1.0
    rs_spread = 0.0                # Monte Carlo (a batch of drives): each drive's scale is
    j_spread = 0.0                 # drawn uniformly from scale * [1 - spread, 1 + spread]
    b_spread = 0.0
    seed = 1                       # of the draw (the same drives for every controller)

Every key is checked before anything runs: an unknown section or key, a value of the wrong
type, a non-finite number or one outside its range (:data:`DURATION`, :data:`VALUES` and the
other domains below) is refused with one :class:`ScenarioError` naming the file and the key.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from firmware_model.inputs import InputError, Int, Real, checked
from firmware_model.spec.schema import SpecError, check_motor_vs_pwm

CONTROLLERS = ("rcsmc", "csmc", "pi")


class ScenarioError(SpecError):
    """A scenario file that cannot be used: ``file: key: reason``."""


INTERPS = ("step", "linear", "smooth")


@dataclass(frozen=True)
class Profile:
    """Piecewise profile over (t, value) points: ``interp`` 'step' holds each
    value, 'linear' ramps between points, 'smooth' moves between them along
    the quintic 10 u^3 - 15 u^4 + 6 u^5 (u the fraction of the segment's
    time): zero first and second derivative at every point, the
    point-to-point shape of a joint trajectory generator (peak rate 15/8 of
    the segment's mean, peak second derivative 5.77 dv/dt^2)."""

    t: np.ndarray
    v: np.ndarray
    interp: str

    def __call__(self, t):
        t = np.asarray(t, dtype=np.float64)
        if len(self.t) == 0:
            return np.zeros_like(t)
        if self.interp == "linear":
            return np.interp(t, self.t, self.v, left=0.0 if self.t[0] > 0 else self.v[0])
        if self.interp == "smooth":
            # from 0 (or the first value at t = 0) through every point; at rest at each
            tk = self.t if self.t[0] <= 0 else np.concatenate(([0.0], self.t))
            vk = self.v if self.t[0] <= 0 else np.concatenate(([0.0], self.v))
            k = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(tk) - 1)
            k1 = np.minimum(k + 1, len(tk) - 1)
            span = tk[k1] - tk[k]
            u = np.clip(np.divide(t - tk[k], span, out=np.zeros_like(t), where=span > 0), 0.0, 1.0)
            return vk[k] + (vk[k1] - vk[k]) * u**3 * (10 - 15 * u + 6 * u * u)
        k = np.searchsorted(self.t, t, side="right") - 1
        return np.where(k >= 0, self.v[np.clip(k, 0, None)], 0.0)


@dataclass(frozen=True)
class Scenario:
    name: str
    path: str
    duration_s: float
    controller: str
    kind: str  # velocity | position
    reference: Profile  # rpm or degrees
    load: Profile  # N*m
    noise_std_rpm: float
    noise_bandwidth_hz: float
    noise_seed: int
    rs_scale: float
    j_scale: float
    b_scale: float
    rs_spread: float = 0.0
    j_spread: float = 0.0
    b_spread: float = 0.0
    spread_seed: int = 1

    def plant_scales(self, batch: int, first: int = 0) -> dict[str, np.ndarray]:
        """Each drive's (rs, j, b) scale of the spec's plant: the scenario's scales, times a
        uniform draw in [1 - spread, 1 + spread] when a spread is set.  Drive k's draw is
        seeded by (seed, k): the same drive in any batch size, for every controller.  The
        drives are ``first .. first + batch - 1`` (a part of a larger batch)."""
        u = np.array(
            [
                np.random.default_rng([self.spread_seed, 0x5CA1E, k]).uniform(-1.0, 1.0, 3)
                for k in range(first, first + batch)
            ]
        ).reshape(batch, 3)
        return {
            k: getattr(self, f"{k}_scale") * (1.0 + getattr(self, f"{k}_spread") * u[:, j])
            for j, k in enumerate(("rs", "j", "b"))
        }

    @property
    def spread(self) -> bool:
        return self.rs_spread > 0 or self.j_spread > 0 or self.b_spread > 0

    def check(self, spec) -> None:
        """Refuse (:class:`ScenarioError`) what this scenario cannot do with ``spec``: run less
        than one PWM period, or perturb the motor past the spec's rule against its PWM (the
        plant model would diverge).  The firmware loops check it before they run; a command
        can check it before it writes anything."""
        self.periods(spec["rates"]["pwm_hz"])
        worst = {
            "rs_ohm": self.rs_scale * (1 + self.rs_spread),
            "j_kgm2": self.j_scale * (1 - self.j_spread),
            "b_nms_per_rad": self.b_scale * (1 + self.b_spread),
        }  # the fastest drive of a batch
        motor = {**spec["motor"], **{k: spec["motor"][k] * f for k, f in worst.items()}}
        try:
            check_motor_vs_pwm(motor, spec["rates"]["pwm_hz"], self.path)
        except SpecError as e:
            scale = {"motor.b_nms_per_rad": "b_scale", "motor.j_kgm2": "j_scale"}.get(e.key, "rs_scale")
            raise ScenarioError(
                self.path, f"perturbation.{scale}", f"the perturbed motor of spec {spec.path}: {e.reason}"
            ) from None

    def periods(self, rate_hz: float, what: str = "PWM") -> int:
        """The periods at ``rate_hz`` the run steps: ``duration_s`` rounded to whole periods,
        refused when that is none (the scenario is read without a spec: a duration shorter
        than the spec's period is only known here)."""
        n = int(round(self.duration_s / (1.0 / rate_hz)))  # as the loops have always counted
        if n < 1:
            raise ScenarioError(
                self.path,
                "scenario.duration_s",
                f"{self.duration_s:g} s is shorter than one {what} period of the spec "
                f"({1 / rate_hz:g} s): nothing to simulate",
            )
        return n


def builtin_dir() -> Path:
    return Path(str(resources.files("firmware_model") / "data" / "scenarios"))


def builtin(name: str) -> Path:
    return builtin_dir() / f"{name}.toml"


#: The ranges of a scenario's values.  A scenario is read without a spec, so the bounds are
#: physical ones, not the formats' (the fixed-point modes saturate a reference beyond their
#: format as the firmware does): a minute of simulated time (the built-ins are 30 ms .. 1 s);
#: +-1e6 rpm, +-1e6 turns (3.6e8 degrees), +-1e5 N*m -- beyond any servo drive, small enough
#: that the float model stays finite; plant scales within a decade of the spec's values (and
#: the perturbed motor within the spec's rule against its PWM: :meth:`Scenario.check`).
MAX_DURATION_S = 60.0
DURATION = Real(gt=0, le=MAX_DURATION_S)
TIME = Real(ge=0, le=MAX_DURATION_S)
VALUES = {
    "velocity": ("rpm", Real(ge=-1e6, le=1e6)),
    "position": ("degrees", Real(ge=-3.6e8, le=3.6e8)),
    "load": ("torque_nm", Real(ge=-1e5, le=1e5)),
}
NOISE_STD = Real(ge=0, le=1e6)
BANDWIDTH = Real(ge=1e-3, le=1e9)  # Hz; the noise is held for velocity_hz / (2 bandwidth) periods
SEED = Int(ge=0)  # numpy's generators take non-negative seeds
SCALE = Real(ge=0.1, le=10)
B_SCALE = Real(ge=0, le=10)
SPREAD = Real(ge=0, lt=1)
NAME = re.compile(r"^[^./\\\x00-\x1f][^/\\\x00-\x1f]*$")  # part of the output file names: no folders

#: section -> its known keys
KEYS = {
    "scenario": ("name", "duration_s", "controller"),
    "reference": ("kind", "interp", "points"),
    "load": ("interp", "points"),
    "noise": ("std_rpm", "bandwidth_hz", "seed"),
    "perturbation": ("rs_scale", "j_scale", "b_scale", "rs_spread", "j_spread", "b_spread", "seed"),
}


def _checked(file, key: str, v, domain, meaning: str = ""):
    """:func:`inputs.checked`, refused as a :class:`ScenarioError` (the CLI names the file kind by it)."""
    try:
        return checked(file, key, v, domain)
    except InputError as e:
        raise ScenarioError(e.file, e.key, f"{e.reason} ({meaning})" if meaning else e.reason) from None


def _section(doc: dict, name: str, file) -> dict:
    table = doc.get(name, {})
    if not isinstance(table, dict):
        raise ScenarioError(file, name, f"must be a table [{name}], got {type(table).__name__} {table!r}")
    for key in table:
        if key not in KEYS[name]:
            raise ScenarioError(file, f"{name}.{key}", f"unknown key (known: {', '.join(KEYS[name])})")
    return table


def _value(table: dict, section: str, key: str, file, domain, default=None, meaning: str = ""):
    if key not in table:
        if default is None:
            raise ScenarioError(file, f"{section}.{key}", "missing key")
        return default
    return _checked(file, f"{section}.{key}", table[key], domain, meaning)


def _choice(table: dict, section: str, key: str, file, choices, default: str) -> str:
    v = table.get(key, default)
    if not isinstance(v, str) or v not in choices:
        raise ScenarioError(file, f"{section}.{key}", f"must be one of {', '.join(choices)}, got {v!r}")
    return v


def _profile(table: dict, file, where: str, kind: str) -> Profile:
    interp = _choice(table, where, "interp", file, INTERPS, "step")
    pts = table.get("points", [])
    unit, dom = VALUES[kind]
    if not isinstance(pts, list):
        raise ScenarioError(file, f"{where}.points", f"must be a list of [t_s, {unit}] pairs, got {pts!r}")
    for k, pt in enumerate(pts):
        if not (isinstance(pt, list) and len(pt) == 2):
            raise ScenarioError(file, f"{where}.points[{k}]", f"must be a [t_s, {unit}] pair, got {pt!r}")
        _checked(file, f"{where}.points[{k}].t_s", pt[0], TIME)
        _checked(file, f"{where}.points[{k}].{unit}", pt[1], dom)
    t = np.array([p[0] for p in pts], dtype=np.float64)
    bad = np.flatnonzero(np.diff(t) < 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise ScenarioError(
            file, f"{where}.points[{k}].t_s", f"times must not decrease ({t[k]:g} s after {t[k - 1]:g} s)"
        )
    return Profile(t, np.array([p[1] for p in pts], dtype=np.float64), interp)


def read_document(p: Path, sections, unreadable_hint: str = "") -> dict:
    """The TOML document of the scenario file ``p``, every section one of ``sections``: or
    one :class:`ScenarioError` (unreadable, not UTF-8, not TOML, an unknown section)."""
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise ScenarioError(p, "", f"cannot read scenario file ({e.strerror}){unreadable_hint}") from None
    except UnicodeDecodeError as e:
        raise ScenarioError(p, "", f"not UTF-8 text ({e.reason} at byte {e.start})") from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(p, "", f"not valid TOML: {e}") from None
    for s in doc:
        if s not in sections:
            raise ScenarioError(p, s, f"unknown section (known: {', '.join(sorted(sections))})")
    return doc


def load(path: str | Path) -> Scenario:
    """Read a scenario file; a bare name (``step``) means a built-in one.  Every value is
    checked against its domain above; anything else is one :class:`ScenarioError`."""
    p = Path(path)
    if not p.suffix and not p.exists():
        p = builtin(str(path))
    known = ", ".join(sorted(q.stem for q in builtin_dir().glob("*.toml")))
    arm = ", ".join(sorted(q.stem for q in (builtin_dir().parent / "manipulator").glob("*.toml")))
    doc = read_document(p, KEYS, f"; built-in: {known}; manipulator: {arm}")
    sc, ref, ld, noise, pert = (_section(doc, s, p) for s in KEYS)
    name = sc.get("name", p.stem)
    if "name" in sc and not (isinstance(name, str) and NAME.match(name)):
        raise ScenarioError(
            p,
            "scenario.name",
            "must be a file-name stem (no '/', '\\', control characters or "
            f"leading '.'; it names the output files), got {name!r}",
        )
    kind = ref.get("kind", "velocity")
    if kind not in ("velocity", "position"):
        raise ScenarioError(p, "reference.kind", f"must be 'velocity' or 'position', got {kind!r}")
    return Scenario(
        name=name,
        path=str(p),
        duration_s=_value(sc, "scenario", "duration_s", p, DURATION),
        controller=_choice(sc, "scenario", "controller", p, CONTROLLERS, "rcsmc"),
        kind=kind,
        reference=_profile(ref, p, "reference", kind),
        load=_profile(ld, p, "load", "load"),
        noise_std_rpm=_value(noise, "noise", "std_rpm", p, NOISE_STD, 0.0),
        noise_bandwidth_hz=_value(noise, "noise", "bandwidth_hz", p, BANDWIDTH, 1000.0),
        noise_seed=_value(noise, "noise", "seed", p, SEED, 1),
        rs_scale=_value(pert, "perturbation", "rs_scale", p, SCALE, 1.0),
        j_scale=_value(pert, "perturbation", "j_scale", p, SCALE, 1.0),
        b_scale=_value(pert, "perturbation", "b_scale", p, B_SCALE, 1.0),
        **{
            f"{k}_spread": _value(pert, "perturbation", f"{k}_spread", p, SPREAD, 0.0, "a relative half-width")
            for k in ("rs", "j", "b")
        },
        spread_seed=_value(pert, "perturbation", "seed", p, SEED, 1),
    )
