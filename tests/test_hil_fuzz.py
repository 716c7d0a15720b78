"""Decoder fuzz: ``$HILKIT_FUZZ_FRAMES`` (default 100000) random and mutated frames into the
Python decoders (COBS stream, packet, CAN reassembly, payload layouts) and into the board's C
decoders and command handlers built with -fsanitize=undefined,address (the runner
dsp_c/host/mc_proto_fuzz.c).  Nothing may crash: Python raises only ProtocolError, the C
runner exits 0 with no sanitizer report."""

from __future__ import annotations

import os
import random
import struct
import subprocess

import pytest

from firmware_model.verify import gcc
from hil import protocol
from hil.emulator import FW_SOURCES

N = int(os.environ.get("HILKIT_FUZZ_FRAMES", "100000"))


def _valid_request(rng: random.Random) -> bytes:
    c = rng.choice(list(protocol.PROTO.commands.values()))
    vals = {}
    for name, typ in c.request.fields:
        bits = {"u8": 8, "u16": 16, "u32": 32, "i32": 32, "i64": 64}[typ]
        v = rng.choice([0, 1, 2, 3, 7, 24, 255, rng.getrandbits(bits)]) & ((1 << bits) - 1)
        if typ.startswith("i") and v >= 1 << (bits - 1):
            v -= 1 << bits
        vals[name] = v
    if c.request.tail:
        name, typ = c.request.tail
        k = rng.randrange(0, 12)
        vals[name] = (
            bytes(rng.randrange(10) for _ in range(k))
            if typ == "u8"
            else [rng.getrandbits(63) * rng.choice([1, -1]) for _ in range(k)]
        )
        vals.get("count") is not None and rng.random() < 0.5 and vals.update(count=k)
    payload = c.request.pack(vals)[: protocol.PROTO.max_payload_request]
    return protocol.build_request(rng.choice([1, 1, 1, 0, 2]), rng.randrange(256), c.id, payload)


def _mutate(rng: random.Random, d: bytes) -> bytes:
    b = bytearray(d)
    for _ in range(rng.randrange(1, 4)):
        op = rng.randrange(5)
        if op == 0 and b:
            i = rng.randrange(len(b) * 8)
            b[i // 8] ^= 1 << (i % 8)
        elif op == 1 and b:
            del b[rng.randrange(len(b)) :]
        elif op == 2:
            b[rng.randrange(len(b) + 1) : 0] = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 9)))
        elif op == 3 and b:
            b[rng.randrange(len(b))] = rng.choice([0, 0xFF, 0x80, 0x7F])
        else:
            b += bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300)))
    return bytes(b)


def frames(n: int, seed: int = 7):
    rng = random.Random(seed)
    for _k in range(n):
        r = rng.random()
        if r < 0.15:
            yield bytes(rng.randrange(256) for _ in range(rng.randrange(0, 320)))
        elif r < 0.3:
            yield _valid_request(rng)  # intact: exercises the handlers
        elif r < 0.55:
            yield _mutate(rng, _valid_request(rng))
        elif r < 0.8:
            yield protocol.cobs_encode(_mutate(rng, _valid_request(rng)))[:-1]
        else:
            yield _mutate(rng, protocol.cobs_encode(_valid_request(rng)))


@pytest.mark.slow
def test_python_decoders_never_crash():
    dec, can = protocol.CobsDecoder(), protocol.CanReassembler()
    layouts = [c.response for c in protocol.PROTO.commands.values()] + [
        c.request for c in protocol.PROTO.commands.values()
    ]
    n_ok = 0
    for k, f in enumerate(frames(N)):
        for pkt in dec.feed(f + b"\x00"):
            try:
                rsp = protocol.parse_response(pkt)
                layouts[k % len(layouts)].unpack(rsp.payload)
            except protocol.ProtocolError:
                pass
        try:
            protocol.cobs_decode(f)
        except protocol.ProtocolError:
            pass
        for i in range(0, len(f), 8):
            out = can.feed(f[i : i + 8])
            if out is not None:
                try:
                    protocol.parse_request(out)
                    n_ok += 1
                except protocol.ProtocolError:
                    pass
        try:
            node, seq, cmd, payload = protocol.parse_request(f)
            protocol.PROTO.command(cmd).request.unpack(payload)
            n_ok += 1
        except (protocol.ProtocolError, KeyError):
            pass
    assert n_ok > N // 20  # the corpus does reach the payload decoders


@pytest.fixture(scope="module")
def runner():
    return gcc.build_exe([gcc.HOST / "mc_proto_fuzz.c", *FW_SOURCES], "mc_proto_fuzz", sanitize=True)


@pytest.mark.slow
@pytest.mark.gcc
def test_c_decoders_under_sanitizers(runner, tmp_path):
    path = tmp_path / "frames.bin"
    with open(path, "wb") as fp:
        for f in frames(N, seed=11):
            fp.write(struct.pack("<H", len(f)) + f)
    env = {**os.environ, "ASAN_OPTIONS": "abort_on_error=1:detect_leaks=0", "UBSAN_OPTIONS": "print_stacktrace=1"}
    proc = subprocess.run([str(runner), str(path)], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "runtime error" not in proc.stderr and "AddressSanitizer" not in proc.stderr
    rec, _, tx_bytes, _, tx_frames = proc.stdout.split()[1:6]
    assert int(rec) == N
    assert int(tx_bytes) > 0 and int(tx_frames) > 0  # the handlers answered (both links)
