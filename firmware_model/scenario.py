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
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .spec import SpecError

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
            return vk[k] + (vk[k1] - vk[k]) * u ** 3 * (10 - 15 * u + 6 * u * u)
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

    def plant_scales(self, batch: int) -> dict[str, np.ndarray]:
        """Each drive's (rs, j, b) scale of the spec's plant: the scenario's scales, times a
        uniform draw in [1 - spread, 1 + spread] when a spread is set.  Drive k's draw is
        seeded by (seed, k): the same drive in any batch size, for every controller."""
        u = np.array([np.random.default_rng([self.spread_seed, 0x5CA1E, k]).uniform(-1.0, 1.0, 3)
                      for k in range(batch)]).reshape(batch, 3)
        return {k: getattr(self, f"{k}_scale") * (1.0 + getattr(self, f"{k}_spread") * u[:, j])
                for j, k in enumerate(("rs", "j", "b"))}

    @property
    def spread(self) -> bool:
        return self.rs_spread > 0 or self.j_spread > 0 or self.b_spread > 0


def builtin_dir() -> Path:
    return Path(str(resources.files("firmware_model") / "data" / "scenarios"))


def builtin(name: str) -> Path:
    return builtin_dir() / f"{name}.toml"


def _num(table: dict, key: str, file, where: str, default=None, gt=None, ge=None) -> float:
    if key not in table:
        if default is None:
            raise ScenarioError(file, f"{where}.{key}", "missing key")
        return default
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(file, f"{where}.{key}", f"must be a number, got {v!r}")
    if gt is not None and not v > gt:
        raise ScenarioError(file, f"{where}.{key}", f"must be > {gt:g}, got {v!r}")
    if ge is not None and not v >= ge:
        raise ScenarioError(file, f"{where}.{key}", f"must be >= {ge:g}, got {v!r}")
    return float(v)


def _profile(table: dict, file, where: str) -> Profile:
    pts = table.get("points", [])
    interp = table.get("interp", "step")
    if interp not in INTERPS:
        raise ScenarioError(file, f"{where}.interp", f"must be one of {', '.join(INTERPS)}, got {interp!r}")
    if not isinstance(pts, list) or not all(isinstance(p, list) and len(p) == 2 and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in p) for p in pts):
        raise ScenarioError(file, f"{where}.points", "must be a list of [t_s, value] pairs")
    t = np.array([p[0] for p in pts], dtype=np.float64)
    if np.any(np.diff(t) < 0):
        raise ScenarioError(file, f"{where}.points", "times must not decrease")
    return Profile(t, np.array([p[1] for p in pts], dtype=np.float64), interp)


def load(path: str | Path) -> Scenario:
    """Read a scenario file; a bare name (``step``) means a built-in one."""
    p = Path(path)
    if not p.suffix and not p.exists():
        p = builtin(str(path))
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as e:
        known = ", ".join(sorted(q.stem for q in builtin_dir().glob("*.toml")))
        raise ScenarioError(p, "", f"cannot read scenario file ({e.strerror}); built-in: {known}") from None
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(p, "", f"not valid TOML: {e}") from None
    known_sections = {"scenario", "reference", "load", "noise", "perturbation"}
    for s in doc:
        if s not in known_sections:
            raise ScenarioError(p, s, f"unknown section (known: {', '.join(sorted(known_sections))})")
    sc: dict[str, Any] = doc.get("scenario", {})
    ref = doc.get("reference", {})
    kind = ref.get("kind", "velocity")
    if kind not in ("velocity", "position"):
        raise ScenarioError(p, "reference.kind", f"must be 'velocity' or 'position', got {kind!r}")
    controller = sc.get("controller", "rcsmc")
    if controller not in CONTROLLERS:
        raise ScenarioError(p, "scenario.controller", f"must be one of {', '.join(CONTROLLERS)}, got {controller!r}")
    noise, pert = doc.get("noise", {}), doc.get("perturbation", {})
    return Scenario(
        name=str(sc.get("name", p.stem)), path=str(p),
        duration_s=_num(sc, "duration_s", p, "scenario", gt=0),
        controller=controller, kind=kind, reference=_profile(ref, p, "reference"),
        load=_profile(doc.get("load", {}), p, "load"),
        noise_std_rpm=_num(noise, "std_rpm", p, "noise", default=0.0, ge=0),
        noise_bandwidth_hz=_num(noise, "bandwidth_hz", p, "noise", default=1000.0, gt=0),
        noise_seed=int(_num(noise, "seed", p, "noise", default=1.0)),
        rs_scale=_num(pert, "rs_scale", p, "perturbation", default=1.0, gt=0),
        j_scale=_num(pert, "j_scale", p, "perturbation", default=1.0, gt=0),
        b_scale=_num(pert, "b_scale", p, "perturbation", default=1.0, ge=0),
        **{f"{k}_spread": _spread(pert, f"{k}_spread", p) for k in ("rs", "j", "b")},
        spread_seed=int(_num(pert, "seed", p, "perturbation", default=1.0)),
    )


def _spread(table: dict, key: str, file) -> float:
    v = _num(table, key, file, "perturbation", default=0.0, ge=0)
    if not v < 1:
        raise ScenarioError(file, f"perturbation.{key}", f"must be < 1 (a relative half-width), got {v!r}")
    return v
