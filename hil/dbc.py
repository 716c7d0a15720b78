"""The board's CAN frames as a DBC (cantools), generated from ``hil/protocol.toml``
(``hilkit dbc``).

A packet of the bench protocol travels on CAN segmented (:func:`hil.protocol.can_segment`:
single, first and consecutive frames), so a frame holds a segment, not a whole packet: the DBC
describes what one frame shows.  Two messages per node, the request (host -> board, id
``can_request_base + node``) and the response (board -> host, ``can_response_base + node``), each
multiplexed on the frame type ``pci`` (the high nibble of byte 0):

* single frame (``pci`` 0): ``sf_length`` packet bytes, the packet's ``node``, ``seq``, ``cmd``
  (its name as a value description), a response's ``status`` (the error names), then the
  remaining bytes as ``sf_byteK``;
* first frame (1): the packet length ``ff_length`` (12 bits, big-endian), ``node``, ``seq``,
  ``cmd``, ``status``, then ``ff_byteK``;
* consecutive frame (2): the index ``cf_index`` and ``cf_byte1`` ... ``cf_byte7``.

Payload fields cross frames, so they are not signals here: the bytes are, and the packet they
make is the protocol's (:func:`packet_bytes` rebuilds a frame's share of it from the decoded
signals; the tests check it against :class:`~hil.protocol.CanReassembler`).  Frames shorter than
8 bytes (the protocol does not pad) decode with ``allow_truncated=True``.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from pathlib import Path
from typing import cast

import cantools
from cantools.database import Database, Message, Signal
from cantools.database.can import Node
from cantools.database.conversion import BaseConversion

from .protocol import PROTO

#: frame types of the segmentation (the ``pci`` nibble)
FRAME_TYPES = {0: "single", 1: "first", 2: "consecutive"}
#: bytes of the packet header each direction carries (node, seq, cmd[, status])
_HEADER = {"request": ("node", "seq", "cmd"), "response": ("node", "seq", "cmd", "status")}


def _sig(name: str, start: int, length: int, mux: int | None = None, choices=None, **kw) -> Signal:
    conv = BaseConversion.factory(choices=OrderedDict(sorted(choices.items()))) if choices else None
    return Signal(
        name, start, length, conversion=conv, multiplexer_ids=None if mux is None else [mux],
        multiplexer_signal=None if mux is None else "pci", **kw,
    )  # fmt: skip


def message(direction: str, node: int) -> Message:
    """The ``request`` or ``response`` message of ``node``."""
    request = direction == "request"
    frame_id = (PROTO.can_request_base if request else PROTO.can_response_base) + node
    cmds = {c.id | (0 if request else 0x80): c.name for c in PROTO.commands.values()}
    errors = {v: k for k, v in PROTO.errors.items()}
    header = _HEADER[direction]
    choices = {"cmd": cmds, "status": errors}
    sigs = [_sig("pci", 4, 4, is_multiplexer=True, choices=FRAME_TYPES)]
    sigs.append(_sig("sf_length", 0, 4, 0))
    for k, name in enumerate(header):  # single frame: the packet from byte 1
        sigs.append(_sig(f"sf_{name}", 8 * (1 + k), 8, 0, choices.get(name)))
    sigs += [_sig(f"sf_byte{b}", 8 * b, 8, 0) for b in range(1 + len(header), 8)]
    sigs.append(_sig("ff_length", 3, 12, 1, byte_order="big_endian"))
    for k, name in enumerate(header):  # first frame: the packet from byte 2
        sigs.append(_sig(f"ff_{name}", 8 * (2 + k), 8, 1, choices.get(name)))
    sigs += [_sig(f"ff_byte{b}", 8 * b, 8, 1) for b in range(2 + len(header), 8)]
    sigs.append(_sig("cf_index", 0, 4, 2))
    sigs += [_sig(f"cf_byte{b}", 8 * b, 8, 2) for b in range(1, 8)]
    who = ("host", "board") if request else ("board", "host")
    for s in sigs:
        s.receivers = [who[1]]
    return Message(
        frame_id,
        f"mcp_{direction}_node{node}",
        8,
        sigs,
        senders=[who[0]],
        comment=f"bench protocol v{PROTO.version} {direction} segments (hil/protocol.toml), node {node}",
    )


def database(nodes: tuple[int, ...] = (PROTO.node_default,)) -> Database:
    """The DBC of the boards ``nodes``: every frame they send or receive."""
    msgs = [message(d, n) for n in nodes for d in ("request", "response")]
    return Database(messages=msgs, nodes=[Node("host"), Node("board")], version=f"hilkit protocol {PROTO.version}")


def packet_bytes(decoded: dict, direction: str) -> bytes:
    """The packet bytes a frame carries, from its decoded (raw, ``decode_choices=False``) signals:
    the DBC's reading of a segment, to set beside :class:`~hil.protocol.CanReassembler`'s."""
    kind = decoded["pci"]
    header = _HEADER[direction]
    if kind == 0:
        names = [f"sf_{h}" for h in header] + [f"sf_byte{b}" for b in range(1 + len(header), 8)]
        return bytes(decoded[n] for n in names if n in decoded)[: decoded["sf_length"]]
    if kind == 1:
        names = [f"ff_{h}" for h in header] + [f"ff_byte{b}" for b in range(2 + len(header), 8)]
        return bytes(decoded[n] for n in names if n in decoded)
    return bytes(decoded[f"cf_byte{b}"] for b in range(1, 8) if f"cf_byte{b}" in decoded)


def decode_log(path: str | os.PathLike, db: Database | None = None) -> list[str]:
    """A CAN bus log (python-can's ASC or BLF) decoded through the DBC: one line per frame --
    time, id, message, frame type and its header signals by name -- and, when a frame completes a
    packet (:class:`~hil.protocol.CanReassembler`), the command and status it carried."""
    import can

    from .protocol import CanReassembler, ProtocolError, parse_request, parse_response

    db = db or database()
    streams: dict[int, CanReassembler] = {}
    lines = []
    with can.LogReader(str(path)) as reader:
        for msg in reader:
            data, fid = bytes(msg.data), msg.arbitration_id
            try:
                m = db.get_message_by_frame_id(fid)
            except KeyError:
                lines.append(f"{msg.timestamp:.6f} 0x{fid:03X} not in the DBC: {data.hex(' ')}")
                continue
            dec = cast(dict, m.decode(data, allow_truncated=True))  # a plain message, not a container: a dict
            fields = " ".join(f"{k}={v}" for k, v in dec.items())
            line = f"{msg.timestamp:.6f} 0x{fid:03X} {m.name} {fields}"
            pkt = streams.setdefault(fid, CanReassembler()).feed(data)
            if pkt is not None:
                try:
                    if m.name.startswith("mcp_request"):
                        node, seq, cmd, payload = parse_request(pkt)
                        line += f"  => request {PROTO.command(cmd).name} node {node} seq {seq}, {len(payload)} payload bytes"
                    else:
                        r = parse_response(pkt)
                        line += (
                            f"  => response {PROTO.command(r.cmd).name} {PROTO.error_name(r.status)} node {r.node} "
                            f"seq {r.seq}, {len(r.payload)} payload bytes"
                        )
                except (ProtocolError, KeyError) as e:
                    line += f"  => a packet that does not parse ({e})"
            lines.append(line)
    return lines


def write(path: str | os.PathLike, nodes: tuple[int, ...] = (PROTO.node_default,)) -> Path:
    """Write the DBC of ``nodes`` to ``path`` (atomically) and return it; it is read back with
    cantools before it replaces ``path``."""
    path = Path(path)
    text = database(nodes).as_dbc_string()
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text)
        cantools.database.load_file(str(tmp), database_format="dbc")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
