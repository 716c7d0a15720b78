"""Host transports to the bench board: one interface, a name -> backend table.

The shape is python-can's ``BusABC``: the base class holds the template methods (``send``,
``recv`` with a deadline, ``close``, ``reconnect``, context manager) and a backend
implements ``_open`` / ``_close`` / ``_send_packet`` / ``_recv_packet``.  A packet is the
protocol's unit (header + payload + CRC, :mod:`hil.protocol`); the backend frames it for its
link (COBS on RS485, segmentation on CAN).

    open_transport("rs485:/dev/pts/7")                  # any pyserial URL or device
    open_transport("rs485:/dev/ttyUSB0", baudrate=1_000_000, rs485="on")
    open_transport("can:virtual:hil0")                  # any python-can interface:channel
    open_transport("can:udp_multicast:239.74.163.2")

RS485 mode (pyserial ``rs485_mode``: RTS drives the transceiver's DE) is a per-port profile
option: ``"on"`` requires it, ``"auto"`` (default) tries it and falls back to plain serial
(ptys and most USB adapters with automatic direction control reject the ioctl),
``"off"`` never asks.
"""

from __future__ import annotations

import importlib
import time
from abc import ABC, abstractmethod
from typing import Any

from firmware_model.inputs import Domain

from . import protocol


class TransportError(OSError):
    """The link is closed, cannot be opened, or failed while in use."""


class Transport(ABC):
    """One link to one or more boards (template methods; see the module doc)."""

    kind = "?"
    #: the largest packet the host asks for in bulk reads (capture blocks) on this link
    bulk_packet = protocol.PROTO.max_packet

    def __init__(self, channel: str, **config):
        self.channel = channel
        self.config = config
        self._is_open = False
        self.stats = {"tx_packets": 0, "rx_packets": 0, "rx_errors": 0, "reconnects": 0}
        self.open()

    # --- template methods ------------------------------------------------------------
    def open(self) -> None:
        if not self._is_open:
            try:
                self._open()
            except TransportError:
                raise
            except Exception as e:  # serial.SerialException, can.CanError, OSError
                raise TransportError(f"cannot open {self}: {e}") from e
            self._is_open = True

    def close(self) -> None:
        if self._is_open:
            self._is_open = False
            try:
                self._close()
            except Exception:  # noqa: BLE001 -- closing must not raise
                pass

    def reconnect(self) -> None:
        """Close and re-open the link (e.g. after a USB adapter was replugged)."""
        self.close()
        self.stats["reconnects"] += 1
        self.open()

    def send(self, packet: bytes) -> None:
        if not self._is_open:
            raise TransportError(f"{self} is closed")
        try:
            self._send_packet(packet)
        except TransportError:
            raise
        except Exception as e:
            raise TransportError(f"send on {self} failed: {e}") from e
        self.stats["tx_packets"] += 1

    def recv(self, timeout: float) -> bytes | None:
        """The next received packet (unchecked bytes), or None when ``timeout`` s pass."""
        if not self._is_open:
            raise TransportError(f"{self} is closed")
        deadline = time.monotonic() + max(timeout, 0.0)
        while True:
            remaining = deadline - time.monotonic()
            try:
                pkt = self._recv_packet(max(remaining, 0.0))
            except TransportError:
                raise
            except Exception as e:
                raise TransportError(f"receive on {self} failed: {e}") from e
            if pkt is not None:
                self.stats["rx_packets"] += 1
                return pkt
            if remaining <= 0:
                return None

    def wire_s(self, n_bytes: int) -> float:
        """Seconds ``n_bytes`` of packet take on the wire, framing included (0: not known)."""
        return 0.0

    def flush_input(self) -> None:
        """Drop whatever was received and not read yet."""
        while self._is_open and self._recv_packet(0.0) is not None:
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        self.close()

    def __str__(self) -> str:
        return f"{self.kind}:{self.channel}"

    # --- backend ---------------------------------------------------------------------
    @abstractmethod
    def _open(self) -> None: ...

    @abstractmethod
    def _close(self) -> None: ...

    @abstractmethod
    def _send_packet(self, packet: bytes) -> None: ...

    @abstractmethod
    def _recv_packet(self, timeout: float) -> bytes | None:
        """One packet within ``timeout`` s (may return early with None)."""


class Rs485Transport(Transport):
    """RS485 through pyserial (``serial_for_url``: a device, a pty, ``socket://``, ``loop://``)."""

    kind = "rs485"
    #: longest single blocking read (bounds every wait; set once: changing a pyserial timeout
    #: reconfigures the port)
    POLL_S = 0.005

    def _open(self) -> None:
        import serial

        cfg = self.config
        self.ser = serial.serial_for_url(
            self.channel,
            baudrate=cfg.get("baudrate", 115200),
            timeout=self.POLL_S,
            exclusive=cfg.get("exclusive"),
            do_not_open=False,
        )
        mode = cfg.get("rs485", "auto")
        self.rs485_active = False
        if mode in ("on", "auto", True):
            try:
                import serial.rs485

                self.ser.rs485_mode = serial.rs485.RS485Settings(
                    rts_level_for_tx=cfg.get("rts_level_for_tx", True),
                    rts_level_for_rx=cfg.get("rts_level_for_rx", False),
                )
                self.rs485_active = True
            except (ValueError, OSError, AttributeError, NotImplementedError) as e:
                self.ser.rs485_mode = None  # pyserial keeps the refused setting otherwise
                if mode in ("on", True):
                    self.ser.close()
                    raise TransportError(
                        f"{self}: RS485 mode requested but the port refuses it ({e}); "
                        f"use rs485='auto' or 'off' for ptys and auto-direction adapters"
                    ) from e
        self.decoder = protocol.CobsDecoder()
        self.pending: list[bytes] = []

    def _close(self) -> None:
        self.ser.close()

    def wire_s(self, n_bytes: int) -> float:
        # COBS adds a byte per 254 and the delimiter; 10 bits per byte (8N1)
        return 10 * (n_bytes + n_bytes // 254 + 2) / self.config.get("baudrate", 115200)

    def _send_packet(self, packet: bytes) -> None:
        self.ser.write(protocol.cobs_encode(packet))
        self.ser.flush()

    def _in_waiting(self) -> int:
        """Bytes ready to read.  pyserial's ``socket://`` in_waiting is 0 or 1 (a select): the
        kernel's count (FIONREAD) instead, so a read-out takes what has arrived in one read
        rather than byte by byte (the qemu-m3 board, a serial-over-TCP gateway)."""
        n = self.ser.in_waiting
        if n == 1 and self.channel.startswith("socket://"):
            import array
            import fcntl
            import termios

            buf = array.array("i", [0])
            fcntl.ioctl(self.ser.fileno(), termios.FIONREAD, buf)
            n = max(1, buf[0])
        return n

    def _recv_packet(self, timeout: float) -> bytes | None:
        if self.pending:
            return self.pending.pop(0)
        deadline = time.monotonic() + timeout
        while True:
            n = self._in_waiting()
            if n:
                before = self.decoder.errors
                self.pending += self.decoder.feed(self.ser.read(n))
                self.stats["rx_errors"] += self.decoder.errors - before
                if self.pending:
                    return self.pending.pop(0)
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            if timeout <= 0:
                return None
            b = self.ser.read(1)  # blocks at most POLL_S
            if b:
                self.pending += self.decoder.feed(b)
                if self.pending:
                    return self.pending.pop(0)


class CanTransport(Transport):
    """CAN through python-can: ``can:INTERFACE:CHANNEL`` (``virtual``, ``udp_multicast``,
    ``slcan``, ``socketcan``, ...).  ``node`` selects the request/response ids."""

    kind = "can"
    # 250 bytes = 36 frames: on CAN the framing costs the same per byte for any packet
    # length, while a longer packet is lost whole more often on a noisy bus
    bulk_packet = 250
    bus: Any  # a can.BusABC, or what wraps one with its interface (hil.logged's tap)

    def _open(self) -> None:
        import can

        iface, _, chan = self.channel.partition(":")
        self.node = self.config.get("node", protocol.PROTO.node_default)
        self.tx_id = protocol.PROTO.can_request_base + self.node
        self.rx_id = protocol.PROTO.can_response_base + self.node
        kw = {k: v for k, v in self.config.items() if k in ("bitrate", "receive_own_messages")}
        self.bus = can.Bus(interface=iface, channel=chan or None, **host_local(iface), **kw)
        self.bus.set_filters([{"can_id": self.rx_id, "can_mask": 0x7FF, "extended": False}])
        self.reasm = protocol.CanReassembler()
        self.frame_gap_s = float(self.config.get("frame_gap_s", 0.0))

    def _close(self) -> None:
        self.bus.shutdown()

    def _send_packet(self, packet: bytes) -> None:
        import can

        for data in protocol.can_segment(packet):
            self.bus.send(can.Message(arbitration_id=self.tx_id, data=data, is_extended_id=False))
            if self.frame_gap_s:
                time.sleep(self.frame_gap_s)

    def _recv_packet(self, timeout: float) -> bytes | None:
        deadline = time.monotonic() + timeout
        while True:
            msg = self.bus.recv(timeout=max(deadline - time.monotonic(), 0.0))
            if msg is None:
                return None
            if msg.arbitration_id != self.rx_id or msg.is_extended_id or msg.is_remote_frame:
                continue
            before = self.reasm.errors
            pkt = self.reasm.feed(bytes(msg.data))
            self.stats["rx_errors"] += self.reasm.errors - before
            if pkt is not None:
                return pkt
            if time.monotonic() >= deadline:
                return None


#: name -> (module, class): the backend table (python-can's ``BACKENDS`` shape).
BACKENDS: dict[str, tuple[str, str]] = {
    "rs485": ("hil.transport", "Rs485Transport"),
    "can": ("hil.transport", "CanTransport"),
}


def host_local(interface: str) -> dict:
    """Bus options that keep an emulated bus on this machine: python-can's
    udp_multicast gets multicast TTL 0 (delivered to local processes only,
    never sent on the network)."""
    return {"hop_limit": 0} if interface == "udp_multicast" else {}


class Link(Domain):
    """The domain of a link name (:mod:`firmware_model.inputs`): ``rs485:PORT`` or
    ``can:INTERFACE:CHANNEL`` with an interface python-can has; checked before anything opens."""

    def check(self, link) -> str | None:
        if not isinstance(link, str):
            return f"must be a string, got {type(link).__name__} {link!r}"
        kind, sep, chan = link.partition(":")
        if not sep or kind not in BACKENDS:
            return f"{link!r}: expected rs485:PORT or can:INTERFACE:CHANNEL"
        if not chan:
            return f"{link!r}: no {'port' if kind == 'rs485' else 'interface'} after {kind}:"
        if kind == "can":
            from can.interfaces import BACKENDS as CAN_BACKENDS

            iface = chan.partition(":")[0]
            if iface not in CAN_BACKENDS:
                return f"{link!r}: python-can has no interface {iface!r} (known: {', '.join(sorted(CAN_BACKENDS))})"
        return None


def open_transport(link: str, **config) -> Transport:
    """Open ``KIND:CHANNEL`` (see the module doc) with backend options ``config``."""
    kind, sep, channel = link.partition(":")
    if not sep or kind not in BACKENDS:
        raise ValueError(f"link {link!r}: expected one of {', '.join(f'{k}:CHANNEL' for k in BACKENDS)}")
    mod, cls = BACKENDS[kind]
    return getattr(importlib.import_module(mod), cls)(channel, **config)


def udp_multicast_available() -> bool:
    """python-can's udp_multicast needs msgpack (and a multicast route)."""
    try:
        import msgpack  # noqa: F401
    except ImportError:
        return False
    return True
