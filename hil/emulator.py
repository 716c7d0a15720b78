"""The emulated bench board: the firmware C (``mc_fw.c`` + ``mc_proto.c`` + the DSP blocks,
behind the emulator HAL ``mc_fw_hal_emu.c``) built with gcc as a shared library and hosted
here, with simulated time and a plant.

Plant (first slice): an *ideal current loop* -- the motor current equals the firmware's
iq_ref at once -- and the mechanics of the spec, w' = (kt iq - B w - T_load) / J with
kt = p psi_f (the paper's eq. 8 torque), integrated exactly over each velocity-loop period
(zero-order hold of iq_ref).  The bit-true FPGA current loop (firmware_model/fpga/) is not
finished; when it is, it replaces :class:`IdealCurrentPlant` between iq_ref and the
mechanics.

Links: :class:`PtyLink` (RS485 bytes on a pty master, or any pyserial port),
:class:`CanLink` (a python-can bus).  :func:`serve` runs the board against its links,
advancing simulated time with wall time times ``speed``.
"""

from __future__ import annotations

import ctypes
import math
import os
import select
import threading
import time

import numpy as np

from firmware_model.dsp.firmware import EMU_SOURCES, FW_SOURCES, SRC, firmware_lib

from . import protocol as P

#: re-exported: the firmware sources and library moved to firmware_model.dsp.firmware
__all__ = ["EMU_SOURCES", "FW_SOURCES", "SRC", "BoardThread", "CanLink", "EmulatedBoard", "IdealCurrentPlant",
           "PtyLink", "firmware_lib", "serve"]


class IdealCurrentPlant:
    """Ideal current loop + rigid rotor (see the module doc); SI units inside."""

    def __init__(self, params, load_nm: float = 0.0):
        m = params.spec["motor"]
        self.kt = m["pole_pairs"] * m["psi_f_wb"]
        self.j = m["j_kgm2"]
        self.b = m["b_nms_per_rad"]
        self.load_nm = load_nm
        self.w = 0.0      # rad/s, mechanical
        self.theta = 0.0  # rad, multi-turn

    def step(self, iq_a: float, dt: float) -> None:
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


class EmulatedBoard:
    """One axis: the firmware library instance, the plant and simulated time."""

    def __init__(self, params=None, node: int | None = None, load_nm: float = 0.0, lib: ctypes.CDLL | None = None,
                 flash: bytearray | None = None):
        """``flash``: the board's flash region (MC_BOOT_FLASH_BYTES, erased = 0xFF); it is kept
        across :meth:`reset` (a power cut) and may be shared with another board."""
        from firmware_model.params import load_params

        self.params = params or load_params(None)
        self.lib = lib or firmware_lib()
        self.node = P.PROTO.node_default if node is None else node
        self.sample_hz = int(self.params.spec["rates"]["velocity_loop_hz"])
        self.dt = 1.0 / self.sample_hz
        self._mem = ctypes.create_string_buffer(self.lib.mc_fw_emu_sizeof())
        self.h = ctypes.cast(self._mem, ctypes.c_void_p)
        n = self.lib.mc_fw_emu_flash_bytes()
        self.flash = (ctypes.c_ubyte * n).from_buffer(flash) if flash is not None else (ctypes.c_ubyte * n)()
        if flash is None:
            ctypes.memset(self.flash, 0xFF, n)
        self._boot()
        self.plant = IdealCurrentPlant(self.params, load_nm)
        self.k = 0  # velocity-loop periods since power-on
        sig = self.params.signals
        self._theta_scale = 2.0 ** sig["position"].fmt.f / (2 * math.pi)
        self._theta_lim = 2 ** (sig["position"].fmt.i + sig["position"].fmt.f) - 1
        self._w_scale = 2.0 ** sig["omega"].fmt.f * 60.0 / (2 * math.pi) / self.params.spec["base"]["speed_rpm"]
        self._w_lim = 2 ** (sig["omega"].fmt.i + sig["omega"].fmt.f) - 1
        self._iq_scale = self.params.spec["base"]["current_a"] * 2.0 ** -sig["iq_ref"].fmt.f
        self.iq_ref_code = 0
        self._ubuf = ctypes.create_string_buffer(16384)
        self._ids = (ctypes.c_uint32 * 1024)()
        self._dlcs = (ctypes.c_uint32 * 1024)()
        self._cdata = ctypes.create_string_buffer(1024 * 8)
        self.lock = threading.Lock()

    def _boot(self) -> None:
        self.lib.mc_fw_emu_init(self.h, self.node, self.sample_hz)
        self.lib.mc_fw_emu_boot(self.h, ctypes.cast(self.flash, ctypes.c_void_p), len(self.flash))

    def reset(self) -> None:
        """A power cut and restart: RAM (session, log, parameters, motion) is lost, the flash
        stays; the bootloader selects the image to run again.  Time goes on (the host's clock)."""
        with self.lock:
            self._boot()
            self.iq_ref_code = 0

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
        th = max(-self._theta_lim, min(self._theta_lim, round(self.plant.theta * self._theta_scale)))
        w = max(-self._w_lim, min(self._w_lim, round(self.plant.w * self._w_scale)))
        return th, w

    def run(self, n: int) -> None:
        """Advance ``n`` velocity-loop periods: measure, run the firmware, hold iq_ref."""
        lib, h, plant, dt = self.lib, self.h, self.plant, self.dt
        with self.lock:
            for _ in range(n):
                th, w = self.codes()
                self.iq_ref_code = lib.mc_fw_emu_step(h, self.t_us, th, w)
                plant.step(self.iq_ref_code * self._iq_scale, dt)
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
        return [(self._ids[i], raw[i * 8:i * 8 + self._dlcs[i]]) for i in range(n)]

    def params_table(self) -> list[int]:
        out = np.zeros(self.lib.mc_fw_emu_n_params(), dtype=np.int64)
        self.lib.mc_fw_emu_read_params(self.h, out.ctypes.data_as(ctypes.c_void_p))
        return out.tolist()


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

    @classmethod
    def open_pty(cls, **kw) -> tuple["PtyLink", str]:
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

    def __init__(self, interface: str, channel: str, frame_gap_s: float = 0.0, mangle_rx=None, mangle_tx=None,
                 **kw):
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

    def close(self):
        self.bus.shutdown()


def serve(board: EmulatedBoard, links, stop: threading.Event, speed: float = 1.0, max_chunk_s: float = 0.005,
          idle_s: float = 0.0005) -> None:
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

    def __init__(self, board: EmulatedBoard, links, speed: float = 1.0):
        self.board, self.links, self.speed = board, list(links), speed
        self.stop = threading.Event()
        self.thread = threading.Thread(target=serve, args=(board, self.links, self.stop, speed), daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(timeout=5)
        for lk in self.links:
            lk.close()
