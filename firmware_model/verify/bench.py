"""The streaming benches: ``tb_<block>``, generated from a block's ports.

A block's bench (:func:`bench_vhdl`) is the block's entity, the shared
streaming entity ``firmware_model/verify/tb_mc_stream.vhd`` and the port
mapping between them, nothing else: it streams a vector file (:mod:`.stream`)
through the entity, checks every output and its latency.  ``mc_pwm``'s
(:func:`pwm_bench_vhdl`) also marks the checked cycles (:class:`~.stimulus.PwmStream`).
The VHDL is that of the templates ``tb_block.vhd.in`` and ``tb_mc_pwm.vhd.in``
beside this file (:class:`string.Template`, ``$name`` placeholders); the
functions here compute only the port-dependent lines.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path
from string import Template

from ..fpga._block import FpgaBlock
from .stimulus import PwmStream
from .stream import _check_input_widths, out_lanes

_HERE = Path(__file__).resolve().parent
#: bench-only VHDL shared by the streaming benches (package data): the
#: reader/scoreboard package and the streaming entity every generated bench instantiates
STREAM_PKG = _HERE / "tb_mc_stream_pkg.vhd"
STREAM_ENTITY = _HERE / "tb_mc_stream.vhd"


@cache
def _template(file: str) -> Template:
    return Template((_HERE / file).read_text())


def _fill(file: str, **fields) -> str:
    """The template ``file`` with every placeholder filled (a missing one raises)."""
    return _template(file).substitute(fields)


def bench_vhdl(model: FpgaBlock) -> str:
    """The streaming bench of a block, from its ports: the block's entity,
    ``tb_mc_stream`` (verify/tb_mc_stream.vhd) and the mapping between
    them (x(k) / y(k) = the code of the k-th input / output port)."""
    name = type(model).__name__
    _check_input_widths(model)
    ins, outs = list(model.INPUTS), list(model.OUTPUTS)
    w = max(len(p) for p, _ in ins + outs)
    sigs = [f"  signal {p:<{w}} : std_logic_vector(mc_fix_width(mc_fmt_{s}_c) - 1 downto 0);" for p, s in ins + outs]
    drive = [f"  {p:<{w}} <= tb_to_slv(x({k}), mc_fmt_{s}_c);" for k, (p, s) in enumerate(ins)]
    lanes = out_lanes(model)
    if lanes is None:
        read = [f"         {k} => tb_to_int({p}, mc_fmt_{s}_c)" for k, (p, s) in enumerate(outs)]
    else:
        # the outputs' bits concatenated (first port lowest), cut into lanes (stream.out_lanes)
        sigs.append(f"  signal y_bits : std_logic_vector({lanes[-1][1] - 1} downto 0);")
        drive.append("  y_bits <= " + " & ".join(p for p, _ in reversed(outs)) + ";")
        read = [f"         {j} => tb_to_uint(y_bits({hi - 1} downto {lo}))" for j, (lo, hi) in enumerate(lanes)]
    return _fill(
        "tb_block.vhd.in",
        name=name,
        latency=model.LATENCY,
        n_in=len(ins),
        x_last=len(ins) - 1,
        n_out=len(read),
        y_last=len(read) - 1,
        signals="\n".join(sigs),
        drive="\n".join(drive),
        read=",\n".join(read),
        port_map=",\n".join(f"              {p} => {p}" for p, _ in ins + outs),
    )


def pwm_bench_vhdl(pw: PwmStream) -> str:
    """The streaming bench of mc_pwm: tb_mc_stream, the entity, and the
    registered marker of the checked cycles (:class:`PwmStream`)."""
    bits = [p for p, s in pw.OUTPUTS if s == "bit"]
    read = ",\n".join(
        ["         0 => tb_to_int(cnt, mc_fmt_pwm_compare_c)"]
        + [f"         {k} => tb_to_int({p})" for k, p in enumerate(bits, 1)]
    )
    return _fill(
        "tb_mc_pwm.vhd.in",
        latency=pw.LATENCY,
        n_out=len(pw.OUTPUTS),
        y_last=len(pw.OUTPUTS) - 1,
        bits=", ".join(bits),
        read=read,
        bit_map=", ".join(f"{b} => {b}" for b in bits),
    )
