"""The host talking to the emulated board (the real firmware C, gcc) over real links: a pty
pair for RS485 (pyserial on the slave) and a python-can ``virtual`` bus for CAN; the
``udp_multicast`` bus (separate processes) when msgpack is installed.

Identify, parameter round trip (equal codes), hash mismatch refused (host and board),
a triggered capture read out in CRC-checked blocks and saved as a Trace, corrupted frames
detected and retried, a silent board giving a bounded, clear timeout; what the host records of
the state-changing requests it sent (the outcome a failed command reports), and a vendor flash
tool that ran and failed reported as having maybe acted."""

from __future__ import annotations

import itertools
import os
import select
import subprocess
import sys
import time

import numpy as np
import pytest

from firmware_model.build import build_hash32, load_params
from firmware_model.sim.trace import Trace
from hil import protocol
from hil.emulator import BoardThread, CanLink, EmulatedBoard, PtyLink
from hil.host import Board, BoardError, BoardTimeout, HashMismatch, capture_to_trace
from hil.transport import TransportError, open_transport

PARAMS = load_params(None)
_bus_names = itertools.count()


def _start(kind: str, **link_kw):
    board = EmulatedBoard(PARAMS)
    if kind == "rs485":
        link, path = PtyLink.open_pty(**link_kw)
        url = f"rs485:{path}"
    else:
        chan = f"hil_test_{os.getpid()}_{next(_bus_names)}"
        link = CanLink("virtual", chan, **link_kw)
        url = f"can:virtual:{chan}"
    return board, link, url


@pytest.fixture(params=["rs485", "can"])
def kind(request):
    return request.param


@pytest.fixture
def rig(kind):
    board, link, url = _start(kind)
    with BoardThread(board, [link], speed=2.0):
        with Board(open_transport(url), timeout=0.2, retries=3) as host:
            yield board, link, host


@pytest.mark.gcc
def test_identify(rig):
    board, _, host = rig
    ident = host.identify()
    assert ident["spec_hash32"] == PARAMS.spec_hash32
    assert ident["build_hash32"] == build_hash32(PARAMS) != PARAMS.spec_hash32
    assert ident["proto_version"] == protocol.PROTO.version
    assert ident["n_params"] == len(PARAMS.coefs)
    assert ident["n_channels"] == len(protocol.PROTO.channels)
    assert ident["sample_hz"] == PARAMS.spec["rates"]["velocity_loop_hz"]
    assert host.last_rtt_s < 0.1


@pytest.mark.gcc
def test_param_roundtrip_equal_codes(rig):
    board, _, host = rig
    h, codes = host.read_params()
    assert h == build_hash32(PARAMS)
    assert codes == [c.code for c in PARAMS.coefs.values()]
    # write a changed (in-format) set, read back equal codes, then restore the spec's set
    changed = list(codes)
    changed[10] -= 1
    changed[16] //= 2
    assert host.write_params(changed, build_hash32(PARAMS)) == len(codes)
    assert host.read_params()[1] == changed
    assert board.params_table() == changed
    assert host.write_param_set(PARAMS) == len(codes)
    assert host.read_params()[1] == codes


@pytest.mark.gcc
def test_hash_mismatch_refused(rig):
    board, _, host = rig
    before = host.status()["rx_packets"]
    with pytest.raises(HashMismatch, match="build hash"):
        host.write_params([1] * 3, build_hash32(PARAMS) ^ 1)
    with pytest.raises(HashMismatch, match="build hash"):  # the spec hash is not the write's
        host.write_params([1] * 3, PARAMS.spec_hash32)
    # the host sent identify only, never the write
    log = [e["name"] for e in host.read_log()]
    assert "param_write" not in log and "param_refused" not in log
    assert host.status()["rx_packets"] >= before
    # the board refuses it too (a host that skips the check)
    with pytest.raises(BoardError) as e:
        host.request("param_write", build_hash32=build_hash32(PARAMS) ^ 1, first=0, count=1, codes=[5])
    assert e.value.name == "hash_mismatch"
    with pytest.raises(BoardError) as e:  # a code outside its format
        host.request("param_write", build_hash32=build_hash32(PARAMS), first=0, count=1, codes=[-1])
    assert e.value.name == "range"
    assert board.params_table() == [c.code for c in PARAMS.coefs.values()]


def _spec_variant(tmp_path, name: str, edits: dict):
    """Params of the default spec with ``edits`` (old -> new text, each once)."""
    from firmware_model.spec.schema import default_spec_path

    text = default_spec_path().read_text()
    for a, b in edits.items():
        assert text.count(a) == 1, a
        text = text.replace(a, b)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return load_params(path)


@pytest.mark.gcc
@pytest.mark.parametrize(
    "edits, what",
    [
        (
            {"csmc_c2        = { sif = [0, 12, 16] }": "csmc_c2        = { sif = [0, 13, 16] }"},
            "formats: formats.coefficients.csmc_c2",
        ),
        ({"alpha = 0.6843": "alpha = 0.6"}, "tables: power_table"),
        ({"current_kp = 21.99 ": "current_kp = 25.0 "}, "FPGA (build-time) codes: cur_kp"),
    ],
)
def test_parameter_set_of_another_build_refused(rig, tmp_path, edits, what):
    """A set whose build differs (a format, alpha -> the power table, an FPGA gain) is refused
    by the host before anything is sent, naming both hashes and what differs."""
    board, _, host = rig
    other = _spec_variant(tmp_path, "other", edits)
    assert build_hash32(other) != build_hash32(PARAMS)
    with pytest.raises(HashMismatch) as e:
        host.write_param_set(other)
    msg = str(e.value)
    assert f"{build_hash32(other):#010x}" in msg and f"{build_hash32(PARAMS):#010x}" in msg and what in msg, msg
    assert "param_write" not in [x["name"] for x in host.read_log()]
    assert board.params_table() == [c.code for c in PARAMS.coefs.values()]


@pytest.mark.gcc
def test_errors_are_answered(rig):
    _, _, host = rig
    with pytest.raises(BoardError) as e:
        host.request("capture_read", offset=0, max_len=64)
    assert e.value.name == "not_ready"
    with pytest.raises(BoardError) as e:
        host.request("param_read", first=20, count=10)
    assert e.value.name == "bad_argument"
    with pytest.raises(BoardError) as e:
        host.request(
            "capture_arm", trig_channel=99, edge=0, decimation=1, pre_trigger=0, length=10, level=0, channels=b"\x00"
        )
    assert e.value.name == "bad_argument"
    # an unknown command id, sent raw
    host.seq = (host.seq + 1) & 0xFF
    host.t.send(
        protocol.build_response(0, 0, 0, 0)[:0]
        or bytes([host.node, host.seq, 0x7E]) + protocol.crc16(bytes([host.node, host.seq, 0x7E])).to_bytes(2, "big")
    )
    rsp = protocol.parse_response(host.t.recv(1.0))
    assert rsp.status == protocol.PROTO.errors["unknown_command"] and rsp.seq == host.seq


@pytest.mark.gcc
def test_triggered_capture_to_trace(rig, tmp_path):
    board, _, host = rig
    chans = ["theta", "omega", "omega_ref", "iq_ref", "eso_z2", "sat"]
    level = round(50.0 / PARAMS.spec["base"]["speed_rpm"] * 2 ** PARAMS.signals["omega"].fmt.f)
    n = host.arm(chans, trigger="omega", level_code=level, edge="rising", pre_trigger=200, length=1500, decimation=2)
    assert n == 1500
    time.sleep(0.3)  # let the pre-trigger history fill (400 periods = 40 ms of board time)
    assert host.capture_status()["state_name"] == "armed"
    host.start("velocity", round(300.0 / PARAMS.spec["base"]["speed_rpm"] * 2**30))
    st = host.wait_capture(timeout=5.0)
    cap = host.read_capture(st)  # CRC-16 per block, then CRC-32 of the whole
    host.stop()
    assert cap.words.shape == (1500, len(chans))
    assert cap.crc32 == protocol.crc32(cap.words.astype("<i4").tobytes())
    tr = capture_to_trace(cap, PARAMS, {"link": str(host.t)})
    # the trigger sample is the first at or above the level, its predecessor below
    w = tr["omega_code"]
    assert w[200] >= level > w[199]
    assert tr.t[200] == 0.0 and np.isclose(tr.t[1] - tr.t[0], 2 / PARAMS.spec["rates"]["velocity_loop_hz"])
    # the step reaches the board between two samples: the speed crosses 50 rpm a few samples later
    k_step = int(np.flatnonzero(tr["omega_ref"] != 0)[0])
    assert 190 <= k_step <= 200 and np.all(tr["omega_ref"][:k_step] == 0)
    assert tr["omega_ref"][-1] == pytest.approx(300.0, abs=1e-3)
    assert np.max(np.abs(tr["iq_ref"])) <= PARAMS.spec["inverter"]["current_limit_a"] + 1e-6
    assert tr["omega"][-1] > 100  # the ideal-current plant really turned
    saved = Trace.load(tr.save(tmp_path / "capture.npz"))
    assert saved.names == tr.names and np.array_equal(saved["omega_code"], w)
    assert saved.meta["crc32"] == f"{cap.crc32:#010x}"
    ev = [e["name"] for e in host.read_log()]
    assert ev.index("capture_armed") < ev.index("capture_triggered") < ev.index("capture_done")


@pytest.mark.gcc
def test_corrupted_request_and_response_retried(kind):
    hits = {"rx": 0, "tx": 0}

    def flip_first(key):
        def f(data: bytes) -> bytes:
            if hits[key] == 0 and len(data) > 2:
                hits[key] += 1
                b = bytearray(data)
                b[2] ^= 0x10 if b[2] not in (0x10, 0x00) else 0x01  # never create or remove a delimiter
                return bytes(b)
            return data

        return f

    board, link, url = _start(kind, mangle_rx=flip_first("rx"))
    with BoardThread(board, [link], speed=2.0), Board(open_transport(url), timeout=0.15, retries=3) as host:
        assert host.identify()["spec_hash32"] == PARAMS.spec_hash32
        assert hits["rx"] == 1 and host.stats["retries"] >= 1
        st = host.status()
        assert st["rx_crc_errors"] + st["rx_framing_errors"] >= 1
        # now corrupt one answer: the host sees a bad packet, repeats the seq, the board
        # answers from its reply cache without executing the write again
        link.mangle_tx = flip_first("tx")
        retries = host.stats["retries"]
        assert host.write_param_set(PARAMS) == len(PARAMS.coefs)
        assert hits["tx"] == 1 and host.stats["retries"] > retries
        names = [e["name"] for e in host.read_log()]
        assert "retry_answered" in names and names.count("param_write") == 1


@pytest.mark.gcc
def test_silent_board_times_out_bounded(kind):
    board, link, url = _start(kind)
    link.silent = True
    with BoardThread(board, [link]), Board(open_transport(url), timeout=0.1, retries=2) as host:
        t0 = time.monotonic()
        with pytest.raises(BoardTimeout, match=r"no valid answer from node 1 .* identify \(3 attempts x 0.1 s"):
            host.identify()
        assert time.monotonic() - t0 < 0.6


@pytest.mark.gcc
def test_transport_close_and_reconnect():
    board, link, url = _start("rs485")
    with BoardThread(board, [link]):
        t = open_transport(url)
        host = Board(t)
        assert host.identify()["node"] == 1
        t.reconnect()
        assert host.identify()["node"] == 1 and t.stats["reconnects"] == 1
        t.close()
        with pytest.raises(TransportError, match="closed"):
            host.identify()
        t.close()  # idempotent
    with pytest.raises(TransportError, match="cannot open"):
        open_transport("rs485:/nonexistent/tty")
    with pytest.raises(ValueError):
        open_transport("spi:0")


def test_rs485_mode_profile():
    # a pty refuses the RS485 ioctls: "auto" falls back, "on" fails with a clear message
    link, path = PtyLink.open_pty()
    try:
        with open_transport(f"rs485:{path}") as t:
            assert t.rs485_active is False
        with pytest.raises(TransportError, match="RS485 mode requested"):
            open_transport(f"rs485:{path}", rs485="on")
    finally:
        link.close()


@pytest.mark.gcc
def test_udp_multicast_other_process():
    chan = f"239.74.163.{os.getpid() % 200 + 10}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "firmware_model.cli.hilkit", "board", "emulate", "--can", f"udp_multicast:{chan}"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        # the board process may build the firmware first: wait (bounded) for its "ready" line
        deadline, seen = time.monotonic() + 60, []
        while time.monotonic() < deadline and not any("ready" in ln for ln in seen):
            if select.select([proc.stdout], [], [], 1.0)[0]:
                line = proc.stdout.readline()
                assert line, f"board process ended before ready: {seen}"
                seen.append(line)
        assert any("ready" in ln for ln in seen), f"board not ready within 60 s: {seen}"
        with Board(open_transport(f"can:udp_multicast:{chan}", frame_gap_s=0.0002), timeout=0.5) as host:
            assert host.identify()["spec_hash32"] == PARAMS.spec_hash32
            assert host.read_params()[1] == [c.code for c in PARAMS.coefs.values()]
    finally:
        proc.terminate()
        proc.wait(timeout=5)


@pytest.mark.gcc
def test_outcome_of_state_changing_requests(kind):
    """What the board may have done, as `Board` records it: reads do not count, a refusal did
    not act, an answered write did, one sent into silence may have."""
    board, link, url = _start(kind)
    with BoardThread(board, [link], speed=2.0), Board(open_transport(url), timeout=0.1, retries=1) as host:
        host.identify()
        host.read_params()
        host.capture_status()
        assert host.may_have_acted() == [] and host.outcome == {}
        with pytest.raises(BoardError):  # refused (bad channel id): nothing applied
            host.request(
                "capture_arm",
                trig_channel=99,
                edge=0,
                decimation=1,
                pre_trigger=0,
                length=10,
                level=0,
                channels=b"\x00",
            )
        assert host.may_have_acted() == []
        host.start("velocity", 0)
        host.stop()
        host.stop()
        link.silent = True
        with pytest.raises(BoardTimeout):
            host.stop()
        assert host.outcome == {"motion_start": [1, 0], "motion_stop": [2, 1]}
        assert host.may_have_acted() == [
            "motion_start answered",
            "motion_stop answered (x2)",
            "motion_stop sent without an answer",
        ]


def test_vendor_tool_that_fails_may_have_acted(tmp_path, monkeypatch, capsys):
    """A vendor tool that ran and failed may have programmed part of the target: exit 4 and
    the line saying so; one that is not there did nothing: exit 3."""
    from firmware_model.cli.hilkit import main
    from hil import image

    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    tool = bin_dir / "openFPGALoader"
    tool.write_text("#!/bin/sh\necho 'erase ok, write failed at 0x4000' >&2\nexit 1\n")
    tool.chmod(0o755)
    bench = tmp_path / "bench.toml"
    bench.write_text('[flash.fpga]\ntool = "openfpgaloader"\ncable = "usb-blaster"\n')
    img = image.Image("fpga", 1, b"\x02" * 64).save(tmp_path / "fpga.hkimg")
    monkeypatch.setenv("PATH", str(bin_dir))
    assert main(["board", "flash", str(img), "--bench", str(bench)]) == 4
    lines = capsys.readouterr().err.strip().splitlines()
    assert "openFPGALoader failed (exit 1): erase ok, write failed at 0x4000" in lines[0], lines
    assert lines[1].startswith(
        "hilkit: board flash: the board may have acted: openFPGALoader ran and failed, "
        "the FPGA may be partly programmed"
    ), lines
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    assert main(["board", "flash", str(img), "--bench", str(bench)]) == 3
    assert "may have acted" not in capsys.readouterr().err


@pytest.mark.gcc
@pytest.mark.parametrize("forged", [1, 3])
def test_a_block_with_wrong_bytes_and_a_valid_crc16_is_read_again(forged):
    """What a CRC-16 lets through now and then on a noisy link (a broken packet that happens
    to pass: 2**-16 each): the first capture_read answer of a read-out with a data byte changed
    and its CRC-16 re-sealed.  The whole's CRC-32 catches it and the capture is read again from the start;
    forged in every read-out, the host gives up after CAPTURE_REREADS re-reads."""
    from hil.host import CAPTURE_REREADS

    left = {"n": forged}
    dec = protocol.CobsDecoder()

    def forge(data: bytes) -> bytes:
        out = bytearray()
        for pkt in dec.feed(data):
            rsp = protocol.parse_response(pkt)
            first = rsp.payload[:4] == bytes(4)  # offset 0: the first block of a read-out
            if rsp.cmd == protocol.PROTO.command("capture_read").id and first and left["n"] > 0:
                left["n"] -= 1
                body = bytearray(pkt[:-2])
                body[-1] ^= 0xFE  # the block's last data byte
                pkt = protocol._seal(bytes(body))
            out += protocol.cobs_encode(pkt)
        return bytes(out)

    board, link, url = _start("rs485", mangle_tx=forge)
    with BoardThread(board, [link], speed=2.0), Board(open_transport(url), timeout=0.2, retries=3) as host:
        host.arm(["theta", "omega"], trigger="omega", edge="immediate", length=600)
        st = host.wait_capture(timeout=5.0)
        if forged <= CAPTURE_REREADS:
            cap = host.read_capture(st)
            assert cap.crc32 == protocol.crc32(cap.words.astype("<i4").tobytes()) == st["crc32"]
            assert host.stats["capture_rereads"] == forged and left["n"] == 0
        else:
            with pytest.raises(BoardError, match="CRC-32 of the whole capture"):
                host.read_capture(st)
            assert host.stats["capture_rereads"] == CAPTURE_REREADS + 1
