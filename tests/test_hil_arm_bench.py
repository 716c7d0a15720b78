"""The manipulator's bench run (hil/arm_bench.py, ``hilkit board run`` of a bench file with
[arm]) on the six-axis emulated board of the paper's manipulator (its firmware built for the
system, the arm behind the bit-true FPGAs: hil/arm_board.py), over RS485 (a pty) and CAN
(python-can virtual).

- The board's compiled engine (the sil loop, one kernel call per position period) equals its
  numpy engine (the models stepped per period) word for word: every axis's loop state, the
  FPGAs' registers and the motors' angles after every run, across a release, set-points, a stop
  (the brakes) and a restart.
- The cuboid in CI: every edge of a cuboid 1/25 the paper's (its limits raised so that the
  cycle takes ~0.5 s), set-points every 2.5 ms; on request the paper's whole cuboid
  (examples/bench_arm_cuboid.toml, the ``long`` marker: ``pytest -m long``).  The board's captures of theta and
  iq_ref of every axis equal the model's replay, code for code (the board keeps theta >> 1),
  so the limits hold with zero error.  The step (examples/bench_arm.toml) likewise, one link.
- A parameter write to one axis acts in that axis's loop only (the others' words unchanged,
  period for period, with the arm held by its brakes: the same measurements for both boards).
- Bad arm bench files are refused with one line naming the key, exit 2."""

from __future__ import annotations

import itertools
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from firmware_model.cli.hilkit import main
from hil import protocol
from hil.arm_bench import is_arm_bench, load_arm_bench
from hil.bench_file import BenchError
from hil.emulator import BoardThread, CanLink, PtyLink

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "bench_arm.toml"
CUBOID = ROOT / "examples" / "bench_arm_cuboid.toml"
SPEC = ROOT / "firmware_model" / "data" / "paper_manipulator.toml"
_bus = itertools.count()


def _bench_file(tmp_path: Path, link: str, edits: dict | None = None, example: Path = EXAMPLE) -> Path:
    text = example.read_text().replace('"rs485:/tmp/hil-rs485"', f'"{link}"')
    text = text.replace('"../firmware_model/data/paper_manipulator.toml"', f'"{SPEC}"')
    for a, b in (edits or {}).items():
        assert text.count(a) == 1, a
        text = text.replace(a, b)
    p = tmp_path / "bench_arm.toml"
    p.write_text(text)
    return p


def _small_cuboid(tmp_path: Path) -> Path:
    """The built-in scenario with its cuboid shrunk 25x about A and its limits raised: every
    edge in 40-60 ms, no hold."""
    from firmware_model.sim import trajectory

    text = trajectory.builtin().read_text()
    a = np.array([401.0, -8.0, 951.0])

    def shrink(m: re.Match) -> str:
        v = a + (np.array([float(x) for x in m.group(2).split(",")]) - a) / 25
        return f"{m.group(1)} = [{v[0]:.3f}, {v[1]:.3f}, {v[2]:.3f}]"

    text = re.sub(r"^([A-H]) = \[([^\]]+)\]", shrink, text, flags=re.M)
    for k, v in (("hold_s", "0.0"), ("speed_m_s", "0.5"), ("acceleration_m_s2", "20.0"), ("jerk_m_s3", "1.0e4")):
        text, n = re.subn(rf"^{k} = [0-9.]+", f"{k} = {v}", text, flags=re.M)
        assert n == 1, k
    p = tmp_path / "small_cuboid.toml"
    p.write_text(text)
    return p


def _link(kind: str):
    if kind == "rs485":
        link, path = PtyLink.open_pty()
        return link, f"rs485:{path}"
    chan = f"hil_arm_{os.getpid()}_{next(_bus)}"
    return CanLink("virtual", chan), f"can:virtual:{chan}"


def _run(system, bench_path: Path, tmp_path: Path, kind: str, speed: float = 1.0) -> tuple[dict, object]:
    """``hilkit board run bench_path`` against a new arm board served from a thread of this
    process at ``speed`` (board seconds per wall second)."""
    from hil.arm_board import arm_board

    board = arm_board(system)
    link, url = _link(kind)
    f = bench_path.read_text().replace('"rs485:/tmp/hil-rs485"', f'"{url}"')
    bench_path.write_text(f)
    with BoardThread(board, [link], speed=speed):  # hilkit board run, in this process (CAN: virtual)
        assert main(["board", "run", str(bench_path), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    return json.loads((tmp_path / "out" / "summary.json").read_text()), board


def _zero_error(s: dict) -> None:
    assert s["result"] == "pass"
    for a in range(6):
        for sig in ("theta", "iq_ref"):
            assert s["compare"][f"{sig}_j{a + 1}"]["max_abs_err"] == 0.0, (a, sig)


# --- the compiled board == the numpy board ----------------------------------------------------


class _Feed:
    """Requests into a board's RS485 receive buffer directly (no link, no thread): two boards
    given the same requests between the same runs are in the same state."""

    def __init__(self):
        self.seq = 0

    def __call__(self, board, cmd: str, **fields) -> bytes:
        c = protocol.PROTO.command(cmd)
        self.seq = (self.seq + 1) & 0xFF
        pkt = protocol.build_request(board.node, self.seq, c.id, c.request.pack(fields))
        board.rx_uart(protocol.cobs_encode(pkt) + b"\0")
        return board.take_uart()


def _words(board) -> np.ndarray:
    w = np.zeros((board.axes, 128), np.int64)
    board.lib.mc_fw_emu_loop_state_axes(board.h, w.ctypes.data, 128)
    return w


def _start_codes(board):
    from firmware_model.mc_fix import to_code

    run = board.plant.run
    p0 = run.params[0]
    code_a = to_code(run.ref_rad[0] / (2 * np.pi) - run.turn0, p0.signals["position"].fmt)
    hold = to_code(run.hold_a / np.array([p.derived.i_base_a for p in run.params]), p0.signals["iq_ref"].fmt)
    return [int(x) for x in code_a], [int(x) for x in hold]


def _measured_system(d):
    """The paper's manipulator with every joint's ESO fed its FPGA lane's i_q."""
    from firmware_model.spec.schema import uniform_spec_path
    from firmware_model.spec.system import default_system_path, load_system

    (d / "drive.toml").write_text(
        uniform_spec_path().read_text().replace('eso_input = "iq_ref"', 'eso_input = "measured"')
    )
    (d / "system.toml").write_text(
        default_system_path().read_text().replace('"paper_drive_uniform.toml"', '"drive.toml"')
    )
    return load_system(d / "system.toml")


@pytest.mark.gcc
@pytest.mark.parametrize("eso_input", ["iq_ref", "measured"])
def test_compiled_board_equals_numpy_board(system, tmp_path, eso_input):
    """The compiled board equals the numpy board word for word (and its FPGAs' registers, the
    measured i_q among them), with the spec's ESO input and with every joint's ESO fed its
    FPGA lane's i_q."""
    from hil.arm_board import arm_board

    if eso_input == "measured":
        system = _measured_system(tmp_path)
        assert system.drive["dsp"]["eso_input"] == "measured"

    def drive(engine: str) -> list:
        board, feed = arm_board(system, engine=engine), _Feed()
        code_a, hold = _start_codes(board)
        out = []
        # runs of odd lengths (a chunk ends inside a position period), requests between them
        for n, req in [
            (3, ("motion_start_axes", {"mode": 0, "controller": 0, "pad16": 0, "refs": code_a + hold})),
            (5, None),
            (7, ("motion_set_axes", {"refs": [x + 2000 * (a + 1) for a, x in enumerate(code_a)]})),
            (9, ("motion_stop", {"axis": 3})),  # the brakes engage at the pose reached
            (4, ("motion_start_axes", {"mode": 0, "controller": 2, "pad16": 0, "refs": code_a + hold})),
            (11, None),
        ]:
            if req is not None:
                feed(board, req[0], **req[1])
            board.run(n)
            th, w = board.codes()
            i_q = board.plant.i_q()
            out.append((board.k, _words(board), np.asarray(th), np.asarray(w), i_q, board.plant.theta_rad))
        assert board.plant.releases == 2
        return out

    for a, b in zip(drive("numpy"), drive("compiled"), strict=True):
        assert a[0] == b[0]
        for x, y in zip(a[1:], b[1:]):
            assert np.array_equal(x, y), (a[0], x, y)


# --- a parameter write acts on its axis only ------------------------------------------------


@pytest.mark.gcc
def test_a_parameter_write_acts_on_that_axis_only(system):
    """Two boards, axis 2's gains changed on one; axes 0-4 start (axis 5 off: the brakes hold
    the arm, so both boards' firmware reads the same registers every period): axis 2's words
    differ from the second period on, every other axis's are equal, period for period."""
    from firmware_model.build import build_hash32
    from firmware_model.build.axes import system_build
    from hil.arm_board import arm_board

    sb = system_build(system)
    boards = [arm_board(system), arm_board(system)]
    feed = _Feed()
    changed = [c.code for c in sb.axes[2].coefs.values()]
    runtime = [k for k, c in enumerate(sb.axes[2].coefs.values()) if c.runtime]
    changed[runtime[0]] -= 1
    changed[runtime[3]] //= 2
    rsp = feed(boards[1], "param_write", axis=2, build_hash32=build_hash32(sb.axes[2]), first=0,
               count=len(changed), codes=changed)  # fmt: skip
    assert protocol.parse_response(protocol.cobs_decode(rsp[:-1])).status == 0
    code_a, hold = _start_codes(boards[0])
    for b in boards:
        for a in range(5):
            feed(b, "motion_start", axis=a, mode=0, controller=0, pad=0, target=code_a[a] + 500, hold=hold[a])
    differs = []
    for _ in range(20):
        w = []
        for b in boards:
            b.run(1)
            assert not b.plant.released
            w.append(_words(b))
        assert np.array_equal(np.delete(w[0], 2, axis=0), np.delete(w[1], 2, axis=0))
        differs.append(not np.array_equal(w[0][2], w[1][2]))
    # measured: axis 2's first-period words are equal on both, every later period's differ
    assert all(differs[1:]) and boards[0].params_table(2) != boards[1].params_table(2)


# --- the bench runs -----------------------------------------------------------------------


@pytest.mark.gcc
@pytest.mark.parametrize("kind", ["rs485", "can"])
def test_arm_bench_cuboid_equals_the_replay(system, tmp_path, kind, capsys):
    sc = _small_cuboid(tmp_path)
    payload = tmp_path / "fw.bin"
    payload.write_bytes(bytes(range(256)) * 8)
    f = _bench_file(
        tmp_path,
        "rs485:/tmp/hil-rs485",
        {
            "setpoint_ms = 5.0": f'setpoint_ms = 2.5\nscenario = "{sc}"',
            "[capture]": f'[image]\npayload = "{payload}"\nversion = "0.2.0"\n\n[capture]',
            'name = "arm_cuboid"': 'name = "arm_cuboid"\nplots = false',  # the step's run draws them
        },
        example=CUBOID,
    )
    assert is_arm_bench(f)
    # a quarter of real time: the host's request per 2.5 ms of board time keeps up on a loaded
    # machine, so the path ends inside the capture (path_captured)
    s, board = _run(system, f, tmp_path, kind, speed=0.25)
    _zero_error(s)
    assert s["edges"] == 10 and s["setpoints_due"] == 202  # every edge of the cycle, back at A
    assert 150 <= s["setpoints"] <= 202  # a host behind the board's clock skips to the latest due
    assert {c["name"] for c in s["checks"]} >= {"path_captured", "readout_complete"}
    assert s["flash"]["skipped"] is False and s["flash"]["reset"] is True  # flashed, runs it
    assert board.plant.releases == 1 and not board.moving().any()  # stopped: the brakes hold
    names = {p.name for p in (tmp_path / "out").iterdir()}
    assert {"board.npz", "model.npz", "compare.json", "summary.json", "board-log.txt"} <= names
    if kind == "can":
        decoded = (tmp_path / "out" / "bus-can-decoded.txt").read_text()
        assert s["bus_decoded"] == "bus-can-decoded.txt" and "motion_set_axes" in decoded
    else:
        assert "bus-rs485.log" in names
    assert "PASS" in capsys.readouterr().out


@pytest.mark.gcc
def test_arm_bench_step_equals_the_replay(system, tmp_path):
    edits = {"duration_s = 0.01": "duration_s = 0.004", 'name = "arm_edge"': 'name = "arm_edge"\nplots = false'}
    s, _ = _run(system, _bench_file(tmp_path, "rs485:/tmp/hil-rs485", edits), tmp_path, "rs485")
    _zero_error(s)
    assert abs(s["move_deg"][0]) > 70 and abs(s["move_deg"][5]) > 70  # axes 0 and 5 by 72 motor degrees


@pytest.mark.gcc
@pytest.mark.slow
@pytest.mark.long
@pytest.mark.parametrize("kind", ["rs485", "can"])
def test_arm_bench_whole_cuboid(system, tmp_path, kind):
    s, _ = _run(system, _bench_file(tmp_path, "rs485:/tmp/hil-rs485", example=CUBOID), tmp_path, kind)
    _zero_error(s)
    assert s["edges"] == 10 and s["setpoints_due"] == 3300 and s["setpoints"] >= 2000
    assert {"index.html", "theta_j1.png", "iq_ref_j6.png"} <= {p.name for p in (tmp_path / "out").iterdir()}


# --- refusals -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "example, edits, key",
    [
        (EXAMPLE, {"fraction = 0.02": "fraction = nan"}, "arm.fraction"),
        (EXAMPLE, {"fraction = 0.02": "fraction = 1.5"}, "arm.fraction"),
        (EXAMPLE, {"fraction = 0.02": ""}, "arm.fraction"),  # a step needs it
        (EXAMPLE, {"duration_s = 0.01": "duration_s = -1"}, "arm.duration_s"),
        (EXAMPLE, {"settle_s = 0.005": "settle_s = inf"}, "arm.settle_s"),
        (EXAMPLE, {"fraction = 0.02": "fraction = 0.02\nspeed = 3"}, "arm.speed"),
        (EXAMPLE, {'motion = "step"': 'motion = "circle"'}, "arm.motion"),
        (EXAMPLE, {"fraction = 0.02": "fraction = 0.02\npath_s = 1.0"}, "arm.path_s"),  # a cuboid's key
        (EXAMPLE, {"theta_err_max_deg = 5.0": "theta_err_max_deg = -1"}, "limits.theta_err_max_deg"),
        (EXAMPLE, {'controller = "rcsmc"': 'controller = "lqr"'}, "arm.controller"),
        (EXAMPLE, {"[capture]": '[image]\nfile = "/nonexistent/fw.hkimg"\n\n[capture]'}, "image.file"),
        (CUBOID, {"setpoint_ms = 5.0": "setpoint_ms = 0"}, "arm.setpoint_ms"),
        (CUBOID, {"setpoint_ms = 5.0": "setpoint_ms = nan"}, "arm.setpoint_ms"),
        (CUBOID, {"setpoint_ms = 5.0": "setpoint_ms = 5.0\npath_s = -1"}, "arm.path_s"),
        (CUBOID, {"setpoint_ms = 5.0": "setpoint_ms = 5.0\npath_s = 20.0"}, "arm.path_s"),  # longer than the path
        (CUBOID, {"setpoint_ms = 5.0": "setpoint_ms = 5.0\nfraction = 0.5"}, "arm.fraction"),  # a step's key
        (CUBOID, {"setpoint_ms = 5.0": "setpoint_ms = 5.0\nduration_s = 0.1"}, "arm.duration_s"),
        (CUBOID, {"wait_s = 300.0": "wait_s = 1e9"}, "capture.wait_s"),
        (CUBOID, {"[capture]": "[flash]\ndsp = 3\n\n[capture]"}, "flash.dsp"),
    ],
)
def test_bad_arm_bench_refused(tmp_path, capsys, example, edits, key):
    f = _bench_file(tmp_path, "rs485:/nonexistent/port", edits, example=example)
    with pytest.raises(BenchError) as e:
        load_arm_bench(f)
    assert e.value.key == key
    assert main(["board", "run", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"hilkit: bench error: {f}: {key}:"), err


def test_arm_bench_needs_a_system_with_an_arm(tmp_path):
    f = _bench_file(tmp_path, "rs485:/nonexistent/port")
    f.write_text(f.read_text().replace(str(SPEC), f"{ROOT}/firmware_model/data/paper_drive.toml"))
    with pytest.raises(BenchError) as e:
        load_arm_bench(f)
    assert e.value.key == "bench.spec" and "[arm]" in e.value.reason


def test_board_flash_reads_an_arm_bench(tmp_path, capsys):
    """``hilkit board flash --bench`` reads an arm bench as ``board run`` does: its [flash]
    tools are used (a missing tool: exit 3 naming it), a bad key of it is refused (exit 2)."""
    from hil import image

    f = _bench_file(
        tmp_path, "rs485:/nonexistent/port", {"[capture]": '[flash.fpga]\ntool = "openfpgaloader"\n\n[capture]'}
    )
    img = image.Image("fpga", 1, b"\x02" * 64).save(tmp_path / "fpga.hkimg")
    assert main(["board", "flash", str(img), "--bench", str(f)]) == 3
    assert "openFPGALoader" in capsys.readouterr().err
    f.write_text(f.read_text().replace("fraction = 0.02", "fraction = 2.0"))
    assert main(["board", "flash", str(img), "--bench", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{f}: arm.fraction:" in err[0], err
