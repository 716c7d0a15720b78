"""The host's reader of the RS485 link for XCP on SxI: the frames of the A2L's XCP_ON_SxI
(``HEADER_LEN_CTR_WORD CHECKSUM_WORD``, :data:`hil.xcp_daq.SXI_HEADER`) found in the byte stream,
checked and handed on, and -- on a link shared with the bench protocol -- its COBS frames told
apart at frame boundaries by the rule the board's own reader uses (``mc_fw_rx_uart``).

Why not pyxcp's receiver: it never resynchronises.  After a lost or an extra byte it takes the next
frame's first bytes as the rest of the cut one, then a LEN from inside a frame, and waits for up
to 1 KiB before it starts afresh; a DAQ stream has no quiet in which to start afresh, so under a
single lost byte dozens of DTOs go.  Here a frame that fails (LEN out of 1 .. MAX_CTO, or its
checksum) makes the reader hunt: it slides one byte and tries again, so the next whole frame is
found within one frame's bytes.

What a frame found by hunting must show besides its checksum: a CTR within :data:`CTR_WINDOW` after
the last frame taken (the slave counts every response and DTO, so frames lost between are few).
A window of bytes from inside two frames thus passes only if its checksum and its CTR both fit
(about 2**-16 x 2**-8 a try) -- the 16-bit checksum alone, tried at every offset of a hunt, would
let one through in a few 10 000 hunts.  The gaps in the CTR of the frames taken count the frames
lost (:attr:`SxiReader.frames_lost`): a dropped, corrupted or cut frame is counted, never data.
As on the board, the line's silence marks a boundary: a partial frame held over more than
:data:`GAP_S` without bytes is dropped once a whole frame follows the silence -- not before, so a
frame whose bytes merely waited for a starved reader thread (the time seen is the reader's, not
the line's) is completed as it was.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from .xcp_daq import MAX_DTO as MAX_PACKET  # MAX_CTO = MAX_DTO: the packets of CAN

#: XCP on SxI's header (LEN, CTR) and checksum, bytes
HEADER, CHECKSUM = 4, 2
#: a frame found by hunting is taken only with a CTR this close after the last one taken
CTR_WINDOW = 256
#: a hunt this long without a frame in the window: the window is dropped (a long blackout)
HUNT_LIMIT = 4096
#: a silence this long may end a partial frame (the board's is 100 ms)
GAP_S = 0.05


def sum16(data: bytes | bytearray) -> int:
    """CHECKSUM_WORD: the sum mod 2**16 of the little-endian words of ``data`` (even length)."""
    return sum(int.from_bytes(data[i : i + 2], "little") for i in range(0, len(data), 2)) & 0xFFFF


def frame(ctr: int, packet: bytes) -> bytes:
    """``packet`` (1 .. 8 bytes) framed with counter ``ctr`` as the board frames it
    (``mc_xcp_sxi_frame``)."""
    if not 1 <= len(packet) <= MAX_PACKET:
        raise ValueError(f"an SxI packet of {len(packet)} bytes (1 .. {MAX_PACKET})")
    body = len(packet).to_bytes(2, "little") + (ctr & 0xFFFF).to_bytes(2, "little") + packet
    body += b"\0" * (len(packet) & 1)
    return body + sum16(body).to_bytes(2, "little")


def _starts(b0: int, b1: int) -> bool:
    """The first two bytes of an SxI frame (``mc_xcp_sxi_starts``): LEN 1 .. MAX_CTO, high byte 0."""
    return 1 <= b0 <= MAX_PACKET and b1 == 0


class SxiReader:
    """A byte-stream reader with pyxcp's receiver interface (``feed_bytes``; ``on_frame(packet,
    length, ctr)`` for each frame taken).  ``on_cobs(frame)``, if given, takes each COBS frame (its
    bytes and the 0 that ends it) met at a frame boundary while the reader is in step; without it
    (a link XCP has to itself) such bytes are a framing error like any other."""

    def __init__(self, on_frame: Callable[[bytes, int, int], None], on_cobs: Callable[[bytes], None] | None = None):
        self.on_frame, self.on_cobs = on_frame, on_cobs
        self.frames = 0  # frames taken
        self.frames_lost = 0  # by the CTR's gaps between frames taken
        self.framing_errors = 0  # hunts started: a failed frame, a stray byte, a partial frame dropped
        self.bytes_skipped = 0
        self._buf = bytearray()
        self._cobs: bytearray | None = None  # inside a COBS frame
        self._hunting = False
        self._hunted = 0
        self._expect: int | None = None  # the CTR of the next frame
        self._last = 0.0
        self._split: int | None = None  # where the bytes after a silence begin in _buf

    def reset(self) -> None:
        """The line is quiet: what is held is no frame, the next byte begins one."""
        if self._buf or self._cobs:
            self.framing_errors += 1
            self.bytes_skipped += len(self._buf) + len(self._cobs or b"")
        self._buf.clear()
        self._cobs, self._hunting, self._hunted, self._split = None, False, 0, None

    def feed_bytes(self, data: bytes) -> None:
        now = time.monotonic()
        if self._buf and now - self._last > GAP_S:
            self._split = len(self._buf)  # a frame may begin here: the line was quiet
        self._last = now
        self._buf += data
        self._scan()

    def _frame_at(self, j: int) -> tuple[int, int] | None:
        """(LEN, CTR) of a whole frame at ``j`` whose checksum holds (and, when hunting, whose CTR
        is in the window), None when there is none (yet)."""
        buf = self._buf
        if len(buf) - j < 2 or not _starts(buf[j], buf[j + 1]):
            return None
        n = buf[j]
        body = HEADER + n + (n & 1)
        if len(buf) - j < body + CHECKSUM:
            return None
        if sum16(buf[j : j + body]) != int.from_bytes(buf[j + body : j + body + CHECKSUM], "little"):
            return None
        ctr = int.from_bytes(buf[j + 2 : j + 4], "little")
        if self._hunting and self._expect is not None and (ctr - self._expect) % 0x10000 >= CTR_WINDOW:
            return None
        return n, ctr

    def _skip(self, i: int) -> int:
        if not self._hunting:
            self.framing_errors += 1
            self._hunting = True
        self.bytes_skipped += 1
        self._hunted += 1
        if self._hunted > HUNT_LIMIT:  # lost for long: take the next frame on its checksum
            self._expect = None
        return i + 1

    def _scan(self) -> None:
        buf, i = self._buf, 0
        while i < len(buf):
            if self._cobs is not None:
                j = buf.find(0, i)
                if j < 0:
                    self._cobs += buf[i:]
                    i = len(buf)
                    break
                got, self._cobs = bytes(self._cobs + buf[i : j + 1]), None
                i = j + 1
                assert self.on_cobs is not None
                self.on_cobs(got)
                continue
            if len(buf) - i < 2:
                break
            if not _starts(buf[i], buf[i + 1]):
                if self.on_cobs is not None and not self._hunting:
                    self._cobs = bytearray()
                    continue
                i = self._skip(i)
                continue
            n = buf[i]
            if len(buf) - i < HEADER + n + (n & 1) + CHECKSUM:  # the frame's rest not here (yet)
                split = self._split
                if split is not None and i < split and self._frame_at(split) is not None:
                    # held over a silence and a whole frame after it: what was held is no frame
                    if not self._hunting:
                        self.framing_errors += 1
                    self.bytes_skipped += split - i
                    i, self._hunting = split, False
                    continue
                break
            hit = self._frame_at(i)
            if hit is None:
                i = self._skip(i)
                continue
            n, ctr = hit
            if self._expect is not None:
                self.frames_lost += (ctr - self._expect) % 0x10000
            self._expect = (ctr + 1) & 0xFFFF
            self._hunting, self._hunted = False, 0
            self.frames += 1
            packet = bytes(buf[i + HEADER : i + HEADER + n])
            i += HEADER + n + (n & 1) + CHECKSUM
            self.on_frame(packet, n, ctr)
        del buf[:i]
        if self._split is not None:
            self._split = self._split - i if self._split > i else None

    def stats(self) -> dict[str, int]:
        return {
            "sxi_frames": self.frames,
            "sxi_frames_lost": self.frames_lost,
            "sxi_framing_errors": self.framing_errors,
            "sxi_bytes_skipped": self.bytes_skipped,
        }


class _View:
    """One protocol's side of a :class:`SharedLink`: a pyserial-like port (``read`` with the port's
    timeout, ``in_waiting``, ``write``) whose reads are that protocol's frames only."""

    def __init__(self, link: SharedLink, timeout: float):
        self._link, self.timeout = link, timeout
        self._buf = bytearray()
        self._cond = threading.Condition()
        self.portstr = link.name
        self.is_open = True

    def push(self, data: bytes) -> None:
        with self._cond:
            self._buf += data
            self._cond.notify_all()

    @property
    def in_waiting(self) -> int:
        with self._cond:
            return len(self._buf)

    def read(self, n: int = 1) -> bytes:
        with self._cond:
            if not self._buf:
                self._cond.wait(self.timeout)
            got = bytes(self._buf[:n])
            del self._buf[:n]
            return got

    def write(self, data) -> int:
        return self._link.write(bytes(data))

    def flush(self) -> None:
        self._link.flush()

    def reset_input_buffer(self) -> None:
        with self._cond:
            self._buf.clear()

    def close(self) -> None:
        pass


class SharedLink:
    """The host's side of the RS485 link shared by the bench protocol and XCP on SxI, as the board
    shares it (frame by frame, no mode switch): one thread reads the port and sorts its frames with
    an :class:`SxiReader` -- SxI frames to :attr:`sxi` (pyxcp's SxI transport's port), COBS frames
    to the bench protocol's transport -- and both write whole frames through one lock.  Made on the
    bench transport ``t`` (:class:`hil.transport.Rs485Transport`, its ``ser`` perhaps logged: every
    byte stays in the run's byte log); :meth:`close` gives ``t`` its port back."""

    def __init__(self, t):
        self.t, self.port = t, t.ser
        self.name = getattr(self.port, "portstr", t.channel)
        self._wlock = threading.Lock()
        self.sxi = _View(self, 0.1)
        self.cobs = _View(self, t.POLL_S)
        self.reader = SxiReader(lambda p, n, c: self.sxi.push(frame(c, p)), on_cobs=self.cobs.push)
        self._stop = threading.Event()
        t.ser = self.cobs
        self._thread = threading.Thread(target=self._run, name="rs485-shared", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.port.read(max(1, self.port.in_waiting))  # blocks the port's timeout at most
            except Exception:  # noqa: BLE001 -- the port closed under the reader: the link is gone
                return
            if data:
                self.reader.feed_bytes(data)

    def write(self, data: bytes) -> int:
        with self._wlock:  # a frame whole: the other protocol's frame before or after it
            n = self.port.write(data)
            self.port.flush()
            return n

    def flush(self) -> None:
        pass  # each write flushed under the lock

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.t.ser = self.port
