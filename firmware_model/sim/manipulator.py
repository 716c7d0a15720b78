"""The manipulator in closed loop (float): six drives coupled through the arm's dynamics.

Each joint is one drive of the float loop -- one row of the batch its kernel
(:mod:`firmware_model.sim.float_loop`) steps: the dq PMSM behind its inverter, the ADC and
encoder, the position PI, the velocity controller and the current PI at their rates.  The
motor turns its joint through a rigid gear of ratio ``N`` (motor angle = N q).  The arm
(:mod:`firmware_model.plant.arm`, pinocchio) is the motors' load, every PWM period: what its
inertia, Coriolis and centrifugal torques, gravity and payload and the joint friction take of
each motor's torque (the trace's ``t_load_j{k}``).

The coupling.  The motors drive the joints through rigid gears, so the arm with its motors is
one mechanical system, (M(q) + N^2 J_rotor) q'' + C(q, q') q' + g(q) = N (T_e - B w) - friction.
Every PWM period (50 us at 20 kHz), from the state at its start: the drives' torques on the
joints tau_d = N (T_e - B w) - friction(q'), the joints' accelerations
q'' = A(q)^-1 (tau_d - h(q, q')), with A = M + N^2 J_rotor (pinocchio's armature) and
h = C q' + g, and each motor's load the torque that makes its own equation
J_i w_i' = T_e,i - B w_i - T_load,i give that acceleration:

    T_load,i = T_e,i - B w_i - J_i N_i q''_i,     J_i = 1 / (N_i^2 (A^-1)_ii).

J_i is the inertia motor i sees for a change of its own torque (the other joints free), so a
change of T_e within the period (the current loop acts within it) moves its joint as the arm
would, to first order.  A^-1 and h are refreshed every position period (200 us; the arm moves
by < 1e-3 rad in it), the accelerations every PWM period: a first-order scheme, its energy
error with no drive torque and no friction 4e-4 of the kinetic energy exchanged in 1 s,
halving when the rates double (tests/test_manipulator.py).

The arm starts at rest at the path's first vertex, held: every drive's current, its current
PI's integrator and its velocity controller's integral (or, for the RCSMC, its ESO's
disturbance estimate) preset to the gravity torque, as after a brake release with gravity
feed-forward.  Noise: none (the manipulator scenario has none).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba
import numpy as np
from numba import njit

from firmware_model.control import reference as cf
from firmware_model.plant.arm import Arm, arm_params
from firmware_model.plant.drive import P_B, P_J, P_LD, P_LQ, P_POLES, P_PSI, PlantParams, plant_rows
from firmware_model.sim import float_loop
from firmware_model.sim.float_loop import SIGNALS, loop_rates
from firmware_model.sim.trace import Trace
from firmware_model.sim.trajectory import CuboidScenario, JointPath, check_reach, joint_path
from firmware_model.spec.schema import RPM, SpecError
from firmware_model.spec.system import ARM_AXES, System

#: record rate divisor of the position-loop rate (a record every 5 position periods: 1 kHz)
RECORD_PER_POSITION = 5


@dataclass
class Plant:
    """The arm of a system with a scenario's payload, and its joints' constants."""

    arm: Arm  # kinematics, inverse dynamics
    coupled: Arm  # the same arm with each rotor's inertia reflected (N^2 J_rotor, pinocchio's armature)
    gear: np.ndarray
    rotor_j: np.ndarray
    kt: np.ndarray


def plant_of(system: System, sc: CuboidScenario) -> Plant:
    """The system's arm carrying ``sc``'s payload; refused (:class:`SpecError` naming the
    system file) when the system is no manipulator, or (:class:`ScenarioError`) when a vertex
    is out of its reach."""
    if system.arm is None or system.axes != ARM_AXES:
        raise SpecError(
            system.path,
            "arm" if system.arm is None else "system.axes",
            f"a manipulator run needs a {ARM_AXES}-axis system spec with an [arm] "
            f"(this is a {system.axes}-axis system{'' if system.arm else ' without an arm'})",
        )
    arm = Arm(arm_params(system.arm, system.joints).with_payload(sc.payload_kg))
    check_reach(arm, sc)
    js = system.joints
    kt = np.array([PlantParams.of(j.spec).kt_nm_per_a for j in js])
    gear = np.array([j.gear_ratio for j in js])
    rotor = np.array([j.rotor_inertia_kgm2 for j in js])
    coupled = Arm(arm.params, armature=rotor * gear**2)
    return Plant(arm, coupled, gear, rotor, kt)


def reference_path(system: System, sc: CuboidScenario, plant: Plant, duration_s: float) -> JointPath:
    """The joint path at the position-loop rate over ``duration_s``."""
    r = loop_rates(system.drive)
    n = int(round(duration_s * r["position_loop_hz"]))
    return joint_path(plant.arm, sc, np.arange(n) / r["position_loop_hz"])


def run_manipulator(
    system: System,
    sc: CuboidScenario,
    controller: str,
    duration_s: float | None = None,
    plant: Plant | None = None,
    path: JointPath | None = None,
    progress: bool = False,
) -> Trace:
    """The coupled closed loop of ``system`` along ``sc`` with ``controller`` for
    ``duration_s`` (default: the scenario's, every cycle); returns the trace: per axis k
    (1..6) the float loop's signals named ``{signal}_j{k}`` (motor side), the joint's
    reference and actual angle ``q_ref_j{k}``, ``q_j{k}`` (deg), the motor's position
    reference and error ``theta_ref_j{k}``, ``theta_err_j{k}`` (deg) and speed reference and
    error ``omega_ref_j{k}``, ``omega_err_j{k}`` (rpm, the path's), and the tool's reference
    and actual position ``ee_ref_{x,y,z}``, ``ee_{x,y,z}`` and its error ``ee_error`` (mm)."""
    duration_s = sc.duration_s if duration_s is None else duration_s
    plant = plant or plant_of(system, sc)
    path = path or reference_path(system, sc, plant, duration_s)
    js = system.joints
    nax = len(js)
    r = loop_rates(system.drive)
    sens = system.drive["sensors"]
    t_pwm = 1.0 / r["pwm_hz"]
    vel_div = r["pwm_hz"] // r["velocity_loop_hz"]
    pos_div = r["pwm_hz"] // r["position_loop_hz"]
    rec_div = pos_div * RECORD_PER_POSITION
    div = np.array([r["pwm_hz"] // r["current_loop_hz"], vel_div, pos_div, rec_div])
    ts_v = 1.0 / r["velocity_loop_hz"]
    n_steps = min(len(path.t) * pos_div, int(round(duration_s * r["pwm_hz"])))
    if n_steps < 1:
        raise ValueError("nothing to simulate: the duration is shorter than one PWM period")
    gains = [cf.Gains.of(j.spec) for j in js]
    pps = [PlantParams.of(j.spec) for j in js]
    gear, arm = plant.gear, plant.arm
    # the motors' position references (rad, motor side), held over each position period
    ref = np.ascontiguousarray(np.repeat(path.q * gear, pos_div, axis=0)[:n_steps])
    load = np.zeros((n_steps, nax))
    prm_plant = plant_rows(pps)
    inv = np.array([pps[0].vdc_v, pps[0].dead_time_s, t_pwm])
    sensors = np.array([sens["adc_bits"], sens["adc_full_scale_a"], 2 * np.pi / 2 ** sens["encoder_bits"], ts_v, 0.0])
    ma = gains[0].ma_len
    x = np.zeros((nax, 4))
    st_v = np.zeros((nax, cf.V_HIST + ma))
    st_i = np.zeros((nax, 4))
    st_p = np.zeros((nax, 2))
    io = np.zeros((nax, 9))
    n_rec = (n_steps + rec_div - 1) // rec_div
    rec = np.zeros((nax, n_rec, len(SIGNALS)))
    kind = cf.KIND[controller]
    # --- start at rest at the first sample, held against gravity ----------------------
    q0 = path.q[0]
    x[:, 3] = q0 * gear
    hold = arm.gravity(q0) / gear / plant.kt  # A
    x[:, 1] = hold
    io[:, 2] = io[:, 3] = hold
    st_i[:, 1] = st_i[:, 3] = prm_plant[:, 3] * hold  # v_q = Rs i_q at standstill
    g = np.array([gn.g for gn in gains])
    if kind == 0:
        st_v[:, cf.V_Z2] = -g * hold
    else:
        st_v[:, cf.V_S1] = g * hold
    args = (
        kind,
        True,
        ref,
        load,
        np.zeros((n_steps // vel_div + 2, nax)),
        1,
        div,
        sensors,
        np.array([gn.velocity_params(ts_v) for gn in gains]),
        np.array([gn.current_params(div[0] * t_pwm) for gn in gains]),
        np.array([gn.position_params(pos_div * t_pwm) for gn in gains]),
        prm_plant,
        inv,
        1,
        x,
        st_v,
        st_i,
        st_p,
        io,
        rec,
    )
    # the joint state (DH angles, speeds) and the drive torques at each period's start
    th, v, tau_d = np.zeros(nax), np.zeros(nax), np.zeros(nax)
    minv, h = np.zeros((nax, nax)), np.zeros(nax)
    par = arm.params
    fric = np.array([par.coulomb_band, *par.viscous, *par.coulomb])
    cpl = (gear, arm.offset, fric, th, v, tau_d, minv, h)
    joint_state(x, prm_plant, *cpl)
    step = _entry(_position_period, (0, 1, *cpl, *args))
    dyn = arm_dynamics(plant.coupled)
    t0 = time.perf_counter()
    chunk = max(1, n_steps // (50 * pos_div)) * pos_div
    for n0 in range(0, n_steps, pos_div):
        dyn(th, v, minv, h)
        step(n0, min(n_steps, n0 + pos_div), *cpl, *args)
        if progress and (n0 + pos_div) % chunk == 0:
            float_loop._progress(f"{sc.name}/{controller}", min(1.0, (n0 + pos_div) / n_steps), t0)
    wall = time.perf_counter() - t0
    return _trace(
        system,
        sc,
        controller,
        plant,
        path,
        rec,
        ref,
        n_steps,
        rec_div,
        pos_div,
        t_pwm,
        r,
        {"wall_s": wall, "periods": n_steps},
    )


def _trace(system, sc, controller, plant, path, rec, ref, n_steps, rec_div, pos_div, t_pwm, rates, timing) -> Trace:
    gear = plant.gear
    idx = np.arange(0, n_steps, rec_div)
    k_pos = idx // pos_div  # the path sample each record's reference is
    t = idx * t_pwm
    sig: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    for b in range(len(gear)):
        ax = f"j{b + 1}"
        for k, (name, unit) in enumerate(SIGNALS.items()):
            sig[f"{name}_{ax}"] = rec[b, :, k]
            units[f"{name}_{ax}"] = unit
        theta = rec[b, :, list(SIGNALS).index("theta")]
        omega = rec[b, :, list(SIGNALS).index("omega")]
        th_ref = np.rad2deg(ref[idx, b])
        w_ref = path.qd[k_pos, b] * gear[b] / RPM
        extra = {
            "q_ref": (np.rad2deg(path.q[k_pos, b]), "deg"),
            "q": (theta / gear[b], "deg"),
            "theta_ref": (th_ref, "deg"),
            "theta_err": (th_ref - theta, "deg"),
            "omega_ref": (w_ref, "rpm"),
            "omega_err": (w_ref - omega, "rpm"),
        }
        for name, (v, unit) in extra.items():
            sig[f"{name}_{ax}"] = v
            units[f"{name}_{ax}"] = unit
    q_act = np.column_stack([np.deg2rad(sig[f"q_j{b + 1}"]) for b in range(len(gear))])
    ee = plant.arm.fk_positions(q_act) * 1e3
    ee_ref = path.x[k_pos] * 1e3
    for i, c in enumerate("xyz"):
        sig[f"ee_ref_{c}"], units[f"ee_ref_{c}"] = ee_ref[:, i], "mm"
        sig[f"ee_{c}"], units[f"ee_{c}"] = ee[:, i], "mm"
    sig["ee_error"], units["ee_error"] = np.linalg.norm(ee - ee_ref, axis=1), "mm"
    meta = {
        "mode": "float",
        "scenario": sc.name,
        "controller": controller,
        "system": system.path,
        "axes": [j.name for j in system.joints],
        "gear_ratio": gear.tolist(),
        "payload_kg": sc.payload_kg,
        "t_pwm_s": t_pwm,
        "rates_hz": dict(rates),
        "record_div": rec_div,
        "duration_s": n_steps * t_pwm,
        **{k: (round(v, 6) if isinstance(v, float) else v) for k, v in timing.items()},
    }
    return Trace(t, sig, units, meta)


def arm_dynamics(arm: Arm):
    """``f(th, v, minv, h)``: the arm's inverse inertia M(q)^-1 (rotors included; its upper
    triangle, the lower is not filled) into ``minv`` and its non-linear torques C(q, v) v + g(q) into ``h``, at the DH angles ``th``."""
    import pinocchio as pin

    model, data = arm.model, arm.data
    minverse, nle = pin.computeMinverse, pin.nonLinearEffects

    def f(th, v, minv, h):
        minv[:] = minverse(model, data, th)  # the upper triangle is M^-1's (pinocchio's)
        h[:] = nle(model, data, th, v)

    return f


@njit(cache=False)
def joint_state(x, prm_plant, gear, offset, fric, th, v, tau_d, minv, h):
    """The joints' DH angles and speeds from the drives' rotors, and the torques the drives
    apply to the joints: N (T_e - B w) less the joint friction."""
    nj = gear.shape[0]
    for b in range(nj):
        th[b] = x[b, 3] / gear[b] + offset[b]
        v[b] = x[b, 2] / gear[b]
        prm = prm_plant[b]
        t_e = prm[P_POLES] * (prm[P_PSI] * x[b, 1] + (prm[P_LD] - prm[P_LQ]) * x[b, 0] * x[b, 1])
        f = fric[1 + b] * v[b] + fric[1 + nj + b] * np.tanh(v[b] / fric[0])
        tau_d[b] = gear[b] * (t_e - prm[P_B] * x[b, 2]) - f


@njit(cache=False)
def couple(gear, tau_d, minv, h, prm_plant, x, load):
    """One PWM period's coupling at its start: the joints' accelerations qdd = M^-1 (tau_d - h),
    and into ``load`` each motor's load torque, the one that makes its own mechanics give that
    acceleration, T_load = T_e - B w - J N qdd, with J = 1 / (N^2 (M^-1)_ii) (written into
    its plant row: the inertia it sees for a change of its own torque)."""
    nj = gear.shape[0]
    for b in range(nj):
        qdd = 0.0
        for c in range(nj):
            qdd += minv[min(b, c), max(b, c)] * (tau_d[c] - h[c])  # symmetric
        prm = prm_plant[b]
        j_row = 1.0 / (gear[b] * gear[b] * minv[b, b])
        prm[P_J] = j_row
        t_e = prm[P_POLES] * (prm[P_PSI] * x[b, 1] + (prm[P_LD] - prm[P_LQ]) * x[b, 0] * x[b, 1])
        load[b] = t_e - prm[P_B] * x[b, 2] - j_row * gear[b] * qdd


# Not cached on disk, unlike the float kernel they call: numba's cache knows only this file's
# stamp, so a cached copy would keep a changed kernel's (or drive constants') old code.  They
# compile in ~1.3 s per process; the kernel itself comes from its own (checked) cache.
@njit(cache=False)
def _position_period(
    n0,
    n1,
    gear,
    offset,
    fric,
    th,
    v,
    tau_d,
    minv,
    h,
    kind,
    is_position,
    ref,
    load,
    noise,
    noise_hold,
    div,
    sens,
    prm_v,
    prm_i,
    prm_p,
    prm_plant,
    inv,
    substeps,
    x,
    st_v,
    st_i,
    st_p,
    io,
    rec,
):
    """PWM periods n0 .. n1-1 of the coupled loop.  Every period: the joints' accelerations
    at its start, qdd = M^-1 (tau_d - h), from the drives' torques then; each motor's load
    is what makes its own mechanics give that acceleration, T_load = T_e - B w - J N qdd,
    with J = 1 / (N^2 (M^-1)_ii) the inertia the motor sees for a change of its own torque
    (so a change of T_e within the period moves the joints as the arm would, to first
    order); the float kernel over the period; the joint state at the next period's start.
    M^-1 and h are the caller's, at n0's state."""
    for n in range(n0, n1):
        couple(gear, tau_d, minv, h, prm_plant, x, load[n])
        float_loop._kernel(
            n,
            n + 1,
            kind,
            is_position,
            ref,
            load,
            noise,
            noise_hold,
            div,
            sens,
            prm_v,
            prm_i,
            prm_p,
            prm_plant,
            inv,
            substeps,
            x,
            st_v,
            st_i,
            st_p,
            io,
            rec,
        )
        joint_state(x, prm_plant, gear, offset, fric, th, v, tau_d, minv, h)


def _entry(fn, example):
    """The compiled entry point of njit ``fn`` for the types of ``example`` (compiled on first
    use in a process): calling it skips numba's per-call type dispatch (~2 us for the
    loop's 30 arguments, a third of a position period's six drives)."""
    fn.compile(tuple(numba.typeof(a) for a in example))
    return fn.overloads[fn.signatures[-1]].entry_point
