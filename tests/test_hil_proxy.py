"""The host against the emulated board *through the fault proxy* (hil/proxy.py): a real pty
pair on each side for RS485, two real python-can buses for CAN; no mocks.

What must hold on a faulty link (dropped, bit-flipped, duplicated, delayed, reordered units,
a blackout, a reopened port, a board reboot):
(a) a capture read out through it equals the board's own bytes (read by the test straight
    from the firmware through the link the rig does not serve) -- at 1e-3 faults per byte and
    across a 5 s link cut with the default settings -- or the host raises once the link has
    been lost for longer than its bound; (b) written parameters are exactly what the board
    holds; (c) every host call returns or raises within a bounded wall time; (d) a flash
    completes and verifies (also across a 5 s cut), or fails cleanly with the old image still
    booting; (e) a retried request acts once, and a command whose answer is lost for good
    says the board may have acted (exit 4).  Each test prints the proxy's fault counts
    and asserts the kinds it relies on are non-zero, so none can pass on a clean link.

``HILKIT_EMU_LIB=/path/mc_fw_emu.so`` runs against a prebuilt firmware library (e.g. while
the C tree is mid-edit); by default the working tree's firmware is built."""

from __future__ import annotations

import itertools
import json
import os
import re
import select
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest

from firmware_model.build import build_hash32, load_params
from hil import flash, image, protocol
from hil.emulator import BoardThread, CanLink, EmulatedBoard, PtyLink, firmware_lib
from hil.host import Board, BoardError, BoardTimeout, CaptureIncomplete
from hil.proxy import CanProxy, FaultPlan, Rs485Proxy, Scheduled, main
from hil.transport import TransportError, open_transport

PARAMS = load_params(None)
SPEC_CODES = [c.code for c in PARAMS.coefs.values()]
_LIB = os.environ.get("HILKIT_EMU_LIB")
_names = itertools.count()
CHANNELS = ["theta", "omega", "omega_ref", "iq_ref", "eso_z2"]
#: per byte on RS485 (a 250-byte packet survives with p ~ 0.6), per frame on CAN
PLANS = {
    "rs485": {"drop": 5e-4, "corrupt": 5e-4, "duplicate": 5e-4, "delay": 1e-3, "delay_s": 0.01},
    "can": {"drop": 4e-3, "corrupt": 4e-3, "duplicate": 4e-3, "delay": 4e-3, "delay_s": 0.01, "reorder": 4e-3},
}
RANDOM_KINDS = {
    "rs485": ("dropped", "corrupted", "duplicated", "delayed"),
    "can": ("dropped", "corrupted", "duplicated", "delayed", "reordered"),
}


def _new_board() -> EmulatedBoard:
    return EmulatedBoard(PARAMS, lib=firmware_lib(Path(_LIB)) if _LIB else None)


class Rig:
    """Board (served in a thread) <- board link -> proxy -> host link <- host."""

    def __init__(self, kind: str, tmp_path: Path, speed: float = 1.0, **plan):
        self.kind = kind
        self.board = _new_board()
        self.plan = FaultPlan(**{"seed": 11, **PLANS[kind], **plan})
        n = next(_names)
        if kind == "rs485":
            self.link, board_path = PtyLink.open_pty()
            self.proxy = Rs485Proxy(
                board_path, host_link=tmp_path / f"host-pty-{n}", plan=self.plan, reset_hook=self.board.reset
            )
            self.url = f"rs485:{self.proxy.host_path}"
        else:
            bchan, hchan = (f"hil_proxy_{os.getpid()}_{n}_{s}" for s in ("board", "host"))
            self.link = CanLink("virtual", bchan)
            self.proxy = CanProxy(("virtual", hchan), ("virtual", bchan), plan=self.plan, reset_hook=self.board.reset)
            self.url = f"can:virtual:{hchan}"
        self.bt = BoardThread(self.board, [self.link], speed=speed)

    def host(self, timeout: float = 0.1, retries: int = 10) -> Board:
        return Board(open_transport(self.url), timeout=timeout, retries=retries)

    def __enter__(self):
        self.bt.__enter__()
        self.proxy.start()
        return self

    def __exit__(self, *exc):
        self.proxy.stop()
        self.bt.__exit__(*exc)
        assert self.proxy.error is None, f"proxy thread failed: {self.proxy.error!r}"


@pytest.fixture(params=["rs485", "can"])
def kind(request):
    return request.param


def report(capsys, title: str, rig: Rig, host: Board | None = None) -> None:
    with capsys.disabled():
        print(
            f"\n[{title} / {rig.kind}] injected {rig.proxy.injected}, units {rig.proxy.stats['units']}"
            + (f", host {host.stats}" if host else "")
        )


def assert_random_faults(rig: Rig, kinds=None) -> None:
    inj = rig.proxy.injected
    for k in kinds or RANDOM_KINDS[rig.kind]:
        assert inj[k] > 0, f"no {k} fault injected: {inj}"


# --- the board's own view, not through any host code -----------------------------------------


class Direct:
    """Requests straight into the firmware through the link the rig does *not* serve (CAN for
    an RS485 rig, UART for a CAN rig): the reference the faulty read-out is compared with."""

    def __init__(self, rig: Rig):
        self.board, self.kind, self.seq = rig.board, rig.kind, 0x40

    def request(self, cmd: str, **fields) -> dict:
        c = protocol.PROTO.command(cmd)
        self.seq = (self.seq + 1) & 0xFF
        pkt = protocol.build_request(self.board.node, self.seq, c.id, c.request.pack(fields))
        if self.kind == "rs485":
            for data in protocol.can_segment(pkt):
                self.board.rx_can(protocol.PROTO.can_request_base + self.board.node, data)
            reasm, got = protocol.CanReassembler(), []
            for _, data in self.board.take_can():
                r = reasm.feed(data)
                if r is not None:
                    got.append(r)
        else:
            self.board.rx_uart(protocol.cobs_encode(pkt))
            got = protocol.CobsDecoder().feed(self.board.take_uart())
        assert len(got) == 1, f"direct {cmd}: {len(got)} answers"
        rsp = protocol.parse_response(got[0])
        assert rsp.status == 0 and rsp.seq == self.seq, f"direct {cmd}: status {rsp.status}"
        return c.response.unpack(rsp.payload)

    def capture(self) -> tuple[bytes, int]:
        """(the done capture's bytes, the board's CRC-32 of them)."""
        s = self.request("capture_status")
        assert s["state"] == 3
        data = bytearray()
        while len(data) < s["n_bytes"]:
            data += self.request("capture_read", offset=len(data), max_len=200)["data"]
        return bytes(data), s["crc32"]


def _capture(host: Board, length: int = 800) -> dict:
    """A done capture of a velocity step (varying data), armed and read through ``host``."""
    host.start("velocity", round(300.0 / PARAMS.spec["base"]["speed_rpm"] * 2**30))
    assert host.arm(CHANNELS, trigger="omega", edge="immediate", length=length) == length
    return host.wait_capture(timeout=5.0)


def _raw(cap) -> bytes:
    return cap.words.astype("<i4").tobytes()


def _units(rig: Rig, n_bytes: int) -> int:
    """Proxy units (bytes / frames) for about ``n_bytes`` of answers."""
    return n_bytes if rig.kind == "rs485" else n_bytes // 7


# --- (a) captures ---------------------------------------------------------------------------


@pytest.mark.gcc
def test_capture_through_faulty_link_equals_board_bytes(kind, tmp_path, capsys):
    with Rig(kind, tmp_path) as rig, rig.host() as host:
        st = _capture(host)
        cap = host.read_capture(st)
        ref, crc = Direct(rig).capture()
        assert len(ref) == 800 * len(CHANNELS) * 4 and len(set(cap.words[:, 1].tolist())) > 20  # data that varies
        assert _raw(cap) == ref and cap.crc32 == crc == protocol.crc32(ref)
        report(capsys, "capture", rig, host)
        assert_random_faults(rig)
        assert host.stats["retries"] > 0
        rig.proxy.quiet()  # the same ring again on a clean link: equal too
        assert _raw(host.read_capture()) == ref


@pytest.mark.gcc
def test_blackout_mid_capture_read_is_bounded_then_recovers(kind, tmp_path, capsys):
    """A blackout longer than the read-out's link-loss bound: it gives up within the bound."""
    with Rig(kind, tmp_path) as rig, rig.host(timeout=0.1, retries=3) as host:
        rig.proxy.quiet()
        st = _capture(host)
        ref, _ = Direct(rig).capture()
        rig.proxy.at_units(_units(rig, len(ref) // 2), "blackout", 1.0)
        t0 = time.monotonic()
        with pytest.raises(BoardTimeout, match="capture_read: no good block for"):
            host.read_capture(st, link_loss_s=0.4)
        # half the read-out (fast, clean), the bound, one attempt's timeout
        assert time.monotonic() - t0 < 1.5 + 0.4 + 0.1
        assert rig.proxy.injected["blackout_lost"] > 0
        report(capsys, "blackout mid-capture", rig, host)
        while rig.proxy.blacked_out:
            time.sleep(0.05)
        assert _raw(host.read_capture()) == ref  # the board kept it; nothing was altered


@pytest.mark.gcc
def test_missing_block_is_named(tmp_path):
    with Rig("rs485", tmp_path) as rig, rig.host(timeout=0.1, retries=2) as host:
        rig.proxy.quiet()
        st = _capture(host)
        rig.proxy.at_units(st["n_bytes"] // 2, "blackout", 1.0)
        with pytest.raises(CaptureIncomplete) as e:
            host.read_capture(st, link_loss_s=0.3)
        m = re.search(r"offset (\d+)", str(e.value))
        assert m and 0 < int(m.group(1)) < st["n_bytes"], str(e.value)
        assert e.value.offset == int(m.group(1)) == len(e.value.partial) and isinstance(e.value, BoardTimeout)
        assert f"the {e.value.offset} bytes read before it are kept" in str(e.value) and e.value.silent_s > 0.3
        rig.proxy.clear()  # the link is back (and clean): the read resumes at the missing block
        rig.proxy.quiet()
        cap = host.read_capture(st, partial=e.value.partial)
        assert cap.words.size * 4 == st["n_bytes"]


# --- (b) parameters -------------------------------------------------------------------------


@pytest.mark.gcc
def test_params_written_through_faulty_link_are_what_the_board_holds(kind, tmp_path, capsys):
    with Rig(kind, tmp_path, duplicate=PLANS[kind]["duplicate"] * 4) as rig, rig.host() as host:
        for k in range(1, 7):
            changed = list(SPEC_CODES)
            changed[10] -= k % 2
            changed[16] //= 2**k
            assert host.write_params(changed, build_hash32(PARAMS)) == len(changed)
            assert rig.board.params_table() == changed
            assert host.read_params() == (build_hash32(PARAMS), changed)
        assert host.write_param_set(PARAMS) == len(SPEC_CODES)
        assert rig.board.params_table() == SPEC_CODES
        report(capsys, "params", rig, host)
        assert_random_faults(rig, ("dropped", "corrupted", "duplicated"))
        assert host.stats["retries"] > 0


# --- (c) bounded calls ----------------------------------------------------------------------


def _bounded(bound_s: float, fn, *exc):
    t0 = time.monotonic()
    try:
        return fn(), time.monotonic() - t0
    except exc as e:
        dt = time.monotonic() - t0
        assert dt < bound_s, f"{fn} raised {e!r} after {dt:.2f} s (bound {bound_s} s)"
        return e, dt
    finally:
        assert time.monotonic() - t0 < bound_s


@pytest.mark.gcc
def test_host_never_hangs_blackout_and_reboot(kind, tmp_path, capsys):
    timeout, retries = 0.1, 2
    per_request = (retries + 1) * timeout + 0.15
    with Rig(kind, tmp_path) as rig, rig.host(timeout, retries) as host:
        # 100 % drop for a while: every call raises BoardTimeout within one request's bound
        rig.proxy.blackout(1.6)
        calls = [
            host.identify,
            host.status,
            host.capture_status,
            host.read_params,
            lambda: host.write_params(SPEC_CODES, build_hash32(PARAMS)),
        ]
        for fn in calls:
            e, _ = _bounded(per_request, fn, BoardTimeout)
            assert isinstance(e, BoardTimeout)
        assert rig.proxy.injected["blackout_lost"] > 0
        while rig.proxy.blacked_out:
            time.sleep(0.05)
        assert host.identify()["node"] == rig.board.node
        # the board reboots in the middle of a capture read-out: the capture (RAM) is gone,
        # the host is told so at once, nothing half-read is returned
        host.retries = 10
        st = _capture(host)
        rig.proxy.at_units(_units(rig, st["n_bytes"] // 2), "reset")
        e, _ = _bounded(8.0, lambda: host.read_capture(st), BoardError, BoardTimeout)
        assert isinstance(e, BoardError) and e.name == "not_ready", e
        assert rig.proxy.injected["resets"] == 1
        assert host.capture_status()["state_name"] == "idle"
        assert rig.board.params_table() == SPEC_CODES == host.read_params()[1]
        # a reboot during a blackout: bounded too, then the rebooted board answers
        host.retries = retries
        rig.proxy.blackout(0.5)
        rig.proxy.reset_board()
        e, _ = _bounded(per_request, host.status, BoardTimeout)
        assert isinstance(e, BoardTimeout)
        while rig.proxy.blacked_out:
            time.sleep(0.05)
        host.retries = 10
        assert host.status()["capture_state"] == 0
        report(capsys, "never hangs", rig, host)
        assert rig.proxy.injected["resets"] == 2


@pytest.mark.gcc
def test_disconnect_reopen_mid_capture(kind, tmp_path, capsys):
    """The proxy closes its host-side port mid read-out (RS485: the pty hangs up and a new one
    appears behind the same symlink; CAN: its bus is shut down) and reopens it: longer than the
    read-out's bound, so it stops, bounded, keeping its bytes; the next read resumes from
    them and reopens the transport itself."""
    timeout, retries = 0.1, 3
    with Rig(kind, tmp_path) as rig, rig.host(timeout, retries) as host:
        rig.proxy.quiet()  # the reopen is the fault here
        st = _capture(host)
        ref, _ = Direct(rig).capture()
        rig.proxy.at_units(_units(rig, len(ref) // 2), "reopen", 0.8)
        e, _ = _bounded(1.5 + 0.3 + timeout + 0.3, lambda: host.read_capture(st, link_loss_s=0.3), CaptureIncomplete)
        assert isinstance(e, CaptureIncomplete), repr(e)
        # RS485: the host sees the hangup (TransportError); CAN: frames lost (BoardTimeout)
        assert isinstance(e.cause, TransportError if kind == "rs485" else BoardTimeout), repr(e.cause)
        assert 0 < e.offset < len(ref) and e.partial == ref[: e.offset]
        assert rig.proxy.injected["reopens"] == 1
        while rig.proxy.blacked_out:
            time.sleep(0.05)
        assert _raw(host.read_capture(st, partial=e.partial)) == ref
        report(capsys, "reopen", rig, host)


# --- (d) flashing ---------------------------------------------------------------------------


def _img(n: int, version: str, seed: int) -> image.Image:
    import random

    return image.Image("dsp", image.parse_version(version), random.Random(seed).randbytes(n), f"mc_fw {version}")


@pytest.mark.slow
@pytest.mark.gcc
def test_flash_through_lossy_link(kind, tmp_path, capsys):
    v1, v2, v3 = _img(2048, "0.1.0", 1), _img(8 * 1024, "0.2.0", 2), _img(8 * 1024, "0.3.0", 3)
    with Rig(kind, tmp_path, speed=0.5) as rig, rig.host(timeout=0.15) as host:
        rig.proxy.quiet()
        flash.flash_image(host, v1)
        rig.proxy.reset_board()
        rig.proxy.noisy()
        # a lossy link: the flash completes and verifies, and the new image boots
        res = flash.flash_with_resume(host, v2)
        assert res.blocks_sent == res.blocks_total == 64 and not res.skipped
        assert_random_faults(rig, ("dropped", "corrupted"))
        assert host.stats["retries"] > 0
        rig.proxy.reset_board()
        ident = host.identify()
        assert (ident["image_version"], ident["image_crc32"]) == (v2.version, v2.crc32)
        # the link dies half-way for longer than the link-loss bound and the board reboots: a
        # clean, bounded failure, and the image that ran before still boots
        host.timeout, host.retries = 0.1, 5

        def cut(done, total):
            if done == total // 2 and not rig.proxy.blacked_out:
                rig.proxy.blackout(30)

        t0 = time.monotonic()
        with pytest.raises(BoardTimeout, match="longer than the link-loss bound of 1 s"):
            flash.flash_with_resume(host, v3, progress=cut, link_loss_s=1.0)
        # half the blocks, the bound, then at most one identify of (retries + 1) x timeout
        assert time.monotonic() - t0 < 4.0 + 1.0 + 6 * 0.1 + 0.5
        rig.proxy.reset_board()
        rig.proxy.clear()
        host.retries = 10
        ident = host.identify()
        assert (ident["image_version"], ident["image_crc32"]) == (v2.version, v2.crc32)
        assert host.request("flash_status")["state"] == 0
        report(capsys, "flash", rig, host)
        assert rig.proxy.injected["resets"] == 3 and rig.proxy.injected["blackout_lost"] > 0


# --- the CAN proxy on udp_multicast; the command line ------------------------------------------


@pytest.mark.gcc
def test_can_proxy_udp_multicast(tmp_path, capsys):
    """Two multicast groups: the board on one, the host on the other, only the proxy joins
    both (its own frames echoed back by udp_multicast must not be forwarded again)."""
    base, port = os.getpid() % 100 * 2 + 20, 43114 + os.getpid() % 200
    hgrp, bgrp = f"239.74.164.{base}", f"239.74.164.{base + 1}"
    board = _new_board()
    link = CanLink("udp_multicast", bgrp, port=port)  # another port: see CanProxy's doc
    plan = FaultPlan(seed=5, drop=5e-3, corrupt=5e-3)
    with (
        BoardThread(board, [link]),
        CanProxy(("udp_multicast", hgrp), ("udp_multicast", bgrp, {"port": port}), plan) as px,
        Board(open_transport(f"can:udp_multicast:{hgrp}"), timeout=0.15, retries=10) as host,
    ):
        for _ in range(4):
            assert host.read_params() == (build_hash32(PARAMS), SPEC_CODES)
        assert host.write_param_set(PARAMS) == len(SPEC_CODES)
        with capsys.disabled():
            print(f"\n[udp_multicast] injected {px.injected}, host {host.stats}")
        st = px.stats
        assert st["dropped"] > 0 and st["corrupted"] > 0
        # no echo forwarded again and no answer around the proxy: a stale answer only after a retry
        assert st["to_board.units"] < st["to_host.units"] and host.stats["stale"] <= host.stats["retries"]
        assert "param_write" in [e["name"] for e in host.read_log()]


def test_schedule_and_plan_parsing():
    assert Scheduled.parse("2.5:blackout:1") == Scheduled(2.5, "blackout", 1.0, "s")
    assert Scheduled.parse("#4000:reset") == Scheduled(4000, "reset", 0.0, "units")
    for bad in ("2:explode", "blackout", "1:2:3:4"):
        with pytest.raises(ValueError):
            Scheduled.parse(bad)
    with pytest.raises(ValueError, match="outside"):
        FaultPlan(drop=1.5)
    with pytest.raises(ValueError, match="directions"):
        FaultPlan(directions=("sideways",))
    assert main(["--rs485", "nocolon"]) == 2
    for bad in ({"can_corrupt": "bits"}, {"can_retry_s": float("nan")}, {"can_retry_s": -1e-3}):
        with pytest.raises(ValueError, match="can_"):
            FaultPlan(**bad)
    with pytest.raises(SystemExit) as e:  # argparse's refusal of a choice: exit 2, the option named
        main(["--can", "virtual:a,virtual:b", "--can-corrupt", "bits"])
    assert e.value.code == 2


def test_can_corrupt_crc_delivers_every_frame_once_unchanged_in_order_late():
    """``can_corrupt="crc"``: a frame hit on the wire is what the bus makes of it -- rejected by
    every receiver's CRC check and sent again by its sender: it arrives once, unchanged, in its
    place, ``can_retry_s`` later (the frames after it behind it); ``flip`` changes a data bit."""
    chan = f"crc_{os.getpid()}"
    for mode in ("crc", "flip"):
        plan = FaultPlan(corrupt=1.0, can_corrupt=mode, can_retry_s=0.02, directions=("to_board",))
        with (
            can.Bus(interface="virtual", channel=chan + "_h") as host,
            can.Bus(interface="virtual", channel=chan + "_b") as board,
            CanProxy(("virtual", chan + "_h"), ("virtual", chan + "_b"), plan=plan) as px,
        ):
            sent = [bytes([k, 0x55, 0xAA, k]) for k in range(10)]
            t0 = time.monotonic()
            for d in sent:
                host.send(can.Message(arbitration_id=0x123, data=d, is_extended_id=False))
            got = []
            while len(got) < len(sent):
                m = board.recv(timeout=2.0)
                assert m is not None, got
                got.append(bytes(m.data))
            dt = time.monotonic() - t0
            assert px.stats["to_board.corrupted"] == len(sent)
        if mode == "crc":
            assert got == sent and dt >= len(sent) * 0.02
        else:
            assert all(g != d and len(g) == len(d) for g, d in zip(got, sent))
            assert all(
                bin(int.from_bytes(g, "big") ^ int.from_bytes(d, "big")).count("1") == 1 for g, d in zip(got, sent)
            )


@pytest.mark.gcc
def test_cli_rs485_between_board_and_host(tmp_path, capsys):
    """``python -m hil.proxy --rs485 HOST:BOARD`` as its own process between a board and a host,
    with a scripted blackout; the statistics it prints on SIGTERM count the faults."""
    board = _new_board()
    link, board_path = PtyLink.open_pty()
    host_pty = tmp_path / "hil-host"
    with BoardThread(board, [link]):
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "hil.proxy",
                "--rs485",
                f"{host_pty}:{board_path}",
                "--drop",
                "2e-3",
                "--corrupt",
                "2e-3",
                "--seed",
                "3",
                "--schedule",
                "#3000:blackout:0.3",
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            assert select.select([proc.stdout], [], [], 20)[0], "proxy not ready within 20 s"
            assert proc.stdout.readline().startswith("ready: fault proxy rs485")
            with Board(open_transport(f"rs485:{host_pty}"), timeout=0.1, retries=10) as host:
                for _ in range(12):
                    assert host.read_params()[1] == SPEC_CODES
        finally:
            proc.terminate()
            out, _ = proc.communicate(timeout=10)
    assert proc.returncode == 0
    stats = json.loads(out.strip().splitlines()[-1].split("faults: ", 1)[1])
    with capsys.disabled():
        print(f"\n[cli rs485] {stats}")
    assert stats["dropped"] > 0 and stats["corrupted"] > 0 and stats["blackout_lost"] > 0
    assert not host_pty.exists()  # the symlink is removed on exit


# --- (e) resumable read-out, a flash across a cut, outcome reporting: default settings --------

#: "1e-3 faults per byte": each kind at 1e-3 per byte in both directions, as the README's proxy
#: example; 3e-3 of them destroy a byte, so a full 484-byte capture block arrives intact with
#: p ~ 0.23 and the read-out fails on every run when it stops at one block's retries
NOISY_1E3 = {"drop": 1e-3, "corrupt": 1e-3, "duplicate": 1e-3, "delay": 1e-3, "delay_s": 0.02}


def _cli(argv: list[str], capsys) -> tuple[int, str, str, float]:
    from firmware_model.cli.hilkit import main

    t0 = time.monotonic()
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err, time.monotonic() - t0


def _codes(path: Path) -> bytes:
    """A saved capture trace back to the board's i32 words (codes >> the channel's shift)."""
    from firmware_model.sim.trace import Trace

    tr = Trace.load(path)
    cols = [
        (tr[f"{c}_code"].astype("int64") >> protocol.PROTO.channels[c].shift) for c in ("omega", "omega_ref", "iq_ref")
    ]
    return np.column_stack(cols).astype("<i4").tobytes()


@pytest.mark.slow
@pytest.mark.gcc
def test_capture_cli_at_1e3_per_byte_with_defaults(tmp_path, capsys):
    """`hilkit board capture` with every link setting at its default through 1e-3 faults per
    byte: it succeeds, and its bytes equal the board's own and a clean re-read of the capture."""
    with Rig("rs485", tmp_path, **NOISY_1E3) as rig:
        noisy, clean = tmp_path / "noisy.npz", tmp_path / "clean.npz"
        rc, out, err, dt = _cli(
            ["board", "capture", "--link", rig.url, "--level", "50", "--step-velocity-rpm", "300", "--out", str(noisy)],
            capsys,
        )
        assert rc == 0, err
        assert "captured 1000 samples x 3 channels, 12000 bytes" in out, out
        inj = dict(rig.proxy.injected)
        ref, crc = Direct(rig).capture()
        assert _codes(noisy) == ref and len(ref) == 12000 and crc == protocol.crc32(ref)
        assert len(set(np.frombuffer(ref, "<i4")[0::3].tolist())) > 20  # omega varies: not a constant ring
        rig.proxy.quiet()
        rc, _, err, _ = _cli(["board", "capture", "--link", rig.url, "--read-only", "--out", str(clean)], capsys)
        assert rc == 0, err
        assert _codes(clean) == _codes(noisy)
        with capsys.disabled():
            print(f"\n[capture cli 1e-3/byte / rs485] {dt:.2f} s, injected {inj}")
        assert all(inj[k] >= 5 for k in ("dropped", "corrupted", "duplicated", "delayed")), inj
        assert dt < 60


@pytest.mark.slow
@pytest.mark.gcc
def test_capture_readout_survives_5s_link_cut(kind, tmp_path, capsys):
    """Default settings; the host-side port closes for 5 s mid read-out (RS485: the pty hangs
    up, the host must reopen it; CAN: the bus is gone): the read-out rides it out."""
    with Rig(kind, tmp_path) as rig, Board(open_transport(rig.url)) as host:
        rig.proxy.quiet()
        st = _capture(host)
        ref, _ = Direct(rig).capture()
        rig.proxy.at_units(_units(rig, len(ref) // 2), "reopen", 5.0)
        t0 = time.monotonic()
        cap = host.read_capture(st)
        dt = time.monotonic() - t0
        assert _raw(cap) == ref and cap.crc32 == protocol.crc32(ref)
        assert (
            rig.proxy.injected["reopens"] == 1
            and rig.proxy.stats["blackout_lost"] + rig.proxy.stats["disconnect_lost"] + host.stats["retries"] > 0
        )
        assert 5.0 <= dt < 5.0 + 4.0, dt  # the cut, then back within a few attempts (the bound is 10 s)
        if kind == "rs485":
            assert host.stats["reconnects"] >= 1  # the hung-up pty was reopened
        report(capsys, f"5 s cut mid-capture, {dt:.2f} s", rig, host)


@pytest.mark.slow
@pytest.mark.gcc
def test_flash_cli_survives_5s_link_cut(tmp_path, capsys):
    """`hilkit board flash` with its defaults; the pty hangs up for 5 s half-way: it reopens,
    resumes the board's session (the missing blocks only) and commits; the image boots."""
    img = _img(16 * 1024, "0.4.0", 4)
    f = img.save(tmp_path / "fw.hkimg")
    with Rig("rs485", tmp_path) as rig:
        rig.proxy.quiet()
        rig.proxy.at_units(9000, "reopen", 5.0)  # ~141 bytes per 128-byte block: half-way
        rc, out, err, dt = _cli(["board", "flash", str(f), "--link", rig.url], capsys)
        assert rc == 0, err
        assert "resumed" in out and "link lost after" in out and "committed" in out, out
        assert "/128 blocks sent" in out and 5.0 <= dt < 5.0 + 8.0, (dt, out)
        assert rig.proxy.injected["reopens"] == 1
        rig.proxy.reset_board()
        with rig.host() as h:
            ident = h.identify()
        assert (ident["image_version"], ident["image_crc32"]) == (img.version, img.crc32)
        with capsys.disabled():
            print(f"\n[flash cli, 5 s cut / rs485] {dt:.2f} s: {out.strip().splitlines()[-1]}")


@pytest.mark.gcc
def test_resumed_flash_refuses_another_board(tmp_path):
    """A reopened link that leads to another board (a re-enumerated adapter, a recycled pty):
    the resumed flash sees a different identify and stops before writing anything."""
    with Rig("rs485", tmp_path) as rig, rig.host() as host:
        rig.proxy.quiet()
        before = host.identify()
        res = flash.FlashResult(board={**before, "spec_hash32": before["spec_hash32"] ^ 1})  # the first board's
        with pytest.raises(flash.FlashError, match=r"identifies differently \(spec_hash32 .*\): not resumed"):
            flash.flash_image(host, _img(2048, "0.5.0", 5), result=res)
        assert host.request("flash_status")["state"] == 0 and "flash_begin" not in _events(rig)


def _events(rig: Rig) -> list[str]:
    d = Direct(rig)
    out, first = [], 0
    while True:
        r = d.request("log_read", first=first)
        ents = r["entries"]
        size = protocol.PROTO.log_entry.size
        out += [
            protocol.PROTO.events[protocol.PROTO.log_entry.unpack(ents[k : k + size])["event"]][0]
            for k in range(0, len(ents), size)
        ]
        if r["next"] == r["first"]:
            return out
        first = r["next"]


@pytest.mark.slow
@pytest.mark.gcc
def test_outcome_reported_and_retries_act_once(tmp_path, capsys):
    """Through the proxy, answers cut after the board got the request: lost once, the retry is
    answered from the reply cache and the board acts once (exit 0); lost for good, the CLI
    says what the board may have done and how to check (exit 4), and still it acted once; a
    command that failed before sending anything that acts says so (exit 3)."""
    with Rig("rs485", tmp_path) as rig:
        rig.proxy.quiet()
        link = ["--link", rig.url]
        # lost once (0.3 s: two attempts of the default 0.2 s): answered by the reply cache
        rig.proxy.cut_answers("param_write", 0.3)
        rig.proxy.cut_answers("motion_start", 0.3)
        rc, _, err, _ = _cli(["board", "params", "--write", *link], capsys)
        assert rc == 0, err
        rc, _, err, _ = _cli(["board", "step", "--velocity-rpm", "100", *link], capsys)
        assert rc == 0, err
        ev = _events(rig)
        assert ev.count("param_write") == 1 and ev.count("motion_start") == 1 and ev.count("retry_answered") >= 2, ev
        assert rig.proxy.injected["answers_cut"] == 2
        # lost for good (longer than the 4 attempts x 0.2 s): exit 4, the outcome line
        for cmd, argv in (("motion_start", ["step", "--velocity-rpm", "200"]), ("param_write", ["params", "--write"])):
            before = _events(rig).count(cmd)
            rig.proxy.cut_answers(cmd, 1.5)
            rc, _, err, _ = _cli(["board", *argv, *link], capsys)
            lines = err.strip().splitlines()
            assert rc == 4 and len(lines) == 2, err
            assert lines[0].startswith("hilkit: board: no valid answer") and f" to {cmd} (4 attempts" in lines[0]
            assert lines[1].startswith(
                f"hilkit: board: the board may have acted: {cmd} sent without an answer -- "
                f"check with `hilkit board log --link {rig.url}`"
            ), lines[1]
            if cmd == "motion_start":
                assert lines[1].endswith(f"the axis may be moving: `hilkit board stop --link {rig.url}`")
            else:
                assert f"`hilkit board params --link {rig.url}`" in lines[1]
            while rig.proxy.blacked_out:
                time.sleep(0.05)
            assert _events(rig).count(cmd) == before + 1  # sent four times, acted once
            rc, _, err, _ = _cli(["board", "stop", *link], capsys)  # a parameter write is refused while moving
            assert rc == 0, err
        # a capture armed, then the trigger never comes: the arm is reported
        rc, _, err, _ = _cli(
            ["board", "capture", *link, "--level", "3000", "--wait", "0.3", "--out", str(tmp_path / "never.npz")],
            capsys,
        )
        lines = err.strip().splitlines()
        assert rc == 4 and "not done after 0.3 s" in lines[0], err
        assert "the board may have acted: capture_arm answered -- check with" in lines[1], err
        assert not (tmp_path / "never.npz").exists()
        # the link is down before anything that acts was sent: exit 3, and it says so
        rig.proxy.blackout(1e9)  # until cleared: however long the command takes to start
        try:
            rc, _, err, _ = _cli(["board", "params", "--write", *link], capsys)
        finally:
            rig.proxy.clear()
        lines = err.strip().splitlines()
        assert rc == 3 and " to identify (4 attempts" in lines[0], err
        assert lines[1] == "hilkit: board: the board did not act: no request that changes its state was sent"
