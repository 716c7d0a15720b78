"""A fault-injecting proxy between the host and a board: its own component, on real links.

Why a proxy and not hooks inside the emulator: the faults then sit where a bench's faults sit
(the cable, a USB adapter, a noisy bus), they work against any board -- emulated, in another
process (``hilkit board emulate``) or real -- and the host under test is the unmodified
client on an ordinary pty or CAN bus.

* :class:`Rs485Proxy` -- a pty-to-pty byte proxy: the host opens the proxy's pty
  (``host_path``, optionally behind a symlink), the proxy forwards to the board's pty.
* :class:`CanProxy` -- a bus-to-bus frame proxy: two python-can buses (e.g. two ``virtual``
  channels or two ``udp_multicast`` groups), every frame forwarded both ways.

Faults (:class:`FaultPlan`, seeded RNG, one stream per direction so a run is repeatable for
the same traffic), per *unit* -- a byte on RS485, a frame on CAN:

``drop`` (lost), ``corrupt`` (one random bit flipped; on CAN, with ``can_corrupt="crc"``, what
the bus's CRC makes of that: the frame rejected and repeated, late), ``duplicate`` (sent twice),
``delay`` (the link stalls ``delay_s``: this and every later unit wait, order kept),
``reorder`` (CAN: the frame is held back and sent after the next one, or after
``reorder_hold_s``); and link events, from the plan's ``schedule`` (at a time since start, or
after a number of units) or called directly: :meth:`~_Proxy.blackout` (nothing forwarded for
a while: 100 % drop; or one direction only), :meth:`~_Proxy.cut_answers` (once the host
sends a request for a given command, nothing is forwarded to the host for a while: the board
acts, its answer -- and the answers to the retries -- are lost), :meth:`~_Proxy.reopen`
(RS485: the host-side pty is closed, the symlink removed, and after the pause a new pty
opened behind it -- the host sees the hangup; the board side / CAN: the proxy's port or buses
are closed and reopened), :meth:`~_Proxy.reset_board` (the ``reset_hook``: a board reboot),
:meth:`~_Proxy.quiet` (faults suspended: a clean link for a reference read).

``stats`` counts every injected fault (``dropped``, ``corrupted``, ``duplicated``,
``delayed``, ``reordered``, ``blackout_lost``, ``answers_cut``, ``reopens``, ``resets``) and
the units seen and forwarded, in all and per direction (``to_board.dropped``, ...).

Command line (runs until SIGTERM / Ctrl-C, prints the statistics as JSON at the end)::

    python -m hil.proxy --rs485 /tmp/hil-host:/tmp/hil-rs485 --drop 1e-3 --corrupt 1e-3
    python -m hil.proxy --can udp_multicast:239.74.163.3,udp_multicast:239.74.163.2@43114 --drop 0.01 \\
        --schedule 5:blackout:2 --schedule 10:reset --reset-cmd "kill -TERM 1234"
    python -m hil.proxy --rs485 /tmp/hil-host:/tmp/hil-rs485 --cut-answers motion_start:2
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import random
import select
import shlex
import signal
import subprocess
import sys
import termios
import threading
import time
import tty
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

DIRECTIONS = ("to_board", "to_host")
# a CanProxy side: (INTERFACE, CHANNEL) or (INTERFACE, CHANNEL, extra can.Bus keywords)
BusSpec = tuple[str, str] | tuple[str, str, dict[str, Any]]
ACTIONS = ("blackout", "reopen", "reset", "quiet")


@dataclass
class Scheduled:
    """One scripted link event: ``action`` at ``at`` seconds since the proxy started
    (``unit="s"``) or once ``at`` units have been seen (``unit="units"``)."""

    at: float
    action: str
    duration: float = 0.0
    unit: str = "s"

    def __post_init__(self):
        if self.action not in ACTIONS:
            raise ValueError(f"schedule: unknown action {self.action!r} (one of {', '.join(ACTIONS)})")
        if self.unit not in ("s", "units"):
            raise ValueError(f"schedule: unit {self.unit!r} is not 's' or 'units'")

    @classmethod
    def parse(cls, text: str) -> Scheduled:
        """``AT:ACTION[:DURATION]``; AT in seconds, or ``#N`` for after N units."""
        parts = text.split(":")
        if len(parts) not in (2, 3):
            raise ValueError(f"schedule {text!r}: expected AT:ACTION[:DURATION_S]")
        at, unit = (parts[0][1:], "units") if parts[0].startswith("#") else (parts[0], "s")
        return cls(float(at), parts[1], float(parts[2]) if len(parts) == 3 else 0.0, unit)


@dataclass
class FaultPlan:
    """Fault rates per unit (a byte on RS485, a frame on CAN) and a scripted schedule."""

    drop: float = 0.0
    corrupt: float = 0.0
    duplicate: float = 0.0
    delay: float = 0.0
    delay_s: float = 0.02
    reorder: float = 0.0  # CAN only
    reorder_hold_s: float = 0.005
    # CAN: what ``corrupt`` does to a frame -- "flip": one bit of its data changed and delivered
    # (a fault past the bus's CRC: a gateway, an adapter; the bench protocol's CRC-16 catches it);
    # "crc": what a bus does with a frame hit on the wire -- every receiver's CRC check fails, an
    # error frame, the sender's automatic retransmission: the frame arrives once, unchanged,
    # ``can_retry_s`` late, the frames after it behind it (XCP on CAN relies on exactly this)
    can_corrupt: str = "flip"
    can_retry_s: float = 0.00025  # an error frame and a classical frame again at 1 Mbit/s
    seed: int = 0
    directions: tuple[str, ...] = DIRECTIONS
    schedule: list[Scheduled] = field(default_factory=list)

    def __post_init__(self):
        for k in ("drop", "corrupt", "duplicate", "delay", "reorder"):
            v = getattr(self, k)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"fault rate {k}={v} outside [0, 1]")
        if self.can_corrupt not in ("flip", "crc"):
            raise ValueError(f"can_corrupt {self.can_corrupt!r}: 'flip' or 'crc'")
        if not 0.0 <= self.can_retry_s <= 1.0:
            raise ValueError(f"can_retry_s={self.can_retry_s} outside [0, 1] s")
        bad = set(self.directions) - set(DIRECTIONS)
        if bad:
            raise ValueError(f"unknown directions {sorted(bad)} (use {', '.join(DIRECTIONS)})")


class _Proxy:
    """The common engine: per-unit fault decisions, stall queues, link events, a worker thread."""

    name = "?"

    def __init__(self, plan: FaultPlan | None = None, reset_hook=None):
        self.plan = plan or FaultPlan()
        self.reset_hook = reset_hook
        self.stats: collections.Counter = collections.Counter()
        self._rng = {d: random.Random(f"{self.plan.seed}/{d}") for d in DIRECTIONS}
        self._queue: dict[str, collections.deque[tuple[float, Any]]] = {
            d: collections.deque() for d in DIRECTIONS
        }  # (release_t, unit)
        self._stall = dict.fromkeys(DIRECTIONS, 0.0)
        self._blackout_until = 0.0
        self._cut_until = dict.fromkeys(DIRECTIONS, 0.0)  # one direction's blackout
        self._cuts: list[list] = []  # [command id, seconds, count left] (cut_answers)
        self._quiet_until = 0.0
        self._schedule = sorted(self.plan.schedule, key=lambda s: (s.unit, s.at))
        self._pending: list[tuple[str, float, str, float]] = []  # (unit, at_abs, action, duration)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.t0 = time.monotonic()
        for s in self._schedule:
            self._pending.append((s.unit, s.at, s.action, s.duration))

    # --- control (any thread) ------------------------------------------------------------
    def blackout(self, seconds: float, direction: str | None = None) -> None:
        """Forward nothing for ``seconds`` (a cut cable, 100 % drop), or nothing in one
        ``direction`` (``to_board`` / ``to_host``); units are counted as lost."""
        with self._lock:
            until = time.monotonic() + seconds
            if direction is None:
                self._blackout_until = max(self._blackout_until, until)
            elif direction in DIRECTIONS:
                self._cut_until[direction] = max(self._cut_until[direction], until)
            else:
                raise ValueError(f"blackout direction {direction!r}: one of {', '.join(DIRECTIONS)}")

    def cut_answers(self, cmd: str, seconds: float, count: int = 1) -> None:
        """The next ``count`` times the host sends a request for ``cmd`` (a protocol command
        name), forward nothing to the host for ``seconds`` from then: the board gets the
        request and acts, the host never hears (longer than its retries: an answer lost for
        good; shorter: a retry answered from the board's reply cache).  Matched on the bytes
        as the host sent them, before any random fault."""
        from .protocol import PROTO

        cid = PROTO.command(cmd).id
        with self._lock:
            self._cuts.append([cid, float(seconds), int(count)])

    def _request_seen(self, head: bytes) -> None:
        """A request from the host starts with ``head`` (node, seq, cmd, ...): start a cut
        of the answers if it is one :meth:`cut_answers` waits for."""
        if len(head) < 3:
            return
        with self._lock:
            for cut in self._cuts:
                if cut[0] == head[2] and cut[2] > 0:
                    cut[2] -= 1
                    self.blackout(cut[1], "to_host")
                    self.stats["answers_cut"] += 1
                    return

    def quiet(self, seconds: float = 1e9) -> None:
        """Suspend the random faults for ``seconds`` (a clean link); :meth:`noisy` ends it."""
        with self._lock:
            self._quiet_until = time.monotonic() + seconds

    def noisy(self) -> None:
        with self._lock:
            self._quiet_until = 0.0

    def clear(self) -> None:
        """End a blackout (also a one-way one) and a quiet period now."""
        with self._lock:
            self._blackout_until = self._quiet_until = 0.0
            self._cut_until = dict.fromkeys(DIRECTIONS, 0.0)

    @property
    def blacked_out(self) -> bool:
        """Forwarding nothing now: a blackout, or a port closed by :meth:`reopen` and not yet
        open again (a host may reconnect once this is False)."""
        with self._lock:
            now = time.monotonic()
            return now < self._blackout_until or now < max(self._cut_until.values()) or self._port_down()

    def _port_down(self) -> bool:
        return False

    def reset_board(self) -> None:
        """The board reboots: call ``reset_hook`` (counted; a no-op without a hook)."""
        self.stats["resets"] += 1
        if self.reset_hook is not None:
            self.reset_hook()

    def reopen(self, pause_s: float = 0.0, side: str = "host") -> None:
        """Close the ``side`` port, wait ``pause_s`` (nothing forwarded), open it again."""
        with self._lock:
            self.stats["reopens"] += 1
            self._blackout_until = max(self._blackout_until, time.monotonic() + pause_s)
            self._reopen(side, pause_s)

    def at_time(self, seconds: float, action: str, duration: float = 0.0) -> None:
        """Schedule ``action`` ``seconds`` from now."""
        Scheduled(0, action)  # validates
        with self._lock:
            self._pending.append(("s", time.monotonic() - self.t0 + seconds, action, duration))

    def at_units(self, n: int, action: str, duration: float = 0.0) -> None:
        """Schedule ``action`` once ``n`` more units have been seen (e.g. mid-capture)."""
        Scheduled(0, action)
        with self._lock:
            self._pending.append(("units", self.stats["units"] + n, action, duration))

    @property
    def injected(self) -> dict:
        """Counts of the faults injected so far (the kinds only, no traffic counts)."""
        kinds = (
            "dropped",
            "corrupted",
            "duplicated",
            "delayed",
            "reordered",
            "blackout_lost",
            "answers_cut",
            "reopens",
            "resets",
        )
        return {k: self.stats[k] for k in kinds}

    def report(self) -> str:
        return f"{self.name} proxy faults: " + json.dumps(dict(sorted(self.stats.items())))

    # --- life cycle ----------------------------------------------------------------------
    def start(self) -> _Proxy:
        self.t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-proxy", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._events()
                self._poll()
        except BaseException as e:
            self.error = e
            raise

    # --- the engine (worker thread) ------------------------------------------------------
    def _events(self) -> None:
        now = time.monotonic()
        with self._lock:
            due = [
                p
                for p in self._pending
                if (p[0] == "s" and now - self.t0 >= p[1]) or (p[0] == "units" and self.stats["units"] >= p[1])
            ]
            for p in due:
                self._pending.remove(p)
        for _, _, action, dur in due:
            if action == "blackout":
                self.blackout(dur)
            elif action == "quiet":
                self.quiet(dur)
            elif action == "reopen":
                self.reopen(dur)
            elif action == "reset":
                self.reset_board()

    def _inject(self, unit, direction: str) -> list:
        """The units to send for one received ``unit`` (empty when lost), queued with stalls."""
        now = time.monotonic()
        st = self.stats
        st["units"] += 1
        st[f"{direction}.units"] += 1
        if now < self._blackout_until or now < self._cut_until[direction]:
            st["blackout_lost"] += 1
            st[f"{direction}.blackout_lost"] += 1
            return []
        p = self.plan
        out = [unit]
        if now >= self._quiet_until and direction in p.directions:
            r = self._rng[direction]
            if p.drop and r.random() < p.drop:
                self._count("dropped", direction)
                return []
            if p.corrupt and r.random() < p.corrupt:
                flipped = self._corrupted(unit, r, direction, now)
                if flipped is not None:
                    out = [flipped]
                    self._count("corrupted", direction)
            if p.duplicate and r.random() < p.duplicate:
                out = out * 2
                self._count("duplicated", direction)
            if p.delay and r.random() < p.delay:
                self._stall[direction] = max(self._stall[direction], now) + p.delay_s
                self._count("delayed", direction)
            if p.reorder and self._can_reorder and r.random() < p.reorder:
                self._count("reordered", direction)
                return [("hold", u) for u in out]
        release = max(now, self._stall[direction])
        q = self._queue[direction]
        for u in out:
            q.append((release, u))
        return out

    _can_reorder = False

    def _count(self, kind: str, direction: str) -> None:
        self.stats[kind] += 1
        self.stats[f"{direction}.{kind}"] += 1

    def _due(self, direction: str) -> list:
        """Units whose release time has come, in order."""
        q, now, out = self._queue[direction], time.monotonic(), []
        while q and q[0][0] <= now:
            out.append(q.popleft()[1])
        return out

    def _next_release(self) -> float | None:
        ts = [q[0][0] for q in self._queue.values() if q]
        return min(ts) if ts else None

    def _corrupted(self, unit, rng, direction: str, now: float):
        """``unit`` as a corruption delivers it (None: it cannot be corrupted)."""
        return self._flip(unit, rng)

    @staticmethod
    def _flip(unit, rng):  # pragma: no cover - per link
        raise NotImplementedError

    def _poll(self) -> None:  # pragma: no cover - per link
        raise NotImplementedError

    def _reopen(self, side: str, pause_s: float) -> None:  # pragma: no cover - per link
        raise NotImplementedError

    def _close(self) -> None:  # pragma: no cover - per link
        raise NotImplementedError


def _raw_pty() -> tuple[int, int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


class Rs485Proxy(_Proxy):
    """Bytes between a pty of its own (the host's side) and the board's pty (``board_path``;
    or a ``socket://HOST:PORT``, a board listening on TCP).

    ``host_link``: a path made a symlink to the host-side pty's slave (and re-pointed by
    :meth:`reopen`), so a host can :meth:`~hil.transport.Transport.reconnect` to it."""

    name = "rs485"

    def __init__(
        self,
        board_path: str,
        host_link: str | os.PathLike | None = None,
        plan: FaultPlan | None = None,
        reset_hook=None,
    ):
        super().__init__(plan, reset_hook)
        self.board_path = str(board_path)
        self.host_link = Path(host_link) if host_link is not None else None
        self._board_fd: int | None = None
        self._board_reopen_at = 0.0
        self._host_reopen_at = 0.0
        self._host_master: int | None = None
        self._host_slave: int | None = None
        self._from_host = bytearray()  # the host's frame so far (cut_answers looks into it)
        self._open_board()
        self._open_host()

    @property
    def host_path(self) -> str:
        """What the host opens: the symlink when given, else the pty slave."""
        return str(self.host_link) if self.host_link is not None else self._host_name

    def _open_board(self) -> None:
        if self.board_path.startswith("socket://"):  # a board on a TCP socket (the qemu-m3 board)
            import socket

            host, _, port = self.board_path.removeprefix("socket://").rpartition(":")
            sock = socket.create_connection((host, int(port)), timeout=5)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setblocking(False)
            self._board_fd = sock.detach()  # a plain fd from here on, read, written, closed as the pty's
            return
        fd = os.open(self.board_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(fd)
        termios.tcflush(fd, termios.TCIOFLUSH)  # what arrived while disconnected is gone
        self._board_fd = fd

    def _open_host(self) -> None:
        self._host_master, self._host_slave, self._host_name = _raw_pty()
        if self.host_link is not None:
            tmp = self.host_link.with_name(f".{self.host_link.name}.{os.getpid()}.tmp")
            tmp.unlink(missing_ok=True)
            os.symlink(self._host_name, tmp)
            os.replace(tmp, self.host_link)

    def _port_down(self) -> bool:
        return self._host_master is None or self._board_fd is None

    def _reopen(self, side: str, pause_s: float) -> None:
        if side == "host":
            for fd in (self._host_master, self._host_slave):
                if fd is not None:  # already down: a second reopen within the pause
                    os.close(fd)
            self._host_master = self._host_slave = None  # the host's pty hangs up
            # and its name goes, as an unplugged adapter's device node: the pty number is free
            # for any other process's next pty, which a host reopening the name would reach
            if self.host_link is not None and self.host_link.is_symlink():
                self.host_link.unlink()
            self._host_reopen_at = time.monotonic() + pause_s
        elif side == "board":
            if self._board_fd is not None:  # already down: a second reopen within the pause
                os.close(self._board_fd)
            self._board_fd = None
            self._board_reopen_at = time.monotonic() + pause_s
        else:
            raise ValueError(f"reopen side {side!r}: 'host' or 'board'")
        self._queue["to_host" if side == "host" else "to_board"].clear()

    @staticmethod
    def _flip(unit: int, rng) -> int:
        return unit ^ (1 << rng.randrange(8))

    def _host_byte(self, b: int) -> None:
        """Follow the host's COBS frames; a whole one is a request (before it is forwarded)."""
        if b:
            if len(self._from_host) < 4096:
                self._from_host.append(b)
            return
        frame, self._from_host = bytes(self._from_host), bytearray()
        if self._cuts and frame:
            from .protocol import ProtocolError, cobs_decode

            try:
                self._request_seen(cobs_decode(frame))
            except ProtocolError:
                pass

    def _read(self, fd: int) -> bytes:
        try:
            return os.read(fd, 4096)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:  # EIO: the other side closed
            return b""

    def _write(self, fd: int | None, data: bytes, direction: str) -> None:
        if fd is None or not data:
            return
        view = memoryview(data)
        deadline = time.monotonic() + 0.5
        while view:
            try:
                view = view[os.write(fd, view) :]
            except BlockingIOError:
                if time.monotonic() > deadline:  # nobody reads: the rest is lost, like on a wire
                    self.stats[f"{direction}.overrun_lost"] += len(view)
                    return
                select.select([], [fd], [], 0.005)
            except OSError:
                return

    def _poll(self) -> None:
        with self._lock:
            now = time.monotonic()
            if self._board_fd is None and now >= self._board_reopen_at:
                self._open_board()
            if self._host_master is None and now >= self._host_reopen_at:
                self._open_host()
            fds = [fd for fd in (self._host_master, self._board_fd) if fd is not None]
        nxt = self._next_release()
        wait = 0.005 if nxt is None else min(0.005, max(0.0, nxt - time.monotonic()))
        try:
            if fds:
                ready = select.select(fds, [], [], wait)[0]
            else:
                time.sleep(wait)
                ready = []
        except (OSError, ValueError):  # a port closed by reopen() meanwhile
            ready = []
        with self._lock:
            for fd, direction in ((self._host_master, "to_board"), (self._board_fd, "to_host")):
                if fd is not None and fd in ready:
                    for b in self._read(fd):
                        if direction == "to_board":
                            self._host_byte(b)
                        self._inject(b, direction)
            self._write(self._board_fd, bytes(self._due("to_board")), "to_board")
            self._write(self._host_master, bytes(self._due("to_host")), "to_host")

    def _close(self) -> None:
        for fd in (self._host_master, self._host_slave, self._board_fd):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._host_master = self._host_slave = self._board_fd = None
        if self.host_link is not None and self.host_link.is_symlink():
            self.host_link.unlink()


class CanProxy(_Proxy):
    """Frames between a host-side and a board-side python-can bus, each ``(interface,
    channel[, bus_kwargs])``.

    udp_multicast: python-can binds every bus to ``("", port)``, and Linux (``IP_MULTICAST_ALL``)
    then delivers *every* group joined on that port to each socket -- two groups on one port
    are one bus.  So the two sides need different ports (``{"port": 43114}``); the host's
    transport uses the default 43113.  The proxy also receives its own frames back: those
    echoes are recognised (the frames it sent on that bus) and not forwarded again."""

    name = "can"
    _can_reorder = True

    def __init__(self, host_bus: BusSpec, board_bus: BusSpec, plan: FaultPlan | None = None, reset_hook=None, **bus_kw):
        super().__init__(plan, reset_hook)
        self.spec = {"to_board": host_bus, "to_host": board_bus}  # the bus each direction reads
        self.bus_kw = bus_kw
        self._bus: dict[str, Any] = {}  # side -> can.BusABC
        self._echo: dict[str, collections.Counter | None] = {}
        self._down_until: dict[str, float] = {}
        self._held: dict[str, list] = {d: [] for d in DIRECTIONS}  # [(release_t, msg)]
        for side in ("host", "board"):
            self._open_bus(side)

    def _open_bus(self, side: str) -> None:
        import can

        from .transport import host_local

        iface, chan, *extra = self.spec["to_board" if side == "host" else "to_host"]
        kw = {**host_local(iface), **self.bus_kw, **(extra[0] if extra else {})}
        self._bus[side] = can.Bus(interface=iface, channel=chan, **kw)
        self._echo[side] = collections.Counter() if iface == "udp_multicast" else None
        self._down_until.pop(side, None)

    def _port_down(self) -> bool:
        return bool(self._down_until)

    def _reopen(self, side: str, pause_s: float) -> None:
        sides = ("host", "board") if side == "both" else (side,)
        for s in sides:
            if s not in ("host", "board"):
                raise ValueError(f"reopen side {side!r}: 'host', 'board' or 'both'")
            bus = self._bus.pop(s, None)
            if bus is not None:
                bus.shutdown()
            self._down_until[s] = time.monotonic() + pause_s

    def _corrupted(self, msg, rng, direction: str, now: float):
        if self.plan.can_corrupt == "flip":
            return self._flip(msg, rng)
        # "crc": the bus's CRC rejects it, the sender repeats it; the link behind it waits
        self._stall[direction] = max(self._stall[direction], now) + self.plan.can_retry_s
        return msg

    @staticmethod
    def _flip(msg, rng):
        if not msg.dlc:
            return None
        data = bytearray(msg.data)
        i = rng.randrange(len(data) * 8)
        data[i // 8] ^= 1 << (i % 8)
        return _copy(msg, bytes(data))

    def _send(self, side: str, msg) -> None:
        bus = self._bus.get(side)
        if bus is None:
            self.stats["disconnect_lost"] += 1
            return
        echo = self._echo[side]
        if echo is not None:
            echo[(msg.arbitration_id, bytes(msg.data))] += 1
        try:
            bus.send(_copy(msg, bytes(msg.data)))
        except Exception:  # noqa: BLE001 -- a bus error loses the frame, as on a wire
            self.stats["send_errors"] += 1

    def _poll(self) -> None:
        now = time.monotonic()
        with self._lock:
            for side, until in list(self._down_until.items()):
                if now >= until:
                    self._open_bus(side)
            got = 0
            for side, direction in (("host", "to_board"), ("board", "to_host")):
                bus = self._bus.get(side)
                for _ in range(256):
                    msg = bus.recv(timeout=0) if bus is not None else None
                    if msg is None:
                        break
                    got += 1
                    echo = self._echo[side]
                    key = (msg.arbitration_id, bytes(msg.data))
                    if echo is not None and echo[key] > 0:
                        echo[key] -= 1
                        continue
                    if direction == "to_board" and self._cuts and msg.dlc >= 4:
                        pci = msg.data[0] >> 4  # a single or a first frame starts a request
                        if pci in (0, 1):
                            self._request_seen(bytes(msg.data[1 + pci :]))
                    out = self._inject(msg, direction)
                    if out and isinstance(out[0], tuple):  # reorder: hold until the next frame
                        self._held[direction] += [(now + self.plan.reorder_hold_s, m) for _, m in out]
                    elif out and self._held[direction]:
                        self._queue[direction].extend((now, m) for _, m in self._held[direction])
                        self._held[direction].clear()
            for direction in DIRECTIONS:
                held = self._held[direction]
                if held and held[0][0] <= now:
                    self._queue[direction].extend((max(now, self._stall[direction]), m) for _, m in held)
                    held.clear()
            for direction, side in (("to_board", "board"), ("to_host", "host")):
                for m in self._due(direction):
                    self._send(side, m)
        if not got:
            time.sleep(0.0005)

    def _close(self) -> None:
        for bus in self._bus.values():
            bus.shutdown()
        self._bus.clear()


def _copy(msg, data: bytes):
    import can

    return can.Message(
        arbitration_id=msg.arbitration_id,
        data=data,
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        is_fd=msg.is_fd,
        dlc=len(data) if not msg.is_remote_frame else msg.dlc,
    )


# --- command line ---------------------------------------------------------------------------


def _bus_spec(text: str) -> BusSpec:
    """``IFACE:CHANNEL[@PORT]`` (the port for udp_multicast)."""
    iface, sep, chan = text.partition(":")
    chan, at, port = chan.rpartition("@") if "@" in chan else (chan, "", "")
    if not sep or not iface or not chan:
        raise ValueError(f"bus {text!r}: expected INTERFACE:CHANNEL[@PORT]")
    return (iface, chan, {"port": int(port)}) if at else (iface, chan)


def _cut_spec(text: str) -> tuple[str, float, int]:
    """``CMD:SECONDS[:COUNT]`` of ``--cut-answers``."""
    from firmware_model.inputs import Int, Real

    from .protocol import PROTO

    parts = text.split(":")
    if len(parts) not in (2, 3) or parts[0] not in PROTO.commands:
        raise ValueError(
            f"--cut-answers {text!r}: expected CMD:SECONDS[:COUNT], CMD one of {', '.join(PROTO.commands)}"
        )
    try:
        seconds = Real(gt=0, le=3600).parse(parts[1])
        count = Int(ge=1, le=10**6).parse(parts[2]) if len(parts) == 3 else 1
    except ValueError as e:
        raise ValueError(f"--cut-answers {text!r}: {e}") from None
    return parts[0], seconds, count


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m hil.proxy",
        description=__doc__.split("\n\n")[0] + " Rates are per byte on RS485, per frame on CAN.",
    )
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument(
        "--rs485",
        metavar="HOST_PTY:BOARD_PTY",
        help="make HOST_PTY a symlink to a new pty for the host; forward to the board's BOARD_PTY",
    )
    g.add_argument(
        "--can",
        metavar="IFACE:CHAN[@PORT],IFACE:CHAN[@PORT]",
        help="host-side bus, board-side bus, e.g. udp_multicast:239.74.163.3,udp_multicast:239.74.163.2@43114 "
        "(udp_multicast: the two sides on different ports)",
    )
    for k, h in (
        ("drop", "probability a unit is lost"),
        ("corrupt", "probability of one flipped bit"),
        ("duplicate", "probability a unit is sent twice"),
        ("delay", "probability the link stalls"),
        ("reorder", "CAN: probability a frame is sent after the next one"),
    ):
        p.add_argument(f"--{k}", type=float, default=0.0, help=h)
    p.add_argument("--delay-ms", type=float, default=20.0, help="length of a stall")
    p.add_argument(
        "--can-corrupt",
        choices=["flip", "crc"],
        default="flip",
        help="CAN: flip = one data bit changed and delivered (a fault past the bus's CRC); crc = the bus's "
        "CRC rejects the frame and the sender repeats it (delivered once, unchanged, late)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--direction",
        choices=["both", "to-board", "to-host"],
        default="both",
        help="which direction the random faults hit",
    )
    p.add_argument(
        "--schedule",
        action="append",
        default=[],
        metavar="AT:ACTION[:DURATION]",
        help=f"a link event ({', '.join(ACTIONS)}) at AT s, or at #N units; repeatable",
    )
    p.add_argument(
        "--cut-answers",
        action="append",
        default=[],
        metavar="CMD:SECONDS[:COUNT]",
        help="once the host sends CMD (e.g. motion_start), forward nothing to the host for SECONDS "
        "(COUNT times, default 1): the board acts, its answers are lost; repeatable",
    )
    p.add_argument("--reset-cmd", default=None, help="command run for a 'reset' event (reboots the board)")
    p.add_argument("--stats-every", type=float, default=0.0, help="print the statistics every S seconds")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        plan = FaultPlan(
            drop=args.drop,
            corrupt=args.corrupt,
            duplicate=args.duplicate,
            delay=args.delay,
            delay_s=args.delay_ms / 1e3,
            reorder=args.reorder,
            can_corrupt=args.can_corrupt,
            seed=args.seed,
            directions=DIRECTIONS if args.direction == "both" else (args.direction.replace("-", "_"),),
            schedule=[Scheduled.parse(s) for s in args.schedule],
        )
        cuts = [_cut_spec(c) for c in args.cut_answers]
        hook = (lambda: subprocess.run(shlex.split(args.reset_cmd), check=False)) if args.reset_cmd else None
        proxy: _Proxy
        if args.rs485:
            host, sep, board = args.rs485.partition(":")
            if not sep or not host or not board:
                raise ValueError(f"--rs485 {args.rs485!r}: expected HOST_PTY:BOARD_PTY")
            proxy = Rs485Proxy(board, host_link=host, plan=plan, reset_hook=hook)
            where = f"rs485 host {host} -> {proxy._host_name}, board {board}"
        else:
            host, sep, board = args.can.partition(",")
            if not sep:
                raise ValueError(f"--can {args.can!r}: expected HOST_IFACE:CHAN,BOARD_IFACE:CHAN")
            proxy = CanProxy(_bus_spec(host), _bus_spec(board), plan=plan, reset_hook=hook)
            where = f"can host {host}, board {board}"
    except (ValueError, OSError) as e:
        print(f"hil.proxy: {e}", file=sys.stderr)
        return 2
    for cut in cuts:
        proxy.cut_answers(*cut)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    print(f"ready: fault proxy {where}", flush=True)
    with proxy:
        try:
            while not stop.wait(args.stats_every or 0.2):
                if proxy.error is not None:
                    break
                if args.stats_every:
                    print(proxy.report(), flush=True)
        except KeyboardInterrupt:
            pass
    print(proxy.report(), flush=True)
    if proxy.error is not None:
        print(f"hil.proxy: stopped on {proxy.error!r}", file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
