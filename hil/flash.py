"""Flashing a board: over the bench protocol's block bootloader (:func:`flash_image`,
:func:`flash_with_resume`), or through the vendor tools named in a bench file
(:func:`vendor_flash`).

Bootloader flow (``dsp_c/src/mc_boot.c``): identify (skip when the running image has the same
CRC-32, length and version) -> flash_begin (the same header resumes an open session) ->
flash_bitmap (blocks already written) -> flash_write of each missing block (a block the board
refuses with block_crc -- its CRC-16 or its read-back differs -- is sent again) -> flash_verify
(CRC-32 over the staged bank) -> flash_commit.  A lost link raises; :func:`flash_with_resume`
reopens it and resumes with the missing blocks only.

Bench file (TOML), one section per target region::

    [flash.dsp]
    tool = "uniflash"          # TI UniFlash command line (DSLite) for the F28M35
    exe = "dslite.sh"          # optional: the executable (default per tool), a name on PATH or a path
    config = "f28m35.ccxml"    # target configuration
    [flash.fpga]
    tool = "openfpgaloader"    # or "quartus_pgm"
    cable = "usb-blaster"
    args = []                  # optional extra arguments

A target without a section (or with ``tool = "bootloader"``) is flashed over ``--link``.  Every
key is checked before anything runs (:func:`check_vendor_section`: known, used by its tool, of
its type; a tool that programs the other target is refused).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from firmware_model.inputs import Str

from . import image
from .bench_file import BenchError, Names, OneOf
from .host import Board, BoardError, BoardTimeout
from .protocol import crc16
from .transport import TransportError


class FlashError(RuntimeError):
    pass


class VendorToolMissing(FlashError):
    pass


@dataclass
class FlashResult:
    skipped: bool = False
    bank: int = -1
    seq: int = 0
    blocks_sent: int = 0
    blocks_total: int = 0
    resends: int = 0
    resumed: bool = False
    bytes_sent: int = 0
    seconds: float = 0.0
    attempts: int = 1
    notes: list = field(default_factory=list)
    board: dict | None = None  # the identify of the board flashed: a resumed call must see it again


def _as_image(img) -> image.Image:
    if isinstance(img, image.Image):
        return img
    if isinstance(img, (bytes, bytearray)):
        return image.unpack(bytes(img))
    return image.load(img)


def runs_image(ident: dict, img: image.Image) -> bool:
    """The board of ``ident`` (its identify) runs ``img`` (CRC-32, length and version)."""
    return (
        ident["image_bank"] != 0xFF
        and ident["image_crc32"] == img.crc32
        and ident["image_length"] == img.length
        and ident["image_version"] == img.version
    )


def skipped_note(ident: dict, img: image.Image) -> str:
    return f"board already runs {img.version_str} (CRC-32 {img.crc32:#010x}) from bank {'AB'[ident['image_bank']]}: skipped"


def missing_blocks(board: Board, n_blocks: int) -> list[int]:
    out, first = [], 0
    while first < n_blocks:
        r = board.request("flash_bitmap", first=first)
        bits = r["bits"]
        if not bits:
            raise FlashError("flash_bitmap: empty answer")
        for j, byte in enumerate(bits):
            for k in range(8):
                blk = first + 8 * j + k
                if blk < n_blocks and not byte >> k & 1:
                    out.append(blk)
        first += 8 * len(bits)
    return out


def flash_image(
    board: Board,
    img,
    progress=None,
    skip_same: bool = True,
    commit: bool = True,
    block_retries: int = 5,
    result: FlashResult | None = None,
) -> FlashResult:
    """Flash ``img`` (an :class:`~hil.image.Image`, its bytes or a path) through ``board``'s
    bootloader.  ``progress(done, total)`` after every block.  Raises :class:`BoardTimeout` /
    :class:`TransportError` when the link is lost (call again to resume), :class:`BoardError`
    when the board refuses (e.g. ``verify_failed``: commit refused)."""
    img = _as_image(img)
    res = result or FlashResult()
    t0 = time.monotonic()
    ident = board.identify()
    if res.board is None:
        res.board = ident
    elif ident != res.board:  # the reopened link leads elsewhere (a re-enumerated adapter, a recycled pty)
        what = ", ".join(f"{k} {res.board[k]} -> {ident[k]}" for k in ident if ident[k] != res.board.get(k))
        raise FlashError(
            f"after the link came back, the board on {board.t} identifies differently ({what}): "
            f"not resumed, nothing written to it"
        )
    if skip_same and runs_image(ident, img):
        res.skipped = True
        res.bank = ident["image_bank"]
        res.notes.append(skipped_note(ident, img))
        res.seconds += time.monotonic() - t0
        return res
    b = board.request(
        "flash_begin", target=image.TARGETS[img.target], version=img.version, length=img.length, crc32=img.crc32
    )
    bs, n = b["block_size"], b["n_blocks"]
    res.bank, res.blocks_total = b["bank"], n
    res.resumed = res.resumed or bool(b["resumed"])
    todo = missing_blocks(board, n) if b["resumed"] else list(range(n))
    if b["resumed"]:
        res.notes.append(
            f"resumed the board's session on bank {'AB'[b['bank']]}: {n - len(todo)}/{n} blocks already written"
        )
    done = n - len(todo)
    if progress:
        progress(done, n)
    for blk in todo:
        data = img.payload[blk * bs : (blk + 1) * bs]
        c = crc16(data)
        for attempt in range(block_retries + 1):
            try:
                board.request("flash_write", offset=blk * bs, block_crc16=c, data=data)
                break
            except BoardError as e:
                if e.name != "block_crc" or attempt == block_retries:
                    raise
                res.resends += 1
        res.blocks_sent += 1
        res.bytes_sent += len(data)
        done += 1
        if progress:
            progress(done, n)
    v = board.request("flash_verify")
    if v["crc32"] != img.crc32 or v["length"] != img.length:
        raise FlashError(
            f"flash_verify answered CRC-32 {v['crc32']:#010x} / {v['length']} bytes, the image "
            f"has {img.crc32:#010x} / {img.length}"
        )
    if commit:
        committed = board.request("flash_commit", crc32=img.crc32)
        res.bank, res.seq = committed["bank"], committed["seq"]
    res.seconds += time.monotonic() - t0
    return res


def progress_line(enabled: bool = True):
    """A flash's ``progress(done, total)`` callback: the blocks sent as a line on stderr, at
    most twice a second (None when not ``enabled``)."""
    if not enabled:
        return None
    last = [0.0]

    def progress(done: int, total: int) -> None:
        now = time.monotonic()
        if done == total or now - last[0] > 0.5:
            last[0] = now
            print(
                f"\r  {done}/{total} blocks ({100 * done / max(total, 1):5.1f} %)",
                end="" if done < total else "\n",
                file=sys.stderr,
                flush=True,
            )

    return progress


def flash_with_resume(
    board: Board, img, progress=None, resumes: int = 3, link_loss_s: float | None = None, **kw
) -> FlashResult:
    """:func:`flash_image`, riding out lost links: after a timeout or a dropped link it reopens
    the transport and calls it again -- the board keeps its session, so only the missing
    blocks are sent -- for as long as the board last answered at most ``link_loss_s`` s ago
    (default: the board's :attr:`~hil.host.Board.link_loss_s`), and for at most ``resumes``
    separate losses (a loss ends when the board answers again).  A board that has not answered
    in this call is not a lost link: that error is raised at once."""
    bound = board.link_loss_s if link_loss_s is None else link_loss_s
    res = FlashResult()
    t_start = failed_t = time.monotonic()
    losses = 0
    while True:
        try:
            flash_image(board, img, progress=progress, result=res, **kw)
            res.seconds = time.monotonic() - t_start  # the time lost to the link counts too
            return res
        except (BoardTimeout, TransportError) as e:
            last, now = board.last_answer_t, time.monotonic()
            if last < t_start:
                raise
            if last > failed_t:  # it answered since the previous failure: a new loss
                losses += 1
                if losses > resumes:
                    raise type(e)(f"{e} (the link was lost {losses} times; resumes = {resumes})") from e
                res.notes.append(
                    f"link lost after {res.blocks_sent} blocks sent ({e}): reopened and resumed "
                    f"(link-loss bound {bound:g} s)"
                )
            failed_t = now
            while True:
                if time.monotonic() - last > bound:
                    raise type(e)(
                        f"{e} (no answer for {time.monotonic() - last:.1f} s: longer than the "
                        f"link-loss bound of {bound:g} s)"
                    ) from e
                if board.reconnect():  # else the port is not back yet (it pauses)
                    break
            res.attempts += 1


# --- vendor tools -------------------------------------------------------------------------

#: tool -> (default executable, label, what it programs)
VENDOR_TOOLS = {
    "uniflash": ("dslite.sh", "TI UniFlash (DSLite command line)", "dsp"),
    "dslite": ("dslite.sh", "TI UniFlash (DSLite command line)", "dsp"),
    "quartus_pgm": ("quartus_pgm", "Intel Quartus Programmer", "fpga"),
    "openfpgaloader": ("openFPGALoader", "openFPGALoader", "fpga"),
}
#: the keys of a [flash.TARGET] section and their domains; each tool takes the common ones and
#: its own (a key the tool would ignore is refused: it would not do what the file says)
VENDOR_KEYS = {
    "tool": OneOf(tuple(VENDOR_TOOLS) + ("bootloader",)),
    "exe": Str(nonempty=True),
    "config": Str(nonempty=True),
    "cable": Str(nonempty=True),
    "mode": Str(nonempty=True),
    "args": Names(None, "argument"),
    "suffix": Str(nonempty=True),
}
TOOL_KEYS = {
    "uniflash": ("config",),
    "dslite": ("config",),
    "quartus_pgm": ("cable", "mode"),
    "openfpgaloader": ("cable",),
    "bootloader": (),
}
COMMON_KEYS = ("tool", "exe", "args", "suffix")


class BenchFileError(BenchError, FlashError):
    """A [flash.*] section that cannot be used: a bench-file refusal (exit 2) that callers
    catching :class:`FlashError` see as well."""


def check_vendor_section(path, target: str, sec) -> None:
    """Refuse a ``[flash.TARGET]`` section (``FILE: flash.TARGET.KEY: reason``): a table, known
    keys, a tool that programs ``target``, only the keys that tool uses, values in their domains."""
    where = f"flash.{target}"
    if not isinstance(sec, dict):
        raise BenchFileError(path, where, f"must be a table, got {type(sec).__name__} {sec!r}")
    for k in sec:
        if k not in VENDOR_KEYS:
            raise BenchFileError(path, f"{where}.{k}", f"unknown key (known: {', '.join(VENDOR_KEYS)})")
    if "tool" not in sec:
        raise BenchFileError(path, f"{where}.tool", f"missing key (one of {', '.join(TOOL_KEYS)})")
    tool = sec["tool"].lower() if isinstance(sec["tool"], str) else sec["tool"]
    why = VENDOR_KEYS["tool"].check(tool)
    if why:
        raise BenchFileError(path, f"{where}.tool", why)
    if tool != "bootloader" and VENDOR_TOOLS[tool][2] != target:
        _, label, kind = VENDOR_TOOLS[tool]
        raise BenchFileError(path, f"{where}.tool", f"{label} programs the {kind.upper()}, not the {target.upper()}")
    takes = ("tool",) if tool == "bootloader" else COMMON_KEYS + TOOL_KEYS[tool]
    for k, v in sec.items():
        if k not in takes:
            raise BenchFileError(path, f"{where}.{k}", f"not used by {tool} (its keys: {', '.join(takes)})")
        why = None if k == "tool" else VENDOR_KEYS[k].check(v)  # tool: checked above, in any case
        if why:
            raise BenchFileError(path, f"{where}.{k}", why)
    suffix = sec.get("suffix")
    if suffix is not None and not re.fullmatch(r"\.[A-Za-z0-9_]{1,16}", suffix):
        raise BenchFileError(path, f"{where}.suffix", f"must be a file suffix such as .out, got {suffix!r}")


def load_bench(path: str | Path) -> dict:
    """The bench file ``path`` (``hilkit board flash --bench``), checked as ``hilkit board run``
    checks it (:func:`hil.bench_file.check_document`, an arm bench's
    :func:`hil.arm_bench.load_arm_bench`); raises :class:`~hil.bench_file.BenchError`."""
    from .bench_file import check_document, read_toml

    path = Path(path)
    d = read_toml(path)
    if "arm" in d:  # an arm bench (hil.arm_bench): its own sections, [flash] the same
        from .arm_bench import load_arm_bench

        load_arm_bench(path)
    else:
        check_document(path, d)
    d["_path"] = str(path)
    return d


def vendor_section(bench: dict, target: str) -> dict | None:
    """``target``'s vendor-tool section, or None (no section, or ``tool = "bootloader"``)."""
    sec = bench.get("flash", {}).get(target)
    if sec is None:
        return None
    check_vendor_section(bench.get("_path", "?"), target, sec)  # a dict not from load_bench is checked too
    return None if sec["tool"].lower() == "bootloader" else sec


def vendor_command(bench: dict, target: str, payload_file: str) -> list[str]:
    """The command line for ``target``'s tool; raises :class:`VendorToolMissing` naming the tool
    when its executable is not found."""
    where = f"bench file {bench.get('_path', '?')} [flash.{target}]"
    sec = vendor_section(bench, target)
    if sec is None:
        raise FlashError(f"{where}: no vendor tool configured")
    tool = sec["tool"].lower()
    default_exe, label, _ = VENDOR_TOOLS[tool]
    exe = sec.get("exe", default_exe)
    found = shutil.which(exe)
    if found is None:
        raise VendorToolMissing(
            f"{where}: {label} executable {exe!r} not found on PATH "
            f'(install it, put it on PATH, or set exe = "/path/to/{Path(exe).name}")'
        )
    extra = list(sec.get("args", []))
    if tool in ("uniflash", "dslite"):
        cmd = [found, f"--config={sec.get('config', 'f28m35.ccxml')}", "-f", "-v", *extra, payload_file]
    elif tool == "quartus_pgm":
        cmd = [
            found,
            "-c",
            sec.get("cable", "USB-Blaster"),
            "-m",
            sec.get("mode", "JTAG"),
            *extra,
            "-o",
            f"p;{payload_file}",
        ]
    else:
        cmd = [found, "-c", sec.get("cable", "usb-blaster"), *extra, payload_file]
    return cmd


def vendor_flash(bench: dict, img, run=subprocess.run) -> list[str]:
    """Write ``img``'s payload to a temporary file and program it with the bench file's tool
    for the image's target; returns the command that ran."""
    img = _as_image(img)
    sec = vendor_section(bench, img.target) or {}
    quartus = sec.get("tool", "").lower() == "quartus_pgm"
    suffix = sec.get("suffix", {"dsp": ".out", "fpga": ".sof" if quartus else ".rbf"}[img.target])
    with tempfile.TemporaryDirectory(prefix="hilkit-flash-") as d:
        f = Path(d) / f"image{suffix}"
        cmd = vendor_command(bench, img.target, str(f))
        f.write_bytes(img.payload)
        try:
            r = run(cmd, capture_output=True, text=True)
        except OSError as e:  # found on PATH but not runnable (permissions, a bad interpreter line)
            raise FlashError(f"{cmd[0]}: cannot run: {e.strerror or e}") from None
        if r.returncode != 0:
            raise FlashError(
                f"{Path(cmd[0]).name} failed (exit {r.returncode}): {(r.stderr or r.stdout).strip()[-500:]}"
            )
    return cmd
