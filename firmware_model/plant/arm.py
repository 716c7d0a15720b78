"""Float plant: a serial 6-DOF arm's rigid-body dynamics, computed by pinocchio.

The model is built in code from standard Denavit-Hartenberg parameters and link masses, centres
of mass and inertias (the system spec's ``[arm]``, with their source), so nothing is read or
fetched at run time.  Link ``i`` moves with joint ``i``; its inertial data are expressed in DH
frame ``{i}`` (the frame at the link's far end, the convention of the manufacturers' tables).
A payload (mass, centre of mass and inertia in the flange frame ``{6}``) is a rigid body on the
last link; the tool centre point (TCP) is a fixed frame on the flange.

Joint friction (viscous and Coulomb, at the joint) is not part of the rigid-body model: it is
:meth:`Arm.friction`, added by the loop that couples the arm with its drives.

Units: SI (rad, rad/s, N*m, m, kg).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin
from numba import njit

N_JOINTS = 6


@dataclass(frozen=True)
class ArmParams:
    """An arm's geometry and inertia (SI).

    ``dh``: (6, 4) rows (d, a, alpha, theta_offset) of standard DH; ``mass`` (6,),
    ``com`` (6, 3) and ``inertia`` (6, 3: Ixx, Iyy, Izz about the centre of mass, axes of
    frame {i}) of the links; the payload likewise in the flange frame; ``tool_xyz``: the TCP
    in the flange frame (its axes the flange's); ``base_xyz``: the base frame in the world;
    ``viscous``, ``coulomb`` (6,): joint friction; ``coulomb_band``: the speed (rad/s) below
    which the Coulomb term is smoothed (tanh)."""

    dh: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    payload_kg: float
    payload_com: np.ndarray
    payload_inertia: np.ndarray
    tool_xyz: np.ndarray
    base_xyz: np.ndarray
    viscous: np.ndarray
    coulomb: np.ndarray
    coulomb_band: float = 1e-3

    def with_payload(self, kg: float) -> ArmParams:
        """The same arm with a payload of ``kg`` (its inertia scaled with the mass; a point
        mass when the arm had none)."""
        scale = kg / self.payload_kg if self.payload_kg > 0 else 0.0
        return replace(self, payload_kg=kg, payload_inertia=self.payload_inertia * scale)


@njit(cache=True)
def solve(a, b):
    """x with a x = b for a small dense ``a`` (Gaussian elimination, partial pivoting): the
    IK's 6x6 systems, where numpy's solve costs ten times the arithmetic in call overhead."""
    n = b.shape[0]
    m = a.copy()
    x = b.copy()
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(m[i, k]) > abs(m[p, k]):
                p = i
        if p != k:
            for j in range(n):
                m[k, j], m[p, j] = m[p, j], m[k, j]
            x[k], x[p] = x[p], x[k]
        for i in range(k + 1, n):
            f = m[i, k] / m[k, k]
            for j in range(k, n):
                m[i, j] -= f * m[k, j]
            x[i] -= f * x[k]
    for k in range(n - 1, -1, -1):
        acc = x[k]
        for j in range(k + 1, n):
            acc -= m[k, j] * x[j]
        x[k] = acc / m[k, k]
    return x


def _body(m: float, com, diag) -> pin.Inertia:
    return pin.Inertia(float(m), np.asarray(com, dtype=float), np.diag(np.asarray(diag, dtype=float)))


def build_model(p: ArmParams) -> tuple[pin.Model, int]:
    """The pinocchio model of ``p`` and the id of its TCP frame ("tool")."""
    model = pin.Model()
    model.name = "arm"
    parent = 0
    placement = pin.SE3(np.eye(3), np.asarray(p.base_xyz, dtype=float))
    for i in range(N_JOINTS):
        d, a, alpha, _offset = p.dh[i]
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        # frame {i} in joint i's frame: Tz(d) Tx(a) Rx(alpha) (theta is the joint's own rotation)
        rx = pin.utils.rotate("x", float(alpha))
        link = pin.SE3(rx, np.array([float(a), 0.0, float(d)]))
        model.appendBodyToJoint(jid, _body(p.mass[i], p.com[i], p.inertia[i]), link)
        parent, placement = jid, link
    flange = placement  # frame {6} in joint 6's frame
    if p.payload_kg > 0:
        model.appendBodyToJoint(
            parent, flange.act(_body(p.payload_kg, p.payload_com, p.payload_inertia)), pin.SE3.Identity()
        )
    tool = flange * pin.SE3(np.eye(3), np.asarray(p.tool_xyz, dtype=float))
    fid = model.addFrame(pin.Frame("tool", parent, tool, pin.FrameType.OP_FRAME))
    model.lowerPositionLimit[:] = -2 * np.pi
    model.upperPositionLimit[:] = 2 * np.pi
    return model, fid


class Arm:
    """One arm: inverse and forward dynamics, kinematics and inverse kinematics.

    ``armature``: inertias (6,) added to the diagonal of M (the motors' rotors reflected
    through their gears: the drive train's own inertia, part of the coupled joint's).

    Joint angles ``q`` are the DH joint variables minus the DH offsets (q = 0 is the
    manufacturer's zero).  Every method works on one configuration (6,)."""

    def __init__(self, params: ArmParams, armature=None):
        self.params = params
        self.model, self.tool = build_model(params)
        if armature is not None:  # rotor inertias reflected through the gears, N^2 J_rotor
            self.model.armature = np.asarray(armature, dtype=float)
        self.data = self.model.createData()
        self.offset = np.ascontiguousarray(params.dh[:, 3], dtype=float)
        self._vis = np.asarray(params.viscous, dtype=float)
        self._cou = np.asarray(params.coulomb, dtype=float)

    def _th(self, q) -> np.ndarray:
        return np.asarray(q, dtype=float) + self.offset

    # --- dynamics ------------------------------------------------------------------
    def rnea(self, q, v, a) -> np.ndarray:
        """Joint torques of motion (q, v, a): M(q) a + C(q, v) v + g(q) (no friction)."""
        return pin.rnea(self.model, self.data, self._th(q), np.asarray(v, float), np.asarray(a, float)).copy()

    def aba(self, q, v, tau) -> np.ndarray:
        """Joint accelerations under torques ``tau`` (no friction)."""
        return pin.aba(self.model, self.data, self._th(q), np.asarray(v, float), np.asarray(tau, float)).copy()

    def gravity(self, q) -> np.ndarray:
        """g(q): the joint torques that hold the arm at rest."""
        return pin.computeGeneralizedGravity(self.model, self.data, self._th(q)).copy()

    def mass(self, q) -> np.ndarray:
        """The joint-space inertia matrix M(q) (symmetric)."""
        m = pin.crba(self.model, self.data, self._th(q))
        return np.triu(m) + np.triu(m, 1).T

    def mass_diagonal(self, th) -> np.ndarray:
        """The diagonal of M at the DH joint angles ``th`` (q plus the DH offsets)."""
        return np.diagonal(pin.crba(self.model, self.data, th)).copy()

    def friction(self, v) -> np.ndarray:
        """Joint friction torques at joint speeds ``v``: viscous + Coulomb (tanh-smoothed below
        ``coulomb_band``: a speed reversal is continuous, the RK4 of the drives stays in its
        region)."""
        v = np.asarray(v, dtype=float)
        return self._vis * v + self._cou * np.tanh(v / self.params.coulomb_band)

    def energy(self, q, v) -> float:
        """Kinetic plus potential energy (J; potential zero at the world origin's height)."""
        th = self._th(q)
        return float(
            pin.computeKineticEnergy(self.model, self.data, th, np.asarray(v, float))
            + pin.computePotentialEnergy(self.model, self.data, th)
        )

    def step_rk4(self, q, v, tau, h: float) -> tuple[np.ndarray, np.ndarray]:
        """One classical RK4 step of size ``h`` of the arm alone under constant ``tau`` (no
        friction): local error O(h^5), global O(h^4)."""

        def f(qq, vv):
            return vv, self.aba(qq, vv, tau)

        q, v = np.asarray(q, float), np.asarray(v, float)
        k1q, k1v = f(q, v)
        k2q, k2v = f(q + 0.5 * h * k1q, v + 0.5 * h * k1v)
        k3q, k3v = f(q + 0.5 * h * k2q, v + 0.5 * h * k2v)
        k4q, k4v = f(q + h * k3q, v + h * k3v)
        return (
            q + (h / 6) * (k1q + 2 * k2q + 2 * k3q + k4q),
            v + (h / 6) * (k1v + 2 * k2v + 2 * k3v + k4v),
        )

    # --- kinematics ----------------------------------------------------------------
    def fk(self, q) -> tuple[np.ndarray, np.ndarray]:
        """The TCP's position (3,) and rotation (3, 3) in the world."""
        pin.framesForwardKinematics(self.model, self.data, self._th(q))
        f = self.data.oMf[self.tool]
        return f.translation.copy(), f.rotation.copy()

    def fk_positions(self, qs) -> np.ndarray:
        """TCP positions (n, 3) of configurations ``qs`` (n, 6)."""
        out = np.empty((len(qs), 3))
        for k, q in enumerate(qs):
            pin.framesForwardKinematics(self.model, self.data, self._th(q))
            out[k] = self.data.oMf[self.tool].translation
        return out

    def jacobian(self, q) -> np.ndarray:
        """The TCP's geometric Jacobian (6, 6): rows (linear; angular), world axes at the TCP."""
        th = self._th(q)
        pin.computeJointJacobians(self.model, self.data, th)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(self.model, self.data, self.tool, pin.LOCAL_WORLD_ALIGNED).copy()

    def pose_error(self, q, pos, rot) -> np.ndarray:
        """(position error (3,), orientation error (3,), the rotation vector of rot * R(q)^T)."""
        p, r = self.fk(q)
        return np.concatenate((np.asarray(pos) - p, pin.log3(np.asarray(rot) @ r.T)))

    def _pose_jacobian(self, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The TCP's position, rotation and Jacobian (one kinematics pass)."""
        pin.computeJointJacobians(self.model, self.data, self._th(q))
        pin.updateFramePlacements(self.model, self.data)
        f = self.data.oMf[self.tool]
        jac = pin.getFrameJacobian(self.model, self.data, self.tool, pin.LOCAL_WORLD_ALIGNED)
        return f.translation, f.rotation, jac

    def ik(
        self, pos, rot, q0, tol: float = 1e-12, iters: int = 100, damping: float = 1e-6, max_step: float = 0.2
    ) -> tuple[np.ndarray, bool, np.ndarray]:
        """Joint angles putting the TCP at ``pos`` with rotation ``rot``, from ``q0``: damped
        least squares (Levenberg-Marquardt) far from the solution, Newton's step within 1 mm
        and 1 mrad of it, no joint moving more than ``max_step`` rad per iteration (so the
        solution stays on ``q0``'s branch: shoulder, elbow, wrist).  Returns (q, converged,
        the Jacobian at q); converged when the position error is below ``tol`` m and the
        orientation error below ``tol`` rad."""
        q = np.array(q0, dtype=float)
        pos, rot = np.asarray(pos, dtype=float), np.asarray(rot, dtype=float)
        err = np.empty(6)
        log3 = pin.log3
        for _ in range(iters):
            p, r, jac = self._pose_jacobian(q)
            err[:3] = pos - p
            err[3:] = log3(rot @ r.T)
            big = abs(err).max()
            if big < tol:
                return q, True, jac.copy()
            if big < 1e-3:
                dq = solve(jac, err)
            else:
                lam = damping * (1.0 + float(err @ err))
                dq = jac.T @ np.linalg.solve(jac @ jac.T + lam * np.eye(6), err)
            q += dq * min(1.0, max_step / max(abs(dq).max(), 1e-300))
        p, r, jac = self._pose_jacobian(q)
        err[:3] = pos - p
        err[3:] = log3(rot @ r.T)
        return q, bool(abs(err).max() < tol), jac.copy()


def arm_params(arm: dict, joints) -> ArmParams:
    """The :class:`ArmParams` of a system spec's ``[arm]`` values and its joints' friction
    (:class:`firmware_model.spec.system.System`)."""
    pl = arm["payload"]
    return ArmParams(
        dh=np.column_stack([arm["dh_d_m"], arm["dh_a_m"], arm["dh_alpha_rad"], arm["dh_offset_rad"]]),
        mass=np.array(arm["link_mass_kg"], dtype=float),
        com=np.array(arm["link_com_m"], dtype=float),
        inertia=np.array(arm["link_inertia_kgm2"], dtype=float),
        payload_kg=float(pl["mass_kg"]),
        payload_com=np.array(pl["com_m"], dtype=float),
        payload_inertia=np.array(pl["inertia_kgm2"], dtype=float),
        tool_xyz=np.array(arm["tool_xyz_m"], dtype=float),
        base_xyz=np.array(arm["base_xyz_m"], dtype=float),
        viscous=np.array([j.viscous_nms_per_rad for j in joints], dtype=float),
        coulomb=np.array([j.coulomb_nm for j in joints], dtype=float),
        coulomb_band=float(arm["coulomb_band_rad_s"]),
    )
