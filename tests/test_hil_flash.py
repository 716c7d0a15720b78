"""Flashing the emulated board (the real bootloader C, mc_boot.c, over the real links: a pty
pair for RS485, a python-can virtual bus for CAN): the image format, a 256 KiB image end to
end (timed), a cut link resumed, a power cut before commit (and during the commit record)
booting the old image, corrupted blocks detected and re-sent, a wrong CRC-32 refusing the
commit, skip-if-same, and the vendor-tool wrappers' clear error when the tool is missing."""

from __future__ import annotations

import itertools
import os
import stat

import pytest

from firmware_model.build import build_hash32, load_params
from hil import flash, image, protocol
from hil.emulator import BoardThread, CanLink, EmulatedBoard, PtyLink
from hil.host import Board, BoardError
from hil.transport import TransportError, open_transport

PARAMS = load_params(None)
_bus = itertools.count()
KIB256 = 256 * 1024


def _payload(n: int, seed: int) -> bytes:
    import random

    return random.Random(seed).randbytes(n)


def _img(n=KIB256, version="0.2.0", seed=1) -> image.Image:
    return image.Image("dsp", image.parse_version(version), _payload(n, seed), f"mc_fw {version}")


def _link(kind: str, **kw):
    if kind == "rs485":
        link, path = PtyLink.open_pty(**kw)
        return link, f"rs485:{path}"
    chan = f"hil_flash_{os.getpid()}_{next(_bus)}"
    return CanLink("virtual", chan, **kw), f"can:virtual:{chan}"


class Rig:
    def __init__(self, kind="rs485", **kw):
        self.board = EmulatedBoard(PARAMS)
        self.link, self.url = _link(kind, **kw)
        self.bt = BoardThread(self.board, [self.link], speed=0.2)  # slow simulated time: CPU for the links

    def host(self, **kw) -> Board:
        return Board(open_transport(self.url), timeout=kw.pop("timeout", 0.3), **kw)

    def __enter__(self):
        self.bt.__enter__()
        return self

    def __exit__(self, *exc):
        self.bt.__exit__(*exc)


@pytest.fixture(params=["rs485", "can"])
def kind(request):
    return request.param


# --- the image format ---------------------------------------------------------------------


def test_image_roundtrip_and_errors(tmp_path):
    img = _img(1000, "1.2.3")
    data = img.pack()
    assert len(data) == image.HEADER_SIZE + 1000
    back = image.unpack(data)
    assert back == img and back.version_str == "1.2.3" and back.crc32 == image.crc32(img.payload)
    f = img.save(tmp_path / "fw.hkimg")
    assert image.load(f) == img

    def bad(blob, match):
        p = tmp_path / "bad.hkimg"
        p.write_bytes(blob)
        with pytest.raises(image.ImageError, match=match) as e:
            image.load(p)
        assert str(p) in str(e.value)

    bad(data[:40], "shorter than the 64-byte header")
    bad(b"XXXX" + data[4:], "bad magic")
    hdr = bytearray(data)
    hdr[13] ^= 1  # version byte: the header CRC catches it
    bad(bytes(hdr), "header CRC-32")
    bad(data[:-1], "header says 1000 payload bytes, the file holds 999 \\(truncated\\)")
    bad(data + b"\0", "trailing bytes")
    body = bytearray(data)
    body[500] ^= 0x40
    bad(bytes(body), "payload CRC-32 .* \\(corrupted payload\\)")
    fpga = image.unpack(image.pack(b"\x01" * 10, "fpga", "3.0.1"))
    assert fpga.target == "fpga" and fpga.version == 0x030001
    with pytest.raises(image.ImageError, match="cannot read"):
        image.load(tmp_path / "missing.hkimg")
    with pytest.raises(ValueError, match="MAJOR.MINOR.PATCH"):
        image.parse_version("1.2.300")


# --- end to end ---------------------------------------------------------------------------


def _figures(res: flash.FlashResult, kind: str, img: image.Image) -> str:
    """Link-time figures at 1 Mbit/s for this protocol (stop-and-wait, one block per request)."""
    bs = 128
    req = protocol.PROTO.command("flash_write").request.size + bs + 3 + 2
    rsp = 4 + 2
    n = -(-img.length // bs)
    can_frames = len(protocol.can_segment(b"\x01" * req))

    # classical CAN, 11-bit id: 47 + 8 dlc bits (incl. 3 IFS), + worst-case stuffing
    def bits(dlc, worst):
        b = 47 + 8 * dlc
        return b + ((34 + 8 * dlc - 1) // 4 if worst else 0)

    last = (req - 6) % 7 or 7
    frames_req = [8] * (can_frames - 1) + [1 + last]
    can_nom = n * (sum(bits(d, False) for d in frames_req) + bits(rsp + 1, False)) / 1e6
    can_worst = n * (sum(bits(d, True) for d in frames_req) + bits(rsp + 1, True)) / 1e6
    uart = n * ((len(protocol.cobs_encode(b"\x01" * req)) + len(protocol.cobs_encode(b"\x01" * rsp))) * 10) / 1e6
    return (
        f"[flash {kind}] {img.length // 1024} KiB in {res.seconds:.2f} s wall (emulation, "
        f"{res.bytes_sent / res.seconds / 1e3:.0f} kB/s, {res.blocks_sent} blocks, "
        f"{res.seconds / max(res.blocks_sent, 1) * 1e3:.2f} ms/block round trip); at 1 Mbit/s the link "
        f"alone needs: CAN {can_nom:.2f} s nominal / {can_worst:.2f} s worst-case stuffing "
        f"({can_frames}+1 frames per {bs}-byte block), RS485 {uart:.2f} s"
    )


@pytest.mark.gcc
def test_flash_256k_commit_and_boot(kind, capsys):
    img = _img()
    with Rig(kind) as rig, rig.host() as h:
        assert h.identify()["image_bank"] == 0xFF  # a blank board runs no image
        seen = []
        res = flash.flash_image(h, img, progress=lambda d, t: seen.append(d))
        assert not res.skipped and res.blocks_sent == res.blocks_total == KIB256 // 128
        assert seen[-1] == res.blocks_total and res.bank == 0 and res.seq == 1
        st = h.request("flash_status")
        assert st["state"] == 3 and st["next_bank"] == 0 and st["running_bank"] == 0xFF
        with capsys.disabled():
            print("\n" + _figures(res, kind, img))
        rig.board.reset()  # the new image runs after a restart
        ident = h.identify()
        assert (ident["image_bank"], ident["image_version"], ident["image_crc32"], ident["image_length"]) == (
            0,
            img.version,
            img.crc32,
            img.length,
        )
        assert "boot_image" in [e["name"] for e in h.read_log()]
        # the same image again: skipped (identify reports the running image)
        again = flash.flash_image(h, img)
        assert again.skipped and again.blocks_sent == 0


def _flash_v1(rig, h, n=32 * 1024) -> image.Image:
    v1 = _img(n, "0.1.0", seed=10)
    flash.flash_image(h, v1)
    rig.board.reset()
    assert h.identify()["image_version"] == v1.version
    return v1


@pytest.mark.gcc
def test_reset_command_restarts_into_the_committed_image(kind):
    """The reset command (over each link): answered first, then the board restarts as at
    power-on -- RAM parameters back to the build's defaults, the log begun again with a
    boot entry -- and the bootloader runs the newly committed image.  Refused with a wrong
    key (bad_argument) and while a motion runs (busy), and then nothing restarts."""
    img = _img(16 * 1024, "0.3.0", seed=5)
    with Rig(kind) as rig, rig.host() as h:
        flash.flash_image(h, img)
        assert h.identify()["image_bank"] == 0xFF  # committed, not running yet
        _, defaults = h.read_params()
        changed = list(defaults)
        changed[0] += 1
        h.write_params(changed[:1], build_hash32(PARAMS))
        before = h.status()["log_next"]
        with pytest.raises(BoardError) as e:
            h.request("reset", key=protocol.PROTO.reset_key ^ 1)
        assert e.value.code == protocol.PROTO.errors["bad_argument"]
        h.start("velocity", 0)
        with pytest.raises(BoardError) as e:
            h.reset()
        assert e.value.code == protocol.PROTO.errors["busy"]
        h.stop()
        assert h.read_params()[1][0] == changed[0] and h.status()["log_next"] > before  # no restart so far
        ident = h.reset()
        assert (ident["image_bank"], ident["image_crc32"], ident["image_version"]) == (0, img.crc32, img.version)
        assert h.read_params()[1] == defaults
        log = [e["name"] for e in h.read_log()]
        assert log[0] == "boot" and "boot_image" in log and h.status()["log_next"] < before


@pytest.mark.gcc
def test_cli_flash_reset_and_board_reset(tmp_path, capsys):
    from firmware_model.cli.hilkit import main

    img = _img(16 * 1024, "0.6.0", seed=8)
    f = img.save(tmp_path / "fw.hkimg")
    with Rig("rs485") as rig:
        assert main(["board", "flash", str(f), "--link", rig.url, "--quiet", "--reset"]) == 0
        out = capsys.readouterr().out
        assert f"reset: running {img} from bank A" in out
        with rig.host() as h:
            assert h.identify()["image_crc32"] == img.crc32
        assert main(["board", "reset", "--link", rig.url]) == 0
        assert f"image CRC-32 {img.crc32:#010x} from bank A" in capsys.readouterr().out


@pytest.mark.gcc
def test_cut_link_mid_flash_then_resume():
    img = _img(64 * 1024, seed=3)
    with Rig("rs485") as rig:
        h = rig.host()

        def cut(done, total):
            if done == total // 2:
                h.t.close()  # the cable is pulled

        with pytest.raises(TransportError):
            flash.flash_image(h, img, progress=cut)
        st_host = rig.host()  # a new host process: same header resumes the session
        st = st_host.request("flash_status")
        assert st["state"] == 1 and st["n_done"] == st["n_blocks"] // 2
        res = flash.flash_image(st_host, img)
        assert res.resumed and res.blocks_sent == res.blocks_total - res.blocks_total // 2
        assert res.seq == 1
        st_host.close()


@pytest.mark.gcc
def test_cut_link_reconnect_resume_can():
    img = _img(64 * 1024, seed=4)
    with Rig("can") as rig, rig.host() as h:
        cuts = []

        def cut(done, total):
            if done == total // 3 and not cuts:
                cuts.append(done)
                h.t.close()

        res = flash.flash_with_resume(h, img, progress=cut)
        assert cuts and res.attempts == 2 and res.resumed and h.t.stats["reconnects"] == 1
        assert res.blocks_sent == res.blocks_total  # each block sent once in all
        rig.board.reset()
        assert h.identify()["image_crc32"] == img.crc32


@pytest.mark.gcc
def test_power_cut_before_commit_boots_old_image():
    with Rig("rs485") as rig, rig.host() as h:
        v1 = _flash_v1(rig, h)
        v2 = _img(48 * 1024, "0.3.0", seed=20)

        class Cut(Exception):
            pass

        def cut(done, total):
            if done == total // 2:
                rig.board.reset()  # power cut mid-flash
                raise Cut

        with pytest.raises(Cut):
            flash.flash_image(h, v2, progress=cut)
        ident = h.identify()
        assert (ident["image_version"], ident["image_crc32"], ident["image_bank"]) == (v1.version, v1.crc32, 0)
        assert h.request("flash_status")["state"] == 0  # the session was in RAM
        # staged and verified, but the power goes before the commit record
        flash.flash_image(h, v2, commit=False)
        rig.board.reset()
        assert h.identify()["image_crc32"] == v1.crc32
        # the power goes while the commit record is programmed: a torn record never boots
        h.request("flash_begin", target=1, version=v2.version, length=v2.length, crc32=v2.crc32)
        flash.flash_image(h, v2, commit=False)
        rig.board.flash_fault(1)
        with pytest.raises(BoardError) as e:
            h.request("flash_commit", crc32=v2.crc32)
        assert e.value.name == "flash_failed"
        rig.board.reset()
        assert h.identify()["image_crc32"] == v1.crc32
        # and a clean commit then boots the new one in bank B
        res = flash.flash_image(h, v2)
        assert res.bank == 1 and res.seq == 2
        rig.board.reset()
        ident = h.identify()
        assert (ident["image_version"], ident["image_bank"]) == (v2.version, 1)


@pytest.mark.gcc
def test_corrupted_blocks_detected_and_resent():
    img = _img(32 * 1024, seed=5)
    hits = {"n": 0}

    def flip_one_write(data: bytes) -> bytes:  # one byte of one flash_write on the wire
        if len(data) > 100 and hits["n"] == 0:
            hits["n"] += 1
            b = bytearray(data)
            b[60] ^= 0x04 if b[60] not in (0x04, 0x00) else 0x01
            return bytes(b)
        return data

    with Rig("rs485", mangle_rx=flip_one_write) as rig, rig.host(timeout=0.15) as h:
        # the bad packet CRC drops it, the host repeats it
        rig.board.flash_fault(3)  # three programs leave a byte unprogrammed: read-back CRC-16 differs
        res = flash.flash_image(h, img)
        assert hits["n"] == 1 and h.stats["retries"] >= 1
        assert res.resends == 3 and res.blocks_sent == res.blocks_total
        st = h.request("flash_status")
        assert st["flash_errors"] == 3 and st["state"] == 3
        assert [e["name"] for e in h.read_log()].count("flash_error") == 3
        # a block whose CRC-16 does not match its data (intact packet) is refused
        h.request("flash_begin", target=1, version=1, length=1000, crc32=0)
        with pytest.raises(BoardError) as e:
            h.request("flash_write", offset=0, block_crc16=protocol.crc16(b"\x00" * 128) ^ 1, data=b"\x00" * 128)
        assert e.value.name == "block_crc"
        # re-writing a block: the same data is fine (idempotent), other data is a conflict
        h.request("flash_write", offset=128, block_crc16=protocol.crc16(b"\x55" * 128), data=b"\x55" * 128)
        h.request("flash_write", offset=128, block_crc16=protocol.crc16(b"\x55" * 128), data=b"\x55" * 128)
        with pytest.raises(BoardError) as e:
            h.request("flash_write", offset=128, block_crc16=protocol.crc16(b"\x54" * 128), data=b"\x54" * 128)
        assert e.value.name == "conflict"
        for bad, name in ((dict(offset=5), "bad_argument"), (dict(offset=1024), "bad_argument")):
            with pytest.raises(BoardError) as e:
                h.request("flash_write", block_crc16=0, data=b"\x00" * 128, **bad)
            assert e.value.name == name
        with pytest.raises(BoardError) as e:  # the last block is 1000 - 896 = 104 bytes
            h.request("flash_write", offset=896, block_crc16=protocol.crc16(b"\x00" * 128), data=b"\x00" * 128)
        assert e.value.name == "bad_length"


@pytest.mark.gcc
def test_wrong_crc32_refuses_commit():
    with Rig("can") as rig, rig.host() as h:
        v1 = _flash_v1(rig, h, 8 * 1024)
        img = _img(16 * 1024, "0.4.0", seed=6)
        with pytest.raises(BoardError) as e:
            h.request("flash_commit", crc32=img.crc32)  # nothing staged
        assert e.value.name == "not_ready"
        b = h.request("flash_begin", target=1, version=img.version, length=img.length, crc32=img.crc32 ^ 0xDEAD)
        for k in range(b["n_blocks"]):
            d = img.payload[k * 128 : (k + 1) * 128]
            h.request("flash_write", offset=k * 128, block_crc16=protocol.crc16(d), data=d)
        with pytest.raises(BoardError) as e:
            h.request("flash_verify")
        assert e.value.name == "verify_failed"
        with pytest.raises(BoardError) as e:
            h.request("flash_commit", crc32=img.crc32 ^ 0xDEAD)
        assert e.value.name == "not_ready"  # refused: not verified
        rig.board.reset()
        assert h.identify()["image_crc32"] == v1.crc32
        # a verified session still refuses a commit naming another CRC-32
        flash.flash_image(h, img, commit=False)
        with pytest.raises(BoardError) as e:
            h.request("flash_commit", crc32=img.crc32 ^ 1)
        assert e.value.name == "verify_failed"
        with pytest.raises(BoardError) as e:  # an FPGA image is not for the DSP's bootloader
            h.request("flash_begin", target=2, version=1, length=100, crc32=0)
        assert e.value.name == "wrong_target"
        with pytest.raises(BoardError) as e:
            h.request("flash_begin", target=1, version=1, length=2 * 1024 * 1024, crc32=0)
        assert e.value.name == "bad_argument"


# --- the bootloader C alone, under UBSan + ASan, with torn power cuts -------------------------

BOOT_FUZZ_C = r"""/* Random flash sessions against mc_boot.c on a RAM flash with power cuts at random flash
 * operations (the cut operation torn: a random prefix written); after every cut the boot must
 * select the last committed image (or, for a cut inside flash_commit, the old or the new). */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mc_boot.h"

static mc_proto_byte_t flash[MC_BOOT_FLASH_BYTES];
static uint64_t rng = 88172645463325252u;
static uint32_t rnd(void)
{
    rng ^= rng << 13; rng ^= rng >> 7; rng ^= rng << 17;
    return (uint32_t)(rng >> 11);
}

typedef struct { long ops_left; int dead; } ctx_t;

static int32_t f_read(void *c, uint32_t a, mc_proto_byte_t *d, uint32_t n)
{
    (void)c;
    if (a > MC_BOOT_FLASH_BYTES || n > MC_BOOT_FLASH_BYTES - a) return -1;
    memcpy(d, flash + a, n);
    return 0;
}
static int cut_now(ctx_t *x)
{
    if (x->dead) return 1;
    if (x->ops_left > 0 && --x->ops_left == 0) { x->dead = 2; return 1; }
    return 0;
}
static int32_t f_erase(void *c, uint32_t a)
{
    ctx_t *x = c; uint32_t a0 = a - a % MC_BOOT_SECTOR, n = MC_BOOT_SECTOR;
    if (a0 + MC_BOOT_SECTOR > MC_BOOT_FLASH_BYTES) return -1;
    if (cut_now(x)) { if (x->dead != 2) return -1; x->dead = 1; n = rnd() % MC_BOOT_SECTOR; memset(flash + a0, 0xFF, n); return -1; }
    memset(flash + a0, 0xFF, n);
    return 0;
}
static int32_t f_program(void *c, uint32_t a, const mc_proto_byte_t *d, uint32_t n)
{
    ctx_t *x = c; uint32_t i;
    if (a > MC_BOOT_FLASH_BYTES || n > MC_BOOT_FLASH_BYTES - a) return -1;
    if (cut_now(x)) { if (x->dead != 2) return -1; x->dead = 1; n = n ? rnd() % n : 0; for (i = 0; i < n; i++) flash[a + i] &= d[i]; return -1; }
    for (i = 0; i < n; i++) flash[a + i] = (mc_proto_byte_t)(flash[a + i] & d[i]);
    return 0;
}

#define N_IMG 3
static mc_proto_byte_t img[N_IMG][40000];
static uint32_t img_len[N_IMG], img_crc[N_IMG];

static uint32_t cmd(mc_boot_t *b, uint32_t c, const mc_proto_byte_t *q, uint32_t qn, mc_proto_byte_t *p)
{
    uint32_t err = 0;
    uint32_t room = 244u - (rnd() % 2u ? 0u : rnd() % 64u);
    (void)mc_boot_command(b, c, q, qn, p, room, &err);
    return err;
}

int main(int argc, char **argv)
{
    static mc_boot_t b;
    ctx_t x = {0, 0};
    mc_boot_flash_t ops = {&x, f_read, f_erase, f_program};
    mc_proto_byte_t q[300], p[300];
    uint32_t rounds = argc > 1 ? (uint32_t)atoi(argv[1]) : 200, r, k, i, cuts = 0, commits = 0, garbage = 0;
    uint32_t prev = 0; /* crc32 of the running image, 0 none */
    memset(flash, 0xFF, sizeof flash);
    for (i = 0; i < N_IMG; i++) {
        img_len[i] = 1000u + rnd() % 38000u;
        for (k = 0; k < img_len[i]; k++) img[i][k] = (mc_proto_byte_t)(rnd() & 0xFFu);
        img_crc[i] = ~mc_proto_crc32_update(0xFFFFFFFFu, img[i], img_len[i]);
    }
    mc_boot_init(&b, &ops, MC_BOOT_TARGET_DSP);
    for (r = 0; r < rounds; r++) {
        uint32_t m = rnd() % N_IMG, nb, in_commit = 0, ok_commit = 0, wrong = rnd() % 8u == 0u;
        x.dead = 0;
        x.ops_left = rnd() % 3u ? (long)(1 + rnd() % 400u) : 0; /* most rounds are cut somewhere */
        /* garbage requests to every command */
        for (k = 0; k < 20u; k++) {
            uint32_t qn = rnd() % 260u;
            for (i = 0; i < qn; i++) q[i] = (mc_proto_byte_t)(rnd() & 0xFFu);
            (void)cmd(&b, 0x50u + rnd() % 7u, q, qn, p);
            garbage++;
        }
        memset(q, 0, sizeof q);
        mc_proto_put_u8(q + MC_PROTO_FLASH_BEGIN_REQ_TARGET, MC_BOOT_TARGET_DSP);
        mc_proto_put_u32(q + MC_PROTO_FLASH_BEGIN_REQ_VERSION, m + 1u);
        mc_proto_put_u32(q + MC_PROTO_FLASH_BEGIN_REQ_LENGTH, img_len[m]);
        mc_proto_put_u32(q + MC_PROTO_FLASH_BEGIN_REQ_CRC32, img_crc[m] ^ (wrong ? 1u : 0u));
        if (cmd(&b, MC_PROTO_CMD_FLASH_BEGIN, q, MC_PROTO_FLASH_BEGIN_REQ_SIZE, p) == 0) {
            nb = (img_len[m] + MC_BOOT_BLOCK - 1u) / MC_BOOT_BLOCK;
            for (k = 0; k < nb * 2u && !x.dead; k++) { /* random order, repeats */
                uint32_t blk = rnd() % nb, off = blk * MC_BOOT_BLOCK;
                uint32_t n = img_len[m] - off < MC_BOOT_BLOCK ? img_len[m] - off : MC_BOOT_BLOCK;
                mc_proto_put_u32(q, off);
                for (i = 0; i < n; i++) q[MC_PROTO_FLASH_WRITE_REQ_DATA + i] = img[m][off + i];
                mc_proto_put_u16(q + MC_PROTO_FLASH_WRITE_REQ_BLOCK_CRC16,
                                 mc_proto_crc16(q + MC_PROTO_FLASH_WRITE_REQ_DATA, n, 0xFFFFu) ^ (rnd() % 16u == 0u));
                (void)cmd(&b, MC_PROTO_CMD_FLASH_WRITE, q, MC_PROTO_FLASH_WRITE_REQ_SIZE + n, p);
            }
            for (k = 0; k < nb && !x.dead; k++) {
                uint32_t off = k * MC_BOOT_BLOCK, n = img_len[m] - off < MC_BOOT_BLOCK ? img_len[m] - off : MC_BOOT_BLOCK;
                mc_proto_put_u32(q, off);
                for (i = 0; i < n; i++) q[MC_PROTO_FLASH_WRITE_REQ_DATA + i] = img[m][off + i];
                mc_proto_put_u16(q + MC_PROTO_FLASH_WRITE_REQ_BLOCK_CRC16, mc_proto_crc16(q + MC_PROTO_FLASH_WRITE_REQ_DATA, n, 0xFFFFu));
                (void)cmd(&b, MC_PROTO_CMD_FLASH_WRITE, q, MC_PROTO_FLASH_WRITE_REQ_SIZE + n, p);
            }
            if (cmd(&b, MC_PROTO_CMD_FLASH_VERIFY, q, 0, p) == 0) {
                if (wrong) { fprintf(stderr, "round %u: verify passed a wrong CRC-32\n", r); return 1; }
                mc_proto_put_u32(q, img_crc[m]);
                in_commit = !x.dead;
                ok_commit = cmd(&b, MC_PROTO_CMD_FLASH_COMMIT, q, MC_PROTO_FLASH_COMMIT_REQ_SIZE, p) == 0;
                in_commit = in_commit && x.dead; /* the cut hit the commit record */
            }
        }
        if (ok_commit) commits++;
        if (x.dead) cuts++;
        /* power cycle */
        x.dead = 0;
        x.ops_left = 0;
        mc_boot_init(&b, &ops, MC_BOOT_TARGET_DSP);
        {
            const mc_boot_image_t *run = mc_boot_running(&b);
            uint32_t got = run->valid ? run->crc32 : 0u, want = ok_commit ? img_crc[m] : prev;
            if (run->valid && !(run->crc32 == img_crc[0] || run->crc32 == img_crc[1] || run->crc32 == img_crc[2])) {
                fprintf(stderr, "round %u: boots an unknown image %08x\n", r, got); return 1;
            }
            if (got != want && !(in_commit && got == img_crc[m])) {
                fprintf(stderr, "round %u: boots %08x, expected %08x (ok_commit %u, in_commit %u)\n", r, got, want,
                        ok_commit, in_commit);
                return 1;
            }
            prev = got;
        }
    }
    printf("rounds %u cuts %u commits %u garbage %u\n", rounds, cuts, commits, garbage);
    return 0;
}
"""


@pytest.mark.gcc
def test_boot_power_cuts_under_sanitizers():
    """Random sessions (garbage requests, blocks in random order with repeats and bad CRC-16s,
    some wrong CRC-32s) on a RAM flash, a power cut at a random erase/program that writes only
    a prefix of it; after each restart the boot must select the last committed image (either
    one when the cut hit the commit record), never a torn one."""
    import subprocess

    from firmware_model.verify import gcc
    from hil.emulator import SRC

    src = gcc.build_dir() / "mc_boot_fuzz.c"
    if not src.exists() or src.read_text() != BOOT_FUZZ_C:
        tmp = src.with_name(f".mc_boot_fuzz.{os.getpid()}.c")
        tmp.write_text(BOOT_FUZZ_C)
        os.replace(tmp, src)
    exe = gcc.build_exe([src, SRC / "mc_boot.c", SRC / "mc_proto.c"], "mc_boot_fuzz", sanitize=True)
    env = {**os.environ, "ASAN_OPTIONS": "abort_on_error=1:detect_leaks=0", "UBSAN_OPTIONS": "print_stacktrace=1"}
    proc = subprocess.run([str(exe), "300"], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr[-4000:]
    words = proc.stdout.split()
    rounds, cuts, commits = int(words[1]), int(words[3]), int(words[5])
    assert rounds == 300 and cuts > 30 and commits > 30


# --- the CLI and the vendor tools -------------------------------------------------------------


@pytest.mark.gcc
def test_cli_flash_and_skip(tmp_path, capsys):
    from firmware_model.cli.hilkit import main

    img = _img(16 * 1024, "0.5.0", seed=7)
    f = img.save(tmp_path / "fw.hkimg")
    with Rig("rs485") as rig:
        assert main(["board", "flash", str(f), "--link", rig.url, "--quiet"]) == 0
        out = capsys.readouterr().out
        assert "flashed dsp image mc_fw 0.5.0" in out and "committed" in out
        rig.board.reset()
        assert main(["board", "flash", str(f), "--link", rig.url, "--quiet"]) == 0
        assert "skipped" in capsys.readouterr().out
    raw = tmp_path / "fw.bin"
    raw.write_bytes(b"\x11" * 300)
    assert (
        main(
            [
                "board",
                "image",
                str(raw),
                "--target",
                "fpga",
                "--version",
                "1.0.0",
                "--out",
                str(tmp_path / "fpga.hkimg"),
            ]
        )
        == 0
    )
    assert main(["board", "image", str(tmp_path / "fpga.hkimg")]) == 0
    bad = tmp_path / "bad.hkimg"
    bad.write_bytes(f.read_bytes()[:-3])
    assert main(["board", "flash", str(bad), "--link", "rs485:/nonexistent"]) == 2
    assert "truncated" in capsys.readouterr().err


def test_vendor_tool_missing_is_named(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    bench = tmp_path / "bench.toml"
    bench.write_text(
        '[flash.dsp]\ntool = "uniflash"\nconfig = "f28m35.ccxml"\n'
        '[flash.fpga]\ntool = "openfpgaloader"\ncable = "usb-blaster"\n'
    )
    b = flash.load_bench(bench)
    with pytest.raises(
        flash.VendorToolMissing,
        match=r"\[flash.fpga\]: openFPGALoader executable 'openFPGALoader' "
        r"not found on PATH",
    ):
        flash.vendor_flash(b, image.unpack(image.pack(b"\x01" * 64, "fpga", "1.0.0")))
    with pytest.raises(flash.VendorToolMissing, match=r"TI UniFlash \(DSLite command line\) executable 'dslite.sh'"):
        flash.vendor_flash(b, _img(256))
    bench.write_text('[flash.fpga]\ntool = "quartus_pgm"\n')
    with pytest.raises(flash.VendorToolMissing, match="Intel Quartus Programmer executable 'quartus_pgm'"):
        flash.vendor_flash(flash.load_bench(bench), image.unpack(image.pack(b"\x01" * 64, "fpga", "1.0.0")))
    bench.write_text('[flash.fpga]\ntool = "uniflash"\n')
    with pytest.raises(flash.FlashError, match="programs the DSP, not the FPGA"):
        flash.vendor_flash(flash.load_bench(bench), image.unpack(image.pack(b"\x01" * 64, "fpga", "1.0.0")))
    # the CLI: exit 3, one line naming the tool
    from firmware_model.cli.hilkit import main

    bench.write_text('[flash.fpga]\ntool = "openfpgaloader"\n')
    f = image.Image("fpga", 1, b"\x02" * 64).save(tmp_path / "fpga.hkimg")
    assert main(["board", "flash", str(f), "--bench", str(bench)]) == 3
    assert "openFPGALoader" in capsys.readouterr().err


def test_vendor_tool_runs_with_payload(tmp_path, monkeypatch):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    log = tmp_path / "argv.txt"
    tool = bin_dir / "openFPGALoader"
    tool.write_text(
        f'#!/bin/sh\necho "$@" > {log}\nlast=""; for a; do last="$a"; done\ncp "$last" {tmp_path}/got.bin\n'
    )
    tool.chmod(tool.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")
    bench = tmp_path / "bench.toml"
    bench.write_text('[flash.fpga]\ntool = "openfpgaloader"\ncable = "usb-blaster"\n')
    img = image.Image("fpga", 0x010000, b"\x5a" * 1000)
    cmd = flash.vendor_flash(flash.load_bench(bench), img)
    assert cmd[1:3] == ["-c", "usb-blaster"] and cmd[-1].endswith(".rbf")
    assert (tmp_path / "got.bin").read_bytes() == img.payload
    assert "usb-blaster" in log.read_text()
