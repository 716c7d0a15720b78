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

XCP on CAN (the ids of ``[xcp]``: master ``can_id_master_base + node``, slave
``can_id_slave_base + node``) has a packet per frame: byte 0 is its PID -- a CTO's command (the
master's names, pyxcp's), the slave's RES / ERR / EV / SERV, or a DTO's absolute ODT number (its
MSB the overload flag) -- then ``byte1`` ... ``byte7``; a DTO's entries are the A2L's, not the
DBC's, so they stay bytes.

Payload fields cross frames, so they are not signals here: the bytes are, and the packet they
make is the protocol's (:func:`packet_bytes` rebuilds a frame's share of it from the decoded
signals; the tests check it against :class:`~hil.protocol.CanReassembler`).  Frames shorter than
8 bytes (the protocol does not pad) decode with ``allow_truncated=True``.
"""

from __future__ import annotations

import functools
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


#: the slave's packet kinds by PID (XCP part 3); a PID below 0xFC is a DTO's
XCP_SLAVE_PIDS = {0xFF: "RES", 0xFE: "ERR", 0xFD: "EV", 0xFC: "SERV"}


@functools.lru_cache(maxsize=1)
def _xcp_commands() -> dict[int, str]:
    from pyxcp.types import Command

    return {int(c.value): c.name for c in Command if int(c.value) <= 0xFF}


def xcp_message(direction: str, node: int) -> Message:
    """XCP on CAN of ``node``: the master's CTOs (``direction`` "cto") or the slave's packets ("slave")."""
    cto = direction == "cto"
    x = PROTO.xcp
    frame_id = (x["can_id_master_base"] if cto else x["can_id_slave_base"]) + node
    who = ("host", "board") if cto else ("board", "host")
    choices = _xcp_commands() if cto else XCP_SLAVE_PIDS
    sigs = [_sig("pid", 0, 8, choices=choices)] + [_sig(f"byte{b}", 8 * b, 8) for b in range(1, 8)]
    for sg in sigs:
        sg.receivers = [who[1]]
    what = "the master's CTOs" if cto else "the slave's RES / ERR / EV / SERV and DTOs"
    return Message(
        frame_id, f"xcp_{direction}_node{node}", 8, sigs, senders=[who[0]], comment=f"XCP on CAN: {what}, node {node}"
    )


def _xcp_note(name: str, data: bytes) -> str:
    """What an XCP frame is, for the decoded log."""
    from .xcp_host import ERRORS

    if not data:
        return ""
    pid = data[0]
    if name.startswith("xcp_cto"):
        return f"  => XCP {_xcp_commands().get(pid, f'command 0x{pid:02X}')}"
    if pid == 0xFE and len(data) > 1:
        return f"  => XCP {ERRORS.get(data[1], f'error 0x{data[1]:02X}')}"
    if pid in XCP_SLAVE_PIDS:
        return f"  => XCP {XCP_SLAVE_PIDS[pid]}"
    return f"  => XCP DTO of ODT {pid & 0x7F}" + (" (overload: DTOs lost before it)" if pid & 0x80 else "")


def database(nodes: tuple[int, ...] = (PROTO.node_default,)) -> Database:
    """The DBC of the boards ``nodes``: every frame they send or receive (the bench protocol's and XCP on CAN's)."""
    msgs = [message(d, n) for n in nodes for d in ("request", "response")]
    msgs += [xcp_message(d, n) for n in nodes for d in ("cto", "slave")]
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
            if m.name.startswith("xcp_"):
                lines.append(line + _xcp_note(m.name, data))
                continue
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
