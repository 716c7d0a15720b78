"""The arm (firmware_model/plant/arm.py): pinocchio's model of the system spec against hand
derivations and against itself."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from firmware_model.plant.arm import Arm, arm_params
from firmware_model.spec.system import load_system

G = 9.81  # pinocchio's default gravity, m/s^2 along -z


@pytest.fixture(scope="module")
def system():
    return load_system()


@pytest.fixture(scope="module")
def arm(system):
    return Arm(arm_params(system.arm, system.joints))


POSES = [
    np.array([3.0, -1.8, 1.4, -1.1, -1.57, -0.1]),
    np.array([0.7, -0.4, -2.1, 0.9, 0.3, 1.2]),
]


def _two_link(system):
    """The spec's arm with only the upper arm and forearm massive, their centres of mass on
    their own x axes: a planar two-link arm in the vertical plane of joints 2 and 3."""
    p = arm_params(system.arm, system.joints)
    mass = np.zeros(6)
    mass[1], mass[2] = p.mass[1], p.mass[2]
    com = np.zeros((6, 3))
    com[1, 0], com[2, 0] = p.com[1, 0], p.com[2, 0]
    return dataclasses.replace(p, mass=mass, com=com, inertia=np.zeros((6, 3)), payload_kg=0.0)


@pytest.mark.parametrize("q", POSES)
def test_gravity_of_the_planar_two_link_reduction_is_the_hand_derived_one(system, q):
    """V = g (m2 h2 + m3 h3) with h2 = (a2 + c2) sin q2, h3 = a2 sin q2 + (a3 + c3) sin(q2 + q3)
    (standard DH: joint 1 vertical, so x1 is horizontal and y1 points up); tau = dV/dq."""
    p = _two_link(system)
    a2, a3 = p.dh[1, 1], p.dh[2, 1]
    m2, m3, c2, c3 = p.mass[1], p.mass[2], p.com[1, 0], p.com[2, 0]
    q2, q23 = q[1] + p.dh[1, 3], q[1] + q[2] + p.dh[1, 3] + p.dh[2, 3]
    tau2 = G * (m2 * (a2 + c2) * np.cos(q2) + m3 * (a2 * np.cos(q2) + (a3 + c3) * np.cos(q23)))
    tau3 = G * m3 * (a3 + c3) * np.cos(q23)
    g = Arm(p).gravity(q)
    np.testing.assert_allclose(g, [0.0, tau2, tau3, 0.0, 0.0, 0.0], rtol=1e-12, atol=1e-12)
    assert abs(tau2) + abs(tau3) > 1.0  # a pose with real torques to compare


@pytest.mark.parametrize("q", POSES)
def test_rnea_and_aba_are_inverses_and_rnea_is_m_a_plus_h(arm, q):
    rng = np.random.default_rng(7)
    v, a = rng.normal(size=6), rng.normal(size=6)
    tau = arm.rnea(q, v, a)
    np.testing.assert_allclose(arm.aba(q, v, tau), a, rtol=0, atol=1e-9)  # a 6x6 solve's rounding
    h = arm.rnea(q, v, np.zeros(6))
    np.testing.assert_allclose(tau, arm.mass(q) @ a + h, rtol=0, atol=1e-10)
    np.testing.assert_allclose(arm.rnea(q, np.zeros(6), np.zeros(6)), arm.gravity(q), rtol=0, atol=1e-12)


@pytest.mark.parametrize("q", POSES)
def test_payload_adds_its_weight_through_every_joints_lever_arm(system, q):
    """The payload's gravity torque on joint i, hand-derived from the kinematics alone: its
    weight m g at its centre p, on the joint axis z_i through o_i: m g [z_i x (p - o_i)]_z."""
    p = arm_params(system.arm, system.joints)
    with_pl, without = Arm(p), Arm(dataclasses.replace(p, payload_kg=0.0))
    d = with_pl.gravity(q) - without.gravity(q)
    pin.forwardKinematics(with_pl.model, with_pl.data, q + with_pl.offset)
    flange = with_pl.data.oMi[6] * pin.SE3(
        np.eye(3), np.array([p.dh[5, 1], 0.0, p.dh[5, 0]])
    )  # frame {6} = joint 6's frame, Tz(d6) Tx(a6)
    com = flange.act(p.payload_com)
    m = p.payload_kg
    expect = []
    for i in range(1, 7):
        oi = with_pl.data.oMi[i]
        expect.append(m * G * np.cross(oi.rotation[:, 2], com - oi.translation)[2])
    np.testing.assert_allclose(d, expect, rtol=1e-12, atol=1e-12)
    # the 6 kg plate loads the shoulder (J2) and the first wrist (J4) measurably
    assert abs(d[1]) > 10.0 and abs(d[3]) > 0.5


def test_energy_is_conserved_without_torque_or_friction_to_rk4s_order(system):
    """1 s of free motion (gravity only, no friction, no drive torque) from a moving state:
    RK4's global error is O(h^4), so the energy drift falls ~16x when h halves (a first- or
    second-order integrator fails the check: 2x, 4x); at h = 1 ms it is below 1e-5 of the
    kinetic energy exchanged with the potential."""
    arm = Arm(arm_params(system.arm, system.joints), armature=np.full(6, 4e-5 * 101**2))
    q0 = POSES[0]
    v0 = np.array([0.3, -0.2, 0.4, 0.5, -0.3, 0.2])

    def kinetic(q, v):
        return pin.computeKineticEnergy(arm.model, arm.data, q + arm.offset, v)

    def drift(h):
        q, v = q0.copy(), v0.copy()
        e0, ke = arm.energy(q, v), [kinetic(q, v)]
        for _ in range(int(round(1.0 / h))):
            q, v = arm.step_rk4(q, v, np.zeros(6), h)
            ke.append(kinetic(q, v))
        return abs(arm.energy(q, v) - e0), max(ke) - min(ke)

    d1, swing = drift(1e-3)
    d2, _ = drift(5e-4)
    assert swing > 1.0  # J: energy moved between kinetic and potential (the arm fell and swung)
    assert d1 < 1e-5 * swing
    assert d1 / d2 > 8  # fourth order (16 in the limit)


def test_ik_returns_to_the_pose_and_stays_on_its_branch(arm):
    q0 = POSES[0]
    pos, rot = arm.fk(q0)
    q, ok, _ = arm.ik(pos + np.array([0.01, -0.02, 0.015]), rot, q0, tol=1e-12)
    assert ok
    p2, r2 = arm.fk(q)
    np.testing.assert_allclose(p2, pos + np.array([0.01, -0.02, 0.015]), atol=1e-12)
    assert np.linalg.norm(pin.log3(rot @ r2.T)) < 1e-12
    assert np.max(np.abs(q - q0)) < 0.2  # the same shoulder, elbow and wrist branch
