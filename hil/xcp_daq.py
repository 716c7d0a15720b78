"""XCP DAQ from the master's side, for the board's slave (``dsp_c/src/mc_xcp.c``; on CAN and on SxI the
same 8-byte packets):
lay int64 codes into ODT entries, configure one dynamic DAQ list through a pyxcp ``Master``'s
commands, and read the list's samples back from its DTOs.

pyxcp's own DAQ processor (``pyxcp.daq_stim.DaqOnlinePolicy``) packs whole objects into ODTs and
knows no DTO CTR field: an int64 code (8 bytes) does not fit an ODT of classical CAN (7 bytes after
the PID), so with it a code is measured as two 4-byte halves.  Here a code's bytes may run on into
the next ODT: the slave samples every ODT of a list in the same step (its event's consistency is
EVENT), so the bytes of one sample belong together.

DTO layout (absolute ODT numbers): ``PID`` (the list's FIRST_PID + relative ODT; its MSB set on
the first DTO after lost ones), then in the first ODT the DTO CTR (mode :data:`DTO_CTR`) and the
4-byte timestamp in us (mode :data:`TIMESTAMP`), then the entries' bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

from .protocol import PROTO

#: SET_DAQ_LIST_MODE bits
DTO_CTR, TIMESTAMP = 0x08, 0x10
#: the MSB of a DTO's PID: DTOs were lost before it
PID_OVERLOAD = 0x80
#: classical CAN: bytes of a DTO, bytes of a code, of the timestamp
MAX_DTO, CODE_BYTES, TIMESTAMP_BYTES = 8, 8, 4


#: XCP on SxI's frame (the A2L's XCP_ON_SxI, pyxcp's ``header_format`` / ``tail_format``) as the
#: board's transport layer frames it (``mc_xcp_sxi_*`` in ``dsp_c/include/mc_xcp.h``): LEN and CTR
#: of 2 bytes each -- LEN's high byte 0 is what tells an SxI frame from a COBS frame of the bench
#: protocol on the same link -- and a 16-bit sum of the frame's words
SXI_HEADER, SXI_CHECKSUM = "HEADER_LEN_CTR_WORD", "CHECKSUM_WORD"


def pyxcp_sxi_config(port: str) -> dict:
    """pyxcp's configuration of XCP on SxI to the board's RS485 link on serial ``port`` (a device, a
    pty): the line rate of ``[xcp]`` in ``hil/protocol.toml``, 8N1, the frame of :data:`SXI_HEADER`
    and :data:`SXI_CHECKSUM`."""
    sxi = {"port": port, "bitrate": PROTO.xcp["sxi_baudrate"], "header_format": SXI_HEADER, "tail_format": SXI_CHECKSUM}
    return {"Transport": {"SxI": sxi}}


def pyxcp_can_config(interface: str, channel: str, node: int | None = None) -> dict:
    """pyxcp's configuration (``create_application_from_config``) of XCP on CAN with the board at
    ``node`` (default: the protocol's): python-can ``interface`` and ``channel``, the CAN ids of
    ``[xcp]`` in ``hil/protocol.toml``."""
    x, n = PROTO.xcp, PROTO.node_default if node is None else node
    can_ids = {"can_id_master": x["can_id_master_base"] + n, "can_id_slave": x["can_id_slave_base"] + n}
    return {"Transport": {"CAN": {"interface": interface, "channel": channel, **can_ids}}}


def first_odt_room(mode: int) -> int:
    """Data bytes of a list's first ODT in ``mode``: a DTO less its PID, counter and timestamp."""
    return MAX_DTO - 1 - (1 if mode & DTO_CTR else 0) - (TIMESTAMP_BYTES if mode & TIMESTAMP else 0)


def odt_entries(addresses: list[int], mode: int, sizes: list[int] | None = None) -> list[list[tuple[int, int]]]:
    """ODT entries ``(address, size)`` carrying the bytes of each value at ``addresses`` in order
    (``sizes`` bytes each, default the 8 of a code), ODT after ODT (the first with
    :func:`first_odt_room` bytes, the others 7)."""
    odts: list[list[tuple[int, int]]] = [[]]
    free = first_odt_room(mode)
    for a, size in zip(addresses, sizes or [CODE_BYTES] * len(addresses)):
        off = 0
        while off < size:
            if free == 0:
                odts.append([])
                free = MAX_DTO - 1
            n = min(free, size - off)
            odts[-1].append((a + off, n))
            off, free = off + n, free - n
    return odts


def configure(xm, odts: list[list[tuple[int, int]]], mode: int, event: int = 0, prescaler: int = 1) -> int:
    """One DAQ list of these ODT entries on ``event``, selected for START_STOP_SYNCH (FREE_DAQ,
    ALLOC_DAQ, ALLOC_ODT, ALLOC_ODT_ENTRY, SET_DAQ_PTR + WRITE_DAQ, SET_DAQ_LIST_MODE,
    START_STOP_DAQ_LIST select): returns its FIRST_PID."""
    xm.freeDaq()
    xm.allocDaq(1)
    xm.allocOdt(0, len(odts))
    for j, entries in enumerate(odts):
        xm.allocOdtEntry(0, j, len(entries))
    for j, entries in enumerate(odts):
        xm.setDaqPtr(0, j, 0)
        for a, n in entries:
            xm.writeDaq(0xFF, n, 0, a)
    xm.setDaqListMode(mode, 0, event, prescaler, 0)
    return int(xm.startStopDaqList(0x02, 0).firstPid)


@dataclass(frozen=True)
class Sample:
    """One sample of the list: its counter (None without DTO_CTR), timestamp in us (None without
    TIMESTAMP), the codes, and whether its first DTO carried the overload flag."""

    ctr: int | None
    t_us: int | None
    codes: list[int]
    overload: bool


def decode(
    dtos: list[bytes],
    first_pid: int,
    n_odts: int,
    mode: int,
    n_codes: int,
    sizes: list[tuple[int, bool]] | None = None,
) -> list[Sample]:
    """The samples in ``dtos`` (the list's DTOs in order, whole samples: ``n_odts`` each) of
    ``n_codes`` values of (bytes, signed) ``sizes`` (default int64 codes); raises ValueError on a
    DTO out of its place (a lost one)."""
    sizes = sizes or [(CODE_BYTES, True)] * n_codes
    offs = [sum(n for n, _ in sizes[:i]) for i in range(n_codes)]
    if len(dtos) % n_odts:
        raise ValueError(f"{len(dtos)} DTOs are not whole samples of {n_odts}")
    out = []
    for j in range(0, len(dtos), n_odts):
        frames = dtos[j : j + n_odts]
        pids = [d[0] & ~PID_OVERLOAD & 0xFF for d in frames]
        if pids != list(range(first_pid, first_pid + n_odts)):
            raise ValueError(f"DTOs {j}..: PIDs {pids}, not {first_pid}..{first_pid + n_odts - 1}")
        head = frames[0]
        p = 1
        ctr = t_us = None
        if mode & DTO_CTR:
            ctr, p = head[p], p + 1
        if mode & TIMESTAMP:
            t_us, p = int.from_bytes(head[p : p + TIMESTAMP_BYTES], "little"), p + TIMESTAMP_BYTES
        data = head[p:] + b"".join(d[1:] for d in frames[1:])
        codes = [int.from_bytes(data[o : o + n], "little", signed=signed) for o, (n, signed) in zip(offs, sizes)]
        out.append(Sample(ctr, t_us, codes, bool(head[0] & PID_OVERLOAD)))
    return out


@dataclass
class Assembly:
    """The samples a list's DTO stream yields, and what was left out (:func:`assemble`): DTOs
    dropped as copies, DTOs of no whole sample (a DTO of theirs lost, or out of order), and whole
    samples not taken because a loss next to them leaves it open which samples their DTOs are of."""

    samples: list[Sample]
    copies: int = 0
    dropped: int = 0
    unconfirmed: int = 0


def assemble(
    dtos: list[bytes],
    first_pid: int,
    n_odts: int,
    mode: int,
    sizes: list[tuple[int, bool]],
    prescaler: int = 1,
    ctrs: list[int] | None = None,
    sent: int | None = None,
) -> Assembly:
    """The list's samples from its DTOs as received, on a link that may lose, copy, delay or
    reorder them (``mode`` with :data:`DTO_CTR`).  A DTO equal to the one before it is a copy
    (the first ODT carries the DTO CTR, so two DTOs of a list are never alike) and is dropped.  A
    sample is ``n_odts`` DTOs with the list's PIDs in order; its ODTs after the first carry no
    counter, so after a lost first ODT the next sample's later ODTs could complete a sample whose
    own were lost: a sample is taken only when that cannot be -- its frames' transport counters
    (``ctrs``: XCP on SxI's CTR) are consecutive, or the DTO after it is the next sample's first
    ODT with the DTO CTR on by ``prescaler``, or nothing was lost (``sent``, the slave's count of
    DTOs sent, equals the DTOs received less the copies), or the list has one ODT."""
    out = Assembly([])
    keep: list[bytes] = []
    kctr: list[int | None] = []
    for j, d in enumerate(dtos):
        c = None if ctrs is None else ctrs[j]
        if keep and d == keep[-1] and (c is None or c == kctr[-1]):
            out.copies += 1
            continue
        keep.append(d)
        kctr.append(c)
    none_lost = sent is not None and sent == len(keep)
    pid = lambda d: d[0] & ~PID_OVERLOAD & 0xFF  # noqa: E731
    want = list(range(first_pid, first_pid + n_odts))
    k = 0
    while k < len(keep):
        group = keep[k : k + n_odts]
        if len(group) < n_odts or [pid(d) for d in group] != want:
            out.dropped, k = out.dropped + 1, k + 1
            continue
        (s,) = decode(group, first_pid, n_odts, mode, len(sizes), sizes)
        nxt = keep[k + n_odts] if k + n_odts < len(keep) else None
        sure = n_odts == 1 or none_lost
        if not sure and ctrs is not None:
            cs = kctr[k : k + n_odts]
            sure = all((b - a) % 0x10000 == 1 for a, b in zip(cs, cs[1:]))  # type: ignore[operator]
        if not sure and nxt is not None and pid(nxt) == first_pid and s.ctr is not None:
            sure = nxt[1] == (s.ctr + prescaler) % 256
        if sure:
            out.samples.append(s)
        else:
            out.unconfirmed += 1
        k += n_odts
    return out
