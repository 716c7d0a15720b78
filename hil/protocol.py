"""The bench protocol, host side: loaded from ``hil/protocol.toml`` (the one definition; the
board's C header ``mc_proto_defs.h`` is generated from the same file by :mod:`hil.protogen`).

Layers, each a pure function pair tested against the C twin (``dsp_c/src/mc_proto.c``):

* packet  -- header + payload + CRC-16/CCITT-FALSE (:func:`build_request`, :func:`parse_response`);
* RS485   -- COBS framing with a 0x00 delimiter (:func:`cobs_encode`, :class:`CobsDecoder`);
* CAN     -- ISO-15765-like segmentation without flow control (:func:`can_segment`,
  :class:`CanReassembler`).

Every decoder raises or drops on bad input, never anything else: ``tests/test_hil_fuzz.py``
feeds it 1e5 random and mutated frames.
"""

from __future__ import annotations

import struct
import tomllib
from dataclasses import dataclass
from pathlib import Path

from firmware_model.inputs import Domain, Int, Real

PROTOCOL_FILE = Path(__file__).with_name("protocol.toml")

_TYPES = {"u8": "B", "u16": "H", "u32": "I", "i32": "i", "i64": "q"}


class ProtocolError(Exception):
    """A packet that does not decode (CRC, length, unknown code)."""


class CrcError(ProtocolError):
    pass


@dataclass(frozen=True)
class Layout:
    """Fixed fields (name, type) and an optional variable tail (name, element type)."""

    fields: tuple[tuple[str, str], ...]
    tail: tuple[str, str] | None

    @property
    def fmt(self) -> str:
        return "<" + "".join(_TYPES[t] for _, t in self.fields)

    @property
    def size(self) -> int:
        return struct.calcsize(self.fmt)

    def offsets(self) -> list[tuple[str, str, int]]:
        out, off = [], 0
        for name, typ in self.fields:
            out.append((name, typ, off))
            off += struct.calcsize("<" + _TYPES[typ])
        return out

    def pack(self, values: dict) -> bytes:
        try:
            head = struct.pack(self.fmt, *(int(values.get(n, 0)) for n, _ in self.fields))
        except struct.error as e:
            raise ValueError(f"field out of range: {e}") from e
        if self.tail is None:
            return head
        name, typ = self.tail
        items = values.get(name, b"")
        if typ == "u8":
            return head + bytes(items)
        return head + struct.pack(f"<{len(items)}{_TYPES[typ]}", *items)

    def unpack(self, data: bytes) -> dict:
        n = self.size
        if len(data) < n or (self.tail is None and len(data) != n):
            raise ProtocolError(f"payload of {len(data)} bytes, expected {n}{'+' if self.tail else ''}")
        out = dict(zip((f for f, _ in self.fields), struct.unpack(self.fmt, data[:n])))
        if self.tail is not None:
            name, typ = self.tail
            rest = data[n:]
            if typ == "u8":
                out[name] = bytes(rest)
            else:
                size = struct.calcsize("<" + _TYPES[typ])
                if len(rest) % size:
                    raise ProtocolError(f"tail {name} of {len(rest)} bytes is not a multiple of {size}")
                out[name] = list(struct.unpack(f"<{len(rest) // size}{_TYPES[typ]}", rest))
        return out


def _layout(spec: list) -> Layout:
    fields, tail = [], None
    for k, (name, typ) in enumerate(spec):
        if typ.endswith("[]"):
            if k != len(spec) - 1:
                raise ValueError(f"protocol.toml: variable field {name} must be last")
            tail = (name, typ[:-2])
        else:
            fields.append((name, typ))
    for _, t in fields + ([tail] if tail else []):
        if t not in _TYPES:
            raise ValueError(f"protocol.toml: unknown type {t}")
    return Layout(tuple(fields), tail)


@dataclass(frozen=True)
class Command:
    name: str
    id: int
    doc: str
    request: Layout
    response: Layout


@dataclass(frozen=True)
class Channel:
    name: str
    id: int
    signal: str
    shift: int
    unit: str
    base: str


@dataclass(frozen=True)
class Protocol:
    version: int
    max_packet: int
    node_default: int
    can_request_base: int
    can_response_base: int
    timeout_s: float
    retries: int
    reset_key: int
    errors: dict[str, int]
    commands: dict[str, Command]
    log_entry: Layout
    events: dict[int, tuple[str, str]]
    channels: dict[str, Channel]
    xcp: dict[str, int]  # [xcp]: XCP on CAN ids and line rates (the A2L's IF_DATA)

    def command(self, key: str | int) -> Command:
        if isinstance(key, int):
            for c in self.commands.values():
                if c.id == key:
                    return c
            raise KeyError(key)
        return self.commands[key]

    def error_name(self, code: int) -> str:
        for k, v in self.errors.items():
            if v == code:
                return k
        return f"error_{code}"

    @property
    def max_payload_request(self) -> int:
        return self.max_packet - 3 - 2

    @property
    def max_payload_response(self) -> int:
        return self.payload_response(self.max_packet)

    def payload_response(self, packet_bytes: int) -> int:
        """Payload room of a response packet of at most ``packet_bytes`` (and max_packet)."""
        return min(packet_bytes, self.max_packet) - 4 - 2


def load(path: str | Path = PROTOCOL_FILE) -> Protocol:
    with open(path, "rb") as f:
        d = tomllib.load(f)
    p = d["protocol"]
    cmds = {}
    for c in d["command"]:
        if not 0 < c["id"] < 0x80:
            raise ValueError(f"protocol.toml: command {c['name']} id {c['id']} outside 1..127")
        cmds[c["name"]] = Command(c["name"], c["id"], c.get("doc", ""), _layout(c["request"]), _layout(c["response"]))
    if len({c.id for c in cmds.values()}) != len(cmds):
        raise ValueError("protocol.toml: duplicate command id")
    chans = {
        c["name"]: Channel(c["name"], c["id"], c["signal"], c["shift"], c["unit"], c["base"]) for c in d["channel"]
    }
    return Protocol(
        p["version"],
        p["max_packet"],
        p["node_default"],
        p["can_request_base"],
        p["can_response_base"],
        float(p["timeout_s"]),
        int(p["retries"]),
        int(p["reset_key"]),
        dict(d["errors"]),
        cmds,
        _layout(d["log_entry"]["fields"]),
        {e["id"]: (e["name"], e["text"]) for e in d["event"]},
        chans,
        {k: int(v) for k, v in d["xcp"].items()},
    )


PROTO = load()

#: a board's node address: one byte on RS485, and the CAN ids can_request_base + node and
#: can_response_base + node stay below the next id block (0x680 / 0x600) up to 127
NODE = Int(ge=0, le=0x7F)
#: the link's settings, the same for options and bench files: a bounded wait (NaN or inf would
#: never return from a silent board), bounded repeats, a baud rate a UART can have
TIMEOUT_S = Real(gt=0, le=3600)
RETRIES = Int(ge=0, le=1000)
BAUDRATE = Int(ge=50, le=20_000_000)


#: the axis of a capture channel name: ``omega@3`` is axis 3's omega, ``omega`` axis 0's
AXIS_SEP = "@"


def channel_axis(name: str) -> tuple[Channel, int]:
    """(the channel, its axis) of a capture channel name ``NAME`` or ``NAME@AXIS``;
    :class:`KeyError` naming it when the channel is unknown or the axis is not a number."""
    base, sep, ax = name.partition(AXIS_SEP)
    if base not in PROTO.channels or (sep and not (ax.isdigit() and ax.isascii())):
        raise KeyError(name)
    return PROTO.channels[base], int(ax) if sep else 0


class ChannelName(Domain):
    """A capture channel name, ``NAME`` or ``NAME@AXIS`` (an option's or a bench key's domain)."""

    def check(self, v) -> str | None:
        try:
            if isinstance(v, str) and channel_axis(v):
                return None
        except KeyError:
            pass
        return f"{v!r} is no capture channel (known: {', '.join(PROTO.channels)}, each also as NAME@AXIS)"


#: the domain of a channel name
CHANNEL = ChannelName()


def channel_id(name: str, n_channels: int | None = None) -> int:
    """The wire id of channel name ``NAME[@AXIS]``: axis * n_channels + the channel's id
    (protocol.toml; ``n_channels`` of identify, default the protocol's)."""
    ch, axis = channel_axis(name)
    return axis * (len(PROTO.channels) if n_channels is None else n_channels) + ch.id


def channel_name(cid: int, n_channels: int | None = None) -> str:
    """The name of wire id ``cid`` (``NAME`` on axis 0, ``NAME@AXIS`` on the others)."""
    n = len(PROTO.channels) if n_channels is None else n_channels
    axis, k = divmod(cid, n)
    base = next(c.name for c in PROTO.channels.values() if c.id == k)
    return base if axis == 0 else f"{base}{AXIS_SEP}{axis}"


def channel_scale(params, name: str) -> tuple[float, int]:
    """(codes per unit of channel ``name`` (any axis), its largest code) under ``params``."""
    ch = channel_axis(name)[0]
    if not ch.signal:
        return 1.0, 2**31 - 1
    fmt = params.signals[ch.signal].fmt
    return 2.0**fmt.f / (params.spec["base"][ch.base] if ch.base else 1.0), fmt.max_code


def channel_code(params, name: str, value: float) -> int:
    """``value`` in channel ``name``'s unit as the code the board holds for it under ``params``
    (a trigger level, a velocity or position target); :class:`ValueError` (the reason) when it
    is outside the channel's format, taken symmetric so that ``-code`` fits too."""
    ch = channel_axis(name)[0]
    per_unit, hi = channel_scale(params, name)
    code = round(value * per_unit)
    if not -hi <= code <= hi:
        raise ValueError(
            f"{value:g} {ch.unit} is outside what {name} can hold (|value| <= {hi / per_unit:.6g} {ch.unit})"
        )
    return code


# --- CRCs -----------------------------------------------------------------------------


def _crc16_table() -> list[int]:
    t = []
    for b in range(256):
        c = b << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
        t.append(c & 0xFFFF)
    return t


_T16 = _crc16_table()


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (check value of b"123456789": 0x29B1)."""
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _T16[((crc >> 8) ^ b) & 0xFF]
    return crc


def crc32(data: bytes) -> int:
    """CRC-32 (IEEE 802.3, as zlib), the whole-capture check."""
    import zlib

    return zlib.crc32(data) & 0xFFFFFFFF


# --- packets --------------------------------------------------------------------------


def _seal(body: bytes) -> bytes:
    return body + crc16(body).to_bytes(2, "big")


def _open(packet: bytes) -> bytes:
    if len(packet) < 5:
        raise ProtocolError(f"packet of {len(packet)} bytes is too short")
    if len(packet) > PROTO.max_packet:
        raise ProtocolError(f"packet of {len(packet)} bytes is longer than {PROTO.max_packet}")
    if crc16(packet) != 0:
        raise CrcError(f"CRC mismatch on a {len(packet)}-byte packet")
    return packet[:-2]


def build_request(node: int, seq: int, cmd: str | int, payload: bytes = b"") -> bytes:
    c = PROTO.command(cmd)
    pkt = _seal(bytes([node & 0xFF, seq & 0xFF, c.id]) + payload)
    if len(pkt) > PROTO.max_packet:
        raise ValueError(f"{c.name}: request of {len(pkt)} bytes exceeds max_packet {PROTO.max_packet}")
    return pkt


def build_response(node: int, seq: int, cmd_id: int, status: int, payload: bytes = b"") -> bytes:
    return _seal(bytes([node & 0xFF, seq & 0xFF, (cmd_id | 0x80) & 0xFF, status & 0xFF]) + payload)


@dataclass(frozen=True)
class Response:
    node: int
    seq: int
    cmd: int
    status: int
    payload: bytes


def parse_response(packet: bytes) -> Response:
    body = _open(packet)
    if len(body) < 4 or not body[2] & 0x80:
        raise ProtocolError("not a response packet")
    return Response(body[0], body[1], body[2] & 0x7F, body[3], bytes(body[4:]))


def parse_request(packet: bytes) -> tuple[int, int, int, bytes]:
    body = _open(packet)
    if body[2] & 0x80:
        raise ProtocolError("not a request packet")
    return body[0], body[1], body[2], bytes(body[3:])


# --- COBS (RS485) ---------------------------------------------------------------------


def cobs_encode(data: bytes) -> bytes:
    """COBS of ``data`` followed by the 0x00 delimiter."""
    out = bytearray()
    code_pos, code = 0, 1
    out.append(0)
    for b in data:
        if b == 0:
            out[code_pos] = code
            code_pos, code = len(out), 1
            out.append(0)
        else:
            out.append(b)
            code += 1
            if code == 0xFF:
                out[code_pos] = code
                code_pos, code = len(out), 1
                out.append(0)
    out[code_pos] = code
    out.append(0)
    return bytes(out)


def cobs_decode(frame: bytes) -> bytes:
    """Inverse of :func:`cobs_encode` for one frame without its delimiter."""
    out = bytearray()
    i, n = 0, len(frame)
    while i < n:
        code = frame[i]
        if code == 0:
            raise ProtocolError("COBS: zero code byte")
        end = i + code
        if end > n:
            raise ProtocolError("COBS: truncated block")
        block = frame[i + 1 : end]
        if 0 in block:
            raise ProtocolError("COBS: zero inside a block")
        out += block
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


class CobsDecoder:
    """Stream decoder: feed bytes, get complete packets; over-long frames are dropped."""

    def __init__(self, max_frame: int | None = None):
        self.max_frame = max_frame or (PROTO.max_packet + PROTO.max_packet // 254 + 2)
        self.buf = bytearray()
        self.overflow = False
        self.errors = 0

    def feed(self, data: bytes) -> list[bytes]:
        out = []
        for b in data:
            if b == 0:
                if self.buf and not self.overflow:
                    try:
                        out.append(cobs_decode(bytes(self.buf)))
                    except ProtocolError:
                        self.errors += 1
                elif self.overflow:
                    self.errors += 1
                self.buf.clear()
                self.overflow = False
            elif len(self.buf) >= self.max_frame:
                self.overflow = True
            else:
                self.buf.append(b)
        return out


# --- CAN segmentation -----------------------------------------------------------------


def can_segment(packet: bytes) -> list[bytes]:
    """The CAN data fields (<= 8 bytes each) carrying ``packet``."""
    n = len(packet)
    if n == 0 or n > 0xFFF:
        raise ValueError(f"cannot segment {n} bytes")
    if n <= 7:
        return [bytes([n]) + packet]
    frames = [bytes([0x10 | (n >> 8), n & 0xFF]) + packet[:6]]
    pos, sn = 6, 1
    while pos < n:
        frames.append(bytes([0x20 | sn]) + packet[pos : pos + 7])
        pos += 7
        sn = (sn + 1) & 0xF
    return frames


class CanReassembler:
    """Rebuild packets from CAN data fields; a broken sequence drops the packet (counted)."""

    def __init__(self, max_len: int | None = None):
        self.max_len = max_len or PROTO.max_packet
        self.buf = bytearray()
        self.need = 0
        self.sn = 0
        self.errors = 0

    def feed(self, data: bytes) -> bytes | None:
        if not data:
            self.errors += 1
            return None
        pci = data[0] >> 4
        if pci == 0:
            if self.need:
                self.errors += 1
                self.need = 0
            n = data[0] & 0xF
            if n == 0 or n > 7 or len(data) < 1 + n:
                self.errors += 1
                return None
            return bytes(data[1 : 1 + n])
        if pci == 1:
            if self.need:
                self.errors += 1
            if len(data) < 8:
                self.errors += 1
                self.need = 0
                return None
            n = ((data[0] & 0xF) << 8) | data[1]
            if n < 8 or n > self.max_len:
                self.errors += 1
                self.need = 0
                return None
            self.buf = bytearray(data[2:8])
            self.need, self.sn = n, 1
            return None
        if pci == 2 and self.need:
            if (data[0] & 0xF) != self.sn:
                self.errors += 1
                self.need = 0
                return None
            take = min(7, self.need - len(self.buf))
            if len(data) < 1 + take:
                self.errors += 1
                self.need = 0
                return None
            self.buf += data[1 : 1 + take]
            self.sn = (self.sn + 1) & 0xF
            if len(self.buf) >= self.need:
                self.need = 0
                return bytes(self.buf)
            return None
        self.errors += 1
        return None
