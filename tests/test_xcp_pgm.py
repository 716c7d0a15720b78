"""XCP PGM on the emulated board (the firmware C: mc_xcp.c's PGM over mc_boot.c's bootloader):
pyxcp, unmodified, programs an image over python-can ``virtual`` and over SxI on a pty, and the
board then runs it (identify: the image and its bank, A then B); PROGRAM_START refused while a
motion runs; a payload that does not match its header's CRC-32 (and a master's value that
differs) refused at PROGRAM_VERIFY and PROGRAM_RESET, nothing committed; an address outside the
sectors (or in the running bank's) refused with XCP's code and no byte of the flash changed; the
command line's bad input (one line, exit 2) and its refusal (exit 3)."""

from __future__ import annotations

import itertools
import os
from contextlib import contextmanager
from pathlib import Path

import pytest

from firmware_model.build import load_params
from firmware_model.cli.hilkit import main
from firmware_model.sim.firmware import EPK_SYMBOL, board_image, board_symbol_address
from hil import a2l, image, protocol
from hil.emulator import BoardThread, CanLink, EmulatedBoard, PtyLink
from hil.host import Board
from hil.transport import open_transport
from hil.xcp_flash import flash_xcp, sectors
from hil.xcp_host import XcpBoard, XcpRefused

PARAMS = load_params(None)
_bus = itertools.count()
ERR_OUT_OF_RANGE, ERR_ACCESS_DENIED, ERR_SEQUENCE, ERR_GENERIC, ERR_VERIFY = 0x22, 0x24, 0x29, 0x31, 0x32
#: mc_boot.h: a bank's commit-record sector, then its image area
SECTOR, STRIDE = 4096, 4096 + 96 * 4096
#: s an XCP command may wait for its answer: a loaded CI machine, not the board, sets it
TIMEOUT = 2.0


@pytest.fixture(scope="module")
def a2l_elf(tmp_path_factory):
    """(A2L path, board image ELF): the board's addresses, as a calibration tool has them."""
    elf = board_image(PARAMS)
    out = tmp_path_factory.mktemp("pgm") / "board.a2l"
    a2l.write(PARAMS, out, elf)
    return out, elf


@contextmanager
def _rig(a2l_elf, transport: str = "can"):
    """The emulated board at the A2L's addresses on a python-can virtual bus (and an RS485 pty
    for SxI): yields (board, link URL for pyxcp and the CLI, bench-protocol host factory)."""
    path, elf = a2l_elf
    board = EmulatedBoard(PARAMS, xcp_base=board_symbol_address(elf), xcp_epk=board_symbol_address(elf, EPK_SYMBOL))
    chan = f"pgm_{os.getpid()}_{next(_bus)}"
    links: list = [CanLink("virtual", chan)]
    url = f"can:virtual:{chan}"
    if transport == "sxi":
        pty, dev = PtyLink.open_pty()
        links.append(pty)
        url = f"rs485:{dev}"
    with BoardThread(board, links, speed=0.5):
        yield board, url, lambda: Board(open_transport(f"can:virtual:{chan}"), timeout=0.3, retries=3)


def _img(n: int, version: str, seed: int) -> image.Image:
    import random

    return image.Image("dsp", image.parse_version(version), random.Random(seed).randbytes(n), f"mc_fw {version}")


def _cli_flash(image_file, url: str, a2l_elf) -> list[str]:
    """``hilkit board flash`` of ``image_file`` by XCP PGM on ``url`` (its arguments)."""
    a2l_file = str(a2l_elf[0])
    return [
        "board",
        "flash",
        str(image_file),
        "--link",
        url,
        "--protocol",
        "xcp",
        "--a2l",
        a2l_file,
        "--timeout",
        str(TIMEOUT),
    ]


def _bank_area(board, bank: int, n: int) -> bytes:
    a = bank * STRIDE + SECTOR
    return bytes(board.flash[a : a + n])


@pytest.mark.gcc
@pytest.mark.parametrize("transport", ["can", "sxi"])
def test_pyxcp_programs_an_image_and_the_board_runs_it(a2l_elf, tmp_path, capsys, transport):
    with _rig(a2l_elf, transport) as (board, url, host):
        for k, bank in enumerate((0, 1)):  # an empty board stages bank A; then A runs and B is staged
            img = _img(3000 + 777 * k, f"1.{k}.0", seed=k)
            f = img.save(tmp_path / f"fw{k}.hkimg")
            args = _cli_flash(f, url, a2l_elf)
            assert main([*args, "--quiet"]) == 0
            out = capsys.readouterr().out
            assert f"to bank {'AB'[bank]} by XCP PGM" in out and f"reset: running {img} from bank {'AB'[bank]}" in out
            with host() as h:
                i = h.identify()
                st = h.request("flash_status")
            assert (i["image_bank"], i["image_version"], i["image_crc32"], i["image_length"]) == (
                bank,
                img.version,
                img.crc32,
                img.length,
            )
            assert st["running_bank"] == bank and st["next_bank"] == bank
            assert _bank_area(board, bank, img.length) == img.payload  # the bytes programmed, read back
        # the same image again: skipped (the board runs it), as the bench protocol's flash does
        assert main([*args, "--quiet"]) == 0
        assert "skipped" in capsys.readouterr().out


@contextmanager
def _session(a2l_elf, board_url):
    with XcpBoard(board_url, Path(a2l_elf[0]).read_text(), timeout=TIMEOUT) as xb:
        yield xb


def _refused(call) -> int:
    with pytest.raises(XcpRefused) as e:
        call()
    return e.value.code


@pytest.mark.gcc
def test_program_start_while_a_motion_runs_is_refused(a2l_elf, tmp_path, capsys):
    img = _img(2000, "2.0.0", seed=5)
    f = img.save(tmp_path / "fw.hkimg")
    with _rig(a2l_elf) as (board, url, host):
        target = round(300.0 / PARAMS.spec["base"]["speed_rpm"] * 2 ** PARAMS.signals["omega"].fmt.f)
        with host() as h:
            h.start("velocity", target)
        try:
            counts = board.flash_counts()
            with _session(a2l_elf, url) as xb:
                assert _refused(lambda: xb._call("PROGRAM_START", xb.xm.programStart)) == ERR_GENERIC
            args = _cli_flash(f, url, a2l_elf)
            assert main([*args, "--quiet"]) == 3  # refused before anything was written
            err = capsys.readouterr().err
            assert "ERR_GENERIC" in err and "the board did not act" in err
            assert board.flash_counts() == counts
        finally:
            with host() as h:
                h.stop()
        with _session(a2l_elf, url) as xb:  # stopped: the same start goes through
            assert xb._call("PROGRAM_START", xb.xm.programStart).maxBsPgm >= 2


def _program(xb, address: int, data: bytes) -> None:
    """PROGRAM of ``data`` at ``address`` in standard mode (6 bytes a packet)."""
    xb._call("SET_MTA", xb.xm.setMta, address)
    for k in range(0, len(data), 6):
        xb._call("PROGRAM", xb.xm.program, data[k : k + 6], len(data[k : k + 6]), True)


@pytest.mark.gcc
def test_a_payload_that_fails_its_checksum_is_refused_and_nothing_committed(a2l_elf):
    good, bad = _img(1500, "3.0.0", seed=7), bytearray(_img(1500, "3.0.0", seed=7).pack())
    bad[64 + 700] ^= 0x01  # one payload bit: the header's CRC-32 no longer holds
    with _rig(a2l_elf) as (board, url, host):
        with _session(a2l_elf, url) as xb:
            # a board that runs nothing offers bank A, and only A
            assert [(s["clear"], s["program"]) for s in sectors(xb)] == [(0, 1), (0xFF, 0xFF)]
            flash_xcp(xb, good)  # bank A runs the good image: a refusal must leave it running
        with host() as h:
            before = h.identify()
        assert before["image_crc32"] == good.crc32 and before["image_bank"] == 0
        with _session(a2l_elf, url) as xb:
            xm = xb.xm
            xb._call("PROGRAM_START", xm.programStart)
            start = [s for s in sectors(xb) if s["clear"] != 0xFF][0]
            assert start["index"] == 1  # the bank that does not run
            xb._call("SET_MTA", xm.setMta, start["address"])
            xb._call("PROGRAM_CLEAR", xm.programClear, 0, len(bad))
            _program(xb, start["address"], bytes(bad))
            assert _refused(lambda: xb._call("PROGRAM_VERIFY", xm.programVerify, 0, 2, 0)) == ERR_VERIFY
            # the master's own value, not the header's: refused before the slave's check
            assert _refused(lambda: xb._call("PROGRAM_VERIFY", xm.programVerify, 1, 2, good.crc32 ^ 1)) == ERR_VERIFY
            assert _refused(lambda: xb._call("PROGRAM_RESET", xm.programReset)) == ERR_SEQUENCE  # not verified
        with host() as h:
            st = h.request("flash_status")
            assert st["state"] != 3 and st["next_bank"] == 0  # not committed: bank A boots next
            assert h.identify() == before
            # the event log has XCP's flash as it has the bench protocol's: the session on bank B,
            # the refused verify (and no commit)
            events = [(e["name"], e["arg16"]) for e in h.read_log()]
            assert ("flash_begin", 1) in events and ("flash_error", protocol.PROTO.errors["verify_failed"]) in events
            assert not any(name == "flash_commit" for name, _ in events), events
        board.reset()  # a power cut: the bootloader boots what it had
        with host() as h:
            assert h.identify()["image_crc32"] == good.crc32
        assert bytes(board.flash[STRIDE : STRIDE + 32]) == b"\xff" * 32  # bank B has no commit record


@pytest.mark.gcc
def test_an_address_outside_the_sectors_is_refused_and_nothing_written(a2l_elf):
    img = _img(1000, "4.0.0", seed=9)
    with _rig(a2l_elf) as (board, url, host):
        with _session(a2l_elf, url) as xb:
            flash_xcp(xb, img)  # bank A runs: B is the sector to program
        with _session(a2l_elf, url) as xb:
            xm = xb.xm
            # CONNECT named PGM; nothing is protected (no seed and key), PGM included
            assert xm.slaveProperties.supportsPgm and not xm.getStatus().resourceProtectionStatus.pgm
            secs = sectors(xb)
            a, b = secs[0]["address"], secs[1]["address"]
            assert (secs[0]["clear"], secs[1]["clear"]) == (0xFF, 0)
            assert secs[0]["length"] == secs[1]["length"] == 64 + 96 * 4096
            xb._call("PROGRAM_START", xm.programStart)
            snapshot, counts = bytes(board.flash), board.flash_counts()
            for addr, code in (
                (b - 1, ERR_OUT_OF_RANGE),  # just before the sector
                (b + 64, ERR_OUT_OF_RANGE),  # inside it, not its start
                (0x20000000, ERR_OUT_OF_RANGE),  # RAM
                (a, ERR_ACCESS_DENIED),  # the running bank's sector
            ):
                xb._call("SET_MTA", xm.setMta, addr)
                assert _refused(lambda: xb._call("PROGRAM_CLEAR", xm.programClear, 0, 1000)) == code, hex(addr)
            # PROGRAM before a clear, then past the cleared range and outside the sector
            xb._call("SET_MTA", xm.setMta, b)
            assert _refused(lambda: xb._call("PROGRAM", xm.program, b"HKIM", 4, True)) == ERR_SEQUENCE
            xb._call("PROGRAM_CLEAR", xm.programClear, 0, 8)
            for addr in (b + 8, b - 6, a):
                xb._call("SET_MTA", xm.setMta, addr)
                assert _refused(lambda: xb._call("PROGRAM", xm.program, b"\0" * 6, 6, True)) == ERR_OUT_OF_RANGE
            xb._call("SET_MTA", xm.setMta, b)
            assert _refused(lambda: xb._call("PROGRAM_CLEAR", xm.programClear, 0, secs[1]["length"] + 1)) == (
                ERR_OUT_OF_RANGE
            )
            assert bytes(board.flash) == snapshot and board.flash_counts() == counts  # not a byte changed
        with host() as h:
            assert h.identify()["image_crc32"] == img.crc32


@pytest.mark.parametrize(
    "extra, what",
    [
        (["--protocol", "xcp"], "--a2l"),  # names nothing to check the board's EPK against
        (["--a2l", "board.a2l"], "--a2l"),  # an A2L without XCP
        (["--protocol", "xcp", "--a2l", "missing.a2l"], "missing.a2l"),
        (["--protocol", "xcp", "--a2l", "board.a2l", "--bench", "bench.toml"], "--protocol"),
    ],
)
def test_bad_xcp_flash_options_are_one_line_exit_2(tmp_path, capsys, monkeypatch, extra, what):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "board.a2l").write_text("not an a2l")
    f = _img(100, "0.1.0", seed=1).save(tmp_path / "fw.hkimg")
    assert main(["board", "flash", str(f), "--link", "can:virtual:nowhere_pgm", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and what in err[0], err
