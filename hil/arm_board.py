"""The emulated board of a manipulator system spec: the six-axis firmware (the system's build,
``firmware_model.sim.firmware.axes_lib``) with the arm as its plant.

:class:`ArmFpgaPlant` is the plant of ``hilkit sim manipulator --mode sil``
(``firmware_model.sim.arm_loop``): the six drives coupled through the arm
(:class:`~firmware_model.sim.arm_loop.ArmPlant`) behind the bit-true FPGA current loops of
``system.fpgas`` (:func:`~firmware_model.sim.arm_loop.fpga_models`, stepped by
:func:`~firmware_model.sim.arm_loop.step_fpgas`), in the period order of
``modes.firmware_periods`` -- as :class:`hil.emulator.FpgaPlant` runs one drive.

Brakes.  A real arm holds its joints by brakes while its drives are off; so here: while any
axis's motion is off the plant does not move (the mechanics and the FPGAs are held, the
FPGAs in reset), and the DSP reads the position and speed registers a reset FPGA reads first
at that pose.  The brakes release in the period in which every axis runs a motion (started
with the gravity hold, ``motion_start``'s ``hold``); from then on the plant runs as
``run_arm`` runs it from its start -- at rest at the pose, the motor currents the gravity
torque's, every FPGA from reset.  A stop of any axis engages them again at the pose reached.
The power-on pose is the scenario's first vertex (the cuboid's A).

Engines (``engine=``).  ``compiled`` (the default): while the brakes are released the board's
firmware and this plant run as one kernel, the loop of ``hilkit sim manipulator --mode sil``
(:mod:`firmware_model.sim.compiled_arm`, traced from the same FPGA and plant models), with the
board's own ``mc_fw_t`` called through ``mc_fw_emu_board_period_axes`` (the firmware keeps the
set-points its requests gave it); one kernel call per position period, the pinocchio dynamics
between calls.  ``numpy``: the models stepped from Python per period (the reference, ~100x
slower).  Both give the same board, word for word (tests/test_hil_arm_bench.py): a board takes
requests only between :meth:`~hil.emulator.EmulatedBoard.run` calls, and the brakes change only
by a request (a motion start or stop), so the brakes are checked once per run and a run's
periods need no link in between.
"""

from __future__ import annotations

import ctypes
import math
from typing import TYPE_CHECKING

import numpy as np

from firmware_model.sim import arm_loop, trajectory

if TYPE_CHECKING:
    from firmware_model.spec.system import System


class ArmFpgaPlant:
    """The arm behind its FPGAs, held by brakes while an axis is off (module doc)."""

    ENGINES = ("compiled", "numpy")

    def __init__(self, system, sc=None, engine: str = "compiled"):
        if engine not in self.ENGINES:
            raise ValueError(f"engine {engine!r} (known: {', '.join(self.ENGINES)})")
        self.engine = engine
        self._loop: dict | None = None  # the compiled loop and its window, built at the first released run
        sc = sc or trajectory.load(trajectory.BUILTIN)
        r = arm_loop.loop_rates(system.drive)
        # one position period of the path: its first vertex, the power-on pose
        self.run = arm_loop.arm_run(system, sc, 1.0 / r["position_loop_hz"])
        self.system, self.nax = system, system.axes
        self.vel_div = r["pwm_hz"] // r["velocity_loop_hz"]
        self.cur_div = r["pwm_hz"] // r["current_loop_hz"]
        self.pos_div = r["pwm_hz"] // r["position_loop_hz"]
        p0 = self.run.params[0]
        # the plant's load rows are scratch (advance_period(n % pos_div)): a board runs unbounded
        self.arm = arm_loop.ArmPlant(system, p0, self.run.plant, self.pos_div, self.pos_div)
        self.fpgas = arm_loop.fpga_models(system, p0)
        self.released = False
        self.releases = 0  # how often the brakes released since power-on
        self._rest(self.run.ref_rad[0])

    def hold_current(self, theta_rad: np.ndarray) -> np.ndarray:
        """The q-axis currents (A) that hold the arm at rest against gravity with the motors at
        ``theta_rad`` (rad, motor side), as ``arm_run`` holds its start."""
        pl = self.run.plant
        return pl.arm.gravity(theta_rad / pl.gear) / pl.gear / pl.kt

    def _rest(self, theta_rad: np.ndarray) -> None:
        """Held at rest at ``theta_rad``: the plant at its start, the FPGAs in reset, the
        registers a reset FPGA reads first there."""
        self.arm.start(theta_rad, self.hold_current(theta_rad))
        self.arm.duty = np.full((self.nax, 3), 0.5)  # the inverters off, as a run's start has them
        self.st: dict | None = None  # the compiled loop's state: made at the release (its first run)
        self.n = 0
        self.iq_next = np.zeros(self.nax, np.int64)
        self.states = [top.reset(len(axes)) for top, axes in self.fpgas]
        first = [top.reset(len(axes)) for top, axes in self.fpgas]
        self.out, _ = arm_loop.step_fpgas(self.fpgas, first, self._inputs(self.iq_next), self.nax)

    def _inputs(self, iq_active: np.ndarray) -> dict:
        return {**self.arm.sense(), "i_d_ref": np.zeros(self.nax, np.int64), "i_q_ref": iq_active}

    def brake(self, moving: np.ndarray, iq_refs) -> None:
        """Before each velocity period: release when every axis moves, engage when one stops.
        ``iq_refs()``: the firmware's iq_ref words now -- at a release the motion starts' holds,
        the FPGAs' first reference (as run_arm's, the DSP's iq_ref after its motion start)."""
        if not self.released and moving.all():
            self.released = True
            self.releases += 1
            self._rest(self.arm.x[:, 3].copy())
            self.iq_next = np.asarray(iq_refs(), np.int64)
        elif self.released and not moving.all():
            self.released = False
            self._rest(self.arm.x[:, 3].copy())

    def power_cut(self) -> None:
        """The board restarts: every axis is off, the brakes hold the arm where it is."""
        self.released = False
        self._rest(self.arm.x[:, 3].copy())

    def codes(self) -> tuple[np.ndarray, np.ndarray]:
        """The FPGAs' (position, omega) registers as the DSP reads them now."""
        if self.st is not None and self._loop is not None:
            fo, (kp, kw) = self.st["FO"], self._loop["ports"]
            return fo[:, kp].copy(), fo[:, kw].copy()
        return self.out["position"].copy(), self.out["omega"].copy()

    def i_q(self) -> np.ndarray:
        """The FPGAs' i_q registers (their Park outputs of the period :meth:`measure` ran)."""
        if self.st is not None and self._loop is not None:
            return self.st["FO"][:, self._loop["i_q_port"]].copy()
        return self.out["i_q"].copy()

    def run_firmware(self, board, n: int) -> bool:
        """``n`` velocity periods of ``board``'s firmware with this plant in one compiled loop
        (module doc); False, nothing run, unless the brakes are released and the engine is
        compiled (the board then steps the periods itself: :meth:`measure`, :meth:`step`)."""
        if self.engine != "compiled" or not self.released:
            return False
        lp = self._loop or self._compiled(board)
        loop, win, ref = lp["loop"], lp["win"], lp["ref"]
        st = self.st
        if st is None:  # the release: the FPGAs from reset, the firmware's hold as iq_ref
            st = self.st = loop.start(lp["view"], self.nax, entry="mc_fw_emu_board_period_axes")
        arm = self.arm
        gear, _, _, th, v, tau_d, minv, h = arm.cpl
        left = n * self.vel_div
        while left:
            n0 = self.n % self.pos_div
            if n0 == 0:
                arm._dyn(th, v, minv, h)  # the arm's M^-1 and C q' + g, every position period
            m = min(left, self.pos_div - n0)  # whole velocity periods (pos_div, n0: multiples)
            st["d"][3] = board.k - n0 // self.vel_div  # the kernel's clock: period n0 is board.k's
            loop.run(st, arm, ref, n0, n0 + m, lp["w_fmt"], win)
            self.n += m
            board.k += m // self.vel_div
            left -= m
        board.iq_ref_code = int(st["IQN"][0])
        return True

    def _compiled(self, board) -> dict:
        """The compiled loop of sil (``arm_loop_of``: one per process) bound to ``board``'s
        firmware instance, and its scratch arrays."""
        from firmware_model.fpga.mc_current_loop import mc_current_loop
        from firmware_model.sim.compiled_arm import arm_loop_of
        from firmware_model.sim.firmware import DspFirmwareAxesC

        view = DspFirmwareAxesC(self.run.build, lib=board.lib)
        view.h = int(ctypes.cast(board.h, ctypes.c_void_p).value or 0)  # a view of the board's mc_fw_t
        p0 = self.run.params[0]
        loop = arm_loop_of(p0, view, self.run.rates)
        ports = [p for p, _ in mc_current_loop.OUTPUTS]
        nax, pd, nrec = self.nax, self.pos_div, len(loop.kernel.records)
        lp = {
            "loop": loop,
            "view": view,
            "ports": (ports.index("position"), ports.index("omega")),
            "i_q_port": ports.index("i_q"),
            "w_fmt": p0.signals["omega"].fmt,
            "ref": np.zeros((pd, nax), np.int64),  # not read: the board's set-points are its own
            "win": {
                "REC": np.zeros((nax, pd, nrec), np.int64),
                "XS": np.zeros((nax, pd, 4)),
                "IQREC": np.zeros((nax, pd), np.int64),
                "VAB": np.zeros((nax, pd, 2)),
            },
        }
        self._loop = lp
        return lp

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        if self.released:
            self.iq_active = self.iq_next
            self.out, _ = arm_loop.step_fpgas(self.fpgas, self.states, self._inputs(self.iq_active), self.nax)
        return self.codes()

    def step(self, iq_ref: np.ndarray) -> None:
        """The DSP's iq_ref (every axis) reaches the FPGAs at the next velocity period; the
        period's PWM periods run (modes.firmware_periods' order)."""
        self.iq_next = np.asarray(iq_ref, np.int64)
        if not self.released:
            return
        for j in range(self.vel_div):
            if j > 0:
                if j % self.cur_div == 0:
                    self.out, _ = arm_loop.step_fpgas(self.fpgas, self.states, self._inputs(self.iq_active), self.nax)
                else:
                    self.arm.sense()  # the currents at the period's start (the inverter's dead time)
            self.arm.advance_period(self.n % self.pos_div)
            self.n += 1
            if j % self.cur_div == 0:
                self.arm.set_compares(self.out)

    @property
    def theta_rad(self) -> np.ndarray:
        """The motors' angles now (rad, multi-turn)."""
        return self.arm.x[:, 3].copy()

    def turn0(self) -> np.ndarray:
        """The whole motor turns of the pose the FPGAs' multi-turn positions count from."""
        return np.floor(self.theta_rad / (2 * math.pi))


def arm_board(
    system, sc=None, node: int | None = None, flash=None, engine: str = "compiled", xcp_base: int = 0,
    xcp_epk: int | None = None,
):  # fmt: skip
    """An :class:`~hil.emulator.EmulatedBoard` of ``system``'s axes (its build's firmware) with
    the arm (:class:`ArmFpgaPlant`, run by ``engine``) as its plant; ``xcp_base`` / ``xcp_epk`` as
    the board's (the system's A2L: :func:`~firmware_model.sim.firmware.axes_board_image`)."""
    from firmware_model.build.axes import system_build
    from firmware_model.sim.firmware import axes_lib

    from .emulator import EmulatedBoard

    sb = system_build(system)
    return EmulatedBoard(
        sb.axes[0], node=node, lib=axes_lib(sb), flash=flash, plant=ArmFpgaPlant(system, sc, engine),
        xcp_base=xcp_base, xcp_epk=xcp_epk,
    )  # fmt: skip


def system_of(path) -> System | None:
    """The system of a spec file with a ``[system]`` section (a manipulator's: its board is
    :func:`arm_board`), else None (a drive spec).  ``paper_manipulator.toml``, when no such
    file is here, names the built-in one."""
    import tomllib
    from pathlib import Path

    from firmware_model.spec.system import default_system_path, load_system

    if path is None:
        return None
    p = Path(path)
    if not p.exists() and p.name == p.as_posix() == default_system_path().name:
        p = default_system_path()
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None  # the drive spec's own loader names what is wrong with it
    return load_system(p) if "system" in doc else None
