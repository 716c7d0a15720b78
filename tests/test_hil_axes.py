"""The bench protocol's axes (protocol 4) on the emulated boards over the real links (a pty
pair for RS485, python-can ``virtual`` for CAN): the six-axis board of the paper's
manipulator (its build's firmware, the arm as its plant: hil/arm_board.py) and the one-axis
board.  identify reports the axes; a request for an axis outside the build -- every request
that takes one, and capture channels of such an axis -- is refused (bad_argument) and
changes nothing, as is a request of every axis with one value too few or too many; a parameter write to one axis changes that axis's table and coefficient set
only; a capture records channels of several axes."""

from __future__ import annotations

import dataclasses
import itertools
import os

import numpy as np
import pytest

from firmware_model.build import build_hash32, load_params
from hil import protocol
from hil.emulator import BoardThread, CanLink, EmulatedBoard, PtyLink
from hil.host import Board, BoardError, VersionMismatch
from hil.transport import open_transport

pytestmark = pytest.mark.gcc

_bus_names = itertools.count()
N_CH = len(protocol.PROTO.channels)


def _link(kind: str):
    if kind == "rs485":
        link, path = PtyLink.open_pty()
        return link, f"rs485:{path}"
    chan = f"hil_axes_{os.getpid()}_{next(_bus_names)}"
    return CanLink("virtual", chan), f"can:virtual:{chan}"


@pytest.fixture(scope="module")
def arm(system):
    from hil.arm_board import arm_board

    return arm_board(system)


@pytest.fixture(params=["rs485", "can"])
def rig(request, arm):
    link, url = _link(request.param)
    with BoardThread(arm, [link], speed=1.0):
        with Board(open_transport(url), timeout=0.3, retries=3) as host:
            yield arm, host


def _axis_state(board) -> dict:
    """Every axis's parameter table, coefficient set and loop state, and what moves."""
    lib, h = board.lib, board.h
    out: dict = {"moving": board.moving().tolist()}
    for a in range(board.axes):
        coefs = np.zeros(64, np.int64)
        n = lib.mc_fw_emu_axis_coefs(h, a, coefs.ctypes.data)
        words = np.zeros(128, np.int64)
        m = lib.mc_fw_emu_axis_loop_state(h, a, words.ctypes.data, len(words))
        out[a] = (board.params_table(a), coefs[:n].tolist(), words[:m].tolist())
    return out


def _requests(axis: int, board) -> dict[str, dict]:
    """A request of every command that takes an axis, otherwise valid, for ``axis`` (the
    capture's channels: of that axis, or of the last a channel byte can name)."""
    cax = min(axis, 255 // N_CH)
    sb_hash = board.lib.mc_fw_emu_build_hash32()
    codes = board.params_table(0)
    return {
        "status": {"axis": axis},
        "param_read": {"axis": axis, "first": 0, "count": 4},
        "param_write": {"axis": axis, "build_hash32": sb_hash, "first": 0, "count": len(codes), "codes": codes},
        "motion_start": {"axis": axis, "mode": 0, "controller": 0, "target": 0, "hold": 0},
        "motion_stop": {"axis": axis},
        "motion_set": {"axis": axis, "theta_ref": 0, "omega_ref": 0},
        "capture_arm": {
            "trig_channel": cax * N_CH + 2,
            "edge": 3,
            "decimation": 1,
            "pre_trigger": 0,
            "length": 16,
            "level": 0,
            "channels": bytes([2, cax * N_CH + 4]),
        },
    }


def test_identify_reports_the_axes(rig, system):
    board, host = rig
    ident = host.identify()
    assert ident["n_axes"] == system.axes == board.axes == 6
    assert ident["proto_version"] == protocol.PROTO.version == 4
    assert ident["build_hash32"] == build_hash32(board.params)


def test_axis_outside_the_build_refused_and_nothing_changes(rig):
    """Axis 6 (and 255) of six: bad_argument for every request that takes an axis, and every
    axis's tables, coefficients, loops, motion and the capture are as before."""
    board, host = rig
    names = [n for n, c in protocol.PROTO.commands.items() if any(f == "axis" for f, _ in c.request.fields)]
    assert sorted(names) == sorted(set(_requests(0, board)) - {"capture_arm"})
    cap0 = host.capture_status()
    before = _axis_state(board)
    refused = []
    for axis in (6, 255):
        for name, fields in _requests(axis, board).items():
            with pytest.raises(BoardError) as e:
                host.request(name, **fields)
            assert e.value.name == "bad_argument", (name, axis, e.value.name)
            refused.append(name)
    assert _axis_state(board) == before
    assert host.capture_status() == cap0
    assert len(refused) == 2 * len(_requests(0, board))
    # the requests of every axis: one value per axis (and hold) exactly, all or nothing
    iq_max = board.params.signals["iq_ref"].fmt.max_code
    for name, fields, why in (
        ("motion_start_axes", {"refs": [0] * 11}, "bad_length"),
        ("motion_start_axes", {"refs": [0] * 13}, "bad_length"),
        ("motion_start_axes", {"refs": [0] * 11 + [iq_max + 1]}, "bad_argument"),  # axis 5's hold
        ("motion_start_axes", {"mode": 2, "refs": [0] * 12}, "bad_argument"),
        ("motion_set_axes", {"refs": [0] * 7}, "bad_length"),
        ("motion_set_axes", {"refs": [0] * 6}, "not_ready"),  # no axis moves
    ):
        with pytest.raises(BoardError) as e:
            host.request(name, **fields)
        assert e.value.name == why, (name, fields, e.value.name)
    assert _axis_state(board) == before
    # the same requests for axis 5 are the board's (the refusal above is the axis, not the rest)
    assert host.request("param_read", axis=5, first=0, count=4)["axis"] == 5
    assert host.status(axis=5)["motion"] == 0


def test_a_parameter_write_changes_that_axis_only(rig, system):
    board, host = rig
    from firmware_model.build.axes import system_build

    sb = system_build(system)
    before = _axis_state(board)
    tables = [host.read_params(axis=a)[1] for a in range(6)]
    assert tables == [[c.code for c in p.coefs.values()] for p in sb.axes]  # each axis its joint's
    assert len({tuple(t) for t in tables}) == 6
    runtime = [k for k, c in enumerate(sb.axes[2].coefs.values()) if c.runtime]
    changed = list(tables[2])
    changed[runtime[0]] -= 1
    changed[runtime[3]] //= 2
    try:
        assert host.write_params(changed, build_hash32(sb.axes[2]), axis=2) == len(changed)
        after = _axis_state(board)
        assert [host.read_params(axis=a)[1] for a in range(6)] == tables[:2] + [changed] + tables[3:]
        assert after[2][0] == changed and after[2][1] != before[2][1]  # stored and applied
        assert all(after[a] == before[a] for a in (0, 1, 3, 4, 5))
        assert [e["name"] for e in host.read_log()][-1] == "param_write"
    finally:
        host.write_param_set(sb.axes[2], axis=2)
    assert _axis_state(board) == before


def test_a_capture_of_several_axes(rig):
    """theta of axes 0, 3 and 5 and iq_ref of axis 4 in one capture, triggered on axis 3's
    theta: each column is its axis's position register (the arm held by its brakes)."""
    board, host = rig
    chans = ["theta", "theta@3", "iq_ref@4", "theta@5"]
    assert [protocol.channel_id(c) for c in chans] == [0, 3 * N_CH, 4 * N_CH + 4, 5 * N_CH]
    host.arm(chans, trigger="theta@3", edge="immediate", length=20)
    cap = host.read_capture(host.wait_capture(timeout=10.0))
    assert cap.channels == chans
    pos = board.plant.codes()[0] >> protocol.PROTO.channels["theta"].shift
    assert cap.words[:, 0].tolist() == [pos[0]] * 20
    assert cap.words[:, 1].tolist() == [pos[3]] * 20
    assert cap.words[:, 3].tolist() == [pos[5]] * 20
    assert cap.words[:, 2].tolist() == [0] * 20  # axis 4 is off
    with pytest.raises(KeyError):
        protocol.channel_id("theta@x")


@pytest.mark.parametrize("kind", ["rs485", "can"])
def test_one_axis_board_refuses_axis_1(kind):
    """The one-axis board (the committed build): axis 1 is outside it."""
    params = load_params(None)
    board = EmulatedBoard(params)
    link, url = _link(kind)
    with BoardThread(board, [link], speed=2.0), Board(open_transport(url), timeout=0.2, retries=3) as host:
        assert host.identify()["n_axes"] == 1
        table = board.params_table()
        for name, fields in _requests(1, board).items():
            with pytest.raises(BoardError) as e:
                host.request(name, **fields)
            assert e.value.name == "bad_argument", name
        assert board.params_table() == table and host.status()["motion"] == 0


def test_the_host_checks_the_protocol_version(monkeypatch):
    board = EmulatedBoard(load_params(None))
    link, url = _link("rs485")
    with BoardThread(board, [link], speed=2.0), Board(open_transport(url), timeout=0.2, retries=3) as host:
        monkeypatch.setattr(protocol, "PROTO", dataclasses.replace(protocol.PROTO, version=3))
        with pytest.raises(VersionMismatch, match="the board speaks protocol 4, this host 3"):
            host.identify()
