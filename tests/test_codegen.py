"""Generated C header and VHDL package: committed files are current, carry
exactly the model's codes (read back through gcc and GHDL), and are written
atomically."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from firmware_model.build import codegen, load_params
from firmware_model.cli import hilkit as cli
from firmware_model.spec.schema import default_spec_path

ROOT = Path(__file__).resolve().parents[1]
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wconversion", "-Wsign-conversion", "-Wpedantic", "-Werror"]


def _tool(name: str) -> str:
    path = shutil.which(name)
    assert path, f"{name} not found on PATH: install it (Debian: apt-get install {name})"
    return path


def test_committed_files_are_current(capsys):
    assert cli.main(["gen", "--check", "--root", str(ROOT)]) == 0, capsys.readouterr().err


def test_check_detects_stale_and_gen_rewrites_only_changes(tmp_path, capsys):
    (tmp_path / "dsp_c/include").mkdir(parents=True)
    (tmp_path / "fpga_vhdl").mkdir()
    assert cli.main(["gen", "--check", "--root", str(tmp_path)]) == 1  # missing = stale
    assert cli.main(["gen", "--root", str(tmp_path)]) == 0
    assert cli.main(["gen", "--check", "--root", str(tmp_path)]) == 0
    assert cli.main(["gen", "--root", str(tmp_path)]) == 0
    assert capsys.readouterr().out.count("unchanged: ") == 3
    # a changed spec makes both files stale
    spec = tmp_path / "drive.toml"
    spec.write_text(default_spec_path().read_text().replace("c1 = 15000.0", "c1 = 16000.0"))
    assert cli.main(["gen", "--check", "--spec", str(spec), "--root", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "stale: " in err and "mc_params.h" in err and "mc_params_pkg.vhd" in err
    # a hand edit is stale too
    h = tmp_path / codegen.C_HEADER
    h.write_text(h.read_text().replace("#define MC_CUR_KP ", "#define MC_CUR_KP 1+"))
    assert cli.main(["gen", "--check", "--root", str(tmp_path)]) == 1


def test_write_is_all_or_nothing(tmp_path, monkeypatch):
    c, v = tmp_path / "a.h", tmp_path / "b.vhd"
    c.write_text("old c\n")
    v.write_text("old vhdl\n")
    files = codegen.render(load_params(), c, v)
    real_replace = os.replace
    calls = []

    def failing_replace(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError):
        codegen.write(files)
    monkeypatch.setattr(os, "replace", real_replace)
    assert c.read_text() == "old c\n" and v.read_text() == "old vhdl\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.h", "b.vhd"]  # no temporaries left


def test_banner_and_comments():
    p = load_params()
    h = (ROOT / codegen.C_HEADER).read_text()
    v = (ROOT / codegen.VHDL_PACKAGE).read_text()
    for text in (h, v):
        assert "DO NOT EDIT" in text and p.spec_hash in text and "Regenerate: hilkit gen" in text
    assert "/* (0,1,30) ideal 0.485 realised 0.4850000003 error +3.35e-10 [pu A] (dsp)" in h


def _c_reader_source(p) -> str:
    """A C program that prints every code the header defines, one per line."""
    lines = [
        "#include <inttypes.h>",
        "#include <stdio.h>",
        '#include "mc_params.h"',
        "int main(void) {",
        '  printf("%08" PRIx32 "\\n", MC_PARAMS_SPEC_HASH32);',
    ]
    for c in p.coefs.values():
        n = c.name.upper()
        lines.append(f'  printf("{c.name} %" PRId64 " %d %d %d\\n", MC_{n}, MC_{n}_FMT.s, MC_{n}_FMT.i, MC_{n}_FMT.f);')
    for t in p.tables.values():
        lines.append(
            f"  for (uint32_t k = 0; k < MC_{t.name.upper()}_LEN; k++) "
            f'printf("{t.name} %" PRId64 "\\n", (int64_t)mc_{t.name}[k]);'
        )
    lines += ["  return 0;", "}"]
    return "\n".join(lines) + "\n"


def _expected_lines(p, hash_line: str) -> list[str]:
    out = [hash_line]
    out += [f"{c.name} {c.code} {c.fmt.s} {c.fmt.i} {c.fmt.f}" for c in p.coefs.values()]
    for t in p.tables.values():
        out += [f"{t.name} {int(x)}" for x in t.codes]
    return out


@pytest.mark.gcc
def test_header_compiles_strict_and_holds_the_model_codes(tmp_path):
    p = load_params()
    src = tmp_path / "read_params.c"
    src.write_text(_c_reader_source(p))
    exe = tmp_path / "read_params"
    subprocess.run(
        [_tool("gcc"), *STRICT, "-I", str(ROOT / "dsp_c/include"), str(src), "-o", str(exe)],
        check=True,
        capture_output=True,
        text=True,
    )
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.splitlines()
    assert out == _expected_lines(p, f"{p.spec_hash32:08x}")


def _vhdl_reader_source(p) -> str:
    """A VHDL bench that writes every code of the package to a file."""
    body = ["    write(l, to_hstring(mc_params_spec_hash32_c)); writeline(f, l);"]
    for c in p.coefs.values():
        body.append(f'    write(l, string\'("{c.name} ")); write(l, mc_{c.name}_c); writeline(f, l);')
    for t in p.tables.values():
        body.append(
            f'    for k in 0 to mc_{t.name}_len_c - 1 loop write(l, string\'("{t.name} ")); '
            f"write(l, mc_{t.name}_c(k)); writeline(f, l); end loop;"
        )
    return "\n".join(
        [
            "library ieee; use ieee.std_logic_1164.all; use ieee.numeric_std.all;",
            "use std.textio.all; use work.mc_fix_pkg.all; use work.mc_params_pkg.all;",
            "entity read_params is end entity;",
            "architecture sim of read_params is begin",
            '  process file f : text open write_mode is "codes.txt"; variable l : line; begin',
            *body,
            "    file_close(f); wait;",
            "  end process;",
            "end architecture;",
            "",
        ]
    )


@pytest.mark.ghdl
def test_package_analyses_and_holds_the_model_codes(tmp_path):
    ghdl = _tool("ghdl")
    p = load_params()
    tb = tmp_path / "read_params.vhd"
    tb.write_text(_vhdl_reader_source(p))
    for f in (ROOT / "fpga_vhdl/mc_fix_pkg.vhd", ROOT / codegen.VHDL_PACKAGE, tb):
        subprocess.run(
            [ghdl, "-a", "--std=08", "--workdir=" + str(tmp_path), str(f)],
            check=True,
            capture_output=True,
            text=True,
            cwd=tmp_path,
        )
    subprocess.run(
        [ghdl, "--elab-run", "--std=08", "--workdir=" + str(tmp_path), "read_params"],
        check=True,
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    lines = (tmp_path / "codes.txt").read_text().split("\n")[:-1]
    assert int(lines[0], 16) == p.spec_hash32
    got, k = {}, 1
    for c in p.coefs.values():
        name, bits = lines[k].split()
        assert name == c.name and len(bits) == c.fmt.width
        got[name] = int(bits, 2) - ((1 << c.fmt.width) if c.fmt.s and bits[0] == "1" else 0)
        k += 1
    assert got == {c.name: c.code for c in p.coefs.values()}
    for t in p.tables.values():
        rows = [ln.split() for ln in lines[k : k + len(t.codes)]]
        k += len(t.codes)
        w = t.fmt.width
        vals = [int(b, 2) - ((1 << w) if t.fmt.s and b[0] == "1" else 0) for _n, b in rows]
        assert all(n == t.name for n, _b in rows)
        assert vals == [int(x) for x in t.codes]
    assert k == len(lines)
