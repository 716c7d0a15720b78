"""The vector files of the streaming benches (the format:
``firmware_model/verify/tb_mc_stream_pkg.vhd``).

:func:`write_stream_file` writes a :class:`~.stimulus.Stream` one row per
clock.  The bench's integer columns hold at most 31 bits (an input of a
signed format 32) and a row at most ``tb_max_cols_c`` = 8 outputs: a block
with a wider output (``mc_encoder``'s 33-bit ``position``) or more outputs
(``mc_current_loop``'s ten) has its outputs packed into *lanes*
(:func:`out_lanes`): the two's-complement bits of all output ports
concatenated (the first port in the low bits) and cut into 31-bit unsigned
integers, the same packing on both sides (:func:`pack_outputs`,
:func:`.bench.bench_vhdl`), so a mismatch of any bit of any output is one
mismatch of the vector.  Every other block keeps one column per port.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..fpga._block import FpgaBlock
from .stimulus import Stream

#: bits of a packed output lane (the bench's columns are VHDL integers)
LANE_BITS = 31
#: outputs per row of the streaming bench (tb_max_cols_c of tb_mc_stream_pkg.vhd)
MAX_OUT_COLS = 8


def _check_input_widths(model: FpgaBlock) -> None:
    for port, f in model.in_fmts().items():
        if f.width > (32 if f.s else 31):
            raise ValueError(f"{type(model).__name__}.{port}: {f} does not fit the streaming bench's integer columns")


def out_lanes(model: FpgaBlock) -> list[tuple[int, int]] | None:
    """None when every output fits a column of the bench as it is (at most
    31 bits, at most :data:`MAX_OUT_COLS` outputs); else the lanes
    ``(lo, hi)`` (bit ``lo`` to ``hi - 1`` of the outputs' concatenation,
    the first port in the low bits), :data:`LANE_BITS` bits each."""
    widths = [f.width for f in model.out_fmts().values()]
    if len(widths) <= MAX_OUT_COLS and max(widths) <= LANE_BITS:
        return None
    total = sum(widths)
    lanes = [(lo, min(lo + LANE_BITS, total)) for lo in range(0, total, LANE_BITS)]
    if len(lanes) > MAX_OUT_COLS:
        raise ValueError(
            f"{type(model).__name__}: {total} output bits need {len(lanes)} lanes, the bench has {MAX_OUT_COLS}"
        )
    return lanes


def pack_outputs(model: FpgaBlock, codes: dict) -> list[np.ndarray]:
    """The bench's output columns of ``codes`` (one array per port): the
    ports themselves, or their lanes (:func:`out_lanes`)."""
    lanes = out_lanes(model)
    if lanes is None:
        return [np.asarray(codes[p], dtype=np.int64) for p, _ in model.OUTPUTS]
    cols = []
    for lo, hi in lanes:
        col: int | np.ndarray = 0
        off = 0
        for port, f in model.out_fmts().items():
            a, b = max(off, lo), min(off + f.width, hi)
            if a < b:
                bits = (np.asarray(codes[port], dtype=np.int64) >> (a - off)) & ((1 << (b - a)) - 1)
                col = col | (bits << (a - lo))
            off += f.width
        cols.append(np.asarray(col, dtype=np.int64))
    return cols


def write_stream_file(path: Path, model: FpgaBlock, stream: Stream, end: bool = True) -> int:
    """Rows ``v inputs... expected...`` (decimal codes; the expected codes
    packed into lanes where :func:`out_lanes` says so), ``R``/``W`` lines
    and the end line; returns the number of valid rows."""
    _check_input_widths(model)
    cols = [stream.valid] + [stream.inputs[p] for p, _ in model.INPUTS] + pack_outputs(model, stream.expected)
    mat = np.stack([np.asarray(c, dtype=np.int64) for c in cols], axis=1)
    lines = np.array([" ".join(map(str, r)) for r in mat.tolist()], dtype=object)
    if stream.reset.any():
        pre = np.where(stream.reset > 0, np.char.add("R ", stream.reset.astype(str)).astype(object) + "\n", "")
        lines = pre + lines
    if stream.wait.any():
        post = np.where(stream.wait > 0, "\nW " + stream.wait.astype(str).astype(object), "")
        lines = lines + post
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        lanes = out_lanes(model)
        outs = (
            [p for p, _ in model.OUTPUTS]
            if lanes is None
            else [f"lane{j}[{lo}:{hi}]" for j, (lo, hi) in enumerate(lanes)]
        )
        names = " ".join(["v"] + [p for p, _ in model.INPUTS] + outs)
        if lanes is not None:
            names += " (lanes of the bits of " + " & ".join(p for p, _ in reversed(model.OUTPUTS)) + ")"
        fh.write(f"# {getattr(model, 'NAME', type(model).__name__)} vectors from firmware_model.fpga: {names}\n")
        fh.write("\n".join(lines))
        fh.write("\n")
        if end:
            fh.write(f"E {stream.count}\n")
    return stream.count
