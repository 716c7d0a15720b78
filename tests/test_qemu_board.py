"""The qemu-m3 board: the firmware as Cortex-M3 machine code (arm-none-eabi-gcc) under
``qemu-system-arm -M mps2-an385``, reached over a real TCP socket with pyserial (hil/qemu_m3.py).

- the same bench run (parameters, step, triggered capture) on the QEMU board and on the
  host-built board gives the same capture, word for word (``==``);
- identify / params / log / reset over the link;
- flash replaces the image: after the keyed reset the new image runs (its own capture ring
  size, compiled in, is what identify reports), also after QEMU restarts on the same flash file;
- refused images (another target, a CRC-32 that does not match, a bad block CRC) leave the old
  image running; a committed image that is no program for this board is passed over at boot;
- SIGKILL of QEMU at seeded random points of a flash never leaves a board without a flashed image.

No skips: without the toolchain or QEMU every test fails naming scripts/setup.sh.
"""

from __future__ import annotations

import json
import random
import select
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from firmware_model.cli.hilkit import main
from firmware_model.sim.trace import Trace
from firmware_model.spec.schema import default_spec_path
from hil import flash, image, protocol, qemu_m3
from hil.emulator import BoardThread, EmulatedBoard, PtyLink
from hil.host import Board, BoardError, BoardTimeout
from hil.transport import TransportError, open_transport

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.qemu


@pytest.fixture(scope="module")
def built():
    """The image of the sources (-O2, the firmware's ring) and a variant with an 8192-word
    ring: a different program whose identify says so."""
    return qemu_m3.build(), qemu_m3.build(ring_words=8192)


def _host(q: qemu_m3.QemuBoard, timeout: float = 0.3, retries: int = 2) -> Board:
    return Board(open_transport(f"rs485:{q.url}"), timeout=timeout, retries=retries)


def test_missing_toolchain_names_setup_sh(monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(qemu_m3.ToolMissing, match=r"scripts/setup\.sh"):
        qemu_m3.build()


def _bench(d: Path, link: str, name: str, scenario: str, spec: Path | None = None) -> Path:
    f = d / f"{name}.toml"
    spec_line = f'spec = "{spec}"\n' if spec else ""
    f.write_text(
        f'[bench]\nname = "{name}"\nout = "{d / ("out-" + name)}"\n{spec_line}\n[board]\nlink = "{link}"\ntimeout_s = 0.3\n\n'
        f"[scenario]\n{scenario}\nduration_s = 0.03\n\n"
        '[capture]\npre = 100\nchannels = ["sat"]\n\n[limits]\nreadout_complete = true\n'
    )
    return f


CODES = ("omega_code", "omega_ref_code", "iq_ref_code", "sat_code")
SCENARIOS = {
    "velocity-rcsmc": 'mode = "velocity"\ntarget = 1000.0\ncontroller = "rcsmc"',
    "position-csmc": 'mode = "position"\ntarget = 0.25\ncontroller = "csmc"',
    # the ESO fed this period's iq_ref (the default spec feeds it the plant's measured i_q): the
    # spec's runtime choice, written by the bench
    "velocity-rcsmc-iq_ref": 'mode = "velocity"\ntarget = 1000.0\ncontroller = "rcsmc"',
}


@pytest.mark.gcc
@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_bench_run_capture_equals_gcc_board(tmp_path, built, scenario):
    text, spec = SCENARIOS[scenario], None
    if scenario.endswith("-iq_ref"):
        spec = tmp_path / "iq_ref.toml"
        paper = default_spec_path().read_text()
        assert paper.count('eso_input = "measured"') == 1
        spec.write_text(paper.replace('eso_input = "measured"', 'eso_input = "iq_ref"'))
    link, path = PtyLink.open_pty()
    with BoardThread(EmulatedBoard(), [link]):
        assert main(["board", "run", str(_bench(tmp_path, f"rs485:{path}", "gcc", text, spec)), "--quiet"]) == 0
    with qemu_m3.QemuBoard(built[0], tmp_path / "flash.bin") as q:
        assert main(["board", "run", str(_bench(tmp_path, f"rs485:{q.url}", "qemu", text, spec)), "--quiet"]) == 0
    g, m = Trace.load(tmp_path / "out-gcc" / "board.npz"), Trace.load(tmp_path / "out-qemu" / "board.npz")
    assert g["omega_code"].shape == (400,)
    codes = sorted(k for k in g.units if k.endswith("_code"))
    assert set(CODES) <= set(codes) and codes == sorted(k for k in m.units if k.endswith("_code"))
    for k in codes:
        assert np.array_equal(g[k], m[k]), k
    assert np.count_nonzero(np.diff(m["omega_code"])) > 250  # a real step response, not a flat line
    assert g.meta["crc32"] == m.meta["crc32"]  # the board's own CRC-32 of the ring
    # and both equal the bench's model (the bit-true DSP on the ideal plant), every signal compared
    for out in ("out-gcc", "out-qemu"):
        cmp = json.loads((tmp_path / out / "compare.json").read_text())["signals"]
        assert cmp and all(x["max_abs_err"] == 0.0 for x in cmp.values()), (out, cmp)
    if spec is not None:  # the input acts: the same step with the spec's default input differs
        link, path = PtyLink.open_pty()
        with BoardThread(EmulatedBoard(), [link]):
            assert main(["board", "run", str(_bench(tmp_path, f"rs485:{path}", "gcc0", text)), "--quiet"]) == 0
        assert not np.array_equal(Trace.load(tmp_path / "out-gcc0" / "board.npz")["iq_ref_code"], g["iq_ref_code"])


def test_identify_params_log_reset(tmp_path, built):
    from firmware_model.build import build_hash32, load_params

    params = load_params(None)
    with qemu_m3.QemuBoard(built[0], tmp_path / "flash.bin") as q:
        h = _host(q)
        i = h.identify()
        assert (i["image_target"], i["image_bank"], i["ring_words"]) == (3, 0xFF, 16384)  # the factory image
        assert (i["spec_hash32"], i["build_hash32"], i["sample_hz"]) == (
            params.spec_hash32,
            build_hash32(params),
            10000,
        )
        assert h.write_param_set(params) == len(params.coefs)
        hsh, codes = h.read_params()
        assert hsh == build_hash32(params) and codes == [c.code for c in params.coefs.values()]
        t0 = h.status()["t_us"]
        time.sleep(0.3)
        assert h.status()["t_us"] - t0 > 10_000  # the board's clock runs (steps; slower on a loaded host)
        events = [e["name"] for e in h.read_log()]
        assert events[0] == "boot" and "param_write" in events, events
        with pytest.raises(BoardError) as e:
            h.request("reset", key=protocol.PROTO.reset_key ^ 1)
        assert e.value.name == "bad_argument"
        assert h.reset()["image_bank"] == 0xFF
        after = [e["name"] for e in h.read_log()]
        assert after[0] == "boot" and "param_write" not in after, after  # RAM as at power-on
        h.t.close()


def _flash(h: Board, img: image.Image) -> dict:
    r = flash.flash_image(h, img, skip_same=False)
    assert r.blocks_sent == r.blocks_total == (img.length + 127) // 128
    return h.reset()


def test_flash_boots_the_new_image_also_after_a_restart(tmp_path, built):
    a = qemu_m3.image(built[0], "0.1.1")
    b = qemu_m3.image(built[1], "0.2.0")
    f = tmp_path / "flash.bin"
    with qemu_m3.QemuBoard(built[0], f) as q:
        h = _host(q)
        i = _flash(h, a)
        assert (i["image_crc32"], i["image_version"], i["image_bank"], i["ring_words"]) == (
            a.crc32,
            a.version,
            0,
            16384,
        )
        i = _flash(h, b)
        assert (i["image_crc32"], i["image_version"], i["image_bank"], i["ring_words"]) == (b.crc32, b.version, 1, 8192)
        h.t.close()
    with qemu_m3.QemuBoard(built[0], f) as q:  # a new QEMU on the same flash file
        h = _host(q)
        i = h.identify()
        assert (i["image_crc32"], i["image_bank"], i["ring_words"]) == (b.crc32, 1, 8192)
        h.t.close()


def test_refused_images_keep_the_old_one(tmp_path, built):
    a = qemu_m3.image(built[0], "0.1.1")
    b = qemu_m3.image(built[1], "0.2.0")
    with qemu_m3.QemuBoard(built[0], tmp_path / "flash.bin") as q:
        h = _host(q)
        _flash(h, a)
        # another target: refused at flash_begin, before anything is erased
        other = image.Image("dsp", b.version, b.payload, "for the DSP")
        with pytest.raises(BoardError) as e:
            flash.flash_image(h, other)
        assert (e.value.name, e.value.code) == ("wrong_target", protocol.PROTO.errors["wrong_target"])
        # a header CRC-32 the payload does not have: verify and commit refuse it
        s = h.request("flash_begin", target=3, version=b.version, length=b.length, crc32=b.crc32 ^ 0xDEAD)
        for k in range(s["n_blocks"]):
            d = b.payload[k * 128 : (k + 1) * 128]
            h.request("flash_write", offset=k * 128, block_crc16=protocol.crc16(d), data=d)
        with pytest.raises(BoardError) as e:
            h.request("flash_verify")
        assert e.value.name == "verify_failed"
        with pytest.raises(BoardError) as e:
            h.request("flash_commit", crc32=b.crc32 ^ 0xDEAD)
        assert e.value.name == "not_ready"
        # a block corrupted on the way (its CRC-16 does not match)
        s = h.request("flash_begin", target=3, version=b.version, length=b.length, crc32=b.crc32)
        d = bytearray(b.payload[:128])
        crc = protocol.crc16(bytes(d))
        d[5] ^= 0x10
        with pytest.raises(BoardError) as e:
            h.request("flash_write", offset=0, block_crc16=crc, data=bytes(d))
        assert e.value.name == "block_crc"
        i = h.reset()
        assert (i["image_crc32"], i["image_bank"], i["ring_words"]) == (a.crc32, 0, 16384)
        # a corrupted image file: refused by the host before the link is opened (exit 2)
        bad = bytearray(b.pack())
        bad[image.HEADER_SIZE + 1000] ^= 0x01
        (tmp_path / "bad.hkimg").write_bytes(bytes(bad))
        assert main(["board", "flash", str(tmp_path / "bad.hkimg"), "--link", f"rs485:{q.url}"]) == 2
        assert h.identify()["image_crc32"] == a.crc32
        # a qemu-m3 image whose payload is no program for this board: the bootloader commits
        # what checks, the boot stage does not start it and runs the other bank
        junk = image.Image("qemu-m3", image.parse_version("9.9.9"), bytes(range(256)) * 64, "not a program")
        flash.flash_image(h, junk)
        h.request("reset", key=protocol.PROTO.reset_key)
        time.sleep(0.3)
        i = h.identify()
        assert (i["image_crc32"], i["image_bank"], i["ring_words"]) == (a.crc32, 0, 16384)
        st = h.request("flash_status")
        assert (st["running_bank"], st["next_bank"]) == (0, 0)
        # and the next flash stages into the bank the junk took, over it
        i = _flash(h, b)
        assert (i["image_crc32"], i["image_bank"], i["ring_words"]) == (b.crc32, 1, 8192)
        h.t.close()


KILLS = 12
SEED = 19


def test_sigkill_during_flash_never_bricks(tmp_path, built):
    """Power cuts (SIGKILL of QEMU) during a flash, each round flashing the image the board does
    not run: at a seeded random time over the whole transfer (erase, blocks, verify, commit),
    and every fourth round a random few ms after the host had the commit answered.  Every
    restart boots one of the two flashed images -- the new one whenever the commit was answered
    -- and it is that program (its compiled-in ring size)."""
    imgs = (qemu_m3.image(built[0], "0.1.1"), qemu_m3.image(built[1], "0.2.0"))
    rng = random.Random(SEED)
    with qemu_m3.QemuBoard(built[0], tmp_path / "flash.bin") as q:
        h = _host(q)
        t0 = time.monotonic()
        flash.flash_image(h, imgs[0], skip_same=False)
        t_flash = time.monotonic() - t0
        h.reset()
        h.t.close()
        running, after_commit, kept_old = imgs[0], 0, 0
        for k in range(KILLS):
            new = imgs[1] if running is imgs[0] else imgs[0]
            h = _host(q, timeout=0.2, retries=1)
            done = threading.Event()

            def go(h=h, new=new, done=done):
                try:
                    flash.flash_image(h, new, skip_same=False)
                    done.set()
                except (BoardTimeout, BoardError, TransportError, flash.FlashError, OSError):
                    pass

            th = threading.Thread(target=go)
            th.start()
            if k % 4 == 3:
                assert done.wait(30)
                time.sleep(rng.uniform(0.0, 0.02))
            else:
                time.sleep(rng.uniform(0.0, t_flash))
            q.kill()
            th.join(timeout=10)
            assert not th.is_alive()
            h.t.close()
            q.start()
            h = _host(q, timeout=0.3, retries=3)
            i = h.identify()
            assert i["image_bank"] != 0xFF and i["image_crc32"] in (imgs[0].crc32, imgs[1].crc32), i
            if done.is_set():  # the commit was answered before the cut: the new image runs
                assert i["image_crc32"] == new.crc32
                after_commit += 1
            kept_old += i["image_crc32"] == running.crc32
            running = imgs[0] if i["image_crc32"] == imgs[0].crc32 else imgs[1]
            assert i["ring_words"] == (16384 if running is imgs[0] else 8192)  # and it is that program
            h.t.close()
        # both kinds of cut happened: after an answered commit, and before one (the old image kept)
        assert after_commit >= KILLS // 4 and kept_old >= 1, (after_commit, kept_old)


def test_cli_image_emulate_and_bench_qemu_toml(tmp_path):
    img = tmp_path / "mc_fw-qemu-m3.hkimg"
    assert main(["board", "image", "--target", "qemu-m3", "--out", str(img)]) == 0
    assert image.load(img).target == "qemu-m3"
    port = qemu_m3.free_port()
    cmd = [sys.executable, "-m", "firmware_model.cli.hilkit", "board", "emulate", "--target", "qemu-m3"]
    proc = subprocess.Popen(
        [*cmd, "--rs485", f"socket://127.0.0.1:{port}", "--flash", str(tmp_path / "flash.bin")],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert select.select([proc.stdout], [], [], 60)[0]
        line = proc.stdout.readline()
        assert line.startswith("ready: qemu-m3 board") and f"socket://127.0.0.1:{port}" in line, line
        text = (ROOT / "examples" / "bench_qemu.toml").read_text()
        assert "socket://127.0.0.1:47485" in text and 'file = "../mc_fw-qemu-m3.hkimg"' in text
        text = text.replace("socket://127.0.0.1:47485", f"socket://127.0.0.1:{port}")
        text = text.replace('file = "../mc_fw-qemu-m3.hkimg"', f'file = "{img}"')
        text = text.replace('name = "qemu-m3-rs485"', f'name = "qemu-m3-rs485"\nout = "{tmp_path / "out"}"')
        bench = tmp_path / "bench_qemu.toml"
        bench.write_text(text)
        assert main(["board", "run", str(bench), "--quiet"]) == 0
        s = (tmp_path / "out" / "summary.json").read_text()
        assert '"skipped": false' in s  # flashed the real image, reset into it
        # the machine code on its C plant against the bit-true DSP on the Python one: equal
        cmp = json.loads((tmp_path / "out" / "compare.json").read_text())
        assert {n: x["max_abs_err"] for n, x in cmp["signals"].items()} == {"omega": 0.0, "w_ref": 0.0, "iq_ref": 0.0}
        assert main(["board", "run", str(bench), "--quiet"]) == 0  # runs it: not flashed again
    finally:
        proc.terminate()
        assert proc.wait(timeout=10) == 0


FUZZ_FRAMES = 400


def test_fuzzed_frames_leave_the_board_answering(tmp_path, built):
    """The protocol fuzzer's frames (tests/test_hil_fuzz.py: random, mutated and intact
    requests) over the socket into the machine code; the board then still answers, runs the
    image it ran, and its clock has gone on."""
    import socket

    from tests.test_hil_fuzz import frames

    a = qemu_m3.image(built[0], "0.1.1")
    with qemu_m3.QemuBoard(built[0], tmp_path / "flash.bin") as q:
        h = _host(q)
        _flash(h, a)
        st0 = h.status()
        h.t.close()
        with socket.create_connection(("127.0.0.1", q.port)) as s:
            sent = 0
            for f in frames(FUZZ_FRAMES, seed=19):
                s.sendall(f)
                sent += len(f)
            # then a marker request: its answer comes once the guest has taken everything before
            # it (QEMU feeds it ~10 kB/s; a client that closed first would lose the rest)
            s.sendall(b"\0" + protocol.cobs_encode(protocol.build_request(1, 0xC3, "log_read", bytes(4))))
            dec, seen, deadline = protocol.CobsDecoder(), False, time.monotonic() + 60
            s.settimeout(0.1)
            while not seen and time.monotonic() < deadline:
                try:
                    data = s.recv(65536)
                except TimeoutError:
                    continue
                for pkt in dec.feed(data):
                    try:
                        r = protocol.parse_response(pkt)
                    except protocol.ProtocolError:
                        continue
                    seen |= r.seq == 0xC3 and r.cmd == protocol.PROTO.command("log_read").id
            assert seen, "no answer to the marker request within 60 s"
        h = _host(q, timeout=0.5, retries=3)
        h.stop()
        i = h.identify()
        assert (i["image_crc32"], i["image_bank"]) == (a.crc32, 0)
        st = h.status()
        assert st["t_us"] > st0["t_us"] and sent > 20_000
        # the guest took the frames: framing and CRC errors counted by the hundred (garbage
        # without a delimiter swallows the frame after it), packets handled, the marker's too
        bad = st["rx_crc_errors"] + st["rx_framing_errors"] - st0["rx_crc_errors"] - st0["rx_framing_errors"]
        assert bad > FUZZ_FRAMES // 4 and st["rx_packets"] - st0["rx_packets"] >= 2, (st0, st)
        h.t.close()


def test_capture_and_flash_through_the_fault_proxy(tmp_path, built):
    """hil/proxy.py between the host and the QEMU board's socket, with the fault plan of
    tests/test_hil_proxy.py: a capture read through drops, corruptions, duplicates and stalls
    equals its clean re-read and the board's CRC-32, and a flash through it boots."""
    from hil.proxy import FaultPlan, Rs485Proxy
    from tests.test_hil_proxy import CHANNELS, PLANS, RANDOM_KINDS, _capture, _raw

    b = qemu_m3.image(built[1], "0.2.0")
    with qemu_m3.QemuBoard(built[0], tmp_path / "flash.bin") as q:
        proxy = Rs485Proxy(q.url, host_link=tmp_path / "host-pty", plan=FaultPlan(seed=19, **PLANS["rs485"]))
        proxy.start()
        try:
            with Board(open_transport(f"rs485:{proxy.host_path}"), timeout=0.1, retries=10) as h:
                cap = h.read_capture(_capture(h, length=1500))
                h.stop()
                assert (
                    cap.words.shape == (1500, len(CHANNELS)) and len(set(cap.words[:, 0].tolist())) > 1000
                )  # theta turns
                faulty = dict(proxy.injected)
                assert all(faulty[k] > 0 for k in RANDOM_KINDS["rs485"]), faulty
                assert h.stats["retries"] > 0
                r = flash.flash_image(h, b, skip_same=False)
                assert r.blocks_sent == r.blocks_total
                proxy.quiet()
                again = h.read_capture()
                assert _raw(again) == _raw(cap) and again.crc32 == cap.crc32 == protocol.crc32(_raw(cap))
                i = h.reset()
                assert (i["image_crc32"], i["ring_words"]) == (b.crc32, 8192)
        finally:
            proxy.stop()
        assert proxy.error is None


@pytest.mark.gcc
def test_c_plant_is_the_python_plant_step_for_step():
    """dsp_c/bsp/mc_plant_ideal.c (host gcc here; the QEMU tests run it as M3 soft-float) ==
    hil.emulator.IdealCurrentPlant: the state doubles and the codes (position, omega and the
    measured i_q, into saturation too) after every step of a random current sequence that also
    drives the speed code into saturation, and across a power cut."""
    import ctypes

    from firmware_model.build import load_params
    from firmware_model.verify import gcc
    from hil.emulator import IdealCurrentPlant

    params = load_params(None)
    lib = ctypes.CDLL(
        str(
            gcc.build_shared(
                [qemu_m3.BSP / "mc_plant_ideal.c"],
                "mc_plant_ideal",
                include_dirs=(qemu_m3.BSP, qemu_m3.plant_include_dir(params)),
                extra_flags=("-ffp-contract=off",),
            )
        )
    )

    class State(ctypes.Structure):
        _fields_ = [("w", ctypes.c_double), ("theta", ctypes.c_double), ("iq", ctypes.c_int64)]

    c, py = State(), IdealCurrentPlant(params)
    lib.mc_plant_ideal_init(ctypes.byref(c))
    lib.mc_plant_ideal_step.argtypes = [ctypes.POINTER(State), ctypes.c_int64]
    th, w, i_q = ctypes.c_int64(), ctypes.c_int64(), ctypes.c_int64()
    rng = np.random.default_rng(19)
    lim = 2 ** (params.signals["iq_ref"].fmt.i + params.signals["iq_ref"].fmt.f) - 1
    iq = np.concatenate([rng.integers(-lim, lim, 3000), np.full(3000, lim), rng.integers(-lim // 50, lim // 50, 3000)])
    saturated, i_q_lim, i_q_seen = 0, params.signals["i_dq"].fmt.max_code, set()
    for k, code in enumerate(iq.tolist()):
        if k == 4500:
            lib.mc_plant_ideal_power_cut(ctypes.byref(c))
            py.power_cut()
        lib.mc_plant_ideal_codes(ctypes.byref(c), ctypes.byref(th), ctypes.byref(w), ctypes.byref(i_q))
        assert (th.value, w.value, i_q.value) == (*py.codes(), py.i_q())
        assert (c.w, c.theta, c.iq) == (py.w, py.theta, py.iq)
        saturated += abs(w.value) == py._w_lim
        i_q_seen.add(i_q.value)
        lib.mc_plant_ideal_step(ctypes.byref(c), code)
        py.step(code)
    assert saturated > 100 and i_q_lim in i_q_seen and 0 in i_q_seen and len(i_q_seen) > 5000
