"""The manipulator's scenario: a Cartesian path along a cuboid's edges, and its joint angles.

A scenario file (``[scenario]``, ``[path]``, ``[path.vertices_mm]``, ``[limits]``,
``[payload]``; the built-ins are ``data/manipulator/``'s: ``manipulator`` the paper's,
``manipulator_tilted`` its cuboid with the tool tilted so that all six joints move) names the
vertices, the order they are visited in (a closed cycle: it ends where it starts), the number
of cycles, the tool's orientation (held constant), the path's limits and the payload.

Each edge is one quintic move ``s(u) = 10 u^3 - 15 u^4 + 6 u^5`` of the edge's length ``L``
over its duration ``T`` (u = t / T), at rest at both vertices: position, velocity and
acceleration are continuous everywhere (zero at every vertex), the jerk steps there.  Its
peaks are 15/8 L/T (speed), 10/sqrt(3) L/T^2 (acceleration) and 60 L/T^3 (jerk, at the
vertices), so ``T`` is the shortest meeting the three limits.

The joint angles come from the arm's inverse kinematics (damped least squares,
:meth:`~firmware_model.plant.arm.Arm.ik`) at every sample, each started from the last (so the
arm stays on the branch of the scenario's ``seed_rad``); the joint speeds are J(q)^-1 of the
tool's twist.  A vertex or an edge the arm cannot reach with the tool's orientation is refused
(:class:`ScenarioError` naming the vertex) before anything runs.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from firmware_model.inputs import InputError, Int, Real, Str, checked
from firmware_model.plant.arm import Arm, solve
from firmware_model.sim.scenario import CONTROLLERS, NAME, ScenarioError, read_document

#: the built-in manipulator scenario's name
BUILTIN = "manipulator"
#: peaks of the quintic's derivatives over [0, 1]: speed, acceleration, jerk
QUINTIC_PEAKS = (15.0 / 8.0, 10.0 / math.sqrt(3.0), 60.0)
#: IK tolerance at every sample (m and rad); the checks ask FK(IK(x)) = x within 1e-9
IK_TOL = 1e-11

KEYS = {
    "scenario": ("name", "cycles", "controller", "hold_s"),
    "path": ("order", "tool_x", "tool_z", "seed_rad", "vertices_mm"),
    "limits": ("speed_m_s", "acceleration_m_s2", "jerk_m_s3"),
    "payload": ("mass_kg",),
}
CYCLES = Int(ge=1, le=100)
HOLD = Real(ge=0, le=10)
VERTEX_MM = Real(ge=-1e4, le=1e4)
UNIT = Real(ge=-1, le=1)
SEED = Real(ge=-2 * math.pi, le=2 * math.pi)
LIMITS = {"speed_m_s": Real(gt=0, le=10), "acceleration_m_s2": Real(gt=0, le=1e3), "jerk_m_s3": Real(gt=0, le=1e5)}
PAYLOAD = Real(ge=0, le=1e3)
#: the default IK branch of a UR-type arm reaching forward with the tool down: shoulder
#: turned to +x, elbow up, wrist down
DEFAULT_SEED = (math.pi, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)


@dataclass(frozen=True)
class CuboidScenario:
    """A manipulator path scenario (SI: vertices in m)."""

    name: str
    path: str
    cycles: int
    controller: str
    hold_s: float
    order: tuple[str, ...]
    vertices: dict[str, np.ndarray]
    tool_rot: np.ndarray
    seed: np.ndarray
    speed_m_s: float
    acceleration_m_s2: float
    jerk_m_s3: float
    payload_kg: float

    def edge_times(self) -> np.ndarray:
        """Each edge's duration (s): the shortest meeting the speed, acceleration and jerk limits."""
        out = []
        for a, b in zip(self.order, self.order[1:]):
            length = float(np.linalg.norm(self.vertices[b] - self.vertices[a]))
            sp, ac, je = QUINTIC_PEAKS
            out.append(
                max(
                    sp * length / self.speed_m_s,
                    math.sqrt(ac * length / self.acceleration_m_s2),
                    (je * length / self.jerk_m_s3) ** (1 / 3),
                )
            )
        return np.array(out)

    @property
    def cycle_s(self) -> float:
        return float(self.edge_times().sum())

    @property
    def duration_s(self) -> float:
        """The hold at the first vertex plus every cycle."""
        return self.hold_s + self.cycles * self.cycle_s

    def cartesian(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tool's reference position, velocity and acceleration (n, 3) at times ``t`` (s);
        after the last cycle it rests at the last vertex."""
        t = np.asarray(t, dtype=float)
        te = self.edge_times()
        knots = np.concatenate(([0.0], np.cumsum(te)))
        cyc = knots[-1]
        tau = np.clip(t - self.hold_s, 0.0, self.cycles * cyc)
        done = tau >= self.cycles * cyc
        tau = np.where(done, 0.0, np.mod(tau, cyc))
        k = np.clip(np.searchsorted(knots, tau, side="right") - 1, 0, len(te) - 1)
        u = (tau - knots[k]) / te[k]
        s = u**3 * (10 - 15 * u + 6 * u * u)
        ds = 30 * u * u * (1 - u) ** 2 / te[k]
        dds = 60 * u * (1 - u) * (1 - 2 * u) / te[k] ** 2
        p = np.array([self.vertices[v] for v in self.order])
        d = p[k + 1] - p[k]
        x = p[k] + d * s[:, None]
        x[done] = p[-1]
        return x, d * ds[:, None], d * dds[:, None]


def builtin(name: str = BUILTIN) -> Path:
    return Path(str(resources.files("firmware_model") / "data" / "manipulator" / f"{name}.toml"))


def builtins() -> tuple[str, ...]:
    """The names of the built-in manipulator scenarios (``data/manipulator/*.toml``)."""
    return tuple(sorted(p.stem for p in builtin().parent.glob("*.toml")))


def is_manipulator(name: str) -> bool:
    """Whether a scenario argument names a manipulator scenario: a built-in name, or a
    file with a ``[path]`` section (a drive scenario has none)."""
    if name in builtins():
        return True
    p = Path(name)
    if p.suffix != ".toml" or not p.is_file():
        return False
    try:
        return "path" in tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def _c(file, key, v, dom):
    try:
        return checked(file, key, v, dom)
    except InputError as e:
        raise ScenarioError(e.file, e.key, e.reason) from None


def _vec(file, key, v, n, dom) -> np.ndarray:
    if not isinstance(v, list) or len(v) != n:
        raise ScenarioError(file, key, f"must be a list of {n} numbers, got {v!r}")
    return np.array([_c(file, f"{key}[{k}]", x, dom) for k, x in enumerate(v)], dtype=float)


def _section(doc, name, file) -> dict:
    t = doc.get(name, {})
    if not isinstance(t, dict):
        raise ScenarioError(file, name, f"must be a table [{name}]")
    for k in t:
        if k not in KEYS[name]:
            raise ScenarioError(file, f"{name}.{k}", f"unknown key (known: {', '.join(KEYS[name])})")
    return t


def load(path: str | Path) -> CuboidScenario:
    """Read a manipulator scenario file (a bare built-in name: that one); every value is
    checked, anything else is one :class:`ScenarioError`."""
    p = builtin(str(path)) if str(path) in builtins() else Path(path)
    doc = read_document(p, KEYS)
    sc, pa, li, pl = (_section(doc, s, p) for s in KEYS)
    name = sc.get("name", p.stem)
    if not (isinstance(name, str) and NAME.match(name)):
        raise ScenarioError(p, "scenario.name", f"must be a file-name stem (it names the output files), got {name!r}")
    ctl = sc.get("controller", "rcsmc")
    if ctl not in CONTROLLERS:
        raise ScenarioError(p, "scenario.controller", f"must be one of {', '.join(CONTROLLERS)}, got {ctl!r}")
    verts_doc = pa.get("vertices_mm")
    if not isinstance(verts_doc, dict) or not verts_doc:
        raise ScenarioError(p, "path.vertices_mm", "missing table of vertices (NAME = [x, y, z] in mm)")
    verts = {}
    for k, v in verts_doc.items():
        _c(p, f"path.vertices_mm.{k}", k, Str(nonempty=True))
        verts[k] = _vec(p, f"path.vertices_mm.{k}", v, 3, VERTEX_MM) / 1000.0
    order = pa.get("order")
    if not isinstance(order, list) or len(order) < 2:
        raise ScenarioError(p, "path.order", f"must be a list of at least two vertex names, got {order!r}")
    for k, v in enumerate(order):
        if v not in verts:
            raise ScenarioError(p, f"path.order[{k}]", f"{v!r} is not a vertex (known: {', '.join(verts)})")
        if k and v == order[k - 1]:
            raise ScenarioError(p, f"path.order[{k}]", f"{v!r} twice in a row: an edge of length zero")
    if order[0] != order[-1]:
        raise ScenarioError(p, "path.order", f"a cycle must end where it starts ({order[0]!r}), not at {order[-1]!r}")
    tx = _vec(p, "path.tool_x", pa.get("tool_x", [1.0, 0.0, 0.0]), 3, UNIT)
    tz = _vec(p, "path.tool_z", pa.get("tool_z", [0.0, 0.0, -1.0]), 3, UNIT)
    if abs(np.linalg.norm(tx) - 1) > 1e-9 or abs(np.linalg.norm(tz) - 1) > 1e-9 or abs(tx @ tz) > 1e-9:
        raise ScenarioError(p, "path.tool_x", "tool_x and tool_z must be orthogonal unit vectors")
    rot = np.column_stack((tx, np.cross(tz, tx), tz))
    seed = _vec(p, "path.seed_rad", pa.get("seed_rad", list(DEFAULT_SEED)), 6, SEED)
    lim = {}
    for k, dom in LIMITS.items():
        if k not in li:
            raise ScenarioError(p, f"limits.{k}", "missing key")
        lim[k] = _c(p, f"limits.{k}", li[k], dom)
    return CuboidScenario(
        name=name,
        path=str(p),
        cycles=_c(p, "scenario.cycles", sc.get("cycles", 1), CYCLES),
        controller=ctl,
        hold_s=_c(p, "scenario.hold_s", sc.get("hold_s", 0.1), HOLD),
        order=tuple(order),
        vertices=verts,
        tool_rot=rot,
        seed=seed,
        payload_kg=_c(p, "payload.mass_kg", pl.get("mass_kg", 6.0), PAYLOAD),
        **lim,
    )


@dataclass(frozen=True)
class JointPath:
    """The path in joint space at times ``t``: angles ``q``, speeds ``qd`` (n, 6) and the
    Cartesian reference ``x``, ``xd`` (n, 3) they realise."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    x: np.ndarray
    xd: np.ndarray


def check_reach(arm: Arm, sc: CuboidScenario) -> np.ndarray:
    """The joint angles at the first vertex; every vertex must be reachable (in the path's
    order, each IK started from the last) with the tool's orientation, else
    :class:`ScenarioError` naming the vertex."""
    q, q_first = sc.seed, None
    for name in sc.order:
        q, ok, _ = arm.ik(sc.vertices[name], sc.tool_rot, q, tol=IK_TOL, iters=200)
        if not ok:
            err = arm.pose_error(q, sc.vertices[name], sc.tool_rot)
            raise ScenarioError(
                sc.path,
                f"path.vertices_mm.{name}",
                f"{np.round(sc.vertices[name] * 1e3, 3).tolist()} mm is out of the arm's reach with the tool's "
                f"orientation (inverse kinematics left {np.linalg.norm(err[:3]) * 1e3:.3g} mm, "
                f"{np.linalg.norm(err[3:]):.3g} rad)",
            )
        q_first = q if q_first is None else q_first
    assert q_first is not None
    return q_first


def joint_path(arm: Arm, sc: CuboidScenario, t: np.ndarray) -> JointPath:
    """IK at every sample time ``t`` (increasing), each started from the last sample's angles
    advanced by its joint speed.  A sample the IK cannot reach is refused, naming the edge."""
    q0 = check_reach(arm, sc)
    x, xd, _ = sc.cartesian(t)
    n = len(t)
    q, qd = np.empty((n, 6)), np.empty((n, 6))
    qk, dk, tk = q0, np.zeros(6), float(t[0]) if n else 0.0
    for k in range(n):
        guess = qk + dk * (t[k] - tk)
        qk, ok, jac = arm.ik(x[k], sc.tool_rot, guess, tol=IK_TOL, iters=50)
        if not ok:
            raise ScenarioError(
                sc.path, "path.order", f"the path leaves the arm's reach near {np.round(x[k] * 1e3, 1).tolist()} mm"
            )
        dk = solve(jac, np.concatenate((xd[k], np.zeros(3))))
        q[k], qd[k], tk = qk, dk, float(t[k])
    return JointPath(np.asarray(t, float), q, qd, x, xd)
