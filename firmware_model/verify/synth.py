"""GHDL synthesis of the fpga_vhdl/ entities to a Verilog netlist that yosys reads.

``ghdl --synth --out=verilog`` of the sources of ``fpga_vhdl/compile_order.txt``
(generics with ``-g``), then three repairs of what GHDL 2.0's Verilog writer
emits, so that every yosys (Debian's 0.23 for the resource count of
``bench/bench_fpga_resources.py``, 0.71 for the timing flow of
:mod:`firmware_model.verify.fpga_timing`) reads the same hardware:

* ``abs`` is written as a VHDL line: rewritten as a Verilog conditional;
* the VHDL assertions become ``$fatal`` tasks (no hardware): dropped;
* (``signed_products``) a signed VHDL product is written as an unsigned
  multiplication of its operands sign-extended to the product's width
  (``assign n = a_sext * b_sext; // smul``): the same low bits as the
  signed product of the same words, which is how it is rewritten
  (``$signed(a_sext) * $signed(b_sext)``), so that yosys sees through the
  copies of the sign bits and maps an 18x18 signed product to one MULT18
  without the correction adders of an unsigned one;
* each VHDL ``case`` becomes ``always @* case (sel)`` over a one-hot selector
  with one branch per choice and **no default**.  The selector is one-hot by
  construction (GHDL decodes the exhaustive choices), so the missing branch
  is unreachable, but yosys cannot know it: 0.23 infers a latch per case
  (40 latches, 1 159 bits in the top) and 0.71's ``synth_ecp5`` refuses
  them.  A ``default: x <= 'bx;`` is exact for an exhaustive one-hot case
  (the value is never selected) and lets yosys build a mux: no latch.

:func:`vhdl_names` maps the netlist's names back to the VHDL: GHDL writes
each VHDL source position as a comment above the Verilog it made from it,
and each VHDL signal as a Verilog wire of the same name assigned from its
register (``assign a_r = n355_q;``).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

from .sources import FPGA_VHDL, require

SETUP_HINT = "run scripts/setup.sh"


class ToolMissing(RuntimeError):
    """A tool of the synthesis or timing flow is not installed."""


def ghdl_binary() -> str:
    """The GHDL executable (any backend synthesises the same netlist)."""
    for b in ("ghdl", "ghdl-llvm", "ghdl-mcode"):
        if shutil.which(b):
            return b
    raise ToolMissing(f"ghdl not found (GHDL 2.0 synthesises the VHDL): {SETUP_HINT}")


def compile_order(fpga_dir: Path | None = None, replace: dict[str, Path] | None = None) -> list[Path]:
    """The synthesisable sources in compile order; ``replace`` maps a file name of the list
    (``mc_clarke.vhd``) to another file put in its place (a variant of one block)."""
    d = require(fpga_dir or FPGA_VHDL, "GHDL synthesis")
    replace = replace or {}
    files = []
    for raw in (d / "compile_order.txt").read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if line:
            files.append(Path(replace.get(line, d / line)))
    return files


def fix_verilog(text: str, signed_products: bool = False) -> str:
    """GHDL 2.0's Verilog made readable by yosys, with the same hardware (module docstring)."""
    text = re.sub(
        r"^(\s*)(\w+) <= std_logic_vector\(abs \$signed\((\w+)\)\);",
        r"\1assign \2 = $signed(\3) < 0 ? -$signed(\3) : \3;",
        text,
        flags=re.MULTILINE,
    )
    text = re.sub(r"^\s*always @\*\n\s*if \([^\n]*\)\n\s*\$fatal\([^\n]*\);\n", "", text, flags=re.MULTILINE)
    if signed_products:
        text = re.sub(
            r"^(\s*assign \w+ = )(\w+) \* (\w+); // smul$", r"\1$signed(\2) * $signed(\3); // smul", text, flags=re.M
        )
    return _case_defaults(text)


_CASE = re.compile(r"^(\s*)case \((\w+)\)\n((?:\s+[0-9]+'b[01]+: (\w+) <= [^\n]*;\n)+)(\s*)endcase", re.MULTILINE)


def _case_defaults(text: str) -> str:
    def add(m: re.Match) -> str:
        target = m[4]
        return f"{m[1]}case ({m[2]})\n{m[3]}{m[1]}  default: {target} <= 'bx;\n{m[5]}endcase"

    return _CASE.sub(add, text)


def ghdl_verilog(
    entity: str,
    generics: dict | None = None,
    out: Path | None = None,
    replace: dict[str, Path] | None = None,
    fpga_dir: Path | None = None,
    signed_products: bool = False,
) -> str:
    """The repaired Verilog netlist of ``entity`` (written to ``out`` too when given)."""
    gargs = [f"-g{k}={v}" for k, v in (generics or {}).items()]
    work = (out.parent if out else Path.cwd()).resolve()
    proc = subprocess.run(
        [
            ghdl_binary(),
            "--synth",
            "--std=08",
            f"--workdir={work}",
            "--out=verilog",
            *gargs,
            *map(str, compile_order(fpga_dir, replace)),
            "-e",
            entity,
        ],
        cwd=work,
        text=True,
        capture_output=True,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"ghdl --synth {entity} failed:\n{proc.stderr[-3000:]}")
    text = fix_verilog(proc.stdout, signed_products)
    if out is not None:
        out.write_text(text)
    return text


class VhdlNames:
    """The VHDL behind the names of a GHDL netlist, per module: the VHDL signal of each
    register output (``n355_q`` -> ``a_r``, from ``assign a_r = n355_q; // (signal)``), the
    VHDL ``file:line`` of each wire's assignment (from the source comment above it), and the
    module of each instance in its parent (``u_pi`` -> ``mc_current_pi_1``)."""

    def __init__(self, verilog: str, top: str):
        self.top = top
        self.signal: dict[tuple[str, str], str] = {}
        self.position: dict[tuple[str, str], str] = {}
        self.instance: dict[tuple[str, str], str] = {}
        module, here = "", ""
        lines = verilog.splitlines()
        for line in lines:
            m = re.match(r"module (\w+)", line)
            if m:
                module, here = m[1], ""
                continue
            c = re.match(r"\s*/\* .*/([\w.]+\.vhdl?:\d+):\d+\s*\*/", line)
            if c:
                here = c[1]
                continue
            m = re.match(r"\s*(?:assign )?(\w+) = (n\d+_[oq]); // \(i?signal\)", line)
            if m:
                self.signal.setdefault((module, m[2]), m[1])
            m = re.match(r"\s*assign (\w+) = ", line) or re.match(r"\s*(n\d+_q) <= ", line)
            if m and here:
                self.position.setdefault((module, m[1]), here)
            m = re.match(r"\s*(\w+) (u_\w+|\w+_i\d*|\w+) \($", line)
            if m and m[1] not in ("module", "case", "always"):
                self.instance[(module, m[2])] = m[1]

    def of(self, name: str) -> str:
        """The VHDL of a flattened netlist name (``u_pi.n4263_o_LUT4_Z`` ...): the instance
        path and the VHDL signal, or the VHDL line of the wire; '' if it has none."""
        parts = name.lstrip("\\").split(".")
        if parts[0] == "core":  # the instance of the timing shell
            parts = parts[1:]
        path, base = parts[:-1], parts[-1]
        module = self.top
        for inst in path:
            module = self.instance.get((module, inst), module)
        m = re.match(r"(n\d+_[oq])", base) or re.match(
            r"([A-Za-z][A-Za-z0-9]*(?:_(?!TRELLIS|MULT18|CCU2C|LUT4|PFUMX|L6MUX|DP16KD|ALU54|DPR16)[A-Za-z0-9]+)*)",
            base,
        )
        if not m or base.startswith("$"):
            return ""
        word = m[1]
        pre = ".".join(path) + "." if path else ""
        if re.fullmatch(r"n\d+_[oq]", word):
            if (module, word) in self.signal:
                return pre + self.signal[(module, word)]
            if (module, word) in self.position:
                return pre + self.position[(module, word)]
            return ""
        return pre + word
