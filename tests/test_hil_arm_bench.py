"""The manipulator's bench run (hil/arm_bench.py, ``hilkit board run`` of a bench file with
[arm]): the six-axis emulated board of the paper's manipulator (its firmware built for the
system, the arm behind the bit-true FPGAs: hil/arm_board.py) steps the tool 2 % along the
cuboid's first edge over RS485 (a pty) and CAN (python-can virtual); its captures of theta
and iq_ref of every axis equal run_arm's fixed replay, code for code (the board keeps theta
>> 1), so the limits hold with zero error.  Bad arm bench files are refused with one line."""

from __future__ import annotations

import itertools
import json
import os
from pathlib import Path

import pytest

from firmware_model.cli.hilkit import main
from hil.arm_bench import is_arm_bench, load_arm_bench, run_arm_bench
from hil.bench_file import BenchError
from hil.emulator import BoardThread, CanLink, PtyLink

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "bench_arm.toml"
_bus = itertools.count()


def _bench_file(tmp_path: Path, link: str, edits: dict | None = None) -> Path:
    text = EXAMPLE.read_text().replace('"rs485:/tmp/hil-rs485"', f'"{link}"')
    text = text.replace(
        '"../firmware_model/data/paper_manipulator.toml"', f'"{ROOT}/firmware_model/data/paper_manipulator.toml"'
    )
    for a, b in (edits or {}).items():
        assert text.count(a) == 1, a
        text = text.replace(a, b)
    p = tmp_path / "bench_arm.toml"
    p.write_text(text)
    return p


@pytest.mark.gcc
@pytest.mark.slow  # 10-30 s per link by the machine's load: the arm's bit-true plant, the report's PNGs
@pytest.mark.parametrize("kind", ["rs485", "can"])
def test_arm_bench_equals_the_replay(system, tmp_path, kind, capsys):
    from hil.arm_board import arm_board

    board = arm_board(system)
    if kind == "rs485":
        link, path = PtyLink.open_pty()
        url = f"rs485:{path}"
    else:
        chan = f"hil_arm_{os.getpid()}_{next(_bus)}"
        link, url = CanLink("virtual", chan), f"can:virtual:{chan}"
    # shorter than the example's (4 ms after the step, held 2 ms at A): the same checks, half the time
    f = _bench_file(tmp_path, url, {"duration_s = 0.01": "duration_s = 0.004", "settle_s = 0.005": "settle_s = 0.002"})
    assert is_arm_bench(f)
    bench = load_arm_bench(f, out=tmp_path / "out")
    # simulated time at most 1 % of wall time: the board, one thread of this process, does not
    # race to catch up while the host computes (the arm's plant itself runs at ~1.5 %)
    with BoardThread(board, [link], speed=0.01, max_chunk_s=1e-4):
        assert run_arm_bench(bench, quiet=True) == 0
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["result"] == "pass"
    for a in range(6):  # every axis moved (axes 0 and 5 by 72 motor degrees) and equals the replay
        for sig in ("theta", "iq_ref"):
            assert s["compare"][f"{sig}_j{a + 1}"]["max_abs_err"] == 0.0, (a, sig)
    assert abs(s["step_deg"][0]) > 70 and abs(s["step_deg"][5]) > 70
    assert board.plant.releases == 1 and not board.moving().any()  # stopped: the brakes hold
    names = {p.name for p in (tmp_path / "out").iterdir()}
    assert {"board.npz", "model.npz", "index.html", "compare.json", "summary.json"} <= names
    assert ("bus-rs485.log" if kind == "rs485" else "bus-can.asc") in names
    assert "PASS" in capsys.readouterr().out


@pytest.mark.parametrize(
    "edits, key",
    [
        ({"fraction = 0.02": "fraction = nan"}, "arm.fraction"),
        ({"fraction = 0.02": "fraction = 1.5"}, "arm.fraction"),
        ({"duration_s = 0.01": "duration_s = -1"}, "arm.duration_s"),
        ({"settle_s = 0.005": "settle_s = inf"}, "arm.settle_s"),
        ({"fraction = 0.02": "fraction = 0.02\nspeed = 3"}, "arm.speed"),
        ({"theta_err_max_deg = 5.0": "theta_err_max_deg = -1"}, "limits.theta_err_max_deg"),
        ({'controller = "rcsmc"': 'controller = "lqr"'}, "arm.controller"),
    ],
)
def test_bad_arm_bench_refused(tmp_path, capsys, edits, key):
    f = _bench_file(tmp_path, "rs485:/nonexistent/port", edits)
    with pytest.raises(BenchError) as e:
        load_arm_bench(f)
    assert e.value.key == key
    assert main(["board", "run", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"hilkit: bench error: {f}: {key}:"), err


def test_arm_bench_needs_a_system_with_an_arm(tmp_path):
    f = _bench_file(tmp_path, "rs485:/nonexistent/port")
    f.write_text(
        f.read_text().replace(
            f"{ROOT}/firmware_model/data/paper_manipulator.toml", f"{ROOT}/firmware_model/data/paper_drive.toml"
        )
    )
    with pytest.raises(BenchError) as e:
        load_arm_bench(f)
    assert e.value.key == "bench.spec" and "[arm]" in e.value.reason
