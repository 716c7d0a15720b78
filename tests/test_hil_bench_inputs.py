"""Bench files (``hilkit board run``, ``hilkit board flash --bench``) against the one validation
rule (firmware_model.inputs): every value finite, in its range, of its type and known, or one
line ``hilkit: bench error: FILE: KEY: reason``, exit 2, nothing sent or written.

The walk is generated from :data:`hil.bench_file.SCHEMA` (every key, every section); the expected
verdicts for negative and zero values are stated here, so a range widened by mistake fails.
The live-board tests prove that what only the board can refuse (its capture ring, where its
rotor is) is refused right after identify, before anything on the board changes."""

from __future__ import annotations

import itertools
import math
import os
import stat
from pathlib import Path

import pytest

import hil.flash
from firmware_model.build import load_params
from firmware_model.cli.hilkit import main
from firmware_model.inputs import Int, Real, Str
from hil import bench_file, image, protocol
from hil.emulator import BoardThread, CanLink, EmulatedBoard
from hil.host import Board
from hil.transport import open_transport

ROOT = Path(__file__).resolve().parents[1]
PAYLOAD = ROOT / "dsp_c" / "src" / "mc_fw.c"
NOWHERE = "rs485:/nonexistent/tty"  # a valid link name that does not open: a file that passes exits 3
_bus = itertools.count()

#: numeric keys for which -1 is a valid value (a step to -1 rpm)
NEGATIVE_OK = {"scenario.target"}
#: numeric keys for which 0 is a valid value
ZERO_OK = {
    "board.node",
    "board.retries",
    "compare.delay",
    "limits.omega_err_max_rpm",
    "limits.omega_err_rms_rpm",
    "limits.iq_err_max_a",
    "limits.overshoot_pct_max",
    "limits.settling_ms_max",
}


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def _toml(doc: dict) -> str:
    out = []
    for s, sec in doc.items():
        if not isinstance(sec, dict):
            out.append(f"{s} = {_toml_value(sec)}\n")
            continue
        plain = {k: v for k, v in sec.items() if not isinstance(v, dict)}
        out.append(f"[{s}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in plain.items()))
        for k, v in sec.items():
            if isinstance(v, dict):
                out.append(f"[{s}.{k}]\n" + "".join(f"{kk} = {_toml_value(vv)}\n" for kk, vv in v.items()))
    return "\n".join(out)


def _base(tmp_path: Path, link: str = NOWHERE) -> dict:
    """A bench file that sets every key of the SCHEMA that a velocity step takes."""
    return {
        "bench": {"name": "b", "out": str(tmp_path / "runs" / "out-b")},
        "board": {
            "link": link,
            "node": 1,
            "timeout_s": 0.3,
            "retries": 3,
            "baudrate": 115200,
            "rs485_mode": "auto",
            "bus_log": "asc",
        },
        "image": {
            "payload": str(PAYLOAD),
            "target": "dsp",
            "version": "0.2.0",
            "name": "mc_fw test",
            "force": False,
            "reset": True,
        },
        "params": {"write": True},
        "scenario": {"mode": "velocity", "target": 1000.0, "controller": "rcsmc", "duration_s": 0.03},
        "capture": {"channels": ["sat"], "pre": 100, "decimation": 1, "wait_s": 10.0},
        "compare": {"signals": ["omega", "w_ref", "iq_ref"], "delay": 0.0},
        "model": {"plant": "ideal"},
        "limits": {
            "omega_err_max_rpm": 12.0,
            "omega_err_rms_rpm": 3.0,
            "iq_err_max_a": 1.0,
            "overshoot_pct_max": 2.0,
            "settling_ms_max": 20.0,
            "settling_band_pct": 2.0,
            "readout_complete": True,
        },
    }


def _tree(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*")}


def _run(tmp_path: Path, doc: dict, capsys) -> tuple[int, str, Path]:
    f = tmp_path / "b.toml"
    f.write_text(_toml(doc))
    before = _tree(tmp_path)
    rc = main(["board", "run", str(f)])
    err = capsys.readouterr().err.strip()
    if rc == 2:  # a refusal writes nothing: no output folder, no partial or staging one, no parent
        assert _tree(tmp_path) == before, _tree(tmp_path) ^ before
    return rc, err, f


def _refused(rc: int, err: str, f: Path, key: str) -> None:
    assert rc == 2, (rc, err)
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"hilkit: bench error: {f}: {key}: "), err


def test_base_file_is_valid(tmp_path, capsys):
    """The walk's base file passes every check (exit 3: its link does not exist)."""
    rc, err, _ = _run(tmp_path, _base(tmp_path), capsys)
    assert rc == 3 and "cannot open rs485:/nonexistent/tty" in err, err
    assert set(_base(tmp_path)) | {"flash"} == set(bench_file.SCHEMA)


def test_model_plants_are_the_emulated_boards():
    """[model] plant names a plant of the emulated board, and the bench has a model of each."""
    import hil.bench
    import hil.emulator

    assert set(bench_file.PLANTS) == set(hil.emulator.PLANTS) == set(hil.bench.MODEL_PLANTS)


def _numeric_keys():
    for s, sec in bench_file.SCHEMA.items():
        for k, (dom, *_) in sec.items():
            dom = dom.domain if isinstance(dom, bench_file.AutoOr) else dom
            if isinstance(dom, (Real, Int)):
                yield f"{s}.{k}", dom


NUMERIC = dict(_numeric_keys())


def test_numeric_keys_cover_the_stated_exceptions():
    assert NEGATIVE_OK <= set(NUMERIC) and ZERO_OK <= set(NUMERIC)
    assert {
        "board.timeout_s",
        "board.retries",
        "board.node",
        "board.baudrate",
        "scenario.duration_s",
        "capture.pre",
        "capture.decimation",
        "capture.wait_s",
        "compare.delay",
    } <= set(NUMERIC)


def _bad_numbers():
    for key, dom in NUMERIC.items():
        vals = [
            ("nan", math.nan),
            ("inf", math.inf),
            ("-inf", -math.inf),
            ("string", "1"),
            ("bool", True),
            ("huge", 2**63 - 1 if isinstance(dom, Int) else 1e300),
        ]
        if isinstance(dom, Int):
            vals.append(("fraction", 1.5))
        if key not in NEGATIVE_OK:
            vals.append(("negative", -1))
        if key not in ZERO_OK:
            vals.append(("zero", 0))
        for what, v in vals:
            yield pytest.param(key, v, id=f"{key}={what}")


@pytest.mark.parametrize("key, value", list(_bad_numbers()))
def test_bad_number_refused(tmp_path, capsys, key, value):
    doc = _base(tmp_path)
    s, k = key.split(".")
    doc[s][k] = value
    rc, err, f = _run(tmp_path, doc, capsys)
    _refused(rc, err, f, key)


@pytest.mark.parametrize("key", sorted(NEGATIVE_OK | ZERO_OK))
def test_allowed_negative_or_zero_accepted(tmp_path, capsys, key):
    """The stated exceptions do pass (the file gets as far as the missing link)."""
    doc = _base(tmp_path)
    s, k = key.split(".")
    doc[s][k] = -1 if key in NEGATIVE_OK else 0
    rc, err, _ = _run(tmp_path, doc, capsys)
    assert rc == 3 and "cannot open" in err, (rc, err)


def _wrong_types():
    """A value of the wrong kind for every key that is not numeric (numbers: above)."""
    for s, sec in bench_file.SCHEMA.items():
        for k, (dom, *_) in sec.items():
            key = f"{s}.{k}"
            if key in NUMERIC:
                continue
            if isinstance(dom, (Str, bench_file.OneOf)) or type(dom).__name__ == "Link":
                vals = [1, True, ["x"]] + ([""] if getattr(dom, "nonempty", True) else [])
                vals += ["nonsense"] if not isinstance(dom, Str) else []
            elif isinstance(dom, bench_file.Bool):
                vals = ["yes", 1]
            elif isinstance(dom, bench_file.Names):
                vals = ["omega", [1], ["nonsense"], ["omega", "omega"] if s == "compare" else ["sat", "sat"]]
            elif isinstance(dom, bench_file.Table):
                vals = [1, "x"]
            else:
                raise AssertionError(f"no wrong values for {key}: {dom!r}")
            for v in vals:
                yield pytest.param(key, v, id=f"{key}={v!r}")


@pytest.mark.parametrize("key, value", list(_wrong_types()))
def test_wrong_value_refused(tmp_path, capsys, key, value):
    doc = _base(tmp_path)
    s, k = key.split(".")
    if s == "image" and k == "file":
        doc["image"] = {"file": value}  # file or payload; the other keys belong to payload only
    elif s == "scenario" and k == "file":
        doc["scenario"] = {"file": value}
    else:
        doc.setdefault(s, {})[k] = value
    rc, err, f = _run(tmp_path, doc, capsys)
    _refused(rc, err, f, key)


@pytest.mark.parametrize("section", list(bench_file.SCHEMA) + ["flash.dsp", "flash.fpga"])
def test_unknown_key_refused(tmp_path, capsys, section):
    doc = _base(tmp_path)
    if section.startswith("flash."):
        doc["flash"] = {section.split(".")[1]: {"tool": "bootloader", "colour": 1}}
    else:
        doc.setdefault(section, {})["colour"] = 1
    rc, err, f = _run(tmp_path, doc, capsys)
    _refused(rc, err, f, f"{section}.colour")
    assert "unknown key" in err


def test_unknown_section_refused(tmp_path, capsys):
    doc = _base(tmp_path)
    doc["scope"] = {"x": 1}
    rc, err, f = _run(tmp_path, doc, capsys)
    _refused(rc, err, f, "scope")


@pytest.mark.parametrize(
    "edit, key, reason",
    [
        (lambda d: d["capture"].update(wait_s=0.03), "capture.wait_s", "not longer than"),
        (lambda d: d["compare"].update(delay=0.02), "compare.delay", "half the"),
        (lambda d: d["compare"].update(signals=[]), "compare.signals", "at least one"),
        (lambda d: d["compare"].update(signals=["theta"]), "compare.signals", "not a compared signal"),
        (lambda d: d["scenario"].update(target=0.0), "scenario.target", "no edge"),
        (lambda d: d["bench"].update(name="../up"), "bench.name", "path separators"),
        (lambda d: d["bench"].update(out=str(PAYLOAD / "x")), "bench.out", "cannot be made"),
        (lambda d: d["capture"].update(pre=40000, decimation=1000), "capture.pre", "at most 3600 s"),
        (lambda d: d.update(flash={"dsp": {"config": "x.ccxml"}}), "flash.dsp.tool", "missing key"),
    ],
)
def test_contextual_refusals(tmp_path, capsys, edit, key, reason):
    doc = _base(tmp_path)
    edit(doc)
    rc, err, f = _run(tmp_path, doc, capsys)
    _refused(rc, err, f, key)
    assert reason in err


# --- hilkit board flash --bench: the vendor-tool file ----------------------------------------


@pytest.fixture
def fake_tool(tmp_path, monkeypatch):
    """openFPGALoader and dslite.sh on PATH that record that they ran."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    ran = tmp_path / "ran.txt"
    for name in ("openFPGALoader", "dslite.sh"):
        tool = bin_dir / name
        tool.write_text(f'#!/bin/sh\necho "$@" >> {ran}\n')
        tool.chmod(tool.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")
    return ran


@pytest.mark.parametrize(
    "text, key, reason",
    [
        ('[flash.fpga]\ntool = "openfpgaloader"\ncolour = "red"\n', "flash.fpga.colour", "unknown key"),
        ('[flash.fpga]\ncable = "usb-blaster"\n', "flash.fpga.tool", "missing key"),
        ("[flash.fpga]\ntool = 3\n", "flash.fpga.tool", "must be a string"),
        ('[flash.fpga]\ntool = "jlink"\n', "flash.fpga.tool", "must be uniflash, dslite"),
        ('[flash.dsp]\ntool = "openfpgaloader"\n', "flash.dsp.tool", "programs the FPGA, not the DSP"),
        (
            '[flash.fpga]\ntool = "openfpgaloader"\nconfig = "x.ccxml"\n',
            "flash.fpga.config",
            "not used by openfpgaloader",
        ),
        ('[flash.fpga]\ntool = "openfpgaloader"\nargs = "-v"\n', "flash.fpga.args", "must be a list"),
        ('[flash.fpga]\ntool = "openfpgaloader"\nargs = [1]\n', "flash.fpga.args", "must be a list"),
        ('[flash.fpga]\ntool = "openfpgaloader"\ncable = ""\n', "flash.fpga.cable", "must not be empty"),
        ('[flash.fpga]\ntool = "openfpgaloader"\nsuffix = "../x"\n', "flash.fpga.suffix", "file suffix"),
        ('[flash.fpga]\ntool = "bootloader"\nexe = "x"\n', "flash.fpga.exe", "not used by bootloader"),
        ('[flash]\nfpga = "openfpgaloader"\n', "flash.fpga", "must be a table"),
        ('[flash.cpld]\ntool = "openfpgaloader"\n', "flash.cpld", "unknown key"),
        ('[flash.fpga]\ntool = "openfpgaloader"\n[board]\ntimeout_s = inf\n', "board.timeout_s", "must be finite"),
        ("[flashing]\n", "flashing", "unknown section"),
    ],
)
def test_flash_bench_file_refused(tmp_path, capsys, fake_tool, text, key, reason):
    bench = tmp_path / "flash.toml"
    bench.write_text(text)
    img = image.Image("fpga", 0x010000, b"\x5a" * 64).save(tmp_path / "fpga.hkimg")
    assert main(["board", "flash", str(img), "--bench", str(bench)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"hilkit: bench error: {bench}: {key}: "), err
    assert reason in err, err
    assert not fake_tool.exists()  # no tool ran


def test_flash_bench_file_accepted(tmp_path, capsys, fake_tool):
    """A good file runs its tool; a run bench file reads alike (no [flash.*]: bootloader)."""
    bench = tmp_path / "flash.toml"
    bench.write_text('[flash.fpga]\ntool = "OpenFPGALoader"\ncable = "ft2232"\nargs = ["-v"]\n')
    img = image.Image("fpga", 0x010000, b"\x5a" * 64).save(tmp_path / "fpga.hkimg")
    assert main(["board", "flash", str(img), "--bench", str(bench)]) == 0
    assert fake_tool.read_text().startswith("-c ft2232 -v ")
    d = hil.flash.load_bench(ROOT / "examples" / "bench.toml")
    assert hil.flash.vendor_section(d, "dsp") is None


# --- refusals that need the board: right after identify, before anything changes -------------


@pytest.fixture
def recorded_board():
    """An emulated board on a python-can virtual bus; every frame it receives is recorded."""
    chan = f"hil_inputs_{os.getpid()}_{next(_bus)}"
    frames: list[bytes] = []

    def record(data: bytes) -> bytes:
        frames.append(bytes(data))
        return data

    board = EmulatedBoard(load_params(None))
    with BoardThread(board, [CanLink("virtual", chan, mangle_rx=record)]):
        yield board, f"can:virtual:{chan}", frames


@pytest.mark.gcc
def test_board_error_after_identify_keeps_partial_and_says_so(tmp_path, capsys):
    """The counterpart: a board that goes silent after identify is a board error (exit 3), not
    a refusal; what was logged is kept in OUT.partial (replacing an earlier one) and the message
    says the board may have acted."""
    chan = f"hil_inputs_{os.getpid()}_{next(_bus)}"
    re = protocol.CanReassembler()
    done = []

    def answer_identify_only(data: bytes) -> bytes:
        if done:
            link.silent = True  # answers nothing after identify
        if re.feed(bytes(data)) is not None:
            done.append(1)
        return data

    link = CanLink("virtual", chan, mangle_rx=answer_identify_only)
    with BoardThread(EmulatedBoard(load_params(None)), [link]):
        doc = _base(tmp_path, f"can:virtual:{chan}")
        doc["board"].update(timeout_s=0.1, retries=1)
        old = tmp_path / "runs" / "out-b.partial"
        old.mkdir(parents=True)
        (old / "keep.txt").write_text("earlier")
        rc, err, _ = _run(tmp_path, doc, capsys)
    assert rc == 3 and len(err.splitlines()) == 1, err
    assert "partial output kept in" in err and "the board may have acted" in err, err
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["out-b.partial"]  # no staging folder left
    assert sorted(p.name for p in old.iterdir()) == ["bus-can.asc"]


def _commands(frames: list[bytes]) -> list[str]:
    re = protocol.CanReassembler()
    return [protocol.PROTO.command(p[2]).name for p in (re.feed(f) for f in frames) if p is not None]


def _board_state(board, link: str, frames: list[bytes]) -> dict:
    with Board(open_transport(link), node=board.node, timeout=0.5) as h:
        state = {
            "log": h.read_log(),
            "flash": board.flash_counts(),
            "params": board.params_table(),
            "flash_status": h.request("flash_status"),
            "motion": h.status()["motion"],
            "capture": h.capture_status()["state"],
        }
    frames.clear()
    return state


@pytest.mark.gcc
@pytest.mark.parametrize(
    "edit, key, reason, sent",
    [
        # (6000 + 300) samples x 4 channels > 16384 words: the pre-trigger history alone is too long
        (lambda d: d["capture"].update(pre=6000), "capture.pre", "at most 4094", ["identify"]),
        # (100 + 10000) samples x 4 channels: the step's duration is (16384 / 4 - 100 samples fit)
        (lambda d: d["scenario"].update(duration_s=1.0), "scenario.duration_s", "at most 0.3996 s", ["identify"]),
        # a position step (6 channels with sat): 16384 / 6 - 100 = 2630 samples fit; status: where the rotor is
        (
            lambda d: (
                d["scenario"].update(mode="position", target=0.25, duration_s=0.5),
                d["compare"].update(signals=["omega", "iq_ref", "theta"]),
            ),
            "scenario.duration_s",
            "at most 0.263 s, or raise capture.decimation",
            ["identify", "status"],
        ),
    ],
)
def test_refused_after_identify_before_anything_changes(tmp_path, capsys, recorded_board, edit, key, reason, sent):
    board, link, frames = recorded_board
    before = _board_state(board, link, frames)
    doc = _base(tmp_path, link)
    edit(doc)
    old = tmp_path / "runs" / "out-b.partial"  # an earlier failed run's folder survives a refusal
    old.mkdir(parents=True)
    (old / "keep.txt").write_text("earlier")
    rc, err, f = _run(tmp_path, doc, capsys)
    _refused(rc, err, f, key)
    assert reason in err, err
    assert (old / "keep.txt").read_text() == "earlier"
    assert _commands(frames) == sent, _commands(frames)  # nothing that changes the board was sent
    assert _board_state(board, link, frames) == before  # no flash, no parameter write, no capture, no motion


@pytest.mark.gcc
def test_position_target_beyond_the_format_from_the_rotor(tmp_path, capsys, recorded_board):
    """A relative position step that fits the format from 0 but not from where the rotor rests."""
    board, link, frames = recorded_board
    board.plant.theta = 100 * 2 * math.pi  # the rotor rests at 100 turns
    before = _board_state(board, link, frames)
    doc = _base(tmp_path, link)
    doc["scenario"].update(mode="position", target=32700.0)
    doc["compare"].update(signals=["omega", "iq_ref", "theta"])
    rc, err, f = _run(tmp_path, doc, capsys)
    _refused(rc, err, f, "scenario.target")
    assert "from where the rotor rests (100 turns)" in err, err
    assert _commands(frames) == ["identify", "status"], _commands(frames)
    assert _board_state(board, link, frames) == before
