"""The bench protocol's definition and link layers: the generated C header is up to date,
the Python codec round-trips, and the C link layer (mc_proto.c, gcc) agrees with the Python
twin byte for byte (CRCs, COBS, CAN segmentation)."""

from __future__ import annotations

import ctypes
import random

import pytest

from firmware_model.spec.params import COEFFICIENTS
from firmware_model.verify import gcc
from hil import protocol, protogen


def test_generated_header_is_current():
    assert protogen.HEADER.read_text() == protogen.render(), "stale: run python -m hil.protogen"


def test_definition_consistent():
    assert len({c.id for c in protocol.PROTO.commands.values()}) == len(protocol.PROTO.commands)
    assert len({c.id for c in protocol.PROTO.channels.values()}) == len(protocol.PROTO.channels)
    for c in protocol.PROTO.commands.values():  # every fixed part fits a packet
        assert 4 + c.response.size + 2 <= protocol.PROTO.max_packet
        assert 3 + c.request.size + 2 <= protocol.PROTO.max_packet
    # the parameter table carries every generated coefficient
    assert (
        protocol.PROTO.command("param_read").response.size + 8 * len(COEFFICIENTS)
        <= protocol.PROTO.max_payload_response
    )


def test_crc16_check_value():
    assert protocol.crc16(b"123456789") == 0x29B1


def test_cobs_and_can_roundtrip():
    rng = random.Random(1)
    for n in list(range(0, 20)) + [253, 254, 255, 256, 508, 509, 600]:
        for _ in range(20):
            d = bytes(rng.choice([0, 0, 1, 255, rng.randrange(256)]) for _ in range(n))
            e = protocol.cobs_encode(d)
            assert 0 not in e[:-1] and e[-1] == 0
            assert protocol.cobs_decode(e[:-1]) == d
            assert protocol.CobsDecoder(max_frame=10_000).feed(b"\x05garbage\x00" + e) == [d] or n == 0
            if n:
                r = protocol.CanReassembler(max_len=10_000)
                out = [r.feed(f) for f in protocol.can_segment(d)]
                assert out[-1] == d and all(o is None for o in out[:-1])


def test_packet_roundtrip_and_crc_detects_flips():
    c = protocol.PROTO.command("param_write")
    payload = c.request.pack({"build_hash32": 0xDEADBEEF, "first": 3, "count": 2, "codes": [-1, 2**62]})
    pkt = protocol.build_request(1, 7, "param_write", payload)
    node, seq, cmd, pl = protocol.parse_request(pkt)
    assert (node, seq, cmd) == (1, 7, c.id)
    assert c.request.unpack(pl)["codes"] == [-1, 2**62]
    for bit in range(len(pkt) * 8):  # every single-bit error is detected
        bad = bytearray(pkt)
        bad[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(protocol.ProtocolError):
            protocol.parse_request(bytes(bad))


@pytest.fixture(scope="module")
def clib():
    path = gcc.build_shared([gcc.DSP_C / "src" / "mc_proto.c"], "mc_proto")
    lib = ctypes.CDLL(str(path))
    lib.mc_proto_crc16.restype = ctypes.c_uint16
    lib.mc_proto_crc16.argtypes = [ctypes.c_char_p, ctypes.c_uint32, ctypes.c_uint16]
    lib.mc_proto_crc32_update.restype = ctypes.c_uint32
    lib.mc_proto_crc32_update.argtypes = [ctypes.c_uint32, ctypes.c_char_p, ctypes.c_uint32]
    lib.mc_proto_cobs_encode.restype = ctypes.c_uint32
    lib.mc_proto_cobs_encode.argtypes = [ctypes.c_char_p, ctypes.c_uint32, ctypes.c_char_p, ctypes.c_uint32]
    lib.mc_proto_cobs_decode.restype = ctypes.c_int32
    lib.mc_proto_cobs_decode.argtypes = [ctypes.c_char_p, ctypes.c_uint32, ctypes.c_char_p, ctypes.c_uint32]
    lib.mc_proto_can_segment.restype = ctypes.c_uint32
    lib.mc_proto_can_segment.argtypes = [ctypes.c_char_p, ctypes.c_uint32, ctypes.c_uint32, ctypes.c_char_p]
    lib.mc_proto_can_frames.restype = ctypes.c_uint32
    lib.mc_proto_can_frames.argtypes = [ctypes.c_uint32]
    return lib


@pytest.mark.gcc
def test_c_link_layer_equals_python(clib):
    rng = random.Random(2)
    out = ctypes.create_string_buffer(4096)
    fr = ctypes.create_string_buffer(8)
    for _ in range(400):
        n = rng.choice([1, 2, 7, 8, 13, 14, 250, rng.randrange(1, 600)])
        d = bytes(rng.choice([0, 255, rng.randrange(256)]) for _ in range(n))
        assert clib.mc_proto_crc16(d, n, 0xFFFF) == protocol.crc16(d)
        assert ~clib.mc_proto_crc32_update(0xFFFFFFFF, d, n) & 0xFFFFFFFF == protocol.crc32(d)
        m = clib.mc_proto_cobs_encode(d, n, out, len(out))
        assert out.raw[:m] == protocol.cobs_encode(d)
        k = clib.mc_proto_cobs_decode(out.raw[: m - 1], m - 1, out, len(out))
        assert out.raw[:k] == d
        segs = protocol.can_segment(d)
        assert clib.mc_proto_can_frames(n) == len(segs)
        for i, s in enumerate(segs):
            dlc = clib.mc_proto_can_segment(d, n, i, fr)
            assert fr.raw[:dlc] == s
        assert clib.mc_proto_can_segment(d, n, len(segs), fr) == 0
