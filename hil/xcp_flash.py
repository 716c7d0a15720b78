"""Flashing the board with XCP's PGM commands (pyxcp, unmodified: ``Master.programStart`` /
``programClear`` / ``program`` / ``programNext`` / ``programVerify`` / ``programReset``) on the
board's slave, whose PGM is a mapping onto its block bootloader (``dsp_c/include/mc_xcp.h``,
"PGM"): the flash operations are the bootloader's own, so banks, read-back, CRC-32 and commit
are those of :mod:`hil.flash`.

Flow: PROGRAM_START (refused while a motion runs; it names MAX_CTO_PGM and MAX_BS_PGM) ->
GET_PGM_PROCESSOR_INFO and GET_SECTOR_INFO of every sector (the sector to program is the one
the slave gives a clear / program sequence, the bank that does not run) -> SET_MTA to its start,
PROGRAM_CLEAR of the image file's bytes -> SET_MTA, PROGRAM of the image file (header + payload,
:mod:`hil.image`) in master block mode (MAX_BS_PGM packets a block) when the slave has it ->
PROGRAM_VERIFY mode 1 with the payload's CRC-32 -> PROGRAM_RESET (the commit, then the board's
reset into the new bank).  A refusal raises :class:`~hil.xcp_host.XcpRefused` with the slave's
code; a lost answer :class:`~hil.xcp_host.XcpTimeout`.  The outcome (``xb.outcome``) counts the
commands that change the board: "xcp program" (CLEAR and PROGRAM) and "xcp program_reset".
"""

from __future__ import annotations

from .flash import FlashError, FlashResult, _as_image
from .xcp_host import XcpBoard

#: GET_SECTOR_INFO's sequence number of a sector not to be programmed (the bank that runs)
SEQ_NONE = 0xFF
#: PROGRAM_VERIFY: mode 1 (the master's value), verification type "code area(s)"
VERIFY_VALUE, VERIFY_CODE = 1, 0x0002


def sectors(xb: XcpBoard) -> list[dict]:
    """The slave's sectors: ``index``, ``address``, ``length``, ``clear`` / ``program`` sequence
    numbers (GET_PGM_PROCESSOR_INFO, GET_SECTOR_INFO modes 0 and 1)."""
    xm = xb.xm
    info = xb._call("GET_PGM_PROCESSOR_INFO", xm.getPgmProcessorInfo)
    if not info.pgmProperties.absoluteMode:
        raise FlashError("the board's PGM has no absolute access mode")
    out = []
    for k in range(info.maxSector):
        s0 = xb._call("GET_SECTOR_INFO", xm.getSectorInfo, 0, k)
        s1 = xb._call("GET_SECTOR_INFO", xm.getSectorInfo, 1, k)
        out.append(
            {
                "index": k,
                "address": s0.sectorInfo,
                "length": s1.sectorInfo,
                "clear": s0.clearSequenceNumber,
                "program": s0.programSequenceNumber,
            }
        )
    return out


def flash_xcp(xb: XcpBoard, img, progress=None, commit: bool = True) -> FlashResult:
    """Program ``img`` (an :class:`~hil.image.Image`, its bytes or a path) through the XCP session
    ``xb`` (see the module doc).  ``progress(done, total)`` in blocks; ``commit`` False: verified,
    no PROGRAM_RESET (nothing committed).  ``FlashResult.bank`` is the sector (bank) programmed."""
    import time

    img = _as_image(img)
    data = img.pack()
    res, xm = FlashResult(), xb.xm
    t0 = time.monotonic()
    start = xb._call("PROGRAM_START", xm.programStart)
    per = start.maxCtoPgm - 2  # a PROGRAM's data bytes
    block = per * start.maxBsPgm if start.commModePgm.masterBlockMode and start.maxBsPgm >= 2 else per
    block = min(block, 255 // per * per)  # PROGRAM's count is a byte
    free = [s for s in sectors(xb) if s["clear"] != SEQ_NONE]
    if not free:
        raise FlashError("the board names no sector to program (GET_SECTOR_INFO)")
    sec = free[0]
    if len(data) > sec["length"]:
        raise FlashError(f"{img} is {len(data)} bytes, sector {sec['index']} holds {sec['length']}")
    res.bank, res.blocks_total = sec["index"], -(-len(data) // block)
    counts = xb.outcome.setdefault("xcp program", [0, 0])

    def acting(what: str, fn, *args, inside_block: bool = False):
        try:
            r = xb._call(what, fn, *args, inside_block=inside_block)
        except Exception:
            counts[1] += 1
            raise
        counts[0] += 1
        return r

    xb._call("SET_MTA", xm.setMta, sec["address"])
    acting("PROGRAM_CLEAR", xm.programClear, 0, len(data))
    xb._call("SET_MTA", xm.setMta, sec["address"])
    for off in range(0, len(data), block):
        chunk = data[off : off + block]
        first = chunk[:per]
        acting("PROGRAM", xm.program, first, len(chunk), len(chunk) <= per)
        for k in range(per, len(chunk), per):  # the block's rest: answered at its last packet
            rest = chunk[k:]
            acting("PROGRAM_NEXT", xm.programNext, rest[:per], len(rest), len(rest) <= per, inside_block=True)
        res.blocks_sent += 1
        res.bytes_sent += len(chunk)
        if progress:
            progress(res.blocks_sent, res.blocks_total)
    xb._call("PROGRAM_VERIFY", xm.programVerify, VERIFY_VALUE, VERIFY_CODE, img.crc32)
    if commit:
        resets = xb.outcome.setdefault("xcp program_reset", [0, 0])
        try:
            xb._call("PROGRAM_RESET", xm.programReset)
        except Exception:
            resets[1] += 1
            raise
        resets[0] += 1
        xb.gone = True  # the board restarts: its slave is disconnected
    res.seconds = time.monotonic() - t0
    res.notes.append(
        f"XCP PGM: sector {sec['index']} (bank {'AB'[sec['index']]}) at 0x{sec['address']:08X}, "
        f"{len(data)} bytes in blocks of {block}"
    )
    return res
