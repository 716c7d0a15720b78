"""The calibration ecosystem's files: the A2L of ``hilkit a2l`` (hil/a2l.py), checked by the real
a2ltool, its addresses against the gcc-built image read a second way (nm + offsetof)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from firmware_model.build import load_params
from firmware_model.cli.hilkit import main
from firmware_model.sim.firmware import BOARD_SYMBOL, board_image, loop_state_signals
from firmware_model.spec.schema import default_spec_path
from firmware_model.verify import gcc
from hil import a2l

_OBJ = re.compile(
    r"/begin (CHARACTERISTIC|MEASUREMENT) (\S+) .*?(?:VALUE (0x[0-9A-Fa-f]+)|ECU_ADDRESS (0x[0-9A-Fa-f]+))"
    r".*?SYMBOL_LINK \"([^\"]+)\" 0.*?/end \1",
    re.S,
)
_CM = re.compile(r"/begin COMPU_METHOD (\S+) \"[^\"]*\" LINEAR \"[^\"]*\" (\"[^\"]*\") COEFFS_LINEAR (\S+) 0 /end")


def _objects(text: str) -> dict[str, tuple[str, int, str]]:
    """name -> (kind, address, symbol link) of every CHARACTERISTIC and MEASUREMENT."""
    out = {}
    for kind, name, value, ecu, link in _OBJ.findall(text):
        out[name] = (kind, int(value or ecu, 16), link)
    return out


def _offsets(links: list[str], tmp: Path) -> dict[str, int]:
    """Each link's byte offset in mc_fw_t, from gcc's own offsetof (not from DWARF)."""
    src = tmp / "offsets.c"
    body = "\n".join(
        f'    printf("%s %lu\\n", "{ln}", (unsigned long)offsetof(mc_fw_t, {ln.split(".", 1)[1]}));' for ln in links
    )
    src.write_text(
        f'#include <stddef.h>\n#include <stdio.h>\n#include "mc_fw.h"\nint main(void)\n{{\n{body}\n    return 0;\n}}\n'
    )
    exe = gcc.build_exe([src], "a2l_offsets")
    lines = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.splitlines()
    return {ln: int(off) for ln, off in (x.split() for x in lines)}


def _nm_address(elf: Path, symbol: str) -> int:
    for line in subprocess.run(["nm", str(elf)], capture_output=True, text=True, check=True).stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2] == symbol:
            return int(parts[0], 16)
    raise AssertionError(f"{symbol} not in nm {elf}")


@pytest.mark.gcc
def test_a2l_passes_a2ltool_strict_and_every_address_is_the_elf_symbols(tmp_path, capsys):
    out = tmp_path / "board.a2l"
    assert main(["a2l", "--out", str(out)]) == 0
    assert "No problems found" in capsys.readouterr().out
    assert "No problems found" in a2l.check(out)  # the file on disk, once more
    text = out.read_text()
    objs = _objects(text)
    params = load_params(None)
    # every parameter-table entry and every loop-state word, nothing else
    assert [n for n, o in objs.items() if o[0] == "CHARACTERISTIC"] == list(params.coefs)
    assert [n for n, o in objs.items() if o[0] == "MEASUREMENT"] == [n for n, _ in loop_state_signals(params)]
    elf = board_image(params)
    base = _nm_address(elf, BOARD_SYMBOL)
    offsets = _offsets([o[2] for o in objs.values()], tmp_path)
    wrong = {
        n: (hex(addr), hex(base + offsets[link])) for n, (_, addr, link) in objs.items() if addr != base + offsets[link]
    }
    assert not wrong, wrong
    assert all(addr != 0 for _, addr, _ in objs.values())
    # the table in its order: param[k] at 8 k bytes from param[0]
    addrs = [objs[n][1] for n in params.coefs]
    assert addrs == [addrs[0] + 8 * k for k in range(len(addrs))]


def test_a2l_conversions_are_the_formats():
    params = load_params(None)
    text = a2l.render(params)
    cms = {name: (unit, float(a)) for name, unit, a in _CM.findall(text)}
    for o in a2l.characteristics(params) + a2l.measurements(params):
        if o.fmt is None:
            assert o.compu_method == "IDENTICAL"
            continue
        unit, a = cms[o.compu_method]
        assert a == 2.0**-o.fmt.f, o.name
        assert unit == f'"{o.unit}"'
    c = params.coefs["cur_limit"]
    assert f"CM_cur_limit {c.fmt.min_code * 2.0**-c.fmt.f!r} {c.fmt.max_code * 2.0**-c.fmt.f!r}" in text
    assert '"velocity loop 10000 Hz" "vel_loop" 0 DAQ 0xFF 100 3 0' in text  # 100 us
    assert '"current loop 20000 Hz" "cur_loop" 1 DAQ 0xFF 50 3 0' in text


def test_a_changed_format_changes_the_compu_method(tmp_path):
    src = default_spec_path().read_text()
    old = "cur_limit      = { sif = [0, 1, 30] }"
    assert old in src
    spec = tmp_path / "narrow.toml"
    spec.write_text(src.replace(old, "cur_limit      = { sif = [0, 1, 24] }"))
    base, narrow = a2l.render(load_params(None)), a2l.render(load_params(spec))
    cm = lambda text: re.search(r"/begin COMPU_METHOD CM_cur_limit .*?/end COMPU_METHOD", text).group(0)  # noqa: E731
    assert "COEFFS_LINEAR 9.313225746154785e-10 0" in cm(base)  # 2**-30
    assert "COEFFS_LINEAR 5.960464477539063e-08 0" in cm(narrow)  # 2**-24
    assert cm(base) != cm(narrow)
    diff = {ln for ln in narrow.splitlines()} ^ {ln for ln in base.splitlines()}
    assert all("cur_limit" in ln or "sha256" in ln or "build" in ln for ln in diff), diff


@pytest.mark.gcc
@pytest.mark.parametrize(
    "case, named",
    [
        ("spec_missing", "missing.toml"),
        ("out_below_file", "--out"),
        ("out_folder", "--out"),
        ("elf_missing", "--elf"),
        ("elf_folder", "--elf"),
        ("elf_not_elf", "--elf"),
        ("elf_no_dwarf", "--elf"),
        ("spec_other_build", "--spec"),
    ],
)
def test_a2l_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, case, named):
    work = tmp_path / "work"
    work.mkdir()
    (tmp_path / "a_file").write_text("x")
    out = work / "board.a2l"
    args = ["a2l", "--out", str(out)]
    if case == "spec_missing":
        args += ["--spec", str(tmp_path / "missing.toml")]
    elif case == "out_below_file":
        args[2] = str(tmp_path / "a_file" / "x.a2l")
    elif case == "out_folder":
        args[2] = str(work)
    elif case == "elf_missing":
        args += ["--elf", str(tmp_path / "no.elf")]
    elif case == "elf_folder":
        args += ["--elf", str(tmp_path)]
    elif case == "elf_not_elf":
        args += ["--elf", str(tmp_path / "a_file")]
    elif case == "elf_no_dwarf":  # an ELF, but stripped: a2ltool finds no DWARF
        stripped = tmp_path / "stripped"
        shutil.copy(board_image(load_params(None)), stripped)
        subprocess.run(["strip", "--strip-debug", str(stripped)], check=True)
        args += ["--elf", str(stripped)]
    elif case == "spec_other_build":  # a format is fixed by the build: the sources' image is of another
        spec = tmp_path / "other.toml"
        spec.write_text(
            default_spec_path()
            .read_text()
            .replace("cur_limit      = { sif = [0, 1, 30] }", "cur_limit      = { sif = [0, 1, 24] }")
        )
        args += ["--spec", str(spec)]
    rc = main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and named in err[0], err
    assert list(work.iterdir()) == []
