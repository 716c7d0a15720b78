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

A target without a section (or with ``tool = "bootloader"``) is flashed over ``--link``.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from . import image as I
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


def _as_image(img) -> I.Image:
    if isinstance(img, I.Image):
        return img
    if isinstance(img, (bytes, bytearray)):
        return I.unpack(bytes(img))
    return I.load(img)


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


def flash_image(board: Board, img, progress=None, skip_same: bool = True, commit: bool = True,
                block_retries: int = 5, result: FlashResult | None = None) -> FlashResult:
    """Flash ``img`` (an :class:`~hil.image.Image`, its bytes or a path) through ``board``'s
    bootloader.  ``progress(done, total)`` after every block.  Raises :class:`BoardTimeout` /
    :class:`TransportError` when the link is lost (call again to resume), :class:`BoardError`
    when the board refuses (e.g. ``verify_failed``: commit refused)."""
    img = _as_image(img)
    res = result or FlashResult()
    t0 = time.monotonic()
    ident = board.identify()
    if skip_same and ident["image_bank"] != 0xFF and ident["image_crc32"] == img.crc32 and \
            ident["image_length"] == img.length and ident["image_version"] == img.version:
        res.skipped = True
        res.bank = ident["image_bank"]
        res.notes.append(f"board already runs {img.version_str} (CRC-32 {img.crc32:#010x}) from bank "
                         f"{'AB'[res.bank]}: skipped")
        res.seconds += time.monotonic() - t0
        return res
    b = board.request("flash_begin", target=I.TARGETS[img.target], version=img.version, length=img.length,
                      crc32=img.crc32)
    bs, n = b["block_size"], b["n_blocks"]
    res.bank, res.blocks_total = b["bank"], n
    res.resumed = res.resumed or bool(b["resumed"])
    todo = missing_blocks(board, n) if b["resumed"] else list(range(n))
    if b["resumed"]:
        res.notes.append(f"resumed the board's session on bank {'AB'[b['bank']]}: {n - len(todo)}/{n} blocks "
                         f"already written")
    done = n - len(todo)
    if progress:
        progress(done, n)
    for blk in todo:
        data = img.payload[blk * bs:(blk + 1) * bs]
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
        raise FlashError(f"flash_verify answered CRC-32 {v['crc32']:#010x} / {v['length']} bytes, the image "
                         f"has {img.crc32:#010x} / {img.length}")
    if commit:
        c = board.request("flash_commit", crc32=img.crc32)
        res.bank, res.seq = c["bank"], c["seq"]
    res.seconds += time.monotonic() - t0
    return res


def flash_with_resume(board: Board, img, progress=None, resumes: int = 3, **kw) -> FlashResult:
    """:func:`flash_image`, reconnecting the transport and resuming after a lost link (at most
    ``resumes`` times)."""
    res = FlashResult()
    for k in range(resumes + 1):
        try:
            return flash_image(board, img, progress=progress, result=res, **kw)
        except (BoardTimeout, TransportError) as e:
            if k == resumes:
                raise
            res.attempts += 1
            res.notes.append(f"link lost ({e}); reconnecting and resuming")
            try:
                board.t.reconnect()
            except TransportError as e2:
                res.notes.append(f"reconnect failed: {e2}")
                time.sleep(0.2)
    raise AssertionError("unreachable")


# --- vendor tools -------------------------------------------------------------------------

#: tool -> (default executable, what it programs, command builder)
VENDOR_TOOLS = {
    "uniflash": ("dslite.sh", "TI UniFlash (DSLite command line)", "dsp"),
    "dslite": ("dslite.sh", "TI UniFlash (DSLite command line)", "dsp"),
    "quartus_pgm": ("quartus_pgm", "Intel Quartus Programmer", "fpga"),
    "openfpgaloader": ("openFPGALoader", "openFPGALoader", "fpga"),
}


def load_bench(path: str | Path) -> dict:
    path = Path(path)
    try:
        with open(path, "rb") as f:
            d = tomllib.load(f)
    except OSError as e:
        raise FlashError(f"bench file {path}: cannot read: {e.strerror or e}") from e
    except tomllib.TOMLDecodeError as e:
        raise FlashError(f"bench file {path}: not valid TOML: {e}") from e
    d["_path"] = str(path)
    return d


def vendor_section(bench: dict, target: str) -> dict | None:
    sec = bench.get("flash", {}).get(target)
    if not sec or sec.get("tool", "bootloader") == "bootloader":
        return None
    return sec


def vendor_command(bench: dict, target: str, payload_file: str) -> list[str]:
    """The command line for ``target``'s tool; raises :class:`VendorToolMissing` naming the tool
    when its executable is not found."""
    where = f"bench file {bench.get('_path', '?')} [flash.{target}]"
    sec = vendor_section(bench, target)
    if sec is None:
        raise FlashError(f"{where}: no vendor tool configured")
    tool = str(sec["tool"]).lower()
    if tool not in VENDOR_TOOLS:
        raise FlashError(f"{where}: unknown tool {sec['tool']!r} (known: {', '.join(VENDOR_TOOLS)}, bootloader)")
    default_exe, label, kind = VENDOR_TOOLS[tool]
    if kind != target:
        raise FlashError(f"{where}: {label} programs the {kind.upper()}, not the {target.upper()}")
    exe = str(sec.get("exe", default_exe))
    found = shutil.which(exe)
    if found is None:
        raise VendorToolMissing(f"{where}: {label} executable {exe!r} not found on PATH "
                                f"(install it, put it on PATH, or set exe = \"/path/to/{Path(exe).name}\")")
    extra = [str(a) for a in sec.get("args", [])]
    if tool in ("uniflash", "dslite"):
        cmd = [found, f"--config={sec.get('config', 'f28m35.ccxml')}", "-f", "-v", *extra, payload_file]
    elif tool == "quartus_pgm":
        cmd = [found, "-c", str(sec.get("cable", "USB-Blaster")), "-m", str(sec.get("mode", "JTAG")), *extra,
               "-o", f"p;{payload_file}"]
    else:
        cmd = [found, "-c", str(sec.get("cable", "usb-blaster")), *extra, payload_file]
    return cmd


def vendor_flash(bench: dict, img, run=subprocess.run) -> list[str]:
    """Write ``img``'s payload to a temporary file and program it with the bench file's tool
    for the image's target; returns the command that ran."""
    img = _as_image(img)
    sec = vendor_section(bench, img.target) or {}
    suffix = sec.get("suffix", {"dsp": ".out", "fpga": ".sof" if sec.get("tool") == "quartus_pgm" else ".rbf"}
                     [img.target])
    with tempfile.TemporaryDirectory(prefix="hilkit-flash-") as d:
        f = Path(d) / f"image{suffix}"
        cmd = vendor_command(bench, img.target, str(f))
        f.write_bytes(img.payload)
        r = run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            raise FlashError(f"{Path(cmd[0]).name} failed (exit {r.returncode}): {(r.stderr or r.stdout).strip()[-500:]}")
    return cmd
