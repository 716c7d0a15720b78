"""The bench run's links with every byte or frame logged: :class:`ByteLog` (RS485, a text file)
and a ``can.Logger`` (CAN, asc or blf), fed by taps on the port or bus that a reconnect keeps.

The taps sit under the transports of :mod:`hil.transport`, so what is logged is what the
transport sent and received, retries and reconnects included."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from .transport import CanTransport, Rs485Transport


class ByteLog:
    """The RS485 raw byte log (``bus-rs485.log``), a text file::

        # hilkit rs485 byte log v1
        # link: rs485:/tmp/hil-rs485
        # start: 2026-12-13T09:28:23.123456+00:00 (t = 0; t in seconds since, time.monotonic)
        # columns: t_s dir hex  (TX host -> board, RX board -> host; the bytes as on the wire, COBS frames
        #          ending in 00)
        0.000412 TX 0601010101...00
        0.001930 RX 0b01...00

    One line per write or per non-empty read (a frame may span several lines)."""

    def __init__(self, path: Path, link: str):
        import datetime

        self.f = open(path, "w", encoding="ascii")  # noqa: SIM115 -- open for the whole run, closed by close()
        self.t0 = time.monotonic()
        now = datetime.datetime.now(datetime.UTC).isoformat()
        self.f.write(
            f"# hilkit rs485 byte log v1\n# link: {link}\n# start: {now} (t = 0; t in seconds since, "
            f"time.monotonic)\n# columns: t_s dir hex (TX host -> board, RX board -> host; bytes as on "
            f"the wire, COBS frames ending in 00)\n"
        )
        self.n = {"TX": 0, "RX": 0}

    def write(self, direction: str, data: bytes) -> None:
        if data and not self.f.closed:
            self.n[direction] += len(data)
            self.f.write(f"{time.monotonic() - self.t0:.6f} {direction} {data.hex()}\n")

    def close(self) -> None:
        self.f.close()


class _TapSerial:
    """A pyserial port whose reads and writes go to a :class:`ByteLog` too."""

    def __init__(self, ser, log: ByteLog):
        self._ser, self._log = ser, log

    def write(self, data):
        self._log.write("TX", bytes(data))
        return self._ser.write(data)

    def read(self, n=1):
        data = self._ser.read(n)
        self._log.write("RX", data)
        return data

    def __getattr__(self, name):
        return getattr(self._ser, name)


class LoggedRs485Transport(Rs485Transport):
    """:class:`~hil.transport.Rs485Transport` logging every byte (survives reconnects)."""

    def __init__(self, channel: str, log: ByteLog, **config):
        self._log = log
        super().__init__(channel, **config)

    def _open(self) -> None:
        super()._open()
        self.ser = _TapSerial(self.ser, self._log)


class _TapBus:
    """A python-can bus whose sent and received frames go to a ``can.Logger`` too."""

    def __init__(self, bus, logger, channel: str, lock=None):
        self._bus, self._logger, self._channel = bus, logger, channel
        self._lock = lock or threading.Lock()  # python-can's writers are not thread-safe: one lock a log
        self.n = {"tx": 0, "rx": 0}

    def send(self, msg, timeout=None):
        self._bus.send(msg, timeout)
        m = _copy_msg(msg)
        m.timestamp, m.is_rx, m.channel = time.time(), False, self._channel
        with self._lock:
            self._logger.on_message_received(m)
            self.n["tx"] += 1

    def recv(self, timeout=None):
        msg = self._bus.recv(timeout)
        if msg is not None:
            m = _copy_msg(msg)
            m.is_rx, m.channel = True, self._channel
            if not m.timestamp:
                m.timestamp = time.time()
            with self._lock:
                self._logger.on_message_received(m)
                self.n["rx"] += 1
        return msg

    def __getattr__(self, name):
        return getattr(self._bus, name)


def _copy_msg(msg):
    import can

    return can.Message(
        timestamp=msg.timestamp,
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame,
        dlc=msg.dlc,
        data=bytes(msg.data),
        is_rx=msg.is_rx,
    )


class LoggedCanTransport(CanTransport):
    """:class:`~hil.transport.CanTransport` logging every frame to a ``can.Logger``."""

    def __init__(self, channel: str, logger, **config):
        self._logger = logger
        self._log_lock = threading.Lock()  # this link's taps and tap_bus's write one log
        self.tap_counts = {"tx": 0, "rx": 0}
        super().__init__(channel, **config)

    def _open(self) -> None:
        super()._open()
        self.bus = _TapBus(self.bus, self._logger, self.channel, self._log_lock)
        self.bus.n = self.tap_counts

    def tap_bus(self) -> _TapBus:
        """Another bus on this link's channel, its frames logged beside the bench protocol's
        (pyxcp's XCP on CAN in a bench run: the whole bus traffic in one log)."""
        import can

        from .transport import host_local

        iface, _, chan = self.channel.partition(":")
        kw = {k: v for k, v in self.config.items() if k == "bitrate"}
        bus = can.Bus(interface=iface, channel=chan or None, **host_local(iface), **kw)
        return _TapBus(bus, self._logger, self.channel, self._log_lock)
