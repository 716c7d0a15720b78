"""``hilkit board run BENCH.toml`` end to end against the emulated board (the firmware C, gcc):
over a real pty to a ``hilkit board emulate`` subprocess, and over a python-can ``virtual``
bus to an in-process board.  Checks the files, the board-vs-model agreement (equal from a rotor
at rest: the model runs the bit-true DSP on the board's own plant, ideal or fpga), the bus
logs, flash skipped on the second run, the exit codes of a failed limit, a refused parameter
set and of bad bench files."""

from __future__ import annotations

import itertools
import json
import os
import select
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest

from firmware_model.build import build_hash32, load_params
from firmware_model.cli.hilkit import main
from firmware_model.sim.trace import Trace
from hil import protocol
from hil.emulator import BoardThread, CanLink, EmulatedBoard

PARAMS = load_params(None)
ROOT = Path(__file__).resolve().parents[1]
PAYLOAD = ROOT / "dsp_c" / "src" / "mc_fw.c"
_bus = itertools.count()


def _bench(
    tmp_path: Path,
    link: str,
    name: str = "b",
    extra: str = "",
    limits: str = "",
    scenario: str | None = None,
    image: bool = True,
    model: str = "",
) -> Path:
    scen = scenario or 'mode = "velocity"\ntarget = 1000.0\ncontroller = "rcsmc"\nduration_s = 0.03\n'
    img = f'[image]\npayload = "{PAYLOAD}"\ntarget = "dsp"\nversion = "0.2.0"\nname = "mc_fw test"\n' if image else ""
    f = tmp_path / f"{name}.toml"
    f.write_text(
        f'[bench]\nname = "{name}"\nout = "{tmp_path / ("out-" + name)}"\n\n[board]\nlink = "{link}"\n'
        f"timeout_s = 0.3\n{extra}\n{img}\n[scenario]\n{scen}\n[capture]\npre = 100\n\n[model]\n{model}\n\n"
        f"[limits]\nreadout_complete = true\n{limits}"
    )
    return f


#: the park's threshold (hil.bench: |omega| < 0.5 rpm five polls in a row), examples/bench.toml's limit
PARKED_RPM = 0.5


def _check_outputs(out: Path, kind: str) -> dict:
    names = {p.name for p in out.iterdir()}
    need = {
        "board.npz",
        "board.csv",
        "model.npz",
        "model.csv",
        "board.mf4",
        "model.mf4",
        "compare.json",
        "index.html",
        "summary.json",
        "board-log.txt",
        "omega.png",
        "iq_ref.png",
    }
    need |= {"bus-rs485.log"} if kind == "rs485" else set()
    assert need <= names, need - names
    assert not out.with_name(out.name + ".partial").exists()
    s = json.loads((out / "summary.json").read_text())
    board, model = Trace.load(out / "board.npz"), Trace.load(out / "model.npz")
    csv = Trace.load(out / "board.csv")
    assert np.array_equal(csv["omega_code"], board["omega_code"])  # the CSV is lossless for codes
    mf4 = Trace.load(out / "board.mf4")
    assert mf4.units == board.units and mf4.meta == board.meta and np.array_equal(mf4.t, board.t)
    assert all(np.array_equal(mf4[n], board[n]) and mf4[n].dtype == board[n].dtype for n in board.names)
    n = 100 + 300  # pre + 30 ms at 10 kHz
    assert board["omega"].shape == (n,) and board.t[100] == 0.0
    assert board["omega_ref"][99] == 0 and board["omega_ref"][100] == pytest.approx(1000.0, abs=0.01)
    assert model.meta["plant"] == "ideal" and len(model.t) == 300
    cmp = json.loads((out / "compare.json").read_text())
    assert cmp["n_samples"] == 300 and cmp["delay_s"] == 0.0
    assert cmp["signals"]["w_ref"]["max_abs_err"] == 0.0  # the same quantised target
    # the model is the bit-true DSP on the board's own plant, from rest: a board whose rotor
    # rests exactly (a fresh one) gives the model's speed and current in every sample; a rotor
    # parked by an earlier run still turns (< PARKED_RPM) and the difference it seeds is
    # carried by the sliding mode's chatter (measured 0.27 rpm, from 0.08 at the step)
    k0 = int(np.flatnonzero(board.t == 0)[0])
    rest = float(np.max(np.abs(board["omega"][: k0 + 1])))
    err = {n: cmp["signals"][n]["max_abs_err"] for n in ("omega", "iq_ref")}
    if rest == 0.0:
        assert err == {"omega": 0.0, "iq_ref": 0.0}, err
        assert np.array_equal(board["omega"][k0:], model["omega"]) and np.array_equal(
            board["iq_ref"][k0:], model["iq_ref"]
        )
    else:
        assert rest < PARKED_RPM and 0.0 < err["omega"] <= PARKED_RPM, (rest, err)
    assert s["readout"]["complete"] and s["params"]["equal"]
    assert s["response"]["board"]["settling_s"] == pytest.approx(s["response"]["model"]["settling_s"], abs=5e-4)
    return s


def _emulate_subprocess(path: Path, flash: Path | None = None):
    cmd = [sys.executable, "-m", "firmware_model.cli.hilkit", "board", "emulate", "--rs485", str(path)]
    cmd += ["--flash", str(flash)] if flash else []
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    deadline, seen = time.monotonic() + 60, []
    while time.monotonic() < deadline and not any("ready" in ln for ln in seen):
        if select.select([proc.stdout], [], [], 1.0)[0]:
            line = proc.stdout.readline()
            if not line:
                break
            seen.append(line)
    if not any("ready" in ln for ln in seen):
        proc.terminate()
        raise AssertionError(f"board not ready: {seen}")
    return proc


@pytest.mark.gcc
def test_run_rs485_pty_subprocess(tmp_path, capsys):
    pty = tmp_path / "hil-rs485"
    proc = _emulate_subprocess(pty)
    try:
        f = _bench(tmp_path, f"rs485:{pty}", limits=f"omega_err_max_rpm = {PARKED_RPM}\nsettling_ms_max = 20.0\n")
        t0 = time.monotonic()
        assert main(["board", "run", str(f)]) == 0
        wall = time.monotonic() - t0
        o = capsys.readouterr().out
        assert "[1/6]" in o and "flashed dsp image mc_fw test" in o and "bench b: PASS" in o
        assert "reset: the board runs" in o  # the run tests the image it flashed
        assert "PASS  omega_err_max_rpm" in o and "PASS  settling_ms_max" in o
        out = tmp_path / "out-b"
        s = _check_outputs(out, "rs485")
        assert s["flash"]["skipped"] is False and s["flash"]["blocks_sent"] == -(-PAYLOAD.stat().st_size // 128)
        # the raw byte log: both directions, COBS frames that decode to the packets sent
        lines = [ln.split() for ln in (out / "bus-rs485.log").read_text().splitlines() if not ln.startswith("#")]
        assert {d for _, d, _ in lines} == {"TX", "RX"}
        tx = bytes.fromhex("".join(h for _, d, h in lines if d == "TX"))
        frames = [protocol.cobs_decode(fr) for fr in tx.split(b"\0") if fr]
        assert frames[0][2] == protocol.PROTO.command("identify").id and protocol.crc16(frames[0]) == 0
        n_write = sum(fr[2] == protocol.PROTO.command("flash_write").id for fr in frames)
        assert n_write == s["flash"]["blocks_sent"]
        ts = [float(t) for t, _, _ in lines]
        assert ts == sorted(ts)
        assert s["flash"]["reset"] is True and s["flash"]["running_bank"] == 0
        # the second run: the board runs the image, so no block is sent and no reset made
        assert main(["board", "run", str(f)]) == 0
        o = capsys.readouterr().out
        assert "board already runs" in o and "skipped" in o and "reset:" not in o
        s2 = _check_outputs(out, "rs485")
        assert s2["flash"]["skipped"] is True
        tx2 = bytes.fromhex(
            "".join(
                h
                for _, d, h in (
                    ln.split() for ln in (out / "bus-rs485.log").read_text().splitlines() if not ln.startswith("#")
                )
                if d == "TX"
            )
        )
        assert not any(
            protocol.cobs_decode(fr)[2] == protocol.PROTO.command("flash_write").id for fr in tx2.split(b"\0") if fr
        )
        print(
            f"\n[board run rs485] {wall:.2f} s wall; omega board vs model max "
            f"{s['compare']['omega']['max_abs_err']:.3f} rpm, "
            f"rms {s['compare']['omega']['rms_err']:.3f} rpm"
        )
    finally:
        proc.terminate()
        proc.wait(timeout=5)


@pytest.fixture
def can_board():
    chan = f"hil_run_{os.getpid()}_{next(_bus)}"
    board = EmulatedBoard(PARAMS)
    with BoardThread(board, [CanLink("virtual", chan)]):
        yield board, f"can:virtual:{chan}"


def _frames(path: Path) -> list[can.Message]:
    reader = can.ASCReader(str(path)) if path.suffix == ".asc" else can.BLFReader(str(path))
    return list(reader)


@pytest.mark.gcc
def test_run_can_virtual_bus_logs_and_reset_skip(tmp_path, can_board, capsys):
    board, link = can_board
    f = _bench(tmp_path, link, extra='bus_log = "asc"', limits=f"omega_err_max_rpm = {PARKED_RPM}\n")
    assert main(["board", "run", str(f)]) == 0
    out = tmp_path / "out-b"
    s = _check_outputs(out, "can")
    msgs = _frames(out / "bus-can.asc")
    tx = [m for m in msgs if not m.is_rx]
    rx = [m for m in msgs if m.is_rx]
    assert {m.arbitration_id for m in tx} == {protocol.PROTO.can_request_base + 1}
    assert {m.arbitration_id for m in rx} == {protocol.PROTO.can_response_base + 1}
    # every frame of every packet: reassembling the logged requests gives back the first one, identify
    re = protocol.CanReassembler()
    pkts = [p for p in (re.feed(bytes(m.data)) for m in tx) if p is not None]
    assert pkts[0][2] == protocol.PROTO.command("identify").id and re.errors == 0
    assert len(pkts) == s["link_stats"]["tx_packets"]
    # the same log read through the DBC (hil/dbc.py): a line per frame, each packet's command named
    decoded = (out / "bus-can-decoded.txt").read_text().splitlines()
    assert s["bus_decoded"] == "bus-can-decoded.txt" and len(decoded) == len(msgs)
    assert sum("=> request " in ln for ln in decoded) == len(pkts)
    assert sum("=> response " in ln for ln in decoded) == len(pkts)
    assert "=> request identify node 1" in decoded[0] and "sf_cmd=identify" in decoded[0]
    assert not any("not in the DBC" in ln or "does not parse" in ln for ln in decoded)
    assert s["flash"]["skipped"] is False
    capsys.readouterr()
    # a power cycle: the board now runs the image (identify reports it); a second run skips,
    # logging to BLF this time
    board.reset()
    f.write_text(f.read_text().replace('bus_log = "asc"', 'bus_log = "blf"'))
    assert main(["board", "run", str(f)]) == 0
    assert "already runs 0.2.0" in capsys.readouterr().out
    s2 = _check_outputs(out, "can")
    assert s2["flash"]["skipped"] is True and s2["identify"]["image_version"] == 0x000200
    blf = _frames(out / "bus-can.blf")
    assert not (out / "bus-can.asc").exists() and any(m.is_rx for m in blf) and any(not m.is_rx for m in blf)


@pytest.mark.gcc
def test_run_fpga_plant_board_equals_its_model(tmp_path, capsys):
    """A board on the drive's physics (the bit-true FPGA and the motor behind its firmware)
    against the bench model of that plant, [model] plant = "fpga" (the simulator's fixed
    mode): every sample of speed, reference and current equal, limits 0."""
    chan = f"hil_run_{os.getpid()}_{next(_bus)}"
    board = EmulatedBoard(PARAMS, plant="fpga")
    board.run(1)  # the bit-true FPGA's first period builds its blocks (~1 s): before identify's timeout runs
    # ~20x slower than real time: polled every 1 ms of board time, so an answer comes within 0.3 s
    with BoardThread(board, [CanLink("virtual", chan)], max_chunk_s=0.001):
        f = _bench(
            tmp_path,
            f"can:virtual:{chan}",
            image=False,
            scenario='mode = "velocity"\ntarget = 1000.0\ncontroller = "rcsmc"\nduration_s = 0.01\n',
            limits="omega_err_max_rpm = 0.0\niq_err_max_a = 0.0\n",
            model='plant = "fpga"',
        )
        assert main(["board", "run", str(f), "--quiet"]) == 0
    cmp = json.loads((tmp_path / "out-b" / "compare.json").read_text())
    assert cmp["n_samples"] == 100 and {n: x["max_abs_err"] for n, x in cmp["signals"].items()} == {
        "omega": 0.0,
        "w_ref": 0.0,
        "iq_ref": 0.0,
    }
    board = Trace.load(tmp_path / "out-b" / "board.npz")
    assert np.ptp(board["omega"]) > 100.0  # and it moved


@pytest.mark.gcc
def test_scenario_file_and_failed_limit_exit_1(tmp_path, can_board, capsys):
    _, link = can_board
    f = _bench(
        tmp_path,
        link,
        scenario='file = "step"\n',
        image=False,
        limits="omega_err_max_rpm = 1.0\novershoot_pct_max = 5.0\n",
        model='plant = "fpga"',  # the model of another plant than the board's: caught
    )
    assert main(["board", "run", str(f), "--quiet"]) == 1
    o = capsys.readouterr().out
    assert "bench b: FAIL" in o and "FAIL  omega_err_max_rpm" in o and "PASS  overshoot_pct_max" in o
    s = json.loads((tmp_path / "out-b" / "summary.json").read_text())
    assert s["result"] == "fail" and s["target"] == 1000.0 and s["flash"]["reason"] == "no [image]"
    assert [c["ok"] for c in s["checks"] if c["name"] == "omega_err_max_rpm"] == [False]
    # the built-in step: 1000 rpm from t = 1 ms to 30 ms -> 29 ms captured after the step
    assert len(Trace.load(tmp_path / "out-b" / "model.npz").t) == 290


@pytest.mark.gcc
def test_parameter_set_of_another_spec_refused(tmp_path, can_board, capsys):
    _, link = can_board
    spec = (ROOT / "firmware_model" / "data" / "paper_drive.toml").read_text()
    other = tmp_path / "other.toml"
    # a 16-bit encoder, with the angle formats that follow it (another build's sizes)
    other.write_text(
        spec.replace("encoder_bits = 17", "encoder_bits = 16", 1)
        .replace("sif = [0, 0, 17]", "sif = [0, 0, 16]", 1)
        .replace("sif = [1, 15, 17]", "sif = [1, 15, 16]", 1)
    )
    assert build_hash32(load_params(other)) != build_hash32(PARAMS)
    f = _bench(tmp_path, link, image=False, extra="")
    f.write_text(f.read_text().replace("[board]", f'spec = "{other}"\n\n[board]'))
    assert main(["board", "run", str(f)]) == 1
    o = capsys.readouterr().out
    assert "parameter write refused" in o and "refused: the board" in o and "FAIL" in o
    assert f"{build_hash32(load_params(other)):#010x}" in o and f"{build_hash32(PARAMS):#010x}" in o
    assert "sizes: " in o and "encoder_bits" in o  # what differs (the board runs the default spec's build)
    s = json.loads((tmp_path / "out-b" / "summary.json").read_text())
    assert s["result"] == "fail" and "readout" not in s  # no motion with another spec's set


@pytest.mark.gcc
def test_parameter_set_of_a_gains_only_retune_written(tmp_path, can_board, capsys):
    """A spec that differs only in runtime DSP gains is the board's build: the run writes its
    set, reads it back equal, and goes on to the motion."""
    board, link = can_board
    spec = (ROOT / "firmware_model" / "data" / "paper_drive.toml").read_text()
    other = tmp_path / "retuned.toml"
    other.write_text(spec.replace("c2 = 1288.0 ", "c2 = 3000.0 ", 1))
    q = load_params(other)
    assert q.spec_hash32 != PARAMS.spec_hash32 and build_hash32(q) == build_hash32(PARAMS)
    f = _bench(
        tmp_path,
        link,
        image=False,
        extra="",
        scenario='mode = "velocity"\ntarget = 1000.0\ncontroller = "csmc"\nduration_s = 0.01\n',
    )
    f.write_text(f.read_text().replace("[board]", f'spec = "{other}"\n\n[board]'))
    main(["board", "run", str(f), "--quiet"])
    s = json.loads((tmp_path / "out-b" / "summary.json").read_text())
    assert s["params"]["equal"] and s["params"]["board_hash"] == f"{build_hash32(PARAMS):#010x}", s["params"]
    assert s["readout"]["complete"]
    assert board.params_table() == [c.code for c in q.coefs.values()] != [c.code for c in PARAMS.coefs.values()]


@pytest.mark.parametrize(
    "edit, key, reason",
    [
        (lambda t: t.replace('link = "rs485:/nonexistent/tty"\n', ""), "board.link", "missing key"),
        (lambda t: t.replace("[scenario]\n", "[scenario]\nspeed = 3\n"), "scenario.speed", "unknown key"),
        (lambda t: t + "\n[scope]\nx = 1\n", "scope", "unknown section"),
        (lambda t: t.replace("rs485:/nonexistent/tty", "spi:0"), "board.link", "expected rs485:PORT or can:"),
        (lambda t: t.replace("rs485:/nonexistent/tty", "can:nosuchcan:x"), "board.link", "no interface 'nosuchcan'"),
        (lambda t: t.replace("target = 1000.0", 'target = "fast"'), "scenario.target", "must be a number"),
        (lambda t: t.replace('mode = "velocity"', 'mode = "torque"'), "scenario.mode", "velocity or position"),
        (lambda t: t.replace("pre = 100", 'pre = 100\nchannels = ["speed"]'), "capture.channels", "unknown channel"),
        (lambda t: t.replace('version = "0.2.0"', 'version = "1.2.999"'), "image.version", "MAJOR.MINOR.PATCH"),
        (lambda t: t.replace(str(PAYLOAD), "/nonexistent.bin"), "image.payload", "cannot read"),
        (
            lambda t: t.replace("readout_complete = true", "readout_complete = true\nomega_err_max_rpm = -1"),
            "limits.omega_err_max_rpm",
            "must be >= 0",
        ),
        (lambda t: t.replace("[board]", "[board\n"), "", "not valid TOML"),
        # a silent board is waited for timeout_s per attempt: inf never returned (the whole walk:
        # tests/test_hil_bench_inputs.py)
        (lambda t: t.replace("timeout_s = 0.3", "timeout_s = inf"), "board.timeout_s", "must be finite"),
    ],
)
def test_bad_bench_file_exit_2(tmp_path, capsys, edit, key, reason):
    f = _bench(tmp_path, "rs485:/nonexistent/tty")
    f.write_text(edit(f.read_text()))
    assert main(["board", "run", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"hilkit: bench error: {f}: {key + ': ' if key else ''}"), err
    assert reason in err and len(err.splitlines()) == 1
    # nothing sent (the link does not even exist), nothing written
    assert not (tmp_path / "out-b").exists() and not (tmp_path / "out-b.partial").exists()


def test_out_folder_not_a_run_is_not_replaced(tmp_path, capsys):
    f = _bench(tmp_path, "rs485:/nonexistent/tty")
    (tmp_path / "out-b").mkdir()
    (tmp_path / "out-b" / "keep.txt").write_text("mine")
    assert main(["board", "run", str(f)]) == 2
    assert "bench.out: " in capsys.readouterr().err and (tmp_path / "out-b" / "keep.txt").exists()


def test_link_error_exit_3(tmp_path, capsys):
    f = _bench(tmp_path, "rs485:/nonexistent/tty")
    assert main(["board", "run", str(f)]) == 3
    assert "cannot open rs485:/nonexistent/tty" in capsys.readouterr().err
    assert not (tmp_path / "out-b").exists()


@pytest.fixture
def xcp_board(tmp_path, request):
    """The emulated board at the A2L's addresses on a python-can ``virtual`` bus (``request.param``
    "can") or on a pty ("rs485"), and its A2L."""
    from firmware_model.sim.firmware import EPK_SYMBOL, board_image, board_symbol_address
    from hil import a2l
    from hil.emulator import PtyLink

    elf = board_image(PARAMS)
    a2l.write(PARAMS, tmp_path / "board.a2l", elf)
    board = EmulatedBoard(PARAMS, xcp_base=board_symbol_address(elf), xcp_epk=board_symbol_address(elf, EPK_SYMBOL))
    if request.param == "rs485":
        link, path = PtyLink.open_pty()
        links, name = [link], f"rs485:{path}"
    else:
        chan = f"hil_run_{os.getpid()}_{next(_bus)}"
        links, name = [CanLink("virtual", chan)], f"can:virtual:{chan}"
    with BoardThread(board, links):
        yield board, name, tmp_path / "board.a2l"


@pytest.mark.gcc
@pytest.mark.parametrize("xcp_board", ["can", "rs485"], indirect=True)
def test_run_measures_the_step_over_xcp_daq(tmp_path, xcp_board, capsys):
    """``board run --protocol xcp --a2l``: the step measured by pyxcp's DAQ of the channels' A2L
    MEASUREMENTs instead of the capture ring, over XCP on CAN or on SxI sharing the RS485 link with
    the bench protocol (parameters, motion and status polls in COBS between the DTOs): the same
    files, the same agreement with the model (the same bound), every sample whole (no DTO dropped,
    none lost on the link, the DTO CTR +1 each period); the run's bus log holds both protocols'
    traffic: on CAN pyxcp's frames decoded through the DBC (commands, answers, DTOs), on RS485
    the SxI and COBS frames in the byte log."""
    from hil.xcp_sxi import SxiReader

    board, link, a2l_file = xcp_board
    kind = link.partition(":")[0]
    f = _bench(tmp_path, link, limits="omega_err_max_rpm = 12.0\n")
    assert main(["board", "run", str(f), "--protocol", "xcp", "--a2l", str(a2l_file)]) == 0
    out = tmp_path / "out-b"
    s = _check_outputs(out, kind)
    assert s["measured"] == "xcp daq" and s["readout"]["dtos_dropped"] == 0 and s["readout"]["dtos_lost"] == 0
    tr = Trace.load(out / "board.npz")
    assert tr.meta["source"] == "xcp daq" and "crc32" not in tr.meta
    assert "XCP DAQ of 400 samples" in capsys.readouterr().out
    dtos = 5 * s["readout"]["daq_samples"]  # 3 channels with counter and timestamp: 5 DTOs a sample
    if kind == "can":  # pyxcp's frames in the run's bus log, decoded through the DBC beside the bench protocol's
        decoded = (out / "bus-can-decoded.txt").read_text().splitlines()
        xcp = [ln.split("=> XCP ")[1] for ln in decoded if "=> XCP " in ln]
        assert {"CONNECT", "ALLOC_DAQ", "WRITE_DAQ", "START_STOP_SYNCH", "RES", "DISCONNECT"} <= set(xcp)
        assert xcp.count("RES") > 20 and "ERR" not in " ".join(xcp)
        assert sum(x.startswith("DTO of ODT ") for x in xcp) >= dtos
        assert any("=> request motion_start" in ln for ln in decoded)  # the bench protocol's, in the same log
    if kind == "rs485":  # the board's bytes as logged: SxI frames (every DTO) and COBS answers
        sxi, cobs = [], []
        reader = SxiReader(lambda p, n, c: sxi.append(p), on_cobs=cobs.append)
        for ln in (out / "bus-rs485.log").read_text().splitlines():
            if not ln.startswith("#") and ln.split()[1] == "RX":
                reader.feed_bytes(bytes.fromhex(ln.split()[2]))
        assert reader.frames_lost == 0 and len([p for p in sxi if p[0] < 0xFC]) >= dtos
        assert len(cobs) > 10
    # the A2L of another build (its EPK's hash digits changed): the run fails before the step
    from hil import a2l

    epk, _ = a2l.mod_par_epk(a2l_file.read_text())
    other = epk[:-1] + ("0" if epk[-1] != "0" else "1")
    a2l_file.write_text(a2l_file.read_text().replace(f'"{epk}"', f'"{other}"'))
    assert main(["board", "run", str(f), "--protocol", "xcp", "--a2l", str(a2l_file)]) == 1
    s = json.loads((out / "summary.json").read_text())
    assert "an A2L of another build" in s["error"] and s["checks"][-1]["name"] == "xcp_epk"
    assert "board.npz" not in {p.name for p in out.iterdir()}


@pytest.mark.parametrize(
    "opts, named",
    [
        (["--protocol", "xcp"], "--a2l"),
        (["--a2l", "x.a2l"], "--a2l"),
        (["--protocol", "xcp", "--a2l", "missing.a2l"], "--a2l"),
        (["--protocol", "xcp", "--a2l", "{bench}"], "--a2l"),
    ],
)
def test_run_over_xcp_refuses_bad_options_in_one_line(tmp_path, capsys, opts, named):
    f = _bench(tmp_path, "can:virtual:nobody")
    opts = [o.replace("{bench}", str(f)) for o in opts]
    assert main(["board", "run", str(f), *opts]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0], err
    assert not (tmp_path / "out-b").exists()


@pytest.mark.gcc
def test_run_over_xcp_refuses_an_a2l_without_the_channels(tmp_path, capsys):
    from firmware_model.sim.firmware import board_image
    from hil import a2l

    a2l.write(PARAMS, tmp_path / "board.a2l", board_image(PARAMS))
    for link, extra, named in (("can:virtual:nobody", "", "--a2l"),):
        text = (tmp_path / "board.a2l").read_text()
        if named == "--a2l":  # the A2L of a board without omega_ref
            (tmp_path / "board.a2l").write_text(text.replace("MEASUREMENT omega_ref ", "MEASUREMENT omega_rf "))
        f = _bench(tmp_path, link, extra=extra)
        assert main(["board", "run", str(f), "--protocol", "xcp", "--a2l", str(tmp_path / "board.a2l")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and named in err[0], err
        assert not (tmp_path / "out-b").exists()
