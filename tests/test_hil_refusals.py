"""A refused request changes nothing: every command of hil/protocol.toml, each request field
set to the boundary values of its type and of the board's documented limits and beyond
them, plus bad lengths, sent to an EmulatedBoard (the firmware C, in-process, over its
RS485 byte path) in several states; after every refusal (any error status, or a frame the
board drops) the board's observable state must be byte-identical to before.

Observable state, each compared with ``==``:

- the parameter table and the running coefficient set, the outer-loop state
  (``mc_fw_loop_state``), motion and references (``status``);
- the capture: ``capture_status`` (state, channel list, length, pre-trigger, decimation,
  trigger time, CRC-32), the captured bytes read back with ``capture_read`` (and their CRC-32)
  when done, and the raw bytes of the firmware's capture configuration and RAM ring;
- the flash array, the bootloader session (``flash_status``, ``flash_bitmap``, the running
  image of ``identify``, the raw ``mc_boot_t``).

Allowed to move on a refusal, because they count events: the log, the link counters and the
reply cache, and ``flash_errors``, by one, on a ``block_crc`` / ``flash_failed`` refusal.

The raw views come from the firmware's own struct layout: offsets read by gcc from mc_fw.h /
mc_boot.h (offsetof), so the test follows the header.  Between cases the board is put back
into its state by copying its memory and flash back (time is frozen: nothing runs between
requests), and the first put-back is checked to reproduce the state exactly.
"""

from __future__ import annotations

import ctypes
import itertools
import struct
import subprocess
import time

import pytest

from firmware_model.build import build_hash32, load_params
from firmware_model.verify import gcc
from hil import protocol
from hil.emulator import EmulatedBoard

pytestmark = pytest.mark.gcc

PARAMS = load_params(None)
ERR = protocol.PROTO.errors
_BITS = {"u8": 8, "u16": 16, "u32": 32, "i32": 32, "i64": 64}
#: refusals that may count one flash error (the session's flash_errors), nothing else
_FLASH_ERROR_STATUSES = {ERR["block_crc"], ERR["flash_failed"]}

LAYOUT_C = r"""
#include <stddef.h>
#include <stdio.h>
#include "mc_fw.h"
int main(void)
{
    printf("%zu %zu %zu %zu %zu %zu %zu %zu %zu\n", offsetof(mc_fw_t, axis[0].param), offsetof(mc_fw_t, axis[0].motion),
           offsetof(mc_fw_t, cap_state), offsetof(mc_fw_t, ring), offsetof(mc_fw_t, log),
           offsetof(mc_fw_t, boot), sizeof(mc_boot_t), offsetof(mc_boot_t, errors),
           sizeof(((mc_boot_t *)0)->errors));
    return 0;
}
"""


@pytest.fixture(scope="module")
def layout(tmp_path_factory):
    src = tmp_path_factory.mktemp("layout") / "mc_fw_layout.c"
    src.write_text(LAYOUT_C)
    exe = gcc.build_exe([src], "mc_fw_layout")
    names = ("param", "motion", "cap_state", "ring", "log", "boot", "boot_size", "boot_errors", "errors_size")
    return dict(
        zip(names, map(int, subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()))
    )


# --- talking to the board in-process -----------------------------------------------------------


class Talk:
    """Requests into the board's RS485 receive path, answers out of its transmit buffer."""

    def __init__(self, board: EmulatedBoard):
        self.board = board
        self._seq = itertools.count()

    def next_seq(self) -> int:
        return 1 + next(self._seq) % 255  # seq 0 is the state builder's last request

    def raw(self, cmd_id: int, payload: bytes, seq: int | None = None) -> protocol.Response | None:
        seq = self.next_seq() if seq is None else seq
        body = bytes([self.board.node, seq, cmd_id]) + payload
        self.board.rx_uart(protocol.cobs_encode(body + protocol.crc16(body).to_bytes(2, "big")))
        pkts = protocol.CobsDecoder().feed(self.board.take_uart())
        if len(body) + 2 > protocol.PROTO.max_packet:
            assert pkts == [], "an over-long frame must be dropped unanswered"
            return None
        assert len(pkts) == 1, f"one answer per intact request, got {len(pkts)}"
        rsp = protocol.parse_response(pkts[0])
        assert (rsp.seq, rsp.cmd) == (seq, cmd_id)
        return rsp

    def __call__(self, name: str, seq: int | None = None, **fields) -> dict:
        c = protocol.PROTO.command(name)
        rsp = self.raw(c.id, c.request.pack(fields), seq)
        assert rsp.status == ERR["ok"], f"{name}: {protocol.PROTO.error_name(rsp.status)}"
        return c.response.unpack(rsp.payload)


def _raw_bytes(addr: int, n: int) -> bytes:
    return ctypes.string_at(addr, n)


def observe(board: EmulatedBoard, talk: Talk, lay: dict) -> dict[str, bytes]:
    """The board's observable state, as named byte strings."""
    lib, h = board.lib, board.h
    fw = _raw_bytes(h.value, lay["boot"] + ctypes.sizeof(ctypes.c_void_p))
    v = {
        "parameter table + coefficients (raw)": fw[lay["param"] : lay["motion"]],
        "motion, references, loops (raw)": fw[lay["motion"] : lay["cap_state"]],
        "capture configuration/state (raw)": fw[lay["cap_state"] : lay["ring"]],
        "capture ring (raw)": fw[lay["ring"] : lay["log"]],
        "parameter table": struct.pack(f"<{len(PARAMS.coefs)}q", *board.params_table()),
        "flash array": bytes(board.flash),
    }
    words = (ctypes.c_int64 * 512)()
    n = lib.mc_fw_emu_loop_state(h, words, 512)
    v["loop state"] = bytes(words)[: 8 * n]
    st = talk("status")
    v["motion (status)"] = repr(
        [st[k] for k in ("motion", "controller", "capture_state", "theta", "omega", "iq_ref")]
    ).encode()
    cs = talk("capture_status")
    v["capture_status"] = repr(sorted(cs.items())).encode()
    if cs["state"] == 3:
        data, off = b"", 0
        while off < cs["n_bytes"]:
            r = talk("capture_read", offset=off, max_len=480)
            assert r["data"], "capture_read made no progress"
            data += r["data"]
            off += len(r["data"])
        assert protocol.crc32(data) == cs["crc32"]
        v["captured bytes"] = data
        v["capture CRC-32"] = cs["crc32"].to_bytes(4, "little")
    fs = talk("flash_status")
    v["flash_errors"] = fs.pop("flash_errors").to_bytes(4, "little")
    v["flash_status"] = repr(sorted(fs.items())).encode()
    bits, first = b"", 0
    while first < fs["n_blocks"]:
        r = talk("flash_bitmap", first=first)
        bits += r["bits"]
        first += 8 * len(r["bits"])
    v["flash_bitmap"] = bits
    ident = talk("identify")
    v["running image (identify)"] = repr([ident[k] for k in ident if k.startswith("image_")]).encode()
    bp = ctypes.c_void_p.from_buffer_copy(fw[lay["boot"] : lay["boot"] + ctypes.sizeof(ctypes.c_void_p)]).value
    boot = bytearray(_raw_bytes(bp, lay["boot_size"]))
    e0 = lay["boot_errors"]
    boot[e0 : e0 + lay["errors_size"]] = bytes(lay["errors_size"])  # compared as flash_errors above
    v["boot session (raw mc_boot_t)"] = bytes(boot)
    return v


# --- board states ------------------------------------------------------------------------------

OMEGA_100RPM = round(100.0 / PARAMS.spec["base"]["speed_rpm"] * 2 ** PARAMS.signals["omega"].fmt.f)
IMG_V1 = bytes((7 * k + 3) & 0xFF for k in range(2000))
IMG_V2 = bytes((13 * k + 1) & 0xFF for k in range(1500))  # 12 blocks, the last one short


def _begin(talk: Talk, payload: bytes, version: int) -> dict:
    return talk("flash_begin", target=1, version=version, length=len(payload), crc32=protocol.crc32(payload))


def _write_blocks(talk: Talk, payload: bytes, blocks) -> None:
    for k in blocks:
        d = payload[128 * k : 128 * (k + 1)]
        talk("flash_write", offset=128 * k, block_crc16=protocol.crc16(d), data=d)


@pytest.fixture(scope="module")
def flash_v1():
    """A flash array with image v1 committed in bank A (every state boots it)."""
    board = EmulatedBoard(PARAMS)
    talk = Talk(board)
    b = _begin(talk, IMG_V1, 0x000100)
    _write_blocks(talk, IMG_V1, range(b["n_blocks"]))
    talk("flash_verify")
    talk("flash_commit", crc32=protocol.crc32(IMG_V1))
    return bytes(board.flash)


def _move(board, talk, n=200):
    """Spin the rotor up and let it coast: the captured signals vary."""
    talk("motion_start", mode=1, controller=0, target=OMEGA_100RPM)
    board.run(n)
    talk("motion_stop")


def _arm(talk, **kw):
    a = {
        "trig_channel": 2,
        "edge": 0,
        "decimation": 1,
        "pre_trigger": 8,
        "length": 64,
        "level": 0,
        "channels": bytes([2, 3, 4]),
    }
    talk("capture_arm", **{**a, **kw})


def st_idle(board, talk):
    pass


def st_capture_armed(board, talk):
    _move(board, talk)
    _arm(talk, level=1 << 40)  # a level the coasting rotor never reaches: stays armed
    board.run(30)


def st_capture_running(board, talk):
    _move(board, talk)
    _arm(talk, edge=3, pre_trigger=0, length=400, channels=bytes([0, 2, 4, 5]))
    board.run(100)


def st_capture_done(board, talk):
    _move(board, talk)
    _arm(talk, edge=3, pre_trigger=0, length=64)
    board.run(80)


def st_motion_running(board, talk):
    talk("motion_start", mode=0, controller=1, target=1 << 20)
    board.run(50)


def st_flash_session(board, talk):
    _begin(talk, IMG_V2, 0x000200)
    _write_blocks(talk, IMG_V2, range(6))


def st_flash_verified(board, talk):
    b = _begin(talk, IMG_V2, 0x000200)
    _write_blocks(talk, IMG_V2, range(b["n_blocks"]))
    talk("flash_verify")


def st_flash_verified_then_corrupted(board, talk):
    """Verified, then one staged bit decays (1 -> 0): a later verify or commit must refuse it
    and leave the session as it is."""
    st_flash_verified(board, talk)
    stage = talk("flash_status")["bank"]
    addr = stage * (4096 + talk("flash_status")["bank_bytes"]) + 4096 + 700
    assert board.flash[addr] & 0x04
    board.flash[addr] &= ~0x04 & 0xFF


STATES = {
    "idle": (st_idle, lambda s: s["capture_state"] == 0 and s["motion"] == 0 and s["fstate"] == 0),
    "capture armed": (st_capture_armed, lambda s: s["capture_state"] == 1),
    "capture running": (st_capture_running, lambda s: s["capture_state"] == 2),
    "capture done with data": (st_capture_done, lambda s: s["capture_state"] == 3),
    "motion running": (st_motion_running, lambda s: s["motion"] == 1),
    "flash session open": (st_flash_session, lambda s: s["fstate"] == 1 and 0 < s["n_done"] < s["n_blocks"]),
    "flash verified": (st_flash_verified, lambda s: s["fstate"] == 2),
    "flash verified, staged byte decayed": (st_flash_verified_then_corrupted, lambda s: s["fstate"] == 2),
}


# --- the cases, from the protocol definition ---------------------------------------------------


def _type_values(typ: str) -> set[int]:
    b = _BITS[typ]
    if typ.startswith("u"):
        top = (1 << b) - 1
        return {0, 1, 2, 3, 4, 7, 8, top, top - 1, (1 << (b - 1)) - 1, 1 << (b - 1), (1 << (b - 1)) + 1}
    lo, hi = -(1 << (b - 1)), (1 << (b - 1)) - 1
    return {lo, lo + 1, -2, -1, 0, 1, 2, 3, 4, hi - 1, hi}


def _fits(typ: str, v: int) -> bool:
    b = _BITS[typ]
    return 0 <= v < 1 << b if typ.startswith("u") else -(1 << (b - 1)) <= v < 1 << (b - 1)


def board_limits(talk: Talk) -> set[int]:
    """The documented limits the board reports or the protocol and spec fix: each, one below
    and one above become field values."""
    ident, fs, cs = talk("identify"), talk("flash_status"), talk("capture_status")
    pos, om = PARAMS.signals["position"].fmt, PARAMS.signals["omega"].fmt
    lim = {
        ident["n_params"],
        ident["n_channels"],
        ident["ring_words"],
        ident["max_packet"],
        protocol.PROTO.max_payload_request,
        protocol.PROTO.reset_key,
        fs["block_size"],
        fs["bank_bytes"],
        fs["length"],
        fs["n_blocks"],
        fs["block_size"] * fs["n_blocks"],
        fs["crc32"],
        fs["version"],
        cs["length"],
        cs["n_bytes"],
        ident["ring_words"] // max(cs["n_channels"], 1),
        build_hash32(PARAMS),
        pos.min_code,
        pos.max_code,
        -om.max_code,
        om.max_code,
        om.min_code,
    }
    return {x + d for x in lim for d in (-1, 0, 1)}


def base_requests(name: str, talk: Talk, board: EmulatedBoard) -> list[dict]:
    """Requests the board would accept in this state where it can (the starting points that
    each case changes in one place); the fields not named are 0."""
    if name == "motion_start":  # both modes: the target is checked against its mode's format
        return [{"mode": 1, "controller": 0, "target": OMEGA_100RPM}, {"mode": 0, "controller": 2, "target": 1 << 20}]
    return [_base_request(name, talk, board)]


def _base_request(name: str, talk: Talk, board: EmulatedBoard) -> dict:
    fs = talk("flash_status")
    if name == "reset":
        return {"key": protocol.PROTO.reset_key}
    if name == "param_read":
        return {"first": 0, "count": len(PARAMS.coefs)}
    if name == "param_write":
        codes = board.params_table()
        return {"build_hash32": build_hash32(PARAMS), "first": 0, "count": len(codes), "codes": codes}
    if name == "capture_arm":  # channels unlike every state's capture: an overwrite shows
        return {
            "trig_channel": 2,
            "edge": 0,
            "decimation": 1,
            "pre_trigger": 8,
            "length": 64,
            "level": 0,
            "channels": bytes([5, 6, 4, 1]),
        }
    if name == "capture_read":
        return {"offset": 0, "max_len": 64}
    if name == "flash_begin":
        if fs["state"]:
            return {"target": 1, "version": fs["version"], "length": fs["length"], "crc32": fs["crc32"]}
        return {"target": 1, "version": 0x000200, "length": len(IMG_V2), "crc32": protocol.crc32(IMG_V2)}
    if name == "flash_write":
        if fs["state"] and fs["n_done"] < fs["n_blocks"]:
            k = fs["n_done"]  # blocks are written in order by the state builders
        else:
            k = 0
        d = IMG_V2[128 * k : 128 * (k + 1)]
        return {"offset": 128 * k, "block_crc16": protocol.crc16(d), "data": d}
    if name == "flash_commit":
        return {"crc32": fs["crc32"]}
    return {}


def cases(c: protocol.Command, base: dict, limits: set[int]):
    """(description, payload) of every case of command c: each fixed field through its
    values, each tail element through its values, the tail's length, the fixed part cut
    short, bytes beyond the end."""
    lay = c.request
    payload = lay.pack(base)
    yield "as is", payload  # refused in some states (not_ready, busy, verify_failed)
    for name, typ in lay.fields:
        vals = _type_values(typ) | {x for x in limits if _fits(typ, x)}
        vals |= {base.get(name, 0) + d for d in (-1, 1) if _fits(typ, base.get(name, 0) + d)}
        for val in sorted(vals - {base.get(name, 0)}):
            yield f"{name}={val}", lay.pack({**base, name: val})
    room = protocol.PROTO.max_payload_request - lay.size
    if lay.tail:
        tname, ttyp = lay.tail
        tail = list(base.get(tname, b""))
        esize = _BITS[ttyp] // 8
        fmts = [c_.fmt for c_ in PARAMS.coefs.values()]

        def elem_vals(k):
            if ttyp == "u8":  # channel ids, block bytes
                return _type_values("u8") | {x for x in limits if _fits("u8", x)}
            f = fmts[base.get("first", 0) + k]  # a parameter code: the ends of its format, and beyond
            return _type_values(ttyp) | {f.min_code - 1, f.min_code, f.max_code, f.max_code + 1}

        for k in sorted({0, len(tail) // 2, len(tail) - 1} if ttyp == "u8" else range(len(tail))):
            if k < 0:
                continue
            for val in sorted(elem_vals(k) - {tail[k]}):
                if _fits(ttyp, val):
                    t = tail[:k] + [val] + tail[k + 1 :]
                    yield f"{tname}[{k}]={val}", lay.pack({**base, tname: bytes(t) if ttyp == "u8" else t})
        fill = tail[0] if tail else 0
        for m in sorted(
            {
                0,
                1,
                len(tail) - 1,
                len(tail) + 1,
                len(protocol.PROTO.channels),
                len(protocol.PROTO.channels) + 1,
                room // esize,
            }
            - {len(tail)}
        ):
            if m < 0 or m * esize > room:
                continue
            t = (tail + [fill] * m)[:m]
            yield f"len({tname})={m}", lay.pack({**base, tname: bytes(t) if ttyp == "u8" else t})
        if esize > 1:
            for extra in range(1, esize):
                yield f"{tname} + {extra} stray bytes", payload + bytes(extra)
    else:
        for extra in sorted({1, 8, room}):
            yield f"{extra} bytes beyond the fields", payload + b"\x01" * extra
    for n in range(lay.size):
        yield f"cut to {n} of {lay.size} fixed bytes", payload[:n]
    yield "over-long packet (dropped)", payload + b"\x00" * (protocol.PROTO.max_payload_request + 1 - len(payload))


# --- the property ------------------------------------------------------------------------------


def _diff(before: dict, after: dict) -> list[str]:
    return [k for k in before.keys() | after.keys() if before.get(k) != after.get(k)]


@pytest.mark.slow
def test_refusals_change_nothing(layout, flash_v1, capsys):
    t0 = time.monotonic()
    known = {c.id for c in protocol.PROTO.commands.values()}
    totals = {"cases": 0, "refused": 0, "dropped": 0}
    per_cmd: dict[str, int] = {}
    failures = []
    for state, (build, check) in STATES.items():
        board = EmulatedBoard(PARAMS, flash=bytearray(flash_v1))
        talk = Talk(board)
        build(board, talk)
        st, fs = talk("status"), talk("flash_status")
        assert check({**st, "fstate": fs["state"], "n_done": fs["n_done"], "n_blocks": fs["n_blocks"]}), state
        assert talk("identify")["image_crc32"] == protocol.crc32(IMG_V1)
        talk("status", seq=0)  # the reply cache holds seq 0 at every put-back: no case uses it
        mem = _raw_bytes(board.h.value, board.lib.mc_fw_emu_sizeof())
        flash = bytes(board.flash)

        def restore(board=board, mem=mem, flash=flash):
            ctypes.memmove(board.h.value, mem, len(mem))
            ctypes.memmove(ctypes.addressof(board.flash), flash, len(flash))

        ref = observe(board, talk, layout)
        restore()
        assert observe(board, talk, layout) == ref  # the put-back reproduces the state
        limits = board_limits(talk)
        all_cases = []
        for c in protocol.PROTO.commands.values():
            restore()
            seen = set()
            for base in base_requests(c.name, talk, board):
                for d, p in cases(c, base, limits):
                    if p not in seen:
                        seen.add(p)
                        all_cases.append((c.name, c.id, d, p))
        all_cases += [(f"id {i:#04x}", i, "unknown command", b"") for i in range(0x80) if i not in known]
        for name, cid, desc, payload in all_cases:
            restore()
            rsp = talk.raw(cid, payload)
            totals["cases"] += 1
            if rsp is not None and rsp.status == ERR["ok"]:
                continue
            totals["refused" if rsp is not None else "dropped"] += 1
            per_cmd[name] = per_cmd.get(name, 0) + 1
            after = observe(board, talk, layout)
            bad = _diff(ref, after)
            if rsp is not None and rsp.status in _FLASH_ERROR_STATUSES and "flash_errors" in bad:
                e0, e1 = (int.from_bytes(x["flash_errors"], "little") for x in (ref, after))
                if e1 == e0 + 1:
                    bad.remove("flash_errors")
            if bad:
                why = protocol.PROTO.error_name(rsp.status) if rsp is not None else "dropped"
                failures.append((state, name, desc, why, tuple(sorted(bad))))
    dt = time.monotonic() - t0
    with capsys.disabled():
        print(
            f"\n[refusals] {len(STATES)} states, {totals['cases']} requests, {totals['refused']} refused, "
            f"{totals['dropped']} dropped unanswered, {len(failures)} changed the board, {dt:.1f} s"
        )
    groups: dict[tuple, list[str]] = {}
    for state, name, desc, why, bad in failures:
        groups.setdefault((state, name, why, bad), []).append(desc)
    assert not failures, f"{len(failures)} refusals changed the board:\n" + "\n".join(
        f"[{s}] {n} -> {w}: changed {list(b)} ({len(d)} cases, e.g. {', '.join(d[:3])})"
        for (s, n, w, b), d in groups.items()
    )
    # every command of the protocol was refused somewhere, and in bulk
    assert set(per_cmd) >= set(protocol.PROTO.commands), set(protocol.PROTO.commands) - set(per_cmd)
    assert totals["refused"] > 5000
