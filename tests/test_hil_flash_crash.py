"""Power cuts during a flash: a real ``hilkit board emulate --flash FILE --rs485 PTY`` process
is killed (SIGKILL: nothing of it runs any more, as when the supply drops) at seeded random
points while the real host (hil/flash.py flash_with_resume, hil/host.Board over the pty)
flashes an image, and restarted on the same file each time.  Every restart must boot a valid
image -- identify answers and the running image is the old or the new one, whole -- and once
the host has reported the commit, the new one.  A SIGTERM exits cleanly (exit 0, link
removed, flash kept).  A flash file that can not be the board's flash is refused before the
board starts: one line, exit 2.

Kill points, drawn from SEED: after block k of the transfer (k uniform over the image, then
a random delay: the kill lands in a later write, the verify or the commit); a random delay
after the host sent flash_begin (the staging bank's erase), flash_verify or flash_commit
(the commit record: some kills land after the board wrote it but before the host heard of
it); a random time into the flash; a random delay after the host reported the commit.  The
two images alternate, so each round is a real flash of the image the board does not run.
A round whose host lost the link before the kill still checks the restart, but does not
count (SPARE such rounds are drawn; the board dying by itself fails the test).
"""

from __future__ import annotations

import random
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import hil.flash
from firmware_model.cli.hilkit import main
from hil import image
from hil.emulator import FlashFile, firmware_lib
from hil.host import Board, BoardTimeout
from hil.transport import TransportError, open_transport

# the emulated board runs the firmware C
pytestmark = pytest.mark.gcc

SEED = 20240612
N_KILLS = 24
#: rounds whose host link failed before the kill (another process on the machine opening a
#: recycled pty, say) are not a test of the cut: drawn spare, at most this many
SPARE = 3
HILKIT = Path(sys.executable).with_name("hilkit")  # the venv's console script


def _image(n: int, version: str, seed: int) -> image.Image:
    return image.Image("dsp", image.parse_version(version), random.Random(seed).randbytes(n), f"crash {version}")


IMAGES = (_image(12 * 1024, "1.0.0", 1), _image(20 * 1024 - 40, "2.0.0", 2))


class _Host(Board):
    """The host, with a hook called before each request goes out (a kill point)."""

    def __init__(self, *a, before=None, **kw):
        super().__init__(*a, **kw)
        self.before = before

    def request(self, cmd: str, **fields) -> dict:
        if self.before:
            self.before(cmd)
        return super().request(cmd, **fields)


class Emulator:
    """One board process on the flash file, started and ready (its ready line read); listed in
    ``started`` so that a failing test leaves no board running."""

    def __init__(self, flash: Path, pty: Path, started: list):
        self.pty = pty
        self.proc = subprocess.Popen(
            [str(HILKIT), "board", "emulate", "--rs485", str(pty), "--flash", str(flash), "--speed", "0.2"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        started.append(self.proc)
        deadline, line = time.monotonic() + 30, ""
        while time.monotonic() < deadline and not line.startswith("ready:"):
            if select.select([self.proc.stdout], [], [], 1.0)[0]:
                line = self.proc.stdout.readline()
                if not line:
                    break
        if not line.startswith("ready:"):
            self.proc.kill()
            raise AssertionError(f"board not ready: {line!r} {self.proc.stderr.read()}")

    def host(self, before=None) -> Board:
        return _Host(open_transport(f"rs485:{self.pty}"), timeout=0.25, retries=3, before=before)

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)

    def terminate(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=10)


def _running(emu: Emulator) -> dict:
    with emu.host() as h:
        return h.identify()


def _which(ident: dict) -> int:
    """The image the board runs (index into IMAGES): whole -- CRC-32, length and version of
    one of the two."""
    key = (ident["image_crc32"], ident["image_length"], ident["image_version"])
    hits = [k for k, img in enumerate(IMAGES) if (img.crc32, img.length, img.version) == key]
    assert ident["image_bank"] in (0, 1) and len(hits) == 1, f"boots no valid image: {ident}"
    return hits[0]


@pytest.fixture(scope="module")
def flash_bytes() -> int:
    """The emulated board's flash size (from the firmware C: built on first use, not at collection)."""
    return firmware_lib().mc_fw_emu_flash_bytes()


@pytest.fixture
def started():
    procs: list[subprocess.Popen] = []
    yield procs
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait(10)


@pytest.mark.slow
def test_sigkill_during_flash_boots_old_or_new(tmp_path, started, flash_bytes, capsys):
    assert HILKIT.is_file(), HILKIT
    flash, pty = tmp_path / "flash.bin", tmp_path / "hil-rs485"
    rng = random.Random(SEED)
    t_start = time.monotonic()

    # a blank board (the file is created erased) gets the first image; SIGTERM: a clean exit
    emu = Emulator(flash, pty, started)
    assert _running(emu)["image_bank"] == 0xFF
    with emu.host() as h:
        t0 = time.monotonic()
        r = hil.flash.flash_with_resume(h, IMAGES[0])
        t_flash = time.monotonic() - t0
    assert r.seq == 1 and not r.skipped
    assert emu.terminate() == 0 and not pty.is_symlink() and flash.stat().st_size == flash_bytes
    emu = Emulator(flash, pty, started)
    assert _which(_running(emu)) == 0

    # the kill plan, all drawn up front: the same for a seed whatever the rounds do
    modes = ("block", "flash_begin", "flash_verify", "flash_commit", "time", "after commit")
    plan = [(m, rng.random(), rng.random()) for m in rng.choices(modes, weights=[8, 3, 2, 3, 4, 4], k=N_KILLS + SPARE)]
    rounds, spoiled = [], []
    for i, (mode, u_block, u_delay) in enumerate(plan):
        if len(rounds) == N_KILLS:
            break
        old = _which(_running(emu))
        new = 1 - old
        at_block = int(u_block * (-(-IMAGES[new].length // 128) + 1))  # 0 .. n_blocks
        delay = u_delay * {"block": 0.004, "time": 1.3 * t_flash, "after commit": 0.03}.get(mode, 0.002)
        fire, done = threading.Event(), {}

        def progress(d, total):
            if mode == "block" and d >= at_block:
                fire.set()

        def before(cmd):
            if cmd == mode:
                fire.set()

        def host_flash():
            try:
                with emu.host(before) as h:
                    if mode == "time":
                        fire.set()
                    res = hil.flash.flash_with_resume(h, IMAGES[new], progress=progress, resumes=0)
                    done["committed"] = res.seq > 0 and not res.skipped  # the host reported it
            except (BoardTimeout, TransportError, OSError) as e:  # the board went away mid-request
                done["lost"] = f"{type(e).__name__}: {e}"
            except Exception as e:  # a refusal or a wrong answer while the board was still up
                done["unexpected"] = f"{type(e).__name__}: {e}"
            finally:
                fire.set()  # "after commit", or a flash that ended before its kill point

        th = threading.Thread(target=host_flash)
        th.start()
        assert fire.wait(30), f"round {i}: the flash never reached its kill point"
        time.sleep(delay)
        early = "lost" in done  # the host lost its link before the board was cut
        assert emu.proc.poll() is None, f"round {i}: the board died by itself: {emu.proc.stderr.read()[-2000:]}"
        emu.kill()
        th.join(30)
        assert not th.is_alive(), f"round {i}: the host hangs after the kill"
        assert "unexpected" not in done, f"round {i} ({mode}): {done['unexpected']}"
        committed = done.get("committed", False)
        emu = Emulator(flash, pty, started)  # power back on, the same flash file
        now = _which(_running(emu))  # a valid image, the old or the new
        if committed:
            assert now == new, f"round {i} ({mode}): the host reported the commit, the board boots the old image"
        if early:
            spoiled.append(f"round {i} ({mode}): {done['lost']}")
        else:
            rounds.append((mode, committed, now == new))

    assert emu.terminate() == 0 and not pty.is_symlink()
    wall = time.monotonic() - t_start
    n_commit = sum(c for _, c, _ in rounds)
    n_new = sum(nw for _, _, nw in rounds)
    seen = ", ".join(f"{m}: {sum(r[0] == m for r in rounds)}" for m in modes)
    with capsys.disabled():
        print(
            f"\n[flash crash] seed {SEED}: {len(rounds)} SIGKILLs ({seen}); "
            f"{n_commit} after the host reported the commit (all boot the new image), "
            f"{len(rounds) - n_commit} before it ({n_new - n_commit} of them boot the new image, the rest the "
            f"old); {len(spoiled)} spare rounds used; {wall:.1f} s"
        )
    assert len(rounds) == N_KILLS >= 20, spoiled
    # both sides of the commit were cut: the test saw kills that must keep the old image
    assert n_commit >= 3 and len(rounds) - n_commit >= 3, rounds


def test_flash_file_refused_before_the_board_starts(tmp_path, flash_bytes, capsys):
    pty = tmp_path / "hil-rs485"
    short = tmp_path / "short.bin"
    short.write_bytes(b"\xff" * 1000)
    held = tmp_path / "held.bin"
    cases = [
        (short, "1000 bytes, a flash file has"),
        (tmp_path, "is a folder"),
        (tmp_path / "none" / "f.bin", "does not exist"),
        (held, "in use by another emulated board"),
    ]
    with FlashFile(held, flash_bytes):  # created erased, and locked by this "board"
        assert held.read_bytes() == b"\xff" * flash_bytes
        for path, reason in cases:
            before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
            assert main(["board", "emulate", "--rs485", str(pty), "--flash", str(path)]) == 2
            err = capsys.readouterr().err.strip().splitlines()
            assert len(err) == 1 and err[0].startswith(f"hilkit: error: --flash: {path}: ") and reason in err[0], err
            assert not pty.exists() and not pty.is_symlink()  # no link made: nothing acted
            assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")} == before
    assert short.read_bytes() == b"\xff" * 1000
