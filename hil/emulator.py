"""The emulated bench board: the firmware C (``mc_fw.c`` + ``mc_proto.c`` + the DSP blocks,
behind the emulator HAL ``dsp_c/host/mc_fw_hal_emu.c``) built with gcc as a shared library and hosted
here, with simulated time and a plant.

Plants (``plant=``):

- ``"ideal"`` (:class:`IdealCurrentPlant`, the default: fast, real time and beyond): an
  ideal current loop -- the motor current equals the firmware's iq_ref at once -- and the
  mechanics of the spec, w' = (kt iq - B w - T_load) / J with kt = p psi_f (the paper's
  eq. 8 torque), integrated exactly over each velocity-loop period (zero-order hold of
  iq_ref); the firmware reads the exact angle and speed, as codes, and as its measured current
  i_q the iq_ref held over the period that just ended (the FPGA's HALF_UP, SAT conversion to
  i_dq; zero after a power cut).
- ``"fpga"`` (:class:`FpgaPlant`): the drive behind the DSP as the firmware modes of the
  simulator have it (firmware_model/sim/modes.py) -- the bit-true FPGA (``mc_current_loop``:
  encoder acquisition, current PI, SVPWM) at the PWM rate and the float PMSM with its
  inverter, ADC and encoder; the firmware reads the FPGA's speed, position and i_q registers
  and its iq_ref reaches the FPGA at the next velocity period.  The same loop as ``hilkit sim
  --mode sil``, ~20x slower than real time (the bit-true model's speed).

Links: :class:`PtyLink` (RS485 bytes on a pty master, or any pyserial port),
:class:`CanLink` (a python-can bus).  :func:`serve` runs the board against its links,
advancing simulated time with wall time times ``speed``.  :class:`FlashFile`: the flash
region in a file, written through as it is programmed (``board emulate --flash``).
"""

from __future__ import annotations

import ctypes
import math
import mmap
import os
import select
import stat
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.mc_fix import Ovf, Rnd, mc_fix_resize
from firmware_model.sim.firmware import EMU_SOURCES, FW_SOURCES, SRC, firmware_lib

from . import protocol

#: re-exported: the firmware sources and library moved to firmware_model.sim.firmware
__all__ = [
    "EMU_SOURCES",
    "FW_SOURCES",
    "PLANTS",
    "SRC",
    "BoardThread",
    "CanLink",
    "EmulatedBoard",
    "FlashFile",
    "FlashFileError",
    "FpgaPlant",
    "IdealCurrentPlant",
    "PtyLink",
    "firmware_lib",
    "serve",
]


class IdealCurrentPlant:
    """Ideal current loop + rigid rotor (see the module doc); SI units inside."""

    def __init__(self, params, load_nm: float = 0.0):
        m = params.spec["motor"]
        sig = params.signals
        self.dt = 1.0 / params.spec["rates"]["velocity_loop_hz"]
        self._theta_scale = 2.0 ** sig["position"].fmt.f / (2 * math.pi)
        self._theta_lim = 2 ** (sig["position"].fmt.i + sig["position"].fmt.f) - 1
        self._w_scale = 2.0 ** sig["omega"].fmt.f * 60.0 / (2 * math.pi) / params.spec["base"]["speed_rpm"]
        self._w_lim = 2 ** (sig["omega"].fmt.i + sig["omega"].fmt.f) - 1
        self._iq_scale = params.spec["base"]["current_a"] * float(sig["iq_ref"].fmt.lsb)
        self.kt = m["pole_pairs"] * m["psi_f_wb"]
        self.j = m["j_kgm2"]
        self.b = m["b_nms_per_rad"]
        self.load_nm = load_nm
        self.w = 0.0  # rad/s, mechanical
        self.theta = 0.0  # rad, multi-turn
        self.iq = 0  # the iq_ref code held: the current flowing
        self._iq_fmt, self._i_fmt = sig["iq_ref"].fmt, sig["i_dq"].fmt

    def i_q(self) -> int:
        """The measured current i_q (i_dq code) now: the current held over the last period."""
        return int(mc_fix_resize(self.iq, self._iq_fmt, self._i_fmt, Rnd.HALF_UP, Ovf.SAT))

    def codes(self) -> tuple[int, int]:
        """(position, omega) codes of the exact angle and speed (HALF_UP, saturated)."""
        th = max(-self._theta_lim, min(self._theta_lim, round(self.theta * self._theta_scale)))
        w = max(-self._w_lim, min(self._w_lim, round(self.w * self._w_scale)))
        return th, w

    def measure(self) -> tuple[int, int]:
        return self.codes()

    def power_cut(self) -> None:
        """The board restarts; the rotor turns on, no current flows."""
        self.iq = 0

    def step(self, iq_ref_code: int) -> None:
        """One velocity period with iq = iq_ref held."""
        self.advance(iq_ref_code * self._iq_scale, self.dt)
        self.iq = int(iq_ref_code)

    def advance(self, iq_a: float, dt: float) -> None:
        a = (self.kt * iq_a - self.load_nm) / self.j  # rad/s^2 at w = 0
        k = self.b / self.j
        if k * dt < 1e-12:
            w1 = self.w + a * dt
            self.theta += self.w * dt + 0.5 * a * dt * dt
        else:
            e = math.exp(-k * dt)
            w_inf = a / k
            w1 = w_inf + (self.w - w_inf) * e
            self.theta += w_inf * dt + (self.w - w_inf) * (1.0 - e) / k
        self.w = w1


class FpgaPlant:
    """The bit-true FPGA and the float plant behind the board's DSP (see the module doc):
    :meth:`measure` at a velocity instant runs that period's FPGA step (with the current
    reference latched from the DSP's last step) and returns its (position, omega) codes;
    :meth:`step` hands the DSP's new iq_ref code over and runs the velocity period's PWM
    periods -- the timing of modes.firmware_loop."""

    def __init__(self, params, load_nm: float = 0.0):
        from firmware_model.fpga.mc_current_loop import mc_current_loop
        from firmware_model.plant.drive import PlantParams
        from firmware_model.sim.modes import DrivePlant

        spec = params.spec
        self.top = mc_current_loop(params)
        self.state = self.top.reset(1)
        self.drive = DrivePlant(spec, params, PlantParams.of(spec), 1)
        r = spec["rates"]
        self.vel_div = r["pwm_hz"] // r["velocity_loop_hz"]
        self.cur_div = r["pwm_hz"] // r["current_loop_hz"]
        self.load_nm = load_nm
        self.iq_active = self.iq_next = 0
        self.out = {p: np.zeros(1, np.int64) for p, _ in self.top.OUTPUTS}

    @property
    def w(self) -> float:
        """Mechanical speed, rad/s (the plant's)."""
        return float(self.drive.x[0, 2])

    @property
    def theta(self) -> float:
        return float(self.drive.x[0, 3])

    def power_cut(self) -> None:
        """The board restarts: the FPGA's state and registers cleared (rst), the inverter off
        (zero volts); the rotor and its currents go on."""
        self.state = self.top.reset(1)
        self.iq_active = self.iq_next = 0
        self.out = {p: np.zeros(1, np.int64) for p, _ in self.top.OUTPUTS}
        self.drive.duty[:] = 0.5

    def _fpga(self) -> None:
        ins = {**self.drive.sense(), "i_d_ref": np.zeros(1, np.int64), "i_q_ref": np.array([self.iq_active])}
        res = self.top.step(self.state, *(ins[p] for p, _ in self.top.INPUTS))
        self.out = {p: o for (p, _), o in zip(self.top.OUTPUTS, res)}

    def codes(self) -> tuple[int, int]:
        """The FPGA's (position, omega) registers as the DSP reads them now."""
        return int(self.out["position"][0]), int(self.out["omega"][0])

    def i_q(self) -> int:
        """The FPGA's i_q register (its Park output of the period :meth:`measure` ran)."""
        return int(self.out["i_q"][0])

    def measure(self) -> tuple[int, int]:
        self.iq_active = self.iq_next
        self._fpga()
        return self.codes()

    def step(self, iq_ref_code: int) -> None:
        self.iq_next = int(iq_ref_code)
        for j in range(self.vel_div):
            if j > 0:
                if j % self.cur_div == 0:
                    self._fpga()
                else:
                    self.drive.sense()  # the currents at the period's start (the inverter's dead time)
            self.drive.advance(self.load_nm)
            if j % self.cur_div == 0:
                self.drive.set_compares(self.out)


PLANTS: dict[str, type[IdealCurrentPlant] | type[FpgaPlant]] = {"ideal": IdealCurrentPlant, "fpga": FpgaPlant}


class FlashFileError(ValueError):
    """A flash file that cannot be used (``PATH: reason``)."""

    def __init__(self, path: Path, reason: str):
        self.path, self.reason = path, reason
        super().__init__(f"{path}: {reason}")


class FlashFile:
    """The board's flash region kept in a file, written through as real flash is: the file is
    mapped shared (``mmap``, ``MAP_SHARED``) and the bootloader programs and erases the mapping
    itself, so every operation is in the file the moment it happens.  A board process killed
    at any point (SIGKILL: a power cut) leaves the file as the cut would leave the flash --
    the bootloader (mc_boot.c) then boots the old or the new image, and a commit that was
    answered is there.  (The kernel writes the pages back; :meth:`close` also msyncs.  A crash
    of the host OS itself is not what this emulates.)

    A missing file is created erased (0xFF) and appears complete or not at all; a file of
    another size, not a regular file, or not readable and writable is refused before
    anything is mapped.  An exclusive lock refuses a second board process on the same file
    (the kernel drops it with the process).  Pass the object as ``EmulatedBoard(flash=...)``."""

    def __init__(self, path: str | os.PathLike, size: int):
        p = self.path = Path(path)
        self.size = size
        if p.is_dir():
            raise FlashFileError(p, "is a folder")
        if not p.exists():
            if not p.parent.is_dir():
                raise FlashFileError(p, f"folder {p.parent} does not exist")
            tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
            try:
                with open(tmp, "wb") as f:
                    f.write(b"\xff" * size)
                    f.flush()
                    os.fsync(f.fileno())
                os.replace(tmp, p)  # all at once: a half-made file would be refused for its size
            except OSError as e:
                tmp.unlink(missing_ok=True)
                raise FlashFileError(p, f"cannot create it: {e.strerror}") from None
        try:
            fd = os.open(p, os.O_RDWR)
        except OSError as e:
            raise FlashFileError(p, f"cannot open it for reading and writing: {e.strerror}") from None
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                raise FlashFileError(p, "not a regular file")
            if st.st_size != size:
                raise FlashFileError(
                    p, f"{st.st_size} bytes, a flash file has {size} (delete it to start with an erased flash)"
                )
            import fcntl

            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                raise FlashFileError(p, "in use by another emulated board") from None
            self.map = mmap.mmap(fd, size, mmap.MAP_SHARED, mmap.PROT_READ | mmap.PROT_WRITE)
        except BaseException:
            os.close(fd)
            raise
        self._fd: int | None = fd

    def flush(self) -> None:
        """msync: the pages on the disk, not only in the page cache."""
        if self._fd is not None:
            self.map.flush()

    def close(self) -> None:
        if self._fd is None:
            return
        self.map.flush()
        try:
            self.map.close()
        except BufferError:
            pass  # a board still holds a view of it: the mapping ends with the process
        os.close(self._fd)  # and with it the lock
        self._fd = None

    def __enter__(self) -> FlashFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class EmulatedBoard:
    """The firmware library instance (one axis, or the axes it was built for), the plant and
    simulated time."""

    def __init__(
        self,
        params=None,
        node: int | None = None,
        load_nm: float = 0.0,
        lib: ctypes.CDLL | None = None,
        flash: bytearray | mmap.mmap | FlashFile | None = None,
        plant="ideal",
        xcp_base: int = 0,
        xcp_epk: int | None = None,
    ):
        """``flash``: the board's flash region (MC_BOOT_FLASH_BYTES, erased = 0xFF), a writable
        buffer (bytearray, mmap) or a :class:`FlashFile`; it is kept across :meth:`reset` (a
        power cut) and may be shared with another board.  ``plant``: a key of :data:`PLANTS`
        (see the module doc), or a plant object of the board's axes (``measure() -> (theta[N],
        omega[N])``, ``i_q() -> i_q[N]`` (the measured currents of that period), ``step(iq_ref[N])``,
        ``power_cut()``, ``codes()``, and optionally
        ``brake(moving[N], iq_refs)`` called before each run with the axes whose motion runs
        and a function giving the firmware's iq_ref words now, and ``run_firmware(board, n)``
        that may run the run's periods itself (True):
        :class:`hil.arm_board.ArmFpgaPlant`).  ``xcp_base``: the XCP address of the firmware instance, the
        A2L's (:func:`~firmware_model.sim.firmware.board_symbol_address` of the board image);
        0: XCP addresses are offsets into ``mc_fw_t``.  ``xcp_epk``: the XCP address of the EPK
        (``mc_fw_epk``, the A2L's ADDR_EPK: the image's address of
        :data:`~firmware_model.sim.firmware.EPK_SYMBOL`); None: past the instance."""
        if isinstance(plant, str) and plant not in PLANTS:
            raise ValueError(f"plant {plant!r} (known: {', '.join(PLANTS)})")
        from firmware_model.build import load_params

        self.params = params or load_params(None)
        self.lib = lib or firmware_lib(params=self.params)
        self.node = protocol.PROTO.node_default if node is None else node
        self.xcp_base = xcp_base
        self.sample_hz = int(self.params.spec["rates"]["velocity_loop_hz"])
        self.dt = 1.0 / self.sample_hz
        self._mem = ctypes.create_string_buffer(self.lib.mc_fw_emu_sizeof())
        self.xcp_epk = xcp_base + ctypes.sizeof(self._mem) if xcp_epk is None else xcp_epk
        self.h = ctypes.cast(self._mem, ctypes.c_void_p)
        n = self.lib.mc_fw_emu_flash_bytes()
        if isinstance(flash, FlashFile):
            flash = flash.map
        self.flash = (ctypes.c_ubyte * n).from_buffer(flash) if flash is not None else (ctypes.c_ubyte * n)()
        if flash is None:
            ctypes.memset(self.flash, 0xFF, n)
        self._boot()
        self.axes = int(self.lib.mc_fw_emu_axes())
        self.plant: Any = PLANTS[plant](self.params, load_nm) if isinstance(plant, str) else plant
        if self.axes > 1 and isinstance(plant, str):
            raise ValueError(f"a board of {self.axes} axes needs a plant of its axes, not {plant!r}")
        self._iq = np.zeros(self.axes, np.int64)
        self.k = 0  # velocity-loop periods since power-on
        self.iq_ref_code = 0
        self._ubuf = ctypes.create_string_buffer(16384)
        self._ids = (ctypes.c_uint32 * 1024)()
        self._dlcs = (ctypes.c_uint32 * 1024)()
        self._cdata = ctypes.create_string_buffer(1024 * 8)
        self.lock = threading.Lock()

    def _boot(self) -> None:
        self.lib.mc_fw_emu_init(self.h, self.node, self.sample_hz)
        self.lib.mc_fw_emu_xcp_base(self.h, self.xcp_base, self.xcp_epk)
        self.lib.mc_fw_emu_boot(self.h, ctypes.cast(self.flash, ctypes.c_void_p), len(self.flash))

    def reset(self) -> None:
        """A power cut and restart: RAM (session, log, parameters, motion) is lost, the flash
        stays; the bootloader selects the image to run again.  Time goes on (the host's clock)."""
        with self.lock:
            self._boot()
            self.plant.power_cut()
            self.iq_ref_code = 0

    def service_reset(self) -> bool:
        """Restart the board if the firmware asked for it (the reset command) and its answer
        has been taken from the transmit buffers, as a board resets once they drained."""
        with self.lock:
            due = bool(self.lib.mc_fw_emu_reset_due(self.h))
        if due:
            self.reset()
        return due

    def flash_fault(self, n: int = 1) -> None:
        """Fault injection: each of the next ``n`` flash programs leaves one byte unprogrammed."""
        with self.lock:
            self.lib.mc_fw_emu_flash_fault(self.h, n)

    def flash_counts(self) -> tuple[int, int]:
        """(programs, erases) since power-on."""
        e = ctypes.c_uint32()
        with self.lock:
            p = self.lib.mc_fw_emu_flash_counts(self.h, ctypes.byref(e))
        return p, e.value

    @property
    def t_us(self) -> int:
        return self.k * 1_000_000 // self.sample_hz

    def codes(self) -> tuple[int, int]:
        """The (position, omega) codes the firmware reads now."""
        return self.plant.codes()

    def run(self, n: int) -> None:
        """Advance ``n`` velocity-loop periods: measure, run the firmware, hand iq_ref over."""
        lib, h, plant = self.lib, self.h, self.plant
        if self.axes > 1:
            self._run_axes(n)
            return
        with self.lock:
            for _ in range(n):
                th, w = plant.measure()
                self.iq_ref_code = lib.mc_fw_emu_step(h, self.t_us, th, w, plant.i_q())
                plant.step(self.iq_ref_code)
                self.k += 1

    def moving(self) -> np.ndarray:
        """Per axis, whether its motion runs (the firmware's motion state)."""
        return np.array([self.lib.mc_fw_emu_axis_motion(self.h, a) != 0 for a in range(self.axes)])

    def iq_refs(self) -> np.ndarray:
        """Every axis's iq_ref word now (the firmware's loop state; a motion start's hold is
        there before the next control step)."""
        words = np.zeros((self.axes, 128), np.int64)
        self.lib.mc_fw_emu_loop_state_axes(self.h, words.ctypes.data, 128)
        return words[:, 4].copy()  # mc_fw_loop_state: theta_ref, omega_ref, theta, omega, iq_ref, ...

    def _run_axes(self, n: int) -> None:
        """:meth:`run` of a board of several axes: one mc_fw_control_step of every axis per period."""
        lib, h, plant, iq = self.lib, self.h, self.plant, self._iq
        brake = getattr(plant, "brake", None)
        run_firmware = getattr(plant, "run_firmware", None)
        with self.lock:
            if brake is not None:  # a motion changes only by a request, taken between runs: once a run
                brake(self.moving(), self.iq_refs)
            if run_firmware is not None and run_firmware(self, n):  # the plant ran them (compiled)
                return
            for _ in range(n):
                th, w = plant.measure()
                th, w = np.ascontiguousarray(th, np.int64), np.ascontiguousarray(w, np.int64)
                i_q = np.ascontiguousarray(plant.i_q(), np.int64)
                lib.mc_fw_emu_step_axes(h, self.t_us, th.ctypes.data, w.ctypes.data, i_q.ctypes.data, iq.ctypes.data)
                self.iq_ref_code = int(iq[0])
                plant.step(iq.copy())
                self.k += 1

    # --- link side ---------------------------------------------------------------------
    def rx_uart(self, data: bytes) -> None:
        with self.lock:
            self.lib.mc_fw_emu_set_time_us(self.h, self.t_us)
            self.lib.mc_fw_emu_rx_uart(self.h, data, len(data))

    def rx_can(self, can_id: int, data: bytes) -> None:
        with self.lock:
            self.lib.mc_fw_emu_set_time_us(self.h, self.t_us)
            self.lib.mc_fw_emu_rx_can(self.h, can_id, bytes(data), len(data))

    def take_uart(self) -> bytes:
        with self.lock:
            n = self.lib.mc_fw_emu_take_uart(self.h, self._ubuf, len(self._ubuf))
        return self._ubuf.raw[:n]

    def take_can(self) -> list[tuple[int, bytes]]:
        with self.lock:
            n = self.lib.mc_fw_emu_take_can(self.h, self._ids, self._dlcs, self._cdata, 1024)
            raw = self._cdata.raw
        return [(self._ids[i], raw[i * 8 : i * 8 + self._dlcs[i]]) for i in range(n)]

    def loop_state(self) -> list[int]:
        """The firmware's outer-loop state words now (``mc_fw_loop_state``: the order of
        :func:`~firmware_model.sim.firmware.loop_state_names`)."""
        out = np.zeros(64, dtype=np.int64)
        with self.lock:
            n = self.lib.mc_fw_emu_loop_state(self.h, out.ctypes.data_as(ctypes.c_void_p), len(out))
        return out[:n].tolist()

    def memory(self, off: int, n: int) -> bytes:
        """Bytes ``off .. off + n`` of the firmware instance (``mc_fw_t``, the XCP window: the
        emulated board's RAM as a debugger reads it)."""
        with self.lock:
            return self._mem.raw[off : off + n]

    def xcp_daq_counts(self) -> tuple[int, int]:
        """(DTOs queued, DTOs lost to a full CAN buffer) by the XCP slave since power-on."""
        lost = ctypes.c_uint32()
        with self.lock:
            sent = self.lib.mc_fw_emu_xcp_daq_counts(self.h, ctypes.byref(lost))
        return sent, lost.value

    def params_table(self, axis: int = 0) -> list[int]:
        """The parameter table of ``axis`` now."""
        out = np.zeros((self.axes, self.lib.mc_fw_emu_n_params()), dtype=np.int64)
        self.lib.mc_fw_emu_read_params_axes(self.h, out.ctypes.data_as(ctypes.c_void_p))
        return out[axis].tolist()


class PtyLink:
    """RS485 of the emulated board on a file descriptor (a pty master) or a pyserial port.

    ``line_bps``: emulate the line rate for the board's answers (a pty ignores baud);
    0 = as fast as the pty goes.  ``mangle_rx`` / ``mangle_tx``: hooks ``f(bytes) -> bytes``
    applied to what the board receives / sends (fault injection in tests); ``silent``: the
    board answers nothing."""

    def __init__(self, fd: int | None = None, serial_port=None, line_bps: int = 0, mangle_rx=None, mangle_tx=None):
        self.fd, self.ser = fd, serial_port
        self.line_bps = line_bps
        self.mangle_rx, self.mangle_tx = mangle_rx, mangle_tx
        self.silent = False  # tests: a board that never answers
        if fd is not None:
            os.set_blocking(fd, False)

    _slave_fd: int  # open_pty's pty slave, held open (a link on another fd has none)

    @classmethod
    def open_pty(cls, **kw) -> tuple[PtyLink, str]:
        """A new pty pair: the link on the master, the slave's path for the host."""
        import tty

        master, slave = os.openpty()
        tty.setraw(slave)
        path = os.ttyname(slave)
        link = cls(fd=master, **kw)
        link._slave_fd = slave  # keep the slave open so the master never sees EOF/EIO
        return link, path

    def fileno(self):
        return self.fd if self.fd is not None else None

    def poll(self, board: EmulatedBoard) -> None:
        data = b""
        if self.fd is not None:
            try:
                data = os.read(self.fd, 65536)
            except (BlockingIOError, InterruptedError):
                data = b""
            except OSError:
                data = b""
        elif self.ser is not None:
            n = self.ser.in_waiting
            data = self.ser.read(n) if n else b""
        if data:
            if self.mangle_rx:
                data = self.mangle_rx(data)
            board.rx_uart(data)
        out = board.take_uart()
        if out and not self.silent:
            self._write(self.mangle_tx(out) if self.mangle_tx else out)
        board.service_reset()

    def _write(self, out: bytes) -> None:
        if self.line_bps:
            time.sleep(len(out) * 10 / self.line_bps)
        if self.fd is not None:
            view = memoryview(out)
            while view:
                try:
                    n = os.write(self.fd, view)
                    view = view[n:]
                except BlockingIOError:
                    select.select([], [self.fd], [], 0.01)
        else:
            self.ser.write(out)

    def close(self):
        for fd in (self.fd, getattr(self, "_slave_fd", None)):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.fd = None
        if self.ser is not None:
            self.ser.close()


class CanLink:
    """CAN of the emulated board on a python-can bus (``interface``, ``channel``)."""

    def __init__(self, interface: str, channel: str, frame_gap_s: float = 0.0, mangle_rx=None, mangle_tx=None, **kw):
        import can

        self.can = can
        from .transport import host_local

        self.bus = can.Bus(interface=interface, channel=channel, **host_local(interface), **kw)
        self.frame_gap_s = frame_gap_s
        self.mangle_rx, self.mangle_tx = mangle_rx, mangle_tx
        self.silent = False

    def fileno(self):
        return None

    def poll(self, board: EmulatedBoard) -> None:
        for _ in range(256):
            msg = self.bus.recv(timeout=0)
            if msg is None:
                break
            if msg.is_extended_id or msg.is_remote_frame:
                continue
            data = bytes(msg.data)
            if self.mangle_rx:
                data = self.mangle_rx(data)
            board.rx_can(msg.arbitration_id, data)
        for can_id, data in board.take_can():
            if self.silent:
                continue
            if self.mangle_tx:
                data = self.mangle_tx(data)
            self.bus.send(self.can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
            if self.frame_gap_s:
                time.sleep(self.frame_gap_s)
        board.service_reset()

    def close(self):
        self.bus.shutdown()


def serve(
    board: EmulatedBoard,
    links,
    stop: threading.Event,
    speed: float = 1.0,
    max_chunk_s: float = 0.005,
    idle_s: float = 0.0005,
) -> None:
    """Run ``board`` against ``links`` until ``stop`` is set: simulated time follows wall time
    times ``speed`` (catching up at most ``max_chunk_s`` of simulated time per pass, so the
    links are polled at least every few ms of simulated time)."""
    t0 = time.monotonic()
    k0 = board.k
    chunk = max(1, int(max_chunk_s * board.sample_hz))
    fds = [lk.fileno() for lk in links if lk.fileno() is not None]
    while not stop.is_set():
        for lk in links:
            lk.poll(board)
        due = k0 + int((time.monotonic() - t0) * speed * board.sample_hz)
        n = min(due - board.k, chunk)
        if n > 0:
            board.run(n)
        else:
            if fds:
                select.select(fds, [], [], idle_s)
            else:
                time.sleep(idle_s)


class BoardThread:
    """An emulated board served from a background thread (tests, examples)."""

    def __init__(self, board: EmulatedBoard, links, speed: float = 1.0, max_chunk_s: float = 0.005):
        self.board, self.links, self.speed = board, list(links), speed
        self.stop = threading.Event()
        self.thread = threading.Thread(
            target=serve, args=(board, self.links, self.stop, speed, max_chunk_s), daemon=True
        )

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(timeout=5)
        for lk in self.links:
            lk.close()
