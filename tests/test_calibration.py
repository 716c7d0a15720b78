"""The calibration ecosystem's files: the A2L of ``hilkit a2l`` (hil/a2l.py), checked by the real
a2ltool, its addresses against the gcc-built image read a second way (nm + offsetof); traces and
board captures as MF4 (asammdf) and ``hilkit compare`` reading them."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import cantools
import numpy as np
import pytest

from firmware_model.build import identity, load_params
from firmware_model.cli.hilkit import main
from firmware_model.sim.firmware import (
    BOARD_SYMBOL,
    EPK_SYMBOL,
    XCP_SOURCES,
    board_a2l_name,
    board_epk,
    board_image,
    loop_state_names,
    loop_state_signals,
)
from firmware_model.sim.trace import Trace
from firmware_model.spec.schema import default_spec_path
from firmware_model.verify import gcc
from hil import a2l, dbc, protocol, xcp_daq
from hil.protocol import Layout

_OBJ = re.compile(
    r"/begin (CHARACTERISTIC|MEASUREMENT) (\S+) .*?(?:VALUE (0x[0-9A-Fa-f]+)|ECU_ADDRESS (0x[0-9A-Fa-f]+))"
    r".*?SYMBOL_LINK \"([^\"]+)\" 0.*?/end \1",
    re.S,
)
_CM = re.compile(r"/begin COMPU_METHOD (\S+) \"[^\"]*\" LINEAR \"[^\"]*\" (\"[^\"]*\") COEFFS_LINEAR (\S+) 0 /end")


def _objects(text: str) -> dict[str, tuple[str, int, str]]:
    """name -> (kind, address, symbol link) of every CHARACTERISTIC and MEASUREMENT."""
    out = {}
    for kind, name, value, ecu, link in _OBJ.findall(text):
        out[name] = (kind, int(value or ecu, 16), link)
    return out


def _offsets(links: list[str], tmp: Path) -> dict[str, int]:
    """Each link's byte offset in mc_fw_t, from gcc's own offsetof (not from DWARF)."""
    src = tmp / "offsets.c"
    body = "\n".join(
        f'    printf("%s %lu\\n", "{ln}", (unsigned long)offsetof(mc_fw_t, {ln.split(".", 1)[1]}));' for ln in links
    )
    src.write_text(
        f'#include <stddef.h>\n#include <stdio.h>\n#include "mc_fw.h"\nint main(void)\n{{\n{body}\n    return 0;\n}}\n'
    )
    exe = gcc.build_exe([src], "a2l_offsets")
    lines = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.splitlines()
    return {ln: int(off) for ln, off in (x.split() for x in lines)}


def _nm_address(elf: Path, symbol: str) -> int:
    for line in subprocess.run(["nm", str(elf)], capture_output=True, text=True, check=True).stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2] == symbol:
            return int(parts[0], 16)
    raise AssertionError(f"{symbol} not in nm {elf}")


@pytest.mark.gcc
def test_a2l_passes_a2ltool_strict_and_every_address_is_the_elf_symbols(tmp_path, capsys):
    out = tmp_path / "board.a2l"
    assert main(["a2l", "--out", str(out)]) == 0
    assert "No problems found" in capsys.readouterr().out
    assert "No problems found" in a2l.check(out)  # the file on disk, once more
    text = out.read_text()
    objs = _objects(text)
    params = load_params(None)
    # every parameter-table entry, every loop-state word and the slave's DAQ counters, nothing else
    assert [n for n, o in objs.items() if o[0] == "CHARACTERISTIC"] == list(params.coefs)
    assert [n for n, o in objs.items() if o[0] == "MEASUREMENT"] == [n for n, _ in loop_state_signals(params)] + [
        "xcp_daq_dtos",
        "xcp_daq_overloads",
    ]
    elf = board_image(params)
    base = _nm_address(elf, BOARD_SYMBOL)
    offsets = _offsets([o[2] for o in objs.values()], tmp_path)
    wrong = {
        n: (hex(addr), hex(base + offsets[link])) for n, (_, addr, link) in objs.items() if addr != base + offsets[link]
    }
    assert not wrong, wrong
    assert all(addr != 0 for _, addr, _ in objs.values())
    # the table in its order: param[k] at 8 k bytes from param[0]
    addrs = [objs[n][1] for n in params.coefs]
    assert addrs == [addrs[0] + 8 * k for k in range(len(addrs))]
    # MOD_PAR: the build's EPK (version of mc_fw.h, build hash32) at the image's mc_fw_epk, whose
    # bytes there are that text (NUL-terminated)
    epk, addr_epk = a2l.mod_par_epk(text)
    version = ".".join(
        re.search(rf"#define MC_FW_VERSION_{k} (\d+)u", (gcc.INCLUDE / "mc_fw.h").read_text()).group(1)
        for k in ("MAJOR", "MINOR", "PATCH")
    )
    assert epk == board_epk(params) == f"hilkit mc_fw {version} build {identity.build_hash32(params):08x}"
    assert addr_epk == _nm_address(elf, EPK_SYMBOL) != 0
    assert a2l.elf_bytes(elf, addr_epk, len(epk) + 1) == epk.encode() + b"\0"
    # then the A2L's name (its MODULE: GET_ID type 1) and the event names (its EVENTs'), the same
    # version and hash, each NUL-terminated: the slave's identification strings (mc_xcp.h)
    assert a2l.module_name(text) == board_a2l_name(params) == f"mc_fw_{version}_{identity.build_hash32(params):08x}"
    ids = b"".join(t.encode() + b"\0" for t in (epk, a2l.module_name(text), *a2l.event_channels(text).values()))
    assert a2l.elf_bytes(elf, addr_epk, len(ids)) == ids


def test_a2l_conversions_are_the_formats():
    params = load_params(None)
    text = a2l.render(params)
    cms = {name: (unit, float(a)) for name, unit, a in _CM.findall(text)}
    for o in a2l.characteristics(params) + a2l.measurements(params):
        if o.fmt is None:
            assert o.compu_method == "IDENTICAL"
            continue
        unit, a = cms[o.compu_method]
        assert a == 2.0**-o.fmt.f, o.name
        assert unit == f'"{o.unit}"'
    c = params.coefs["cur_limit"]
    assert f"CM_cur_limit {c.fmt.min_code * 2.0**-c.fmt.f!r} {c.fmt.max_code * 2.0**-c.fmt.f!r}" in text
    # the slave's name (GET_DAQ_EVENT_INFO), 100 us; up to the slave's MC_XCP_DAQ_LISTS lists; no
    # event of the current loop (in the FPGA)
    assert '"velocity loop" "vel_loop" 0 DAQ 4 100 3 0' in text
    assert text.count("/begin EVENT") == 1


def test_a_changed_format_changes_the_compu_method(tmp_path):
    src = default_spec_path().read_text()
    old = "cur_limit      = { sif = [0, 1, 30] }"
    assert old in src
    spec = tmp_path / "narrow.toml"
    spec.write_text(src.replace(old, "cur_limit      = { sif = [0, 1, 24] }"))
    base, narrow = a2l.render(load_params(None)), a2l.render(load_params(spec))
    cm = lambda text: re.search(r"/begin COMPU_METHOD CM_cur_limit .*?/end COMPU_METHOD", text).group(0)  # noqa: E731
    assert "COEFFS_LINEAR 9.313225746154785e-10 0" in cm(base)  # 2**-30
    assert "COEFFS_LINEAR 5.960464477539063e-08 0" in cm(narrow)  # 2**-24
    assert cm(base) != cm(narrow)
    diff = {ln for ln in narrow.splitlines()} ^ {ln for ln in base.splitlines()}
    names = (board_a2l_name(load_params(None)), board_a2l_name(load_params(spec)))  # the build's A2L name
    assert all("cur_limit" in ln or "sha256" in ln or "build" in ln or any(n in ln for n in names) for ln in diff), diff


@pytest.mark.gcc
@pytest.mark.parametrize(
    "case, named",
    [
        ("spec_missing", "missing.toml"),
        ("out_below_file", "--out"),
        ("out_folder", "--out"),
        ("elf_missing", "--elf"),
        ("elf_folder", "--elf"),
        ("elf_not_elf", "--elf"),
        ("elf_no_dwarf", "--elf"),
        ("elf_other_build", "--elf"),
    ],
)
def test_a2l_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, case, named):
    work = tmp_path / "work"
    work.mkdir()
    (tmp_path / "a_file").write_text("x")
    out = work / "board.a2l"
    args = ["a2l", "--out", str(out)]
    if case == "spec_missing":
        args += ["--spec", str(tmp_path / "missing.toml")]
    elif case == "out_below_file":
        args[2] = str(tmp_path / "a_file" / "x.a2l")
    elif case == "out_folder":
        args[2] = str(work)
    elif case == "elf_missing":
        args += ["--elf", str(tmp_path / "no.elf")]
    elif case == "elf_folder":
        args += ["--elf", str(tmp_path)]
    elif case == "elf_not_elf":
        args += ["--elf", str(tmp_path / "a_file")]
    elif case == "elf_no_dwarf":  # an ELF, but stripped: a2ltool finds no DWARF
        stripped = tmp_path / "stripped"
        shutil.copy(board_image(load_params(None)), stripped)
        subprocess.run(["strip", "--strip-debug", str(stripped)], check=True)
        args += ["--elf", str(stripped)]
    elif case == "elf_other_build":
        # a format is fixed by the build: the default spec's image is of another; given as --elf,
        # its EPK is not the spec's (without --elf the spec's own image is built)
        spec = tmp_path / "other.toml"
        spec.write_text(
            default_spec_path()
            .read_text()
            .replace("cur_limit      = { sif = [0, 1, 30] }", "cur_limit      = { sif = [0, 1, 24] }")
        )
        args += ["--spec", str(spec), "--elf", str(board_image(load_params(None)))]
    rc = main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and named in err[0], err
    assert list(work.iterdir()) == []


# --- MF4 (asammdf) -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def board_session():
    """A triggered velocity-step capture of the emulated board (the firmware C) over CAN: the
    capture as a trace (every channel in its unit and as its code, ``capture_to_trace``) and
    every frame of the session as a listener on the bus saw it, (id, data)."""
    import can

    from hil.emulator import BoardThread, CanLink, EmulatedBoard
    from hil.host import Board, capture_to_trace
    from hil.transport import open_transport

    params = load_params(None)
    chan = f"calibration_{os.getpid()}"
    board = EmulatedBoard(params)
    with can.Bus(interface="virtual", channel=chan) as sniffer:
        with BoardThread(board, [CanLink("virtual", chan)], speed=2.0):
            with Board(open_transport(f"can:virtual:{chan}"), timeout=0.2, retries=3) as host:
                w = params.signals["omega"].fmt
                rpm = lambda v: round(v / params.spec["base"]["speed_rpm"] * 2**w.f)  # noqa: E731
                host.identify()
                host.read_params()
                chans = ["theta", "omega", "omega_ref", "iq_ref", "eso_z2", "sat"]
                host.arm(chans, trigger="omega", level_code=rpm(50.0), edge="rising", pre_trigger=100, length=600)
                time.sleep(0.1)
                host.start("velocity", rpm(300.0))
                cap = host.read_capture(host.wait_capture(timeout=5.0))
                host.stop()
        frames = []
        while (msg := sniffer.recv(timeout=0.05)) is not None:
            frames.append((msg.arbitration_id, bytes(msg.data)))
    return capture_to_trace(cap, params, {"link": "can:virtual"}), frames


@pytest.fixture(scope="module")
def board_capture(board_session):
    return board_session[0]


def _same(a: Trace, b: Trace) -> None:
    assert a.names == b.names and a.units == b.units and a.meta == b.meta
    assert np.array_equal(a.t, b.t) and a.t.dtype == b.t.dtype
    for n in a.names:
        assert a[n].dtype == b[n].dtype and a[n].shape == b[n].shape, n
        assert np.array_equal(a[n], b[n]), n


@pytest.mark.gcc
def test_a_board_capture_round_trips_through_mf4(board_capture, tmp_path):
    from asammdf import MDF

    tr = board_capture
    assert tr["omega"][-1] > 100 and tr["omega_code"].dtype == np.int64  # the plant turned
    path = tr.save(tmp_path / "capture.mf4")
    _same(Trace.load(path), tr)  # values ==, dtypes, units and metadata kept
    # what another MDF reader sees: the codes raw (int64) and, converted, code * 2**-F
    mdf = MDF(path)
    f = load_params(None).signals["omega"].fmt.f
    raw, phys = mdf.get("omega_code", raw=True), mdf.get("omega_code")
    assert raw.samples.dtype == np.int64 and np.array_equal(raw.samples, tr["omega_code"])
    assert np.array_equal(phys.samples, tr["omega_code"] * 2.0**-f)
    assert mdf.get("omega").unit == "rpm" and mdf.get("omega").conversion is None
    mdf.close()


@pytest.mark.gcc
def test_compare_of_an_mf4_and_an_npz_of_the_same_capture_is_zero(board_capture, tmp_path, capsys):
    a, b = board_capture.save(tmp_path / "a.mf4"), board_capture.save(tmp_path / "b.npz")
    assert main(["compare", str(a), str(b), "--out", str(tmp_path / "report"), "--delay", "0"]) == 0
    cmp = json.loads((tmp_path / "report" / "compare.json").read_text())
    assert set(cmp["signals"]) >= {"omega", "omega_ref", "iq_ref", "theta", "eso_z2", "omega_code"}
    assert all(m["max_abs_err"] == 0.0 and m["rms_err"] == 0.0 for m in cmp["signals"].values()), cmp["signals"]


def test_a_batch_trace_round_trips_through_mf4(tmp_path):
    t = np.arange(500) * 1e-4
    rng = np.random.default_rng(3)
    tr = Trace(
        t,
        {"omega": rng.normal(size=(500, 3)), "iq_ref_code": rng.integers(-(2**40), 2**40, size=500), "e_hist[0]": t},
        {"omega": "rpm", "iq_ref_code": "code (1,1,30)"},  # e_hist[0] without a unit entry
        {"batch": 3, "drives": [0, 1, 2]},
    )
    _same(Trace.load(tr.save(tmp_path / "batch.mf4")), tr)


@pytest.mark.parametrize("content", [b"", b"MDF     garbage" * 20, bytes(range(256))])
def test_compare_refuses_an_unreadable_mf4_in_one_line(tmp_path, capsys, content):
    bad, good = tmp_path / "bad.mf4", tmp_path / "good.npz"
    bad.write_bytes(content)
    Trace(np.arange(10) * 1e-3, {"omega": np.zeros(10)}, {"omega": "rpm"}).save(good)
    assert main(["compare", str(bad), str(good), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.mf4" in err[0], err
    assert not (tmp_path / "r").exists()


# --- DBC (cantools) ----------------------------------------------------------------------


def _sample(layout: Layout, k: int) -> dict:
    """Values of every field of ``layout`` (distinct, in range), a tail of k elements."""
    vals: dict = {}
    for j, (name, typ) in enumerate(layout.fields):
        bits = {"u8": 8, "u16": 16, "u32": 32, "i32": 31, "i64": 63}[typ]
        vals[name] = (0x9E3779B97F4A7C15 * (j + 1) + k) % (1 << bits)
    if layout.tail:
        name, typ = layout.tail
        vals[name] = (
            bytes((7 * i + k) & 0xFF for i in range(k)) if typ == "u8" else [(-1) ** i * 12345 * i for i in range(k)]
        )
    return vals


def _packets():
    """(direction, id, packet) of every command's request and answer, short and segmented."""
    node = protocol.PROTO.node_default
    req_id, rsp_id = protocol.PROTO.can_request_base + node, protocol.PROTO.can_response_base + node
    for c in protocol.PROTO.commands.values():
        for k in (0, 3, 40):  # tails: none, a few, many (first + consecutive frames)
            if k and not (c.request.tail or c.response.tail):
                continue
            yield "request", req_id, protocol.build_request(node, 17 + k, c.name, c.request.pack(_sample(c.request, k)))
            yield (
                "response",
                rsp_id,
                protocol.build_response(node, 17 + k, c.id, 0, c.response.pack(_sample(c.response, k))),
            )
        yield "response", rsp_id, protocol.build_response(node, 99, c.id, protocol.PROTO.errors["busy"])


def _dbc_read(db, direction: str, frame_id: int, frames: list[bytes]) -> bytes:
    """The packet as the DBC reads its frames (each also encoded back to its bytes)."""
    out = b""
    for f in frames:
        dec = db.decode_message(frame_id, f, decode_choices=False, allow_truncated=True)
        assert dec["pci"] == f[0] >> 4
        # the bytes a short frame lacks (the protocol does not pad) encode as 0
        zeros = {s.name: 0 for s in db.get_message_by_frame_id(frame_id).signals}
        enc = db.encode_message(frame_id, {**zeros, **dec}, strict=False)
        assert enc[: len(f)] == f and set(enc[len(f) :]) <= {0}
        out += dbc.packet_bytes(dec, direction)
    return out


def test_every_frame_decodes_through_the_dbc_as_through_the_protocol(tmp_path):
    db = cantools.database.load_file(str(dbc.write(tmp_path / "board.dbc")))
    n = 0
    for direction, frame_id, packet in _packets():
        frames = protocol.can_segment(packet)
        re_ = protocol.CanReassembler()
        assert [re_.feed(f) for f in frames][-1] == packet
        assert _dbc_read(db, direction, frame_id, frames) == packet  # the DBC's bytes == the packet
        first = db.decode_message(frame_id, frames[0], allow_truncated=True)
        pre = "sf_" if len(frames) == 1 else "ff_"
        if direction == "request":
            node, seq, cmd, _ = protocol.parse_request(packet)
            assert str(first[pre + "cmd"]) == protocol.PROTO.command(cmd).name
        else:
            r = protocol.parse_response(packet)
            node, seq = r.node, r.seq
            assert str(first[pre + "cmd"]) == protocol.PROTO.command(r.cmd).name
            assert str(first[pre + "status"]) == protocol.PROTO.error_name(r.status)
        assert (first[pre + "node"], first[pre + "seq"]) == (node, seq)
        if len(frames) > 1:
            assert first["ff_length"] == len(packet)
        n += len(frames)
    assert n > 100


@pytest.mark.gcc
def test_the_bus_of_a_board_session_decodes_through_the_dbc(board_session, tmp_path, capsys):
    _, frames = board_session
    out = tmp_path / "board.dbc"
    assert main(["dbc", "--out", str(out)]) == 0 and "0x601" in capsys.readouterr().out
    db = cantools.database.load_file(str(out))
    streams: dict[int, tuple[str, list[bytes]]] = {}
    packets = {"request": 0, "response": 0}
    names = set()
    for frame_id, data in frames:
        direction = db.get_message_by_frame_id(frame_id).name.split("_")[1]
        frs = streams.setdefault(frame_id, (direction, []))[1]
        frs.append(data)
        pkt = protocol.CanReassembler()
        got = [pkt.feed(f) for f in frs][-1]
        if got is not None:  # a whole packet: the DBC's reading of its frames is the same bytes
            assert _dbc_read(db, direction, frame_id, frs) == got
            cmd = protocol.parse_request(got)[2] if direction == "request" else protocol.parse_response(got).cmd
            names.add(protocol.PROTO.command(cmd).name)
            packets[direction] += 1
            frs.clear()
    assert all(not f for _, f in streams.values())  # every frame belonged to a whole packet
    assert packets["request"] == packets["response"] > 10
    assert {"identify", "param_read", "capture_arm", "motion_start", "capture_read", "motion_stop"} <= names


# --- XCP slave (dsp_c/src/mc_xcp.c) ------------------------------------------------------


@pytest.mark.gcc
def test_the_xcp_command_parser_survives_a_million_random_and_mutated_packets():
    exe = gcc.build_exe([gcc.HOST / "mc_xcp_fuzz.c", *XCP_SOURCES], "mc_xcp_fuzz", sanitize=True)
    for seed in (1, 2):
        r = subprocess.run([str(exe), "1000000", str(seed)], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0 and not r.stderr, r.stderr[-2000:]
        counts = dict(zip(*[iter(r.stdout.split())] * 2))
        assert int(counts["packets"]) == 1_000_000
        # every kind of answer happened, many uploads were checked byte for byte, many staged
        # DOWNLOADs reached the write callback (only ever with whole words of the range)
        assert int(counts["positive"]) > 100_000 and int(counts["errors"]) > 100_000 and int(counts["uploads"]) > 8_000
        assert int(counts["writes"]) > 10_000
        # GET_ID answered (always naming the identification), its bytes uploaded and checked
        assert int(counts["ids"]) > 5_000 and int(counts["id_uploads"]) > 1_000
        # the names (GET_ID of the A2L's name, GET_DAQ_EVENT_INFO) answered with their strings
        assert int(counts["names"]) > 1_000
        # DAQ: configuration commands accepted, DTOs of running lists checked against their
        # configuration, DTOs refused by the transmitter counted as overloads
        assert int(counts["daq_ok"]) > 50_000 and int(counts["dtos"]) > 20_000 and int(counts["overloads"]) > 2_000
        # XCP on SxI: the packets' frames round-tripped, every changed byte past LEN caught
        assert int(counts["sxi_frames"]) > 800_000 and int(counts["sxi_caught"]) > 80_000
        # the same SxI frame twice (its CTR and bytes): answered alike, never executed again
        assert int(counts["copies"]) > 50_000
        # PGM: its commands answered positively, and whole scripts (start, clear, the image by
        # PROGRAM, verify, reset) whose image then runs; no erase or program outside the bank
        # that does not run (the harness fails on one)
        assert int(counts["pgm_ok"]) > 2_000 and int(counts["flashed"]) > 20


def _xcp_channel(tmp_path: Path) -> str:
    """The python-can ``virtual`` channel of :func:`_xcp_board` (a sniffer joins it by name)."""
    return f"xcp_{os.getpid()}_{tmp_path.name}"


#: the transports pyxcp reaches the board's slave on: python-can ``virtual``, SxI on a real pty
XCP_TRANSPORTS = ("can", "sxi")


@contextlib.contextmanager
def _xcp_board(tmp_path: Path, speed: float = 1.0, policy_for=None, transport: str = "can"):
    """The emulated board (the firmware C) at the A2L's addresses on a python-can ``virtual`` bus
    (and, ``transport`` "sxi", its RS485 link on a pty), pyxcp, unmodified, as the XCP master (its
    own ``interface = "virtual"`` configuration, or its SxI transport through pyserial on the pty
    with the A2L's XCP_ON_SxI frame) and the bench protocol's host beside it on CAN: yields
    (params, elf, A2L text, xcp master, host, board).  ``speed`` 0: the board's time stands still
    (its links are served) and the test steps it; ``policy_for``: pyxcp's frame policy (a DAQ
    decoder) made from the A2L's text."""
    import logging

    from pyxcp.config import create_application_from_config
    from pyxcp.master import Master

    from firmware_model.sim.firmware import board_symbol_address
    from hil.emulator import BoardThread, CanLink, EmulatedBoard, PtyLink
    from hil.host import Board
    from hil.transport import open_transport

    params = load_params(None)
    elf = board_image(params)
    out = tmp_path / "board.a2l"
    a2l.write(params, out, elf)
    chan, node = _xcp_channel(tmp_path), protocol.PROTO.node_default
    board = EmulatedBoard(params, xcp_base=board_symbol_address(elf), xcp_epk=board_symbol_address(elf, EPK_SYMBOL))
    links: list = [CanLink("virtual", chan)]
    if transport == "sxi":
        pty, path = PtyLink.open_pty()
        links.append(pty)
        config = xcp_daq.pyxcp_sxi_config(path)
    else:
        config = xcp_daq.pyxcp_can_config("virtual", chan, node)
    app = create_application_from_config(config, log_level=logging.WARNING)
    with BoardThread(board, links, speed=speed):
        with (
            Master(transport, config=app, policy=policy_for(out.read_text()) if policy_for else None) as xm,
            Board(open_transport(f"can:virtual:{chan}"), timeout=0.2, retries=3) as host,
        ):
            yield params, elf, out.read_text(), xm, host, board


def _read_table(xm, params, addr: dict[str, int]) -> list[int]:
    """Every CHARACTERISTIC by SHORT_UPLOAD at its A2L address (an int64 is 8 bytes: 7 + 1 in
    classical CAN's 8-byte CTOs)."""
    return [
        int.from_bytes(
            bytes(xm.shortUpload(7, addr[name])) + bytes(xm.shortUpload(1, addr[name] + 7)), "little", signed=True
        )
        for name in params.coefs
    ]


@pytest.mark.gcc
@pytest.mark.parametrize("transport", XCP_TRANSPORTS)
def test_pyxcp_reads_the_parameter_table_by_a2l_address_from_the_emulated_board(tmp_path, transport):
    """pyxcp, unmodified, as the master over python-can ``virtual`` and over SxI: CONNECT, GET_STATUS, every
    CHARACTERISTIC of the A2L read by SHORT_UPLOAD (and SET_MTA + UPLOAD) at its A2L address, equal
    to the board's table, also after the bench protocol wrote a changed set; a MEASUREMENT
    (omega_ref) during a step."""
    from pyxcp.master.errorhandler import SystemExit as XcpFatal

    from firmware_model.sim.firmware import board_symbol_address

    with _xcp_board(tmp_path, transport=transport) as (params, elf, text, xm, host, board):
        addr = {n: a for n, (kind, a, _) in _objects(text).items() if kind == "CHARACTERISTIC"}
        read_table = lambda xm: _read_table(xm, params, addr)  # noqa: E731
        res = xm.connect()
        assert (res.maxCto, res.maxDto) == (8, 8)
        assert res.resource.calpag is True  # calibration: DOWNLOAD into param[]
        assert res.commModeBasic.optional is True  # GET_COMM_MODE_INFO has more: block mode
        assert xm.getStatus().resourceProtectionStatus.calpag is False  # nothing locked
        assert read_table(xm) == board.params_table() == [c.code for c in params.coefs.values()]
        xm.setMta(addr["pos_kp"])
        assert int.from_bytes(bytes(xm.upload(7)) + bytes(xm.upload(1)), "little") == params.coefs["pos_kp"].code
        changed = [c.code - (1 if c.runtime and c.code > 0 else 0) for c in params.coefs.values()]
        assert host.write_params(changed, identity.build_hash32(params)) == len(changed)
        assert read_table(xm) == board.params_table() == changed  # XCP sees the live table
        # outside the firmware instance: refused with ERR_ACCESS_DENIED (pyxcp's error handler
        # gives up on it: its own SystemExit, not the builtin)
        with pytest.raises(XcpFatal) as e:
            xm.shortUpload(4, board_symbol_address(elf) - 16)
        assert "ERR_ACCESS_DENIED" in str(e.value.error_code)
        assert read_table(xm) == changed  # and the session goes on
        # a MEASUREMENT at its A2L address: the velocity reference of a running step
        meas = {n: a for n, (kind, a, _) in _objects(text).items() if kind == "MEASUREMENT"}
        target = round(300.0 / params.spec["base"]["speed_rpm"] * 2 ** params.signals["omega"].fmt.f)
        host.start("velocity", target)
        word = bytes(xm.shortUpload(7, meas["omega_ref"])) + bytes(xm.shortUpload(1, meas["omega_ref"] + 7))
        host.stop()
        assert int.from_bytes(word, "little", signed=True) == target
        xm.disconnect()


# --- XCP DOWNLOAD: calibration of param[] through the parameter write's checks -------------------


@contextlib.contextmanager
def _raw_errors():
    """pyxcp without its error handler (which repeats or gives up by the ASAM table): a negative
    answer raises XcpResponseError with the slave's own code."""
    from pyxcp.master.errorhandler import disable_error_handling

    disable_error_handling(True)
    try:
        yield
    finally:
        disable_error_handling(False)


def _refusal(call) -> int:
    """The XCP error code of ``call()``'s negative answer (AssertionError if it was positive)."""
    from pyxcp.types import XcpResponseError

    with _raw_errors():
        try:
            call()
        except XcpResponseError as e:
            return int(e.get_error_code())
    raise AssertionError("answered positively")


def _download(xm, address: int, data: bytes) -> None:
    """SET_MTA + DOWNLOADs of at most MAX_CTO - 2 = 6 bytes each, as a calibration tool writes an
    object on classical CAN."""
    xm.setMta(address)
    for k in range(0, len(data), 6):
        xm.download(data[k : k + 6])


def _code_bytes(*codes: int) -> bytes:
    return b"".join(c.to_bytes(8, "little", signed=True) for c in codes)


ERR_OUT_OF_RANGE, ERR_WRITE_PROTECTED, ERR_ACCESS_DENIED = 0x22, 0x23, 0x24
ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE = 0x33


@pytest.fixture(params=XCP_TRANSPORTS)
def xcp_cal(tmp_path, request):
    """A connected pyxcp session on the emulated board, with the A2L's CHARACTERISTIC addresses and
    the address and size of the coefficient set ``coefs`` (gcc's offsetof, the board image's nm):
    (params, xm, host, board, addr, (coefs address, size))."""
    from firmware_model.sim.firmware import board_symbol_address

    with _xcp_board(tmp_path, transport=request.param) as (params, elf, text, xm, host, board):
        addr = {n: a for n, (kind, a, _) in _objects(text).items() if kind == "CHARACTERISTIC"}
        links = ["mc_fw_board.axis[0].coefs", "mc_fw_board.axis[0].motion"]
        off = _offsets(links, tmp_path)
        coefs = (board_symbol_address(elf) + off[links[0]], off[links[1]] - off[links[0]])
        res = xm.connect()
        assert res.resource.calpag is True
        yield params, xm, host, board, addr, coefs
        xm.disconnect()


def _window(xm, params, addr, coefs) -> bytes:
    """The bytes of param[] and of coefs as XCP reads them (SET_MTA + UPLOADs of 7)."""
    out = b""
    for start, size in ((addr[next(iter(params.coefs))], 8 * len(params.coefs)), coefs):
        xm.setMta(start)
        while size > 0:
            n = min(7, size)
            out += bytes(xm.upload(n))
            size -= n
    return out


def _log_names(host) -> list[tuple[str, int, int]]:
    return [(e["name"], e["arg16"], e["arg"]) for e in host.read_log() if e["name"].startswith("param_")]


@pytest.mark.gcc
def test_pyxcp_downloads_a_runtime_coefficient_and_the_bench_protocol_reads_it(xcp_cal):
    params, xm, host, board, addr, coefs = xcp_cal
    names = list(params.coefs)
    k = names.index("eso_l2_ts")
    old = params.coefs["eso_l2_ts"].code
    new = old + 1234
    assert new <= params.coefs["eso_l2_ts"].fmt.max_code
    before = _window(xm, params, addr, coefs)
    _download(xm, addr["eso_l2_ts"], _code_bytes(new))  # 6 + 2 bytes
    # read back by XCP, by the bench protocol and from the board's table: the same code
    got = int.from_bytes(
        bytes(xm.shortUpload(7, addr["eso_l2_ts"])) + bytes(xm.shortUpload(1, addr["eso_l2_ts"] + 7)),
        "little",
        signed=True,
    )
    assert got == new
    build, table = host.read_params()
    assert build == identity.build_hash32(params)
    expect = [c.code for c in params.coefs.values()]
    expect[k] = new
    assert table == board.params_table() == expect
    # applied to coefs through the same function as param_write: its field eso_l2_ts changed,
    # no other byte of param[] or coefs did
    after = _window(xm, params, addr, coefs)
    diff = [i for i in range(len(before)) if before[i] != after[i]]
    assert diff and all(8 * k <= i < 8 * k + 8 or i >= 8 * len(names) for i in diff), diff
    assert after[8 * len(names) :].count(_code_bytes(new)) == 1  # coefs holds the new code
    assert _log_names(host)[-1] == ("param_write", 1, k)
    # two neighbours in one write (6 + 6 + 4 bytes): applied together, one param_write entry
    i = names.index("pos_kp")
    assert names[i + 1] == "pos_ki_ts"
    kp, ki = params.coefs["pos_kp"].code + 5, params.coefs["pos_ki_ts"].code - 7
    _download(xm, addr["pos_kp"], _code_bytes(kp, ki))
    expect[i : i + 2] = [kp, ki]
    assert host.read_params()[1] == _read_table(xm, params, addr) == expect
    assert _log_names(host)[-1] == ("param_write", 2, i)
    _download(xm, addr["eso_l2_ts"], _code_bytes(old))
    expect[k] = old
    assert _read_table(xm, params, addr) == host.read_params()[1] == expect


@pytest.mark.gcc
def test_xcp_downloads_outside_the_runtime_table_are_refused_and_change_nothing(xcp_cal):
    from pyxcp.master.errorhandler import SystemExit as XcpFatal

    from firmware_model.sim.firmware import board_symbol_address

    params, xm, host, board, addr, coefs = xcp_cal
    names = list(params.coefs)
    before, log0 = _window(xm, params, addr, coefs), _log_names(host)
    base = addr[names[0]]
    # coefs (the running set: only through param[]) and a loop-state MEASUREMENT: write protected
    assert _refusal(lambda: _download(xm, coefs[0], b"\x00" * 6)) == ERR_WRITE_PROTECTED
    assert _refusal(lambda: _download(xm, base - 8, b"\x00" * 6)) == ERR_WRITE_PROTECTED
    # past the table's end: the last word's 6 + 6 bytes run out of it
    last = addr[names[-1]]
    xm.setMta(last)
    xm.download(b"\x01" * 6)
    assert _refusal(lambda: xm.download(b"\x01" * 6)) == ERR_WRITE_PROTECTED
    # outside the firmware instance: access denied; pyxcp's handler gives up on it (DISPLAY_ERROR)
    outside = board_symbol_address(board_image(params)) - 16
    assert _refusal(lambda: _download(xm, outside, b"\x00" * 6)) == ERR_ACCESS_DENIED
    with pytest.raises(XcpFatal) as e:
        _download(xm, outside, b"\x00" * 6)
    assert "ERR_ACCESS_DENIED" in str(e.value.error_code)
    # an FPGA entry (READ_ONLY in the A2L, fixed by the build): the whole code is refused
    assert not params.coefs["pwm_period"].runtime
    code = _code_bytes(params.coefs["pwm_period"].code + 1)
    assert _refusal(lambda: _download(xm, addr["pwm_period"], code)) == ERR_WRITE_PROTECTED
    # misaligned: a write that starts inside a word
    assert _refusal(lambda: _download(xm, addr["eso_l2_ts"] + 4, b"\x00" * 4)) == ERR_OUT_OF_RANGE
    assert _refusal(lambda: _download(xm, addr["eso_l2_ts"] + 1, _code_bytes(7))) == ERR_OUT_OF_RANGE
    # partial: 6 bytes of a word, then anything but its continuation drops them; the rest
    # alone is a write starting inside the word
    xm.setMta(addr["eso_l2_ts"])
    xm.download(b"\x11" * 6)
    assert _window(xm, params, addr, coefs) == before  # (SET_MTA + UPLOAD: the stage dropped)
    xm.setMta(addr["eso_l2_ts"] + 6)
    assert _refusal(lambda: xm.download(b"\x00\x00")) == ERR_OUT_OF_RANGE
    xm.setMta(addr["eso_l2_ts"])
    xm.download(b"\x11" * 6)
    xm.getStatus()
    assert _refusal(lambda: xm.download(b"\x00\x00")) == ERR_OUT_OF_RANGE
    # a DOWNLOAD longer than a CTO holds opens a block: not of whole words, or longer than
    # MAX_BS packets: refused at once
    with _raw_errors():
        from pyxcp.types import Command, XcpResponseError

        for count in (7, 12, 248):
            xm.setMta(addr["eso_l2_ts"])
            with pytest.raises(XcpResponseError) as r:
                xm.transport.request(Command.DOWNLOAD, count, 1, 2, 3, 4, 5, 6)
            assert int(r.value.get_error_code()) == ERR_OUT_OF_RANGE, count
    # nothing changed: no byte of param[] or coefs, no write logged
    assert _window(xm, params, addr, coefs) == before
    assert board.params_table() == host.read_params()[1] == [c.code for c in params.coefs.values()]
    assert _log_names(host) == log0


@pytest.mark.gcc
def test_xcp_download_of_an_out_of_format_code_is_refused_by_the_parameter_check(xcp_cal):
    params, xm, host, board, addr, coefs = xcp_cal
    names = list(params.coefs)
    before = _window(xm, params, addr, coefs)
    f = params.coefs["eso_l2_ts"].fmt
    for bad in (f.max_code + 1, f.min_code - 1):
        assert _refusal(lambda: _download(xm, addr["eso_l2_ts"], _code_bytes(bad))) == ERR_OUT_OF_RANGE
    # a two-word write with one bad code: neither applied (all or nothing)
    kp = params.coefs["pos_kp"].code + 1
    bad_ki = params.coefs["pos_ki_ts"].fmt.max_code + 1
    assert _refusal(lambda: _download(xm, addr["pos_kp"], _code_bytes(kp, bad_ki))) == ERR_OUT_OF_RANGE
    assert _window(xm, params, addr, coefs) == before
    assert host.read_params()[1] == [c.code for c in params.coefs.values()]
    # refused by the bench write's own check: its log entry, error range, the bad code's index
    rng = protocol.PROTO.errors["range"]
    assert _log_names(host) == [
        ("param_refused", rng, names.index("eso_l2_ts")),
        ("param_refused", rng, names.index("eso_l2_ts")),
        ("param_refused", rng, names.index("pos_ki_ts")),
    ]
    # the format's own limit is taken
    _download(xm, addr["eso_l2_ts"], _code_bytes(f.max_code))
    assert host.read_params()[1][names.index("eso_l2_ts")] == f.max_code


@pytest.mark.gcc
def test_xcp_download_while_a_motion_runs_is_refused(xcp_cal):
    params, xm, host, board, addr, coefs = xcp_cal
    k = list(params.coefs).index("eso_l2_ts")
    new = params.coefs["eso_l2_ts"].code + 99
    target = round(300.0 / params.spec["base"]["speed_rpm"] * 2 ** params.signals["omega"].fmt.f)
    host.start("velocity", target)
    try:
        before = _window(xm, params, addr, coefs)
        assert _refusal(lambda: _download(xm, addr["eso_l2_ts"], _code_bytes(new))) == (
            ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE
        )
        assert host.read_params()[1][k] == params.coefs["eso_l2_ts"].code
        assert _window(xm, params, addr, coefs) == before
        # refused by the bench write's own check (its busy entry; the hash logged is the board's own)
        h = identity.build_hash32(params)
        assert _log_names(host)[-1] == ("param_refused", protocol.PROTO.errors["busy"], h - (h >> 31 << 32))
    finally:
        host.stop()
    # stopped: the same write goes through
    _download(xm, addr["eso_l2_ts"], _code_bytes(new))
    assert host.read_params()[1][k] == new


def _runtime_run(params, n: int) -> int:
    """Index of the first of ``n`` neighbouring runtime coefficients of the table."""
    rt = [c.runtime for c in params.coefs.values()]
    return next(i for i in range(len(rt) - n + 1) if all(rt[i : i + n]))


def _drain(xm, settle_s: float = 0.05) -> list[bytes]:
    """The answers pyxcp holds that no request took (to blocks' refusals, to copies), removed."""
    time.sleep(settle_s)
    q = xm.transport.resQueue
    got = list(q)
    q.clear()
    return [bytes(a) for a in got]


@pytest.mark.gcc
def test_pyxcp_push_writes_in_master_block_mode_and_a_broken_block_changes_nothing(xcp_cal):
    """GET_COMM_MODE_INFO states master block mode (MAX_BS 40, MIN_ST 0); pyxcp's own push() then
    writes one code (DOWNLOAD 8 + its rest), three (DOWNLOAD 24 + DOWNLOAD_NEXT 18, 12, 6) and a
    block refused whole by the parameter check, past the table, over an FPGA entry, during a
    motion; a block with a lost or a copied DOWNLOAD_NEXT is ERR_SEQUENCE -- and no refused block
    changes a byte of param[] or coefs."""
    from pyxcp.types import Command, XcpResponseError

    params, xm, host, board, addr, coefs = xcp_cal
    names = list(params.coefs)
    info = xm.getCommModeInfo()
    assert info.commModeOptional.masterBlockMode is True and (info.maxBs, info.minSt) == (40, 0)
    i = _runtime_run(params, 3)
    base = [c.code for c in params.coefs.values()]
    one = base[i] + 3
    xm.push(addr[names[i]], 0, _code_bytes(one))
    expect = list(base)
    expect[i] = one
    assert board.params_table() == host.read_params()[1] == _read_table(xm, params, addr) == expect
    assert _log_names(host)[-1] == ("param_write", 1, i)
    three = [base[i + j] + 1 + j for j in range(3)]
    xm.push(addr[names[i]], 0, _code_bytes(*three))
    expect[i : i + 3] = three
    assert board.params_table() == _read_table(xm, params, addr) == expect
    assert _log_names(host)[-1] == ("param_write", 3, i)

    before, log0 = _window(xm, params, addr, coefs), _log_names(host)
    bad = params.coefs[names[i + 1]].fmt.max_code + 1
    with _raw_errors():
        # the parameter check refuses the block whole (all or nothing)
        with pytest.raises(XcpResponseError) as r:
            xm.push(addr[names[i]], 0, _code_bytes(three[0] + 1, bad, three[2] + 1))
        assert int(r.value.get_error_code()) == ERR_OUT_OF_RANGE
        # past the table's end, over an FPGA entry (READ_ONLY), outside the instance
        for start, count, code in (
            (addr[names[-1]], 16, ERR_WRITE_PROTECTED),
            (addr["pwm_period"], 8, ERR_WRITE_PROTECTED),
            (coefs[0], 24, ERR_WRITE_PROTECTED),
            (addr[names[0]] + 0x100000, 16, ERR_ACCESS_DENIED),
        ):
            with pytest.raises(XcpResponseError) as r:
                xm.push(start, 0, b"\x00" * count)
            assert int(r.value.get_error_code()) == code, start
            # the packets pyxcp sent on after a refused block start: no block, ERR_SEQUENCE each
            assert all(a == bytes([0xFE, ERR_SEQUENCE, 0]) for a in _drain(xm))
        # a DOWNLOAD_NEXT lost (the last comes with a count the slave does not expect), then one
        # copied (its count no longer the slave's, and the block gone for the packet after it)
        data = _code_bytes(three[0] + 7, three[1] + 7)
        for nexts in ([(4, data[12:16])], [(10, data[6:12]), (10, data[6:12]), (4, data[12:16])]):
            xm.setMta(addr[names[i]])
            xm.transport.block_request(Command.DOWNLOAD, 16, *data[:6])
            for count, part in nexts[:-1]:
                xm.transport.block_request(Command.DOWNLOAD_NEXT, count, *part)
            with pytest.raises(XcpResponseError) as r:
                xm.transport.request(Command.DOWNLOAD_NEXT, nexts[-1][0], *nexts[-1][1])
            assert int(r.value.get_error_code()) == ERR_SEQUENCE
            assert all(a[:2] == bytes([0xFE, ERR_SEQUENCE]) for a in _drain(xm))
        # a DOWNLOAD_NEXT without a block
        with pytest.raises(XcpResponseError) as r:
            xm.transport.request(Command.DOWNLOAD_NEXT, 2, 0, 0)
        assert int(r.value.get_error_code()) == ERR_SEQUENCE
    target = round(300.0 / params.spec["base"]["speed_rpm"] * 2 ** params.signals["omega"].fmt.f)
    host.start("velocity", target)
    try:
        with _raw_errors(), pytest.raises(XcpResponseError) as r:
            xm.push(addr[names[i]], 0, _code_bytes(*base[i : i + 3]))
        assert int(r.value.get_error_code()) == ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE
    finally:
        host.stop()
    assert _window(xm, params, addr, coefs) == before
    assert board.params_table() == host.read_params()[1] == expect
    assert [e[0] for e in _log_names(host)[len(log0) :]] == ["param_refused", "param_refused"]
    xm.push(addr[names[i]], 0, _code_bytes(*base[i : i + 3]))  # stopped: the block goes through
    assert board.params_table() == base


def _recording_sends(xm) -> list[bytes]:
    """Every frame pyxcp's transport sends from now on, as it went on the link (SxI frame or CAN
    payload), appended to the list returned."""
    sent: list[bytes] = []
    send = xm.transport.send

    def record(frame):
        sent.append(bytes(frame))
        send(frame)

    xm.transport.send = record
    return sent


@pytest.mark.gcc
def test_a_download_repeated_after_a_lost_answer_is_not_applied_twice(xcp_cal):
    """The standard's recovery after a DOWNLOAD whose answer was lost -- SYNCH, SET_MTA to that
    DOWNLOAD's address, the same DOWNLOAD -- on both transports: the repeat of the completing
    DOWNLOAD is answered positively and not applied again (one param_write, the code new); the
    same address with other bytes is ERR_OUT_OF_RANGE; a repeat of a non-completing one finds
    its stage dropped and applies nothing."""
    from pyxcp.types import Command

    params, xm, host, board, addr, coefs = xcp_cal
    names = list(params.coefs)
    k = names.index("eso_l2_ts")
    a = addr["eso_l2_ts"]
    new = params.coefs["eso_l2_ts"].code + 21
    data = _code_bytes(new)
    log0 = len(_log_names(host))
    xm.setMta(a)
    xm.download(data[:6])
    xm.transport.block_request(Command.DOWNLOAD, 2, *data[6:])  # sent; its answer never read
    assert _drain(xm) == [b"\xff"]  # (the answer the master lost)
    assert board.params_table()[k] == new
    xm.synch()
    xm.setMta(a + 6)
    xm.download(data[6:])  # the repeat: positive
    xm.synch()
    xm.setMta(a + 6)
    xm.download(data[6:])  # and a second (pyxcp's table repeats twice)
    assert _log_names(host)[log0:] == [("param_write", 1, k)]
    assert board.params_table()[k] == host.read_params()[1][k] == new
    # other bytes at that address are no repeat: a write cannot start inside a code
    xm.setMta(a + 6)
    assert _refusal(lambda: xm.download(b"\x01\x02")) == ERR_OUT_OF_RANGE
    # a lost answer of the first DOWNLOAD: the SYNCH drops its stage, the repeat of the rest is
    # refused, nothing applied; the master writes the code again
    before = board.params_table()
    xm.setMta(a)
    xm.transport.block_request(Command.DOWNLOAD, 6, *_code_bytes(new + 1)[:6])
    _drain(xm)
    xm.synch()
    xm.setMta(a + 6)
    assert _refusal(lambda: xm.download(_code_bytes(new + 1)[6:])) == ERR_OUT_OF_RANGE
    assert board.params_table() == before
    _download(xm, a, _code_bytes(params.coefs["eso_l2_ts"].code))
    assert board.params_table()[k] == params.coefs["eso_l2_ts"].code


@pytest.mark.gcc
@pytest.mark.parametrize("transport", XCP_TRANSPORTS)
def test_a_copied_download_frame_on_sxi_is_not_executed_on_can_it_leaves_the_code_old(tmp_path, transport):
    """The same frame twice through the real transport, as a link that repeats a frame delivers
    it (pyxcp's own bytes sent again).  SxI: the copy has the first's CTR, so the slave answers it
    again and does not execute it -- the 6 + 2 write of a code is applied once and right, a
    copied completing DOWNLOAD does not move the MTA.  CAN: nothing tells a copy from the next
    DOWNLOAD; a copy of the 6 bytes continues at the moved MTA and the code stays old though
    every DOWNLOAD was answered positively (never another value)."""

    with _xcp_board(tmp_path, transport=transport) as (params, elf, text, xm, host, board):
        addr = {n: a for n, (kind, a, _) in _objects(text).items() if kind == "CHARACTERISTIC"}
        names = list(params.coefs)
        k = names.index("eso_l2_ts")
        old, new = params.coefs["eso_l2_ts"].code, params.coefs["eso_l2_ts"].code + 5
        data = _code_bytes(new)
        xm.connect()
        log0 = len(_log_names(host))
        sent = _recording_sends(xm)
        xm.setMta(addr["eso_l2_ts"])
        xm.download(data[:6])
        xm.transport.send(sent[-1])  # the same DOWNLOAD frame again
        assert _drain(xm) == [b"\xff"]  # answered (SxI: from the record; CAN: executed)
        xm.download(data[6:])
        if transport == "sxi":
            assert board.params_table()[k] == host.read_params()[1][k] == new
            assert _log_names(host)[log0:] == [("param_write", 1, k)]
            xm.transport.send(sent[-1])  # the completing DOWNLOAD again: not applied, MTA kept
            assert _drain(xm) == [b"\xff"]
            assert bytes(xm.upload(1)) == _code_bytes(board.params_table()[k + 1])[:1]
            assert _log_names(host)[log0:] == [("param_write", 1, k)]
        else:
            assert board.params_table()[k] == host.read_params()[1][k] == old
            assert _log_names(host)[log0:] == []
        xm.disconnect()


# --- XCP DAQ: the velocity-loop event sampled by pyxcp, by the A2L's names ----------------------

#: loop-state words measured by DAQ: their A2L MEASUREMENT names
_DAQ_SIGNALS = ("omega", "iq_ref", "theta")
ERR_DAQ_ACTIVE, ERR_SEQUENCE, ERR_DAQ_CONFIG, ERR_MEMORY_OVERFLOW = 0x11, 0x29, 0x2A, 0x30


def _measurements(text: str) -> dict[str, int]:
    """The MEASUREMENTs' addresses as a master reads them from the A2L (hil.a2l), checked against
    this file's own reading."""
    addr = a2l.measurement_addresses(text)
    assert addr == {n: a for n, (kind, a, _) in _objects(text).items() if kind == "MEASUREMENT"}
    return addr


def _wait_for(cond, what: str, timeout_s: float = 10.0) -> None:
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.002)


def _velocity_target(params) -> int:
    return round(300.0 / params.spec["base"]["speed_rpm"] * 2 ** params.signals["omega"].fmt.f)


def _a2l_daq(text: str) -> dict:
    """The DAQ part of the A2L's IF_DATA XCP: DYNAMIC's fields, the timestamp, the EVENTs."""
    dyn = re.search(r"DYNAMIC (\d+) (\d+) (\d+) \S+ (\S+) (\S+) \S+ (\d+) (\S+)", text)
    ts = re.search(r"/begin TIMESTAMP_SUPPORTED (\S+) (\S+) (\S+) /end TIMESTAMP_SUPPORTED", text)
    events = re.findall(r'/begin EVENT "[^"]*" "[^"]*" (\d+) DAQ (\d+) (\d+) (\d+) (\d+)', text)
    assert dyn and ts and events
    return {
        "max_daq": int(dyn[1]),
        "max_event": int(dyn[2]),
        "address_extension": dyn[4],
        "id_field": dyn[5],
        "max_entry": int(dyn[6]),
        "overload": dyn[7],
        "ts": (int(ts[1], 0), ts[2], ts[3]),
        "events": [tuple(int(v) for v in e) for e in events],
    }


@pytest.mark.gcc
@pytest.mark.parametrize("transport", XCP_TRANSPORTS)
def test_pyxcp_daq_samples_every_velocity_loop_step_equal_to_the_firmware_state(tmp_path, monkeypatch, transport):
    """pyxcp's own DAQ (DaqOnlinePolicy: FREE/ALLOC_DAQ, ALLOC_ODT, ALLOC_ODT_ENTRY, SET_DAQ_PTR,
    WRITE_DAQ, SET_DAQ_LIST_MODE, START_STOP_DAQ_LIST, START_STOP_SYNCH) of omega, iq_ref and theta,
    their addresses from the A2L, during a velocity step of the emulated board, stepped by the test:
    every step's sample equals (==) the firmware's loop-state words after that step, its timestamp
    is the step's time (100 us apart: the A2L's event cycle), no DTO lost; the slave's DAQ
    processor, resolution and event answers are the A2L's, whose IF_DATA a2ltool parses."""
    from pyxcp.daq_stim import DaqList, DaqOnlinePolicy

    class Samples(DaqOnlinePolicy):
        def __init__(self, daq_lists):
            super().__init__(daq_lists)
            self.rows: list[tuple[int, int, list[int]]] = []

        def initialize(self):
            pass

        def finalize(self):
            pass

        def on_daq_list(self, daq_list, timestamp0, timestamp1, payload):
            self.rows.append((daq_list, timestamp1, list(payload)))

    def policy_for(text: str) -> Samples:
        # an int64 code is 8 bytes and an ODT on classical CAN carries 7 after its PID: pyxcp packs
        # whole objects, so each code is measured as its two 4-byte halves (little endian)
        meas = _measurements(text)
        halves = []
        for s in _DAQ_SIGNALS:
            halves += [(f"{s}.lo", meas[s], 0, "U32"), (f"{s}.hi", meas[s] + 4, 0, "I32")]
        lists = [DaqList("loop", 0, False, True, halves, 0, 1)]
        return Samples(lists)

    # pyxcp's DAQ processor reads its application's configuration, which parses sys.argv
    monkeypatch.setattr("sys.argv", ["pyxcp"])
    with _xcp_board(tmp_path, speed=0.0, policy_for=policy_for, transport=transport) as (
        params,
        elf,
        text,
        xm,
        host,
        board,
    ):
        policy = xm.transport.policy
        res = xm.connect()
        assert res.resource.daq is True and res.resource.calpag is True
        # the slave's DAQ as the A2L describes it
        daq = _a2l_daq(text)
        lim = a2l.xcp_limits()
        proc = xm.getDaqProcessorInfo()
        assert proc.daqProperties.daqConfigType == "DYNAMIC" and proc.minDaq == 0
        assert proc.daqProperties.overloadMsb is True and daq["overload"] == "OVERLOAD_INDICATION_PID"
        assert proc.daqProperties.prescalerSupported is True and proc.daqProperties.timestampSupported is True
        assert proc.maxEventChannel == daq["max_event"] == len(daq["events"]) == lim["DAQ_EVENTS"]
        id_field = proc.daqKeyByte.Identification_Field
        assert id_field == "IDF_ABS_ODT_NUMBER" and daq["id_field"] == "IDENTIFICATION_FIELD_TYPE_ABSOLUTE"
        assert proc.daqKeyByte.Address_Extension == "AE_SAME_FOR_ALL_DAQ" and daq["address_extension"] == (
            "ADDRESS_EXTENSION_DAQ"
        )
        resol = xm.getDaqResolutionInfo()
        assert resol.maxOdtEntrySizeDaq == daq["max_entry"] == lim["MAX_DTO"] - 1
        ts_mode = resol.timestampMode
        assert (resol.timestampTicks, ts_mode.size, ts_mode.unit) == (1, "S4", "DAQ_TIMESTAMP_UNIT_1US")
        assert daq["ts"] == (1, "SIZE_DWORD", "UNIT_1US") and resol.timestampMode.fixed is False
        ev = xm.getDaqEventInfo(0)
        a2l_ev = daq["events"][0]  # channel, MAX_DAQ_LIST, cycle, unit, priority
        assert (0, ev.maxDaqList, ev.eventChannelTimeCycle, int(ev.eventChannelTimeUnit), 0) == a2l_ev
        assert a2l_ev == (0, daq["max_daq"], 100, 3, 0) and daq["max_daq"] == lim["DAQ_LISTS"]
        assert ev.daqEventProperties.daq is True and ev.daqEventProperties.consistency == "CONSISTENCY_EVENTCHANNEL"
        # the DAQ clock: the board's time in us (standing still here), the timestamps' clock
        board.run(3)
        assert xm.getDaqClock().timestamp == board.t_us == board.k * 100
        # a2ltool parses every IF_DATA of the file by its A2ML (a block it cannot read is "not valid")
        a2l_path = tmp_path / "board.a2l"
        shown = a2l.run_a2ltool(str(a2l_path), "--show-xcp")
        assert "not valid" not in shown and "CAN id slave" in shown

        policy.setup()
        n_odts = len(policy.daq_lists[0].measurements_opt)
        assert n_odts == 7  # the timestamp's ODT (4 of its 7 bytes: no room for a half) + 6 halves
        host.start("velocity", _velocity_target(params))
        policy.start()
        names = loop_state_names(params)
        states = []
        for _ in range(40):  # 1000 periods, 25 at a time: 175 DTOs, within the board's CAN buffer
            for _ in range(25):
                board.run(1)
                states.append(board.loop_state())
            _wait_for(lambda: len(policy.rows) == len(states), "the DAQ samples")
        policy.stop()
        host.stop()
        headers = [h[0] for h in policy.daq_lists[0].headers]
        got = []
        for daq_list, _, payload in policy.rows:
            v = dict(zip(headers, payload))
            assert daq_list == 0
            got.append([v[f"{s}.lo"] | v[f"{s}.hi"] << 32 for s in _DAQ_SIGNALS])
        want = [[st[names.index(s)] for s in _DAQ_SIGNALS] for st in states]
        assert got == want
        omega = [w[0] for w in want]
        assert omega[0] < omega[-1] and len(set(omega)) > 100  # a motion, not a constant
        # timestamps one event cycle apart (pyxcp's decoder gives each in ns from the first sample's,
        # the 32-bit wrap unfolded; their absolute value, the board's us, is the next test's)
        assert [ts for _, ts, _ in policy.rows] == [i * 100 * 1000 for i in range(len(states))]
        assert board.xcp_daq_counts() == (n_odts * len(states), 0)
        assert xm.getStatus().sessionStatus.daqRunning is False
        xm.disconnect()


@pytest.mark.slow
@pytest.mark.gcc
def test_daq_counter_timestamps_and_overload_on_the_bus(tmp_path):
    """pyxcp's commands configure a list with the DTO CTR and the timestamp (pyxcp's decoder knows
    no DTO CTR: the DTOs are read off the bus): for 1 s of board time (10 000 periods) every
    sample == the firmware's loop state of its step, its counter the event's (+1 mod 256 a step:
    no gap), its timestamp 100 us on; a burst that
    overfills the board's CAN buffer loses DTOs, each counted, and the next DTO sent carries the
    PID's MSB, its counter telling the periods missed."""
    import can

    with (
        _xcp_board(tmp_path, speed=0.0) as (params, elf, text, xm, host, board),
        can.Bus(interface="virtual", channel=_xcp_channel(tmp_path)) as sniffer,
    ):
        slave = protocol.PROTO.xcp["can_id_slave_base"] + protocol.PROTO.node_default
        meas = _measurements(text)
        xm.connect()
        mode = xcp_daq.DTO_CTR | xcp_daq.TIMESTAMP
        odts = xcp_daq.odt_entries([meas[s] for s in _DAQ_SIGNALS], mode)
        assert [sum(n for _, n in e) for e in odts] == [2, 7, 7, 7, 1]  # 24 bytes after PID, CTR, time
        # the event has a cycle counter, which DTO_CTR inserts (INSERT_COUNTER); nothing modifiable
        props = xm.dtoCtrProperties(0, 0, 0, 0)
        assert (props.properties.evtCtrPresent, props.properties.daqModePresent) == (True, True)
        assert (props.properties.daqModeFixed, props.properties.relatedEventFixed) == (True, True)
        assert (props.relatedEventChannel, props.mode.daqMode) == (0, False)
        first = xcp_daq.configure(xm, odts, mode)
        lm = xm.getDaqListMode(0)
        assert lm.currentMode.selected is True and lm.currentMode.running is False
        xm.startStopSynch(0x01)
        lm = xm.getDaqListMode(0)
        assert (lm.currentMode.running, lm.currentMode.timestamp, lm.currentMode.selected) == (True, True, False)
        assert xm.getStatus().sessionStatus.daqRunning is True
        host.start("velocity", _velocity_target(params))
        names = loop_state_names(params)
        dtos: list[bytes] = []

        def take(n: int) -> None:
            while len(dtos) < n:
                msg = sniffer.recv(timeout=5.0)
                assert msg is not None, f"{len(dtos)} of {n} DTOs"
                if msg.arbitration_id == slave and msg.data[0] < 0xFC:  # a DTO, not RES/ERR/EV/SERV
                    dtos.append(bytes(msg.data))

        def samples(frames: list[bytes]) -> list[xcp_daq.Sample]:
            return xcp_daq.decode(frames, first, len(odts), mode, len(_DAQ_SIGNALS))

        k0, states = board.k, []
        for _ in range(400):  # 10 000 periods, 1 s of board time, 25 at a time
            for _ in range(25):
                board.run(1)
                states.append(board.loop_state())
            take(len(states) * len(odts))
        got = samples(dtos)
        assert [g.codes for g in got] == [[st[names.index(s)] for s in _DAQ_SIGNALS] for st in states]
        assert [g.t_us for g in got] == [(k0 + i) * 100 for i in range(len(states))]
        ctrs = [g.ctr for g in got]
        assert all((b - a) % 256 == 1 for a, b in zip(ctrs, ctrs[1:]))
        assert not any(g.overload for g in got)  # no overload flag while nothing was lost

        # a burst of 400 periods with the links not served in between: the board's CAN buffer
        # (1024 frames) takes the first 1024 DTOs; the other 2000 - 1024 are lost and counted
        sent0, lost0 = board.xcp_daq_counts()
        assert lost0 == 0
        n0 = len(dtos)
        board.run(400)
        sent, lost = board.xcp_daq_counts()
        assert (sent - sent0, lost) == (1024, 400 * len(odts) - 1024)
        take(n0 + 1024)
        # the burst's whole samples: its first 1024 // 5 periods, in order, none flagged
        whole = 1024 // len(odts)
        burst = samples(dtos[n0 : n0 + whole * len(odts)])
        k1 = k0 + len(states)
        assert [g.t_us for g in burst] == [(k1 + i) * 100 for i in range(whole)]
        assert [(g.ctr - ctrs[-1]) % 256 for g in burst] == [(i + 1) % 256 for i in range(whole)]
        assert not any(d[0] & xcp_daq.PID_OVERLOAD for d in dtos[n0 : n0 + 1024])
        # the next period: its first DTO carries the MSB, the others not; its counter tells the
        # periods since the last whole sample (the master sees what it missed), its timestamp its time
        board.run(1)
        k_next = board.k - 1
        take(n0 + 1024 + len(odts))
        after = dtos[n0 + 1024 :]
        assert after[0][0] == first | xcp_daq.PID_OVERLOAD
        assert [d[0] for d in after[1:]] == [first + i for i in range(1, len(odts))]
        (nxt,) = samples(after)
        assert nxt.overload and (nxt.ctr - burst[-1].ctr) % 256 == (k_next - (k1 + whole - 1)) % 256
        assert nxt.t_us == k_next * 100 and nxt.codes == [board.loop_state()[names.index(s)] for s in _DAQ_SIGNALS]
        assert board.xcp_daq_counts()[1] == lost
        # a tool reads the slave's counters at their A2L addresses
        counters = [
            int.from_bytes(bytes(xm.shortUpload(4, meas[n])), "little") for n in ("xcp_daq_dtos", "xcp_daq_overloads")
        ]
        assert counters == list(board.xcp_daq_counts()) and counters[1] == lost
        host.stop()
        xm.startStopSynch(0x00)
        assert xm.getDaqListMode(0).currentMode.running is False
        xm.disconnect()


@pytest.mark.gcc
def test_the_slave_s_event_cycle_is_the_a2l_s_rule_at_any_rate(tmp_path):
    """GET_DAQ_EVENT_INFO's (cycle, unit) from mc_xcp_daq_event_period == hil.a2l.event_cycle, the
    A2L's EVENT, for rates of whole and of rounded cycles (the rule lives in both languages)."""
    rates = [1, 3, 7, 50, 1000, 3000, 7000, 10000, 20000, 33333, 44100, 65536, 1_000_000, 3_000_001]
    src = tmp_path / "cycle.c"
    src.write_text(
        '#include <stdio.h>\n#include "mc_xcp.h"\nint main(void)\n{\n    static mc_xcp_t x;\n'
        f"    static const uint64_t hz[] = {{ {', '.join(f'{r}u' for r in rates)} }};\n"
        "    unsigned k;\n    mc_xcp_init(&x, 0, 0, 0);\n"
        "    for (k = 0; k < sizeof hz / sizeof hz[0]; k++) {\n"
        "        mc_xcp_daq_event_period(&x, 0, UINT64_C(1000000000), hz[k]);\n"
        '        printf("%u %u\\n", (unsigned)x.ev_cycle[0], (unsigned)x.ev_unit[0]);\n    }\n    return 0;\n}\n'
    )
    exe = gcc.build_exe([src, *XCP_SOURCES], "xcp_event_cycle")
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split("\n")
    got = [tuple(int(v) for v in line.split()) for line in out if line]
    assert got == [a2l.event_cycle(r) for r in rates]
    assert a2l.event_cycle(3000) == (33, 4) and a2l.event_cycle(10000) == (100, 3)  # 33.3 x 10 us rounded; whole


@pytest.mark.gcc
@pytest.mark.parametrize("transport", XCP_TRANSPORTS)
def test_get_id_names_the_a2l_and_get_daq_event_info_its_events(tmp_path, transport):
    """pyxcp, unmodified, reads what a tool matches an A2L by: GET_ID type 1 (transfer mode 0, its
    length, then UPLOAD from the MTA) is the A2L's MODULE name, the build's (the file found as
    ``<name>.a2l``); GET_DAQ_EVENT_INFO's name length and UPLOAD from the MTA give each EVENT's
    name (pyxcp's getDaqInfo).  The types the board does not hold stay ERR_OUT_OF_RANGE."""
    from pyxcp.types import XcpGetIdType

    with _xcp_board(tmp_path, transport=transport) as (params, elf, text, xm, host, board):
        name = a2l.module_name(text)
        assert name == board_a2l_name(params)
        xm.connect()
        gid = xm.getId(XcpGetIdType.FILENAME)
        assert (gid.mode, gid.length) == (0, len(name))
        assert xm.identifier(XcpGetIdType.FILENAME) == name
        # the MTA is where the name lies in the identification, read-only, past the EPK
        epk, addr_epk = a2l.mod_par_epk(text)
        xm.getId(XcpGetIdType.FILENAME)
        assert _upload_epk(xm, addr_epk + len(epk) + 1, len(name)) == name.encode()
        assert _refusal(lambda: _download(xm, addr_epk + len(epk) + 1, b"x" * 6)) == ERR_WRITE_PROTECTED
        # the EPK still answers types 0 and 5 (the MTA moved back to it)
        assert xm.identifier(XcpGetIdType.ASCII_TEXT) == xm.identifier(XcpGetIdType.EPK) == epk
        for t in (XcpGetIdType.FILE_AND_PATH, XcpGetIdType.URL, XcpGetIdType.FILE_TO_UPLOAD, XcpGetIdType.ECU, 0x80):
            assert _refusal(lambda t=t: xm.getId(t)) == ERR_OUT_OF_RANGE, t
        # the event names: the A2L's EVENTs, from mc_xcp.h's one definition
        events = a2l.event_channels(text)
        assert events == dict(enumerate(a2l.event_names())) == {0: "velocity loop"}
        ev = xm.getDaqEventInfo(0)
        assert ev.eventChannelNameLength == len(events[0])
        info = xm.getDaqInfo()
        assert info["valid"]["events"] is True
        assert {k: c["name"] for k, c in enumerate(info["channels"])} == events
        xm.disconnect()


def _frames_of_periods(board, tmp_path: Path, periods: int, n: int) -> list[bytes]:
    """The n frames the board sends while it runs ``periods`` velocity periods (and none more)."""
    import can

    with can.Bus(interface="virtual", channel=_xcp_channel(tmp_path)) as sniffer:
        board.run(periods)
        frames = []
        while len(frames) < n:
            msg = sniffer.recv(timeout=5.0)
            assert msg is not None, f"{len(frames)} of {n} frames"
            frames.append(bytes(msg.data))
        assert sniffer.recv(timeout=0.2) is None
    return frames


@pytest.mark.gcc
def test_refused_daq_configurations_give_their_xcp_error_and_change_nothing(tmp_path):
    """Each refused configuration answers its exact XCP error and leaves the slave's DAQ state
    (lists, ODTs, entries, pointer: the bytes of mc_fw_t's xcp from daq_seq to overload_pending, gcc's
    offsetof) as it was: an entry outside the window, an entry longer than a DTO's data, an ODT
    longer than CAN's 8 bytes, a timestamp and counter that no longer fit the first ODT, more ODTs,
    entries or lists than the pools hold, the standard's allocation order, an event the slave has
    not, a write to a running list; the accepted configuration then runs as configured."""
    from firmware_model.sim.firmware import board_symbol_address

    off = _offsets(["mc_fw_board.xcp.daq_seq", "mc_fw_board.xcp.overload_pending"], tmp_path)
    a, b = off["mc_fw_board.xcp.daq_seq"], off["mc_fw_board.xcp.overload_pending"]
    lim = a2l.xcp_limits()
    with _xcp_board(tmp_path, speed=0.0) as (params, elf, text, xm, host, board):
        meas = _measurements(text)
        state = lambda: board.memory(a, b - a)  # noqa: E731

        def refused(call, code: int) -> None:
            before = state()
            assert _refusal(call) == code
            assert state() == before

        xm.connect()
        base = board_symbol_address(elf)
        # the pools: more lists, ODTs, entries than they hold
        xm.freeDaq()
        refused(lambda: xm.allocDaq(lim["DAQ_LISTS"] + 1), ERR_MEMORY_OVERFLOW)
        refused(lambda: xm.allocOdt(0, 1), ERR_SEQUENCE)  # ALLOC_ODT straight after FREE_DAQ
        xm.allocDaq(2)
        refused(lambda: xm.allocOdt(2, 1), ERR_OUT_OF_RANGE)  # no such list
        xm.allocOdt(0, lim["DAQ_ODTS"] - 4)
        refused(lambda: xm.allocOdt(1, 5), ERR_MEMORY_OVERFLOW)
        xm.allocOdt(1, 4)
        refused(lambda: xm.allocDaq(1), ERR_SEQUENCE)  # ALLOC_DAQ after ALLOC_ODT
        refused(lambda: xm.allocOdtEntry(0, 0, lim["MAX_DTO"]), ERR_OUT_OF_RANGE)  # more than a DTO's bytes
        full = lim["DAQ_ENTRIES"] // 7
        for j in range(full):
            xm.allocOdtEntry(0, j, 7)
        refused(lambda: xm.allocOdtEntry(0, full, lim["DAQ_ENTRIES"] - 7 * full + 1), ERR_MEMORY_OVERFLOW)
        refused(lambda: xm.allocOdt(1, 1), ERR_SEQUENCE)  # ALLOC_ODT after ALLOC_ODT_ENTRY

        # a configuration the refusals below try to break: ODT 0 omega's low 3 bytes after the
        # timestamp (1 + 4 + 3 = 8), ODT 1 iq_ref's low 7 in the first of its 2 entries
        xm.freeDaq()
        xm.allocDaq(1)
        xm.allocOdt(0, 2)
        xm.allocOdtEntry(0, 0, 2)
        xm.allocOdtEntry(0, 1, 2)
        xm.setDaqListMode(0x10, 0, 0, 1, 0)
        xm.setDaqPtr(0, 0, 0)
        xm.writeDaq(0xFF, 3, 0, meas["omega"])
        refused(lambda: xm.writeDaq(0xFF, 1, 0, meas["omega"] + 3), ERR_DAQ_CONFIG)  # 9 bytes
        refused(lambda: xm.setDaqListMode(0x18, 0, 0, 1, 0), ERR_DAQ_CONFIG)  # + the counter: 9 bytes
        xm.setDaqPtr(0, 1, 0)
        refused(lambda: xm.writeDaq(0xFF, lim["MAX_DTO"], 0, meas["iq_ref"]), ERR_OUT_OF_RANGE)  # > 7 bytes
        refused(lambda: xm.writeDaq(0xFF, 4, 0, base - 2), ERR_ACCESS_DENIED)  # starts below mc_fw_board
        refused(lambda: xm.writeDaq(0xFF, 4, 0, 0x10), ERR_ACCESS_DENIED)  # far outside
        refused(lambda: xm.writeDaq(0xFF, 4, 1, meas["iq_ref"]), ERR_OUT_OF_RANGE)  # address extension 1
        refused(lambda: xm.writeDaq(3, 1, 0, meas["iq_ref"]), ERR_OUT_OF_RANGE)  # a bit entry
        xm.writeDaq(0xFF, 7, 0, meas["iq_ref"])
        refused(lambda: xm.writeDaq(0xFF, 1, 0, meas["iq_ref"] + 7), ERR_DAQ_CONFIG)  # 1 + 7 + 1 bytes
        xm.writeDaq(0xFF, 0, 0, 0)  # an empty entry is no data
        refused(lambda: xm.writeDaq(0xFF, 1, 0, meas["iq_ref"]), ERR_OUT_OF_RANGE)  # past the ODT's entries
        refused(lambda: xm.setDaqListMode(0x10, 0, 1, 1, 0), ERR_OUT_OF_RANGE)  # no event 1
        refused(lambda: xm.setDaqListMode(0x10, 0, 0, 0, 0), ERR_OUT_OF_RANGE)  # prescaler 0
        refused(lambda: xm.setDaqListMode(0x12, 0, 0, 1, 0), ERR_OUT_OF_RANGE)  # STIM
        refused(lambda: xm.setDaqListMode(0x30, 0, 0, 1, 0), ERR_OUT_OF_RANGE)  # PID_OFF
        xm.startStopDaqList(0x01, 0)
        refused(lambda: xm.setDaqPtr(0, 0, 0), ERR_DAQ_ACTIVE)
        refused(lambda: xm.setDaqListMode(0x10, 0, 0, 1, 0), ERR_DAQ_ACTIVE)
        refused(lambda: xm.allocDaq(1), ERR_DAQ_ACTIVE)
        # the accepted configuration runs as it was configured: omega's low 3 bytes with the
        # timestamp, then iq_ref's low 7
        frames = _frames_of_periods(board, tmp_path, 1, 2)
        st = board.loop_state()
        names = loop_state_names(params)
        w = [st[names.index(s)].to_bytes(8, "little", signed=True) for s in ("omega", "iq_ref")]
        t = (board.k - 1) * 100
        assert frames == [bytes([0]) + t.to_bytes(4, "little") + w[0][:3], bytes([1]) + w[1][:7]]
        # the prescaler: every 3rd period, the first right at the start
        xm.startStopDaqList(0x00, 0)
        xm.setDaqListMode(0x10, 0, 0, 3, 0)
        assert xm.getDaqListMode(0).currentPrescaler == 3
        xm.startStopDaqList(0x01, 0)
        k1 = board.k
        frames = _frames_of_periods(board, tmp_path, 9, 6)
        assert [int.from_bytes(f[1:5], "little") for f in frames[::2]] == [(k1 + i) * 100 for i in (0, 3, 6)]
        xm.startStopDaqList(0x00, 0)
        xm.disconnect()


# --- the EPK: the build's identification, the tool's guard against an A2L of another build -------


def _other_build_image(tmp_path: Path, spec: Path) -> Path:
    """The board image of another build: the firmware sources with the header generated from
    ``spec`` (a copy of dsp_c/, built as board_image builds the sources' one: -g, strict flags)."""
    root = tmp_path / "other"
    shutil.copytree(gcc.DSP_C, root / "dsp_c")
    (root / "fpga_vhdl").mkdir()
    assert main(["gen", "--spec", str(spec), "--root", str(root)]) == 0
    from firmware_model.sim.firmware import BOARD_SOURCES

    hz = int(load_params(spec).spec["rates"]["velocity_loop_hz"])
    exe = root / "mc_fw_board"
    srcs = [str(root / "dsp_c" / Path(s).relative_to(gcc.DSP_C)) for s in BOARD_SOURCES]
    subprocess.run(
        [
            "gcc",
            *gcc.BASE_FLAGS,
            "-g",
            f"-DMC_FW_BOARD_SAMPLE_HZ={hz}u",
            f"-I{root / 'dsp_c' / 'include'}",
            *srcs,
            "-o",
            str(exe),
        ],
        check=True,
    )
    return exe


def _upload_epk(xm, address: int, n: int) -> bytes:
    """n bytes at ``address`` by SHORT_UPLOADs of at most 7 (how a tool reads the EPK at ADDR_EPK)."""
    return b"".join(bytes(xm.shortUpload(min(7, n - k), address + k)) for k in range(0, n, 7))


@pytest.mark.gcc
def test_the_board_s_epk_at_the_a2l_s_addr_epk_identifies_the_build(tmp_path, capsys):
    """pyxcp as the master does what a calibration tool does at CONNECT: reads the board's EPK at
    the A2L's ADDR_EPK and compares it with the A2L's EPK.  Equal for the A2L of the board's
    build (also by GET_ID, types ASCII and EPK); the A2L of another build (a changed format: its
    own image, its own A2L) has an EPK the board's differs from.  The firmware itself does not
    refuse a DOWNLOAD to a master that skipped the check: the check is the tool's."""
    from pyxcp.types import XcpGetIdType

    spec = tmp_path / "other.toml"
    spec.write_text(
        default_spec_path()
        .read_text()
        .replace("cur_limit      = { sif = [0, 1, 30] }", "cur_limit      = { sif = [0, 1, 24] }")
    )
    other_elf = _other_build_image(tmp_path, spec)
    other_a2l = tmp_path / "other.a2l"
    assert main(["a2l", "--out", str(other_a2l), "--spec", str(spec), "--elf", str(other_elf)]) == 0
    capsys.readouterr()
    other = load_params(spec)
    assert identity.build_hash32(other) != identity.build_hash32(load_params(None))
    with _xcp_board(tmp_path) as (params, elf, text, xm, host, board):
        epk, addr_epk = a2l.mod_par_epk(text)
        xm.connect()
        # the matching build: the bytes at ADDR_EPK are the A2L's EPK
        assert _upload_epk(xm, addr_epk, len(epk)) == epk.encode()
        # GET_ID (transfer mode 0: length, then UPLOAD from the MTA): ASCII text and EPK, the same
        assert xm.identifier(XcpGetIdType.ASCII_TEXT) == epk
        assert xm.identifier(XcpGetIdType.EPK) == epk
        gid = xm.getId(XcpGetIdType.EPK)
        assert (gid.mode, gid.length) == (0, len(epk))
        # the A2L's name (GET_ID type 1): the A2L's MODULE; the other build's A2L has another
        assert xm.identifier(XcpGetIdType.FILENAME) == a2l.module_name(text) != a2l.module_name(other_a2l.read_text())
        # the EPK names what identify reports: the firmware version and the build hash
        ident = host.identify()
        assert epk == f"hilkit mc_fw {ident['fw_major']}.{ident['fw_minor']}.{ident['fw_patch']} build " + (
            f"{ident['build_hash32']:08x}"
        )
        # read-only: a DOWNLOAD there is write protected, the EPK unchanged
        assert _refusal(lambda: _download(xm, addr_epk, b"x" * 6)) == ERR_WRITE_PROTECTED
        assert _upload_epk(xm, addr_epk, len(epk)) == epk.encode()
        # the A2L of another build: its EPK is not what the board holds at its ADDR_EPK
        other_epk, other_addr = a2l.mod_par_epk(other_a2l.read_text())
        assert other_epk == board_epk(other) != epk
        with _raw_errors():
            from pyxcp.types import XcpResponseError

            try:
                got = _upload_epk(xm, other_addr, len(other_epk))
            except XcpResponseError:  # another layout: the address is not even the board's EPK
                got = None
        assert got != other_epk.encode()
        assert other_addr == addr_epk and got == epk.encode()  # the same layout: only the hash digits differ
        xm.disconnect()


# --- XCP on SxI: the RS485 link shared with the bench protocol ----------------------------------


def _sxi_framing():
    """pyxcp's own SxI framer and receiver (its C++ transport layer) in the A2L's frame: (framer,
    the (packet, CTR) pairs received, receiver)."""
    from pyxcp.transport.base import parse_header_format
    from pyxcp.transport.sxi import get_receiver_class
    from pyxcp.transport.transport_ext import ChecksumType, XcpFraming, XcpFramingConfig, XcpTransportLayerType

    n_len, n_ctr, n_fill = parse_header_format(xcp_daq.SXI_HEADER)
    tail = {"NO_CHECKSUM": "NO_CHECKSUM", "CHECKSUM_BYTE": "BYTE_CHECKSUM", "CHECKSUM_WORD": "WORD_CHECKSUM"}
    cfg = XcpFramingConfig(
        transport_layer_type=XcpTransportLayerType.SXI,
        header_len=n_len,
        header_ctr=n_ctr,
        header_fill=n_fill,
        tail_fill=False,
        tail_cs=getattr(ChecksumType, tail[xcp_daq.SXI_CHECKSUM]),
    )
    got: list[tuple[bytes, int]] = []
    rx = get_receiver_class(xcp_daq.SXI_HEADER, xcp_daq.SXI_CHECKSUM)(lambda d, n, c: got.append((bytes(d), c)))
    return XcpFraming(cfg), got, rx


def _sxi_size(frame_start: bytes) -> int:
    """Bytes of the SxI frame beginning so: header, packet, fill to a word, 16-bit checksum."""
    n = int.from_bytes(frame_start[:2], "little")
    return 4 + n + n % 2 + 2


@pytest.mark.gcc
def test_sxi_and_bench_frames_share_the_rs485_link_frame_by_frame():
    """SxI frames (pyxcp's framer) and the bench protocol's COBS frames in one byte stream, whole
    and byte by byte: each answered in its own framing, in order; the slave's CTR counts its
    frames; what pyxcp's receiver takes is the slave's answer (its checksum holds)."""
    from hil.emulator import EmulatedBoard

    node = protocol.PROTO.node_default
    for chunk in (None, 1):
        board = EmulatedBoard(load_params(None))
        fr, got, rx = _sxi_framing()
        stream = (
            fr.prepare_request(0xFF, 0)  # CONNECT
            + protocol.cobs_encode(protocol.build_request(node, 7, "identify"))
            + fr.prepare_request(0xFD)  # GET_STATUS
            + fr.prepare_request(0xF4, 4, 0, 0, 0, 0, 0, 0)  # SHORT_UPLOAD 4 bytes at 0
        )
        for k in range(0, len(stream), chunk or len(stream)):
            board.rx_uart(stream[k : k + (chunk or len(stream))])
        out = board.take_uart()
        n = _sxi_size(out)
        rx.feed_bytes(out[:n])
        end = out.index(0, n) + 1  # the COBS answer ends at its delimiter
        (pkt,) = protocol.CobsDecoder().feed(out[n:end])
        ans = protocol.parse_response(pkt)
        assert (ans.seq, ans.status) == (7, 0)
        rx.feed_bytes(out[end:])
        assert [c for _, c in got] == [0, 1, 2]  # the slave's frame counter
        connect, status, upload = (p for p, _ in got)
        assert connect[0] == 0xFF and connect[3] == 8  # RES, MAX_CTO
        assert status[0] == 0xFF and len(status) == 6
        assert upload == b"\xff" + board.memory(0, 4)  # offsets into mc_fw_t (xcp_base 0)
        assert _sxi_size(out[end:]) + _sxi_size(out[end + _sxi_size(out[end:]) :]) == len(out) - end


def _framing_errors(board) -> int:
    """The board's framing-error count, by the bench protocol's status on the RS485 link (a new
    seq each time: a repeated request is answered from the reply cache)."""
    board.status_seq = getattr(board, "status_seq", 0) + 1
    req = protocol.build_request(protocol.PROTO.node_default, board.status_seq, "status", bytes(1))
    board.rx_uart(protocol.cobs_encode(req))
    (pkt,) = protocol.CobsDecoder().feed(board.take_uart())
    ans = protocol.parse_response(pkt)
    return protocol.PROTO.command("status").response.unpack(ans.payload)["rx_framing_errors"]


@pytest.mark.gcc
def test_a_bad_sxi_frame_is_dropped_and_the_link_finds_the_next_frame():
    """A corrupted checksum: no answer, a framing error, the next frame answered.  A frame cut
    short (a lost byte): after the link's silence (MC_FW_UART_GAP_US, 100 ms of board time) the
    next frame is answered -- without the silence the cut frame swallows it (no answer, the
    master's retry after its timeout is answered)."""
    from hil.emulator import EmulatedBoard

    board = EmulatedBoard(load_params(None))
    fr, got, rx = _sxi_framing()
    board.rx_uart(fr.prepare_request(0xFF, 0))
    rx.feed_bytes(board.take_uart())
    assert len(got) == 1
    e0 = _framing_errors(board)
    bad = bytearray(fr.prepare_request(0xFD))
    bad[-1] ^= 0x40
    board.rx_uart(bytes(bad))
    assert board.take_uart() == b"" and _framing_errors(board) == e0 + 1
    board.rx_uart(fr.prepare_request(0xFD))
    rx.feed_bytes(board.take_uart())
    assert len(got) == 2 and got[-1][0][0] == 0xFF
    # a frame cut short, then silence: dropped as stale, the next frame answered
    cut = fr.prepare_request(0xFD)[:-2]
    board.rx_uart(cut)
    board.run(999)  # 99.9 ms: not yet silence
    board.rx_uart(b"")
    assert board.take_uart() == b""
    board.run(2)
    board.rx_uart(fr.prepare_request(0xFD))
    rx.feed_bytes(board.take_uart())
    assert len(got) == 3 and _framing_errors(board) == e0 + 2
    # cut short and followed at once: the next frame is lost in it; after the silence the master's
    # retry is answered
    board.rx_uart(cut)
    board.rx_uart(fr.prepare_request(0xFD))
    lost = board.take_uart()
    rx.feed_bytes(lost)
    assert len(got) == 3
    board.run(1001)
    board.rx_uart(fr.prepare_request(0xFD))
    rx.feed_bytes(board.take_uart())
    assert len(got) == 4 and got[-1][0][0] == 0xFF


# --- hilkit board params --protocol xcp: the host's calibration through pyxcp by A2L name --------


@pytest.fixture(scope="module")
def xcp_rig(tmp_path_factory):
    """The emulated board at the A2L's addresses on python-can ``virtual`` and on a pty, its A2L:
    (params, board, {"can": link, "sxi": link}, A2L path)."""
    from firmware_model.sim.firmware import board_symbol_address
    from hil.emulator import BoardThread, CanLink, EmulatedBoard, PtyLink

    tmp = tmp_path_factory.mktemp("xcp_rig")
    params = load_params(None)
    elf = board_image(params)
    a2l.write(params, tmp / "board.a2l", elf)
    board = EmulatedBoard(params, xcp_base=board_symbol_address(elf), xcp_epk=board_symbol_address(elf, EPK_SYMBOL))
    chan = f"xcp_rig_{os.getpid()}"
    pty, path = PtyLink.open_pty()
    with BoardThread(board, [CanLink("virtual", chan), pty]):
        yield params, board, {"can": f"can:virtual:{chan}", "sxi": f"rs485:{path}"}, tmp / "board.a2l"


def _physical(params, name: str, code: int) -> str:
    return repr(code * float(params.coefs[name].fmt.lsb))


@pytest.mark.gcc
@pytest.mark.parametrize("transport", XCP_TRANSPORTS)
def test_hilkit_board_params_calibrates_by_a2l_name_through_pyxcp(xcp_rig, transport, capsys):
    """``--protocol xcp --a2l``: --set NAME=VALUE calibrates that coefficient (the board applies the
    code, the bench protocol reads it back), the read-out compares with the spec (exit 1: differs),
    --write restores the spec's runtime set by XCP (exit 0)."""
    params, board, links, a2l_path = xcp_rig
    link = links[transport]
    spec = [c.code for c in params.coefs.values()]
    assert board.params_table() == spec
    k = list(params.coefs).index("eso_l2_ts")
    new = spec[k] + 4321
    xcp = ["board", "params", "--link", link, "--protocol", "xcp", "--a2l", str(a2l_path)]
    assert main([*xcp, "--set", f"eso_l2_ts={_physical(params, 'eso_l2_ts', new)}"]) == 1
    out = capsys.readouterr().out
    assert "set eso_l2_ts = " in out and f"(code {new})" in out and "DIFFERENT (1 codes)" in out
    assert f"over XCP on {'SXI' if transport == 'sxi' else 'CAN'}" in out
    want = list(spec)
    want[k] = new
    assert board.params_table() == want
    assert main(["board", "params", "--link", links["can"]]) == 1  # the bench protocol sees it
    assert f"{new:>20d}   spec: {spec[k]}" in capsys.readouterr().out
    assert main([*xcp, "--write"]) == 0
    assert "wrote 1 parameters by XCP" in capsys.readouterr().out
    assert board.params_table() == spec


@pytest.mark.gcc
def test_hilkit_board_params_over_xcp_refuses_bad_input_and_another_build_s_a2l(xcp_rig, tmp_path, capsys):
    """Bad --a2l / --set / --protocol combinations: one line naming the option, exit 2, nothing sent;
    an A2L whose EPK is not the board's: exit 1 before any DOWNLOAD."""
    params, board, links, a2l_path = xcp_rig
    spec = [c.code for c in params.coefs.values()]
    xcp = ["board", "params", "--link", links["sxi"], "--protocol", "xcp"]
    garbage = tmp_path / "garbage.a2l"
    garbage.write_bytes(bytes(range(256)))
    bad = [
        (xcp, "--a2l"),
        ([*xcp, "--a2l", str(tmp_path / "missing.a2l")], "--a2l"),
        ([*xcp, "--a2l", str(garbage)], "--a2l"),
        ([*xcp, "--a2l", str(a2l_path), "--set", "pwm_period=3"], "--set"),  # READ_ONLY
        ([*xcp, "--a2l", str(a2l_path), "--set", "pos_kp=16"], "--set"),  # past the format's limit
        ([*xcp, "--a2l", str(a2l_path), "--set", "pos_kp=-1e-9"], "--set"),
        ([*xcp, "--a2l", str(a2l_path), "--set", "pos_kp=inf"], "--set"),
        ([*xcp, "--a2l", str(a2l_path), "--set", "pos_kp=1", "--set", "no_such=1"], "--set"),
        ([*xcp, "--a2l", str(a2l_path), "--axis", "1", "--set", "pos_kp=1"], "--a2l"),  # a one-axis A2L
        (["board", "params", "--link", links["sxi"], "--set", "pos_kp=1"], "--set"),  # bench: no names
        (["board", "params", "--link", links["sxi"], "--a2l", str(a2l_path)], "--a2l"),
    ]
    for argv, named in bad:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and named in err[0], (argv, err)
    assert board.params_table() == spec
    other = tmp_path / "other.a2l"
    text = a2l_path.read_text()
    epk, _ = a2l.mod_par_epk(text)
    other.write_text(text.replace(f'EPK "{epk}"', f'EPK "{epk[:-8]}00000000"'))
    assert main([*xcp, "--a2l", str(other), "--set", "pos_kp=1"]) == 1
    err = capsys.readouterr().err
    assert "an A2L of another build" in err and "may have acted" not in err
    _, addr_epk = a2l.mod_par_epk(text)
    other.write_text(text.replace(f"ADDR_EPK 0x{addr_epk:X}", "ADDR_EPK 0x10"))  # nothing readable there
    assert main([*xcp, "--a2l", str(other), "--set", "pos_kp=1"]) == 1
    err = capsys.readouterr().err
    assert "no EPK at the A2L's ADDR_EPK 0x10 (ERR_ACCESS_DENIED)" in err and "may have acted" not in err
    assert board.params_table() == spec


# --- DAQ into MF4: a recording by A2L names, its units and conversions the A2L's ----------------


@contextlib.contextmanager
def _served_board(tmp_path: Path, speed: float):
    """The emulated board at the A2L's addresses on python-can ``virtual`` and on a pty, the bench
    host on CAN: (params, A2L text, board, {"can": link, "sxi": link}, host)."""
    from firmware_model.sim.firmware import board_symbol_address
    from hil.emulator import BoardThread, CanLink, EmulatedBoard, PtyLink
    from hil.host import Board
    from hil.transport import open_transport

    params = load_params(None)
    elf = board_image(params)
    a2l.write(params, tmp_path / "board.a2l", elf)
    board = EmulatedBoard(params, xcp_base=board_symbol_address(elf), xcp_epk=board_symbol_address(elf, EPK_SYMBOL))
    chan = _xcp_channel(tmp_path)
    pty, path = PtyLink.open_pty()
    links = {"can": f"can:virtual:{chan}", "sxi": f"rs485:{path}"}
    with BoardThread(board, [CanLink("virtual", chan), pty], speed=speed):
        with Board(open_transport(links["can"]), timeout=0.2, retries=3) as host:
            yield params, (tmp_path / "board.a2l").read_text(), board, links, host


@pytest.mark.gcc
@pytest.mark.parametrize("transport", XCP_TRANSPORTS)
def test_a_daq_recording_by_a2l_names_round_trips_through_mf4(tmp_path, transport):
    """hil.xcp_host.DaqRecording of omega, omega_ref, iq_ref (int64 codes) and pos_div (a ULONG)
    during a velocity step, the board stepped by the test: every sample == the firmware's loop
    state of its step, t 100 us apart, the DTO CTR without a gap; written as MF4 and read back
    (Trace.load and asammdf itself): the same values, the A2L's units, the codes' conversion."""
    from asammdf import MDF

    from hil.xcp_host import DaqRecording, XcpBoard

    names = ["omega", "omega_ref", "iq_ref", "pos_div"]
    with _served_board(tmp_path, speed=0.0) as (params, text, board, links, host):
        meas = a2l.measured(text)
        with XcpBoard(links[transport], text) as xb:
            rec = DaqRecording(xb, names)
            assert [sum(n for _, n in o) for o in rec.odts] == [2, 7, 7, 7, 5]  # 8 + 8 + 8 + 4 bytes
            rec.start()
            host.start("velocity", _velocity_target(params))
            states, order = [], loop_state_names(params)
            for _ in range(20):  # 500 periods, 25 at a time
                for _ in range(25):
                    board.run(1)
                    states.append(board.loop_state())
                _wait_for(lambda: len(xb.recorder.dtos) >= len(states) * len(rec.odts), "the DTOs")
            rec.stop()
            host.stop()
            tr = rec.trace()
    assert tr.meta["samples"] == len(states) and tr.meta["counter_gaps"] == tr.meta["dtos_dropped"] == 0
    for name in names:
        assert tr[f"{name}_code"].tolist() == [st[order.index(name)] for st in states]
        assert tr.units[name] == meas[name].unit and np.array_equal(tr[name], tr[f"{name}_code"] * meas[name].factor)
    assert len(set(tr["omega_code"].tolist())) > 50  # a motion
    assert np.array_equal(tr.t, np.arange(len(states)) * 100 * 1e-6)
    assert all((b - a) % 256 == 1 for a, b in zip(tr["daq_ctr"], tr["daq_ctr"][1:]))
    path = tr.save(tmp_path / "daq.mf4")
    back = Trace.load(path)
    assert back.names == tr.names and back.units == tr.units and back.meta == tr.meta
    assert all(np.array_equal(back[n], tr[n]) for n in tr.names) and np.array_equal(back.t, tr.t)
    with MDF(path) as mdf:
        omega = mdf.get("omega_code")  # a viewer's value: the A2L's conversion of the code
        assert omega.unit == "code (1,1,30)" and np.array_equal(omega.samples, tr["omega_code"] * 2.0**-30)
        assert mdf.get("omega").unit == meas["omega"].unit == "speed_rpm"


@pytest.mark.gcc
@pytest.mark.parametrize("transport", XCP_TRANSPORTS)
def test_hilkit_board_daq_writes_an_mf4_of_a2l_measurements(tmp_path, transport, capsys):
    """``hilkit board daq`` on the board in real time (prescaler 10: 1 kHz): exit 0, no sample lost
    (the counter advances by the prescaler), the MF4 read back with the A2L's units; bad input:
    one line, exit 2, nothing recorded."""
    with _served_board(tmp_path, speed=1.0) as (params, text, board, links, host):
        a2l_path = str(tmp_path / "board.a2l")
        assert main(["board", "step", "--link", links["can"], "--velocity-rpm", "300"]) == 0
        out = tmp_path / "daq.mf4"
        argv = ["board", "daq", "--link", links[transport], "--a2l", a2l_path, "--seconds", "0.5"]
        assert main([*argv, "--prescaler", "10", "--out", str(out)]) == 0
        said = capsys.readouterr().out
        clean = (
            "0 counter gaps (0 samples missed), 0 DTOs lost on the link, 0 copies dropped, 0 DTOs dropped, "
            "0 samples unconfirmed, 0 overload flags"
        )
        assert clean in said and f"wrote: {out}" in said
        for bad, named in (
            (["--signals", "omega,no_such"], "--signals"),
            (["--signals", "omega,omega"], "--signals"),
            (["--out", str(tmp_path / "daq.txt")], "--out"),
            (["--prescaler", "0"], "--prescaler"),
            (["--seconds", "nan"], "--seconds"),
        ):
            try:
                rc = main([*argv, *bad])
            except SystemExit as e:  # argparse's refusal of an option's domain
                rc = e.code
            assert rc == 2
            err = capsys.readouterr().err.strip().splitlines()
            assert named in err[-1] and (len(err) == 1 or err[0].startswith("usage:")), err
        host.stop()
    tr = Trace.load(out)
    meas = a2l.measured(text)
    # 0.5 s at 1 kHz: up to 500 samples; fewer where the shared machine holds the board below real time
    assert 100 <= tr.meta["samples"] <= 600 and tr.meta["prescaler"] == 10
    # the slave's count of DTOs sent, read before and after: every one arrived
    assert tr.meta["dtos_sent"] == 5 * tr.meta["samples"] and tr.meta["dtos_lost"] == 0
    assert set(np.diff(tr["daq_ctr"]) % 256) == {10} and set(np.round(np.diff(tr.t) * 1e6)) == {1000}
    assert all(tr.units[n] == meas[n].unit for n in ("omega", "omega_ref", "iq_ref"))
    target = _velocity_target(params)
    # the step reached its speed before the recording: omega holds at omega_ref within 0.1 %
    assert set(tr["omega_ref_code"].tolist()) == {target} and np.abs(tr["omega_code"] - target).max() < target * 1e-3


# --- per-axis A2L of a system spec: XCP calibration reaching axis K --------------------------------


@pytest.mark.gcc
def test_a_system_s_a2l_names_every_axis_and_xcp_calibrates_axis_k(tmp_path, system, capsys):
    """``hilkit a2l --spec`` of the six-axis manipulator: a2ltool's strict check passes, every axis's
    table and loop state as NAME_axisK at its axis's addresses (one stride apart, the ELF's
    symbol); on the emulated six-axis board ``hilkit board params --protocol xcp --axis 3 --set``
    changes axis 3's table only (the bench protocol reads it back), a DOWNLOAD between two axes'
    tables is ERR_WRITE_PROTECTED, one into a moving axis's table
    ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE while another axis's is applied."""
    from firmware_model.build.axes import system_build
    from firmware_model.sim.firmware import axes_board_image, axes_lib, board_symbol_address
    from hil.arm_board import ArmFpgaPlant
    from hil.emulator import BoardThread, CanLink, EmulatedBoard, PtyLink
    from hil.host import Board
    from hil.transport import open_transport
    from hil.xcp_host import XcpBoard, XcpRefused

    sb = system_build(system)
    out = tmp_path / "arm.a2l"
    assert main(["a2l", "--spec", str(system.path), "--out", str(out)]) == 0
    assert "6 axes, 168 characteristics" in capsys.readouterr().out
    text = out.read_text()
    cal, meas = a2l.calibrations(text), a2l.measured(text)
    names = list(sb.axes[0].coefs)
    assert set(cal) == {f"{n}_axis{k}" for n in names for k in range(6)}
    elf = axes_board_image(sb)
    base = board_symbol_address(elf)
    stride = cal["pos_kp_axis1"].address - cal["pos_kp_axis0"].address
    for k in range(6):
        assert [cal[f"{n}_axis{k}"].address for n in names] == [
            cal[f"{names[0]}_axis0"].address + k * stride + 8 * i for i in range(len(names))
        ]
        assert meas[f"omega_axis{k}"].address == meas["omega_axis0"].address + k * stride
    assert cal[f"{names[0]}_axis0"].address > base and stride % 8 == 0

    board = EmulatedBoard(
        sb.axes[0], lib=axes_lib(sb), plant=ArmFpgaPlant(system), xcp_base=base,
        xcp_epk=board_symbol_address(elf, EPK_SYMBOL),
    )  # fmt: skip
    tables = [board.params_table(k) for k in range(6)]
    assert tables == [[c.code for c in p.coefs.values()] for p in sb.axes]
    pty, path = PtyLink.open_pty()
    chan = _xcp_channel(tmp_path)
    i = names.index("pos_kp")
    with BoardThread(board, [pty, CanLink("virtual", chan)], speed=0.0):
        new = tables[3][i] + 777
        value = repr(new * float(sb.axes[3].coefs["pos_kp"].fmt.lsb))
        argv = ["board", "params", "--link", f"rs485:{path}", "--spec", str(system.path), "--protocol", "xcp"]
        assert main([*argv, "--a2l", str(out), "--axis", "3", "--set", f"pos_kp={value}"]) == 1
        assert "set pos_kp_axis3 = " in capsys.readouterr().out
        tables[3][i] = new
        assert [board.params_table(k) for k in range(6)] == tables
        with Board(open_transport(f"can:virtual:{chan}"), timeout=0.3, retries=3) as host:
            assert host.read_params(axis=3)[1] == tables[3]
            with XcpBoard(f"rs485:{path}", text) as xb:
                # the bytes between axis 0's table and axis 1's: another member of axis 0
                gap = cal[f"{names[-1]}_axis0"].address + 8
                assert gap < cal[f"{names[0]}_axis1"].address
                xb._call("SET_MTA", xb.xm.setMta, gap)
                xb._call("DOWNLOAD", xb.xm.download, bytes(6))
                with pytest.raises(XcpRefused) as e:
                    xb._call("DOWNLOAD", xb.xm.download, bytes(2))
                assert e.value.code == 0x23
                host.start("velocity", 1000, axis=3)
                with pytest.raises(XcpRefused) as e:
                    xb.write("pos_kp_axis3", new + 1)
                assert e.value.code == 0x33
                xb.write("pos_kp_axis2", tables[2][i] + 1)  # axis 2 does not move
                tables[2][i] += 1
                host.stop(axis=3)
                xb.write("pos_kp_axis3", tables[3][i] - 777)
                tables[3][i] -= 777
                assert [xb.read(f"pos_kp_axis{k}") for k in range(6)] == [t[i] for t in tables]
            assert (
                [host.read_params(axis=k)[1] for k in range(6)] == tables == [board.params_table(k) for k in range(6)]
            )


@pytest.mark.slow
@pytest.mark.gcc
def test_a_pyxcp_script_from_the_a2l_alone_tunes_and_measures_hilkit_board_emulate_over_serial(tmp_path, capsys):
    """What a calibration engineer does: ``hilkit a2l`` and ``hilkit board emulate --rs485`` (its
    own process), then pyxcp by the A2L alone over the pty -- its XCP_ON_SxI frame, its EPK, its
    names: a coefficient calibrated (and restored), a DAQ recording into MF4."""
    import select
    import subprocess
    import sys

    out = tmp_path / "board.a2l"
    assert main(["a2l", "--out", str(out)]) == 0
    text = out.read_text()
    assert f"{xcp_daq.SXI_HEADER} {xcp_daq.SXI_CHECKSUM}" in text
    pty = tmp_path / "hil-rs485"
    cmd = [sys.executable, "-m", "firmware_model.cli.hilkit", "board", "emulate", "--rs485", str(pty)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        seen: list[str] = []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not any("ready" in ln for ln in seen):
            if select.select([proc.stdout], [], [], 1.0)[0]:
                seen.append(proc.stdout.readline())
        assert any("ready" in ln for ln in seen) and any("EPK at" in ln for ln in seen), seen
        link = f"rs485:{pty}"
        params = load_params(None)
        value = repr((params.coefs["pos_kp"].code + 99) * float(params.coefs["pos_kp"].fmt.lsb))
        assert (
            main(
                ["board", "params", "--link", link, "--protocol", "xcp", "--a2l", str(out), "--set", f"pos_kp={value}"]
            )
            == 1
        )
        assert f"(code {params.coefs['pos_kp'].code + 99})" in capsys.readouterr().out
        assert main(["board", "params", "--link", link, "--protocol", "xcp", "--a2l", str(out), "--write"]) == 0
        daq = tmp_path / "daq.mf4"
        argv = ["board", "daq", "--link", link, "--a2l", str(out), "--seconds", "0.3", "--prescaler", "20"]
        assert main([*argv, "--out", str(daq)]) == 0
        tr = Trace.load(daq)
        assert tr.meta["samples"] > 50 and tr.meta["counter_gaps"] == 0 and tr.units["omega"] == "speed_rpm"
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def _reads_through_faults(xb, board, names: list, n: int, after_failure=lambda: None) -> tuple[int, int]:
    """``n`` reads by name through a faulty link: each answered one equal to the board's table;
    (answered, failed -- timed out or refused, ``after_failure`` called after each)."""
    from hil.xcp_host import XcpRefused, XcpTimeout

    ok = failed = 0
    for r in range(n):
        name = names[r % len(names)]
        try:
            got = xb.read(name)
        except (XcpTimeout, XcpRefused):
            failed += 1
            after_failure()
            continue
        assert got == board.params_table()[names.index(name)], name
        ok += 1
    return ok, failed


def _writes_through_faults(xb, board, name: str, n: int, recover) -> set[str]:
    """``n`` calibrations of ``name`` through a faulty link, each a new code: one that answers is
    applied, one that fails (timed out or refused: ``recover(error)`` called first) leaves the
    code old or new, never another; the outcomes seen ("applied", "failed")."""
    from hil.xcp_host import XcpRefused, XcpTimeout

    k = list(board.params.coefs).index(name)
    outcomes = set()
    old = board.params_table()[k]
    for r in range(n):
        new = old + 1 + r
        try:
            xb.write(name, new)
            outcomes.add("applied")
            assert board.params_table()[k] == new
        except (XcpTimeout, XcpRefused) as e:
            outcomes.add("failed")
            recover(e)
            assert board.params_table()[k] in (old, new)
        old = board.params_table()[k]
    return outcomes


def _answers_again(xb, board, tries: int = 50) -> None:
    """Read until a read answers (the board's time moved on by the link's silence after each
    failure): the host has resynchronised and the board has taken every earlier request."""
    from hil.xcp_host import XcpRefused, XcpTimeout

    for _ in range(tries):
        try:
            xb.read("pos_kp")
            return
        except (XcpTimeout, XcpRefused):
            board.run(1001)
    raise AssertionError(f"no read answered in {tries} tries")


@pytest.mark.slow
@pytest.mark.gcc
def test_xcp_on_sxi_through_the_fault_proxy_is_right_or_reports(tmp_path):
    """pyxcp over SxI through hil.proxy's RS485 proxy dropping and corrupting bytes both ways: every
    read that answers equals the board's table (the checksum lets no changed frame through), a
    failed exchange is a timeout the session survives once the link was silent (the board's time
    stands still here: the test lets 100 ms pass); a calibration that times out leaves the code old
    or new, never another."""
    from firmware_model.sim.firmware import board_symbol_address
    from hil.emulator import BoardThread, EmulatedBoard, PtyLink
    from hil.proxy import FaultPlan, Rs485Proxy
    from hil.xcp_host import XcpBoard

    params = load_params(None)
    elf = board_image(params)
    a2l.write(params, tmp_path / "board.a2l", elf)
    text = (tmp_path / "board.a2l").read_text()
    board = EmulatedBoard(params, xcp_base=board_symbol_address(elf), xcp_epk=board_symbol_address(elf, EPK_SYMBOL))
    link, board_path = PtyLink.open_pty()
    proxy = Rs485Proxy(board_path, plan=FaultPlan(drop=1e-3, corrupt=1e-3, seed=5))
    names = list(params.coefs)
    with BoardThread(board, [link], speed=0.0), proxy:
        proxy.quiet()
        with XcpBoard(f"rs485:{proxy.host_path}", text, timeout=0.2) as xb:
            proxy.noisy()
            ok, failed = _reads_through_faults(xb, board, names, 300, lambda: board.run(1001))  # the link's silence

            def recover(_e):
                # judged once a command answers again: the board has then taken every request
                # sent before it (a loaded board may take the timed-out DOWNLOAD after the timeout)
                board.run(1001)
                _answers_again(xb, board)

            outcomes = _writes_through_faults(xb, board, "eso_l2_ts", 60, recover)
    injected = proxy.injected
    print(
        f"[xcp sxi faults] {ok} reads right, {failed} timed out; calibrations {sorted(outcomes)}; injected {injected}"
    )
    assert injected["dropped"] + injected["corrupted"] > 10, injected
    assert failed > 3 and ok > 240 and outcomes == {"applied", "failed"}, (ok, failed, outcomes)


@pytest.mark.slow
@pytest.mark.gcc
def test_xcp_on_can_through_the_fault_proxy_is_right_or_reports(tmp_path):
    """pyxcp over XCP on CAN through hil.proxy's CAN proxy dropping, copying and delaying frames
    both ways (no corruption: CAN's CRC turns a changed frame into a lost one, and a frame repeated
    after an error in its last bit is the copy): every read that answers equals the board's
    table, a failed one is a timeout (or an answer out of step) the session survives; a
    calibration -- one block, DOWNLOAD 8 + DOWNLOAD_NEXT 2 -- that answers is applied, one that
    fails leaves the code old or new, never another."""
    from firmware_model.sim.firmware import board_symbol_address
    from hil.emulator import BoardThread, CanLink, EmulatedBoard
    from hil.proxy import CanProxy, FaultPlan
    from hil.xcp_host import XcpBoard, XcpRefused

    params = load_params(None)
    elf = board_image(params)
    a2l.write(params, tmp_path / "board.a2l", elf)
    text = (tmp_path / "board.a2l").read_text()
    board = EmulatedBoard(params, xcp_base=board_symbol_address(elf), xcp_epk=board_symbol_address(elf, EPK_SYMBOL))
    hchan, bchan = _xcp_channel(tmp_path) + "_host", _xcp_channel(tmp_path) + "_board"
    plan = FaultPlan(drop=0.03, duplicate=0.03, delay=0.03, delay_s=0.01, seed=7)
    names = list(params.coefs)
    refusals: set[str] = set()
    with (
        BoardThread(board, [CanLink("virtual", bchan)], speed=1.0),
        CanProxy(("virtual", hchan), ("virtual", bchan), plan=plan) as proxy,
    ):
        proxy.quiet()
        with XcpBoard(f"can:virtual:{hchan}", text, timeout=0.1) as xb:
            assert xb.block
            proxy.noisy()
            ok, failed = _reads_through_faults(xb, board, names, 150)

            def recover(e):
                if isinstance(e, XcpRefused):
                    refusals.add(e.name)
                else:
                    time.sleep(0.05)  # a late answer lands before the next command (dropped then)

            outcomes = _writes_through_faults(xb, board, "eso_l2_ts", 60, recover)
        injected = proxy.injected
    print(
        f"[xcp can faults] {ok} reads right, {failed} failed; calibrations {sorted(outcomes)} "
        f"(refusals {sorted(refusals)}); injected {injected}"
    )
    assert injected["dropped"] > 10 and injected["duplicated"] > 10, injected
    assert failed > 3 and ok > 100 and outcomes == {"applied", "failed"}, (ok, failed, outcomes)


@pytest.mark.gcc
@pytest.mark.parametrize("lost", ["answer", "request"])
def test_pyxcp_s_own_repeat_of_a_lost_final_download_as_mc_xcp_h_states(tmp_path, lost):
    """pyxcp 0.29's error handler on, SxI through hil.proxy's RS485 proxy, the final DOWNLOAD of a
    6 + 2 write lost one way: the handler's SYNCH, SET_MTA to the write's start and repeat of the
    2 bytes there are answered positively.  A lost answer: the code is new, applied once.  A lost
    request: the code stays old -- the outcome mc_xcp.h states, and why hil.xcp_host turns the
    handler off and writes a code as one block."""
    import logging

    from pyxcp.config import create_application_from_config
    from pyxcp.master import Master

    from firmware_model.sim.firmware import board_symbol_address
    from hil.emulator import BoardThread, CanLink, EmulatedBoard, PtyLink
    from hil.host import Board
    from hil.proxy import Rs485Proxy
    from hil.transport import open_transport

    params = load_params(None)
    elf = board_image(params)
    a2l.write(params, tmp_path / "board.a2l", elf)
    addr = {n: a for n, (kind, a, _) in _objects((tmp_path / "board.a2l").read_text()).items()}
    board = EmulatedBoard(params, xcp_base=board_symbol_address(elf), xcp_epk=board_symbol_address(elf, EPK_SYMBOL))
    link, board_path = PtyLink.open_pty()
    chan = _xcp_channel(tmp_path)
    k = list(params.coefs).index("eso_l2_ts")
    old = params.coefs["eso_l2_ts"].code
    data = _code_bytes(old + 9)
    with BoardThread(board, [link, CanLink("virtual", chan)], speed=1.0), Rs485Proxy(board_path) as proxy:
        app = create_application_from_config(xcp_daq.pyxcp_sxi_config(proxy.host_path), log_level=logging.CRITICAL)
        app.transport.timeout = 0.3
        with (
            Master("sxi", config=app) as xm,
            Board(open_transport(f"can:virtual:{chan}"), timeout=0.2, retries=3) as host,
        ):
            xm.connect()
            log0 = len(_log_names(host))
            xm.setMta(addr["eso_l2_ts"])
            xm.download(data[:6])
            proxy.blackout(0.15, "to_host" if lost == "answer" else "to_board")
            xm.download(data[6:])  # times out, then the handler's recovery: answered positively
            assert proxy.stats["blackout_lost"] > 0
            if lost == "answer":
                assert board.params_table()[k] == old + 9
                assert _log_names(host)[log0:] == [("param_write", 1, k)]
            else:
                assert board.params_table()[k] == old
                assert _log_names(host)[log0:] == []
            xm.disconnect()
