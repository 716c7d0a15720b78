"""The hilkit firmware image: a 64-byte header + the payload, for one target region.

Header (little-endian)::

    off size field
      0   4  magic            b"HKIM"
      4   2  format           1
      6   2  header_size      64
      8   1  target           1 = DSP (F28M35 C28 flash), 2 = FPGA (Cyclone II configuration),
                              3 = qemu-m3 (the Cortex-M3 board under QEMU, hil/qemu_m3.py)
      9   3  reserved         0
     12   4  version          major << 16 | minor << 8 | patch
     16   4  length           payload bytes
     20   4  crc32            CRC-32 (IEEE, as zlib) of the payload
     24   4  flags            0 (reserved)
     28  32  name             ASCII, NUL-padded (e.g. "mc_fw 0.2.0")
     60   4  header_crc32     CRC-32 of bytes 0..59

The board's bootloader (``dsp_c/src/mc_boot.c``) gets target, version, length and crc32 in
``flash_begin`` and the payload in blocks; the vendor-tool wrappers (:mod:`hil.flash`) hand the
payload to UniFlash/DSLite, quartus_pgm or openFPGALoader.

Every check raises :class:`ImageError` naming the file and what is wrong.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

MAGIC = b"HKIM"
FORMAT = 1
HEADER_SIZE = 64
_FMT = "<4sHHB3xIIII32s"  # 60 bytes, then header_crc32
TARGETS = {"dsp": 1, "fpga": 2, "qemu-m3": 3}
TARGET_NAMES = {v: k for k, v in TARGETS.items()}


class ImageError(ValueError):
    """A file that is not a good image (header, length or CRC)."""


def crc32(data: bytes) -> int:
    return zlib.crc32(data) & 0xFFFFFFFF


def parse_version(v: str | int | tuple) -> int:
    if isinstance(v, int):
        return v
    try:
        parts = [int(x) for x in (v.split(".") if isinstance(v, str) else v)]
    except ValueError:
        parts = []
    parts += [0] * (3 - len(parts)) if parts else []
    if len(parts) != 3 or not all(0 <= x <= 255 for x in parts):
        raise ValueError(f"version {v!r}: expected MAJOR.MINOR.PATCH, each 0..255")
    return parts[0] << 16 | parts[1] << 8 | parts[2]


def version_str(v: int) -> str:
    return f"{v >> 16 & 0xFF}.{v >> 8 & 0xFF}.{v & 0xFF}"


@dataclass(frozen=True)
class Image:
    target: str  # "dsp" | "fpga"
    version: int  # packed, see parse_version
    payload: bytes
    name: str = ""
    flags: int = 0

    @property
    def length(self) -> int:
        return len(self.payload)

    @property
    def crc32(self) -> int:
        return crc32(self.payload)

    @property
    def version_str(self) -> str:
        return version_str(self.version)

    def header(self) -> bytes:
        name = self.name.encode("ascii")
        if len(name) > 32:
            raise ValueError(f"image name {self.name!r} longer than 32 bytes")
        if self.target not in TARGETS:
            raise ValueError(f"image target {self.target!r}: expected one of {', '.join(TARGETS)}")
        h = struct.pack(
            _FMT,
            MAGIC,
            FORMAT,
            HEADER_SIZE,
            TARGETS[self.target],
            self.version,
            self.length,
            self.crc32,
            self.flags,
            name,
        )
        return h + struct.pack("<I", crc32(h))

    def pack(self) -> bytes:
        return self.header() + self.payload

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_bytes(self.pack())
        return path

    def __str__(self) -> str:
        return (
            f"{self.target} image {self.name or '(unnamed)'} {self.version_str}, {self.length} bytes, "
            f"CRC-32 {self.crc32:#010x}"
        )


def pack(payload: bytes, target: str, version, name: str = "") -> bytes:
    return Image(target, parse_version(version), bytes(payload), name).pack()


def unpack(data: bytes, source: str = "<bytes>") -> Image:
    """Parse and check ``data`` (from ``source``, named in errors): magic, format, header CRC,
    target, length, payload CRC."""
    where = f"{source}: not a valid hilkit image"
    if len(data) < HEADER_SIZE:
        raise ImageError(f"{where}: {len(data)} bytes, shorter than the {HEADER_SIZE}-byte header")
    magic, fmt, hsize, target, version, length, pcrc, flags, name = struct.unpack(_FMT, data[:60])
    if magic != MAGIC:
        raise ImageError(f"{where}: bad magic {magic!r} (expected {MAGIC!r})")
    if fmt != FORMAT or hsize != HEADER_SIZE:
        raise ImageError(
            f"{where}: header format {fmt} size {hsize} (this tool reads format {FORMAT}, size {HEADER_SIZE})"
        )
    (hcrc,) = struct.unpack("<I", data[60:64])
    if crc32(data[:60]) != hcrc:
        raise ImageError(f"{where}: header CRC-32 {crc32(data[:60]):#010x} != stored {hcrc:#010x} (corrupted header)")
    if target not in TARGET_NAMES:
        raise ImageError(f"{where}: unknown target region {target} (1 = DSP, 2 = FPGA, 3 = qemu-m3)")
    body = data[HEADER_SIZE:]
    if len(body) != length:
        raise ImageError(
            f"{where}: header says {length} payload bytes, the file holds {len(body)} "
            f"({'truncated' if len(body) < length else 'trailing bytes'})"
        )
    if length == 0:
        raise ImageError(f"{where}: empty payload")
    if crc32(body) != pcrc:
        raise ImageError(f"{where}: payload CRC-32 {crc32(body):#010x} != header {pcrc:#010x} (corrupted payload)")
    try:
        nm = name.rstrip(b"\0").decode("ascii")
    except UnicodeDecodeError as e:
        raise ImageError(f"{where}: name is not ASCII") from e
    return Image(TARGET_NAMES[target], version, bytes(body), nm, flags)


def load(path: str | Path) -> Image:
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ImageError(f"{path}: cannot read image: {e.strerror or e}") from e
    return unpack(data, str(path))


def verify(path: str | Path) -> Image:
    """Alias of :func:`load` (every check runs on load)."""
    return load(path)
