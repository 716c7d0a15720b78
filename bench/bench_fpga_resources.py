"""FPGA resources of the fpga_vhdl/ entities, counted against the Cyclone II EP2C20.

    /work/venv/bin/python bench/bench_fpga_resources.py [--entity mc_park ...] [--axes 3] [--json out.json]

Flow per entity: ``ghdl --synth --std=08 --out=verilog`` of the sources of
fpga_vhdl/compile_order.txt (generics with ``-g``), then yosys' coarse passes
(``hierarchy; proc; flatten; opt; fsm; wreduce; peepopt; memory -nomap``:
what ``synth -run begin:fine`` does, without ``alumacc``/``share``, so each
product stays one ``$mul`` cell with its reduced operand widths) and
``write_json``; the cells are counted here.

Operand widths are those that carry information: the copies of a sign bit
(GHDL sign-extends both operands to the product width) and constant zeros
above an unsigned operand are wiring, not multiplier inputs.

Multiplier rule (an honest upper bound of the 18x18 embedded multipliers the
EP2C20 has 26 of): a ``$mul`` with operand widths A x B takes
``ceil(A/18) * ceil(B/18)`` blocks (a 29x29 square: 4).  A constant operand
is first stripped of its trailing zero bits (a factor 2**k is wiring); a
constant that is then +-1 (a power of two) or 0 is no multiplier at all and
is dropped.  Variable x variable and multiply-by-constant are reported apart:
a constant product can also be built from adders in logic cells, a variable
one cannot.  The rule does not pack two 9x9 products into one block (the
Cyclone II can), so small products are counted as one full block each.

Also counted: adders/subtracters (``$add``, ``$sub``, ``$neg``: cells and
result bits), comparators, flip-flop bits (every ``$*dff*`` cell's width) and
ROM/RAM bits (``$mem``).  ``mc_park`` / ``mc_ipark`` are ``mc_park_ipark`` with
its ``inverse`` input tied.

The last table puts the three-axis configuration beside the 26-block budget:
three instances of ``mc_current_loop`` (``axes_g = 1``) and, when the entity
has the generic, one instance time-shared over the axes (``axes_g = --axes``).

Measured (GHDL 2.0, yosys 0.23, the paper's spec), blocks by the rule above:
    one axis, a multiplier per product (Park 4, inverse Park 4, PI 24 of
    which 8 for its two 29x29 squares, sincos 2, Clarke 2, SVPWM 3, encoder
    1): 40 (18 var x var + 22 x const); three instances 120 of 26.
    Park and inverse Park on one rotator, the PI's eight products on one
    30x30 multiplier, the chain time-shared by the axes: 16 (10 + 6) for
    three axes, of 26 (the banks add ~310 flip-flops).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the checkout's firmware_model (the Verilog netlist)

from firmware_model.verify.synth import ghdl_verilog  # noqa: E402

FPGA_DIR = REPO / "fpga_vhdl"
#: the EP2C20's embedded 18x18 multipliers
BUDGET_MULT = 26
BLOCK_BITS = 18
#: entities counted by default (compile order)
ENTITIES = (
    "mc_encoder",
    "mc_sincos",
    "mc_adc_scale",
    "mc_clarke",
    "mc_park",
    "mc_ipark",
    "mc_park_ipark",
    "mc_current_pi",
    "mc_svpwm",
    "mc_pwm",
    "mc_current_loop",
)
YOSYS_PASSES = (
    "hierarchy -check -top {top}; proc; flatten; opt_expr; opt_clean; check; "
    "opt -nodffe -nosdff; fsm; opt; wreduce; peepopt; opt_clean; memory -nomap; opt_clean; "
    "stat; write_json {json}"
)
ADDERS = ("$add", "$sub", "$neg")
COMPARES = ("$lt", "$le", "$gt", "$ge", "$eq", "$ne")


@dataclass
class Mult:
    a: int
    b: int
    const: bool
    blocks: int
    src: str


@dataclass
class Count:
    entity: str
    generics: dict
    mults: list = field(default_factory=list)
    adders: int = 0
    adder_bits: int = 0
    compares: int = 0
    ff_bits: int = 0
    mem_bits: int = 0
    dropped_pow2: int = 0
    latches: int = 0

    @property
    def var_blocks(self) -> int:
        return sum(m.blocks for m in self.mults if not m.const)

    @property
    def const_blocks(self) -> int:
        return sum(m.blocks for m in self.mults if m.const)

    @property
    def n_var(self) -> int:
        return sum(1 for m in self.mults if not m.const)

    @property
    def n_const(self) -> int:
        return sum(1 for m in self.mults if m.const)


def _const_bits(bits: list) -> str | None:
    """The constant of a port's bit list (LSB first) as a '0'/'1' string MSB
    first, or None when a bit is a signal."""
    if all(isinstance(b, str) for b in bits):
        return "".join(reversed(["1" if b == "1" else "0" for b in bits]))
    return None


def _const_width(c: str, signed: bool) -> int:
    """Multiplier width a constant needs once its factor 2**k is wiring (0: no multiplier)."""
    v = int(c, 2)
    if signed and c[0] == "1":
        v -= 1 << len(c)
    if v == 0:
        return 0
    m = abs(v)
    while m % 2 == 0:
        m //= 2
    if m == 1:
        return 0
    return m.bit_length() + (1 if v < 0 or signed else 0)


def _signal_width(bits: list) -> int:
    """Width that carries information: repeated copies of the top bit (a
    sign extension: GHDL's Verilog multiplies unsigned, both operands
    sign-extended to the product width, which is the signed product of the
    narrow operands) and constant zeros on top (a zero extension) are wiring."""
    n = len(bits)
    while n > 1 and bits[n - 1] == bits[n - 2] and not isinstance(bits[n - 1], str):
        n -= 1
    while n > 1 and bits[n - 1] == "0":
        n -= 1
    return n


def _param(cell: dict, name: str) -> int:
    v = cell["parameters"].get(name, "0")
    return int(v, 2) if isinstance(v, str) else int(v)


def _vhdl_source(vlines: list[str], src: str) -> str:
    """The VHDL file:line GHDL wrote in the comment above a Verilog line."""
    m = re.match(r".*?\.v:(\d+)", src)
    if m:
        for k in range(int(m[1]) - 1, max(int(m[1]) - 40, 0), -1):
            c = re.search(r"/\* .*/([\w.]+:\d+):\d+ +\*/", vlines[k - 1])
            if c:
                return c[1]
    return re.sub(r".*/", "", src)


def count_cells(entity: str, generics: dict, mod: dict, vlines: list[str] = ()) -> Count:
    c = Count(entity, generics)
    for name, cell in mod["cells"].items():
        t = cell["type"]
        src = _vhdl_source(vlines, cell.get("attributes", {}).get("src", name).split("|")[0])
        if t == "$mul":
            wa, wb = _param(cell, "A_WIDTH"), _param(cell, "B_WIDTH")
            widths = []
            const = False
            for port, w, sgn in (("A", wa, "A_SIGNED"), ("B", wb, "B_SIGNED")):
                k = _const_bits(cell["connections"][port])
                if k is None:
                    widths.append(_signal_width(cell["connections"][port][:w]))
                else:
                    const = True
                    # a constant extended to the product width is two's complement there
                    signed = bool(_param(cell, sgn)) or w == _param(cell, "Y_WIDTH")
                    widths.append(_const_width(k, signed))
            if min(widths) == 0:
                c.dropped_pow2 += 1
                continue
            blocks = math.ceil(widths[0] / BLOCK_BITS) * math.ceil(widths[1] / BLOCK_BITS)
            c.mults.append(Mult(widths[0], widths[1], const, blocks, src))
        elif t in ADDERS:
            c.adders += 1
            c.adder_bits += _param(cell, "Y_WIDTH")
        elif t in COMPARES:
            c.compares += 1
        elif "dff" in t:
            c.ff_bits += _param(cell, "WIDTH")
        elif "latch" in t:
            c.latches += 1
        elif t.startswith("$mem"):
            c.mem_bits += _param(cell, "WIDTH") * _param(cell, "SIZE")
    return c


def synth(entity: str, generics: dict | None = None, keep: Path | None = None) -> Count:
    generics = generics or {}
    with tempfile.TemporaryDirectory(prefix="hilkit-res-") as tmp:
        work = Path(keep) if keep else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        vfile, jfile = work / f"{entity}.v", work / f"{entity}.json"
        ghdl_verilog(entity, generics, out=vfile)  # GHDL's Verilog, repaired (no latch)
        ys = subprocess.run(
            ["yosys", "-q", "-p", f"read_verilog {vfile}; " + YOSYS_PASSES.format(top=entity, json=jfile)],
            cwd=work,
            text=True,
            capture_output=True,
            check=False,
        )
        if ys.returncode != 0:
            raise RuntimeError(f"yosys on {entity} failed:\n{ys.stderr[-3000:]}{ys.stdout[-2000:]}")
        data = json.loads(jfile.read_text())
        vlines = vfile.read_text().splitlines()
    return count_cells(entity, generics, data["modules"][entity], vlines)


def has_generic(entity: str, generic: str) -> bool:
    text = (FPGA_DIR / f"{entity}.vhd").read_text()
    head = text.split("end entity", 1)[0]
    return re.search(rf"\b{generic}\s*:", head) is not None


def table(counts: list[Count]) -> str:
    hdr = (
        f"{'entity':<28} {'var x var':>12} {'x const':>12} {'18x18 blocks':>13} "
        f"{'adders (bits)':>15} {'cmp':>5} {'FF bits':>8} {'ROM bits':>9}"
    )
    rows = [hdr, "-" * len(hdr)]
    for c in counts:
        label = c.entity + ("" if not c.generics else " " + ",".join(f"{k}={v}" for k, v in c.generics.items()))
        rows.append(
            f"{label:<28} {f'{c.n_var} -> {c.var_blocks}':>12} {f'{c.n_const} -> {c.const_blocks}':>12} "
            f"{c.var_blocks + c.const_blocks:>13} {f'{c.adders} ({c.adder_bits})':>15} {c.compares:>5} "
            f"{c.ff_bits:>8} {c.mem_bits:>9}"
        )
    return "\n".join(rows)


def detail(c: Count) -> str:
    lines = [f"{c.entity}: multipliers (A x B -> blocks, source); {c.dropped_pow2} power-of-two products dropped"]
    for m in sorted(c.mults, key=lambda m: (m.const, -m.blocks, m.src)):
        lines.append(f"  {'const' if m.const else 'var  '} {m.a:>3} x {m.b:<3} -> {m.blocks}   {m.src}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--entity", action="append", help="entities to count (default: all of the chain)")
    ap.add_argument("--axes", type=int, default=3, help="axes of the multi-axis configuration (default 3)")
    ap.add_argument("--detail", action="store_true", help="list every multiplier of mc_current_loop")
    ap.add_argument("--json", type=Path, help="write the counts as JSON")
    args = ap.parse_args(argv)
    names = args.entity or list(ENTITIES)
    counts = [synth(e) for e in names]
    print(table(counts))
    top = next((c for c in counts if c.entity == "mc_current_loop"), None) or synth("mc_current_loop")
    if args.detail:
        print()
        print(detail(top))
    n = args.axes
    configs = [
        (
            f"{n} x mc_current_loop (axes_g = 1)",
            n * top.var_blocks,
            n * top.const_blocks,
            n * top.ff_bits,
            n * top.adders,
        )
    ]
    shared = None
    if has_generic("mc_current_loop", "axes_g"):
        shared = synth("mc_current_loop", {"axes_g": n})
        configs.append(
            (
                f"1 x mc_current_loop (axes_g = {n})",
                shared.var_blocks,
                shared.const_blocks,
                shared.ff_bits,
                shared.adders,
            )
        )
    print(
        f"\n{n}-axis configuration against the EP2C20's {BUDGET_MULT} 18x18 multipliers "
        f"(ceil(A/18)*ceil(B/18) per product):"
    )
    hdr = f"{'configuration':<36} {'var x var':>9} {'x const':>8} {'total':>6} {'budget':>7} {'fits':>5} {'FF bits':>8} {'adders':>7}"
    print(hdr)
    print("-" * len(hdr))
    for label, v, k, ff, ad in configs:
        print(
            f"{label:<36} {v:>9} {k:>8} {v + k:>6} {BUDGET_MULT:>7} {'yes' if v + k <= BUDGET_MULT else 'no':>5} "
            f"{ff:>8} {ad:>7}"
        )
    if args.json:
        out = {
            "entities": [dict(asdict(c), var_blocks=c.var_blocks, const_blocks=c.const_blocks) for c in counts],
            "configs": [dict(zip(("label", "var_blocks", "const_blocks", "ff_bits", "adders"), cf)) for cf in configs],
            "budget": BUDGET_MULT,
        }
        if shared is not None:
            out["shared"] = dict(asdict(shared), var_blocks=shared.var_blocks, const_blocks=shared.const_blocks)
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
