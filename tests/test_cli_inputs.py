"""Every command and option of ``hilkit`` fed bad values, generated from the argument parser.

The walk visits every leaf command of :func:`firmware_model.cli.hilkit.build_parser`.  An option with
a declared domain (:class:`firmware_model.inputs.Arg`) is fed the values its domain refuses:
non-finite, past each bound, huge, wrong-typed; an option with choices a value outside them; a
file argument a missing file, a folder, an empty and a garbage file; an output a path below a
regular file.  Each must end in exit 2 with one line on stderr naming the option or the file,
no traceback, nothing written in the working folder and nothing sent to the emulated board
the board commands talk to.  An option the walk cannot classify fails the test, so a new
option must declare its domain.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import shutil
import signal
from pathlib import Path

import numpy as np
import pytest

from firmware_model.build import load_params
from firmware_model.cli.hilkit import build_parser, main
from firmware_model.inputs import Arg, Int, Real
from firmware_model.sim.trace import Trace
from hil.emulator import BoardThread, EmulatedBoard, PtyLink
from hil.host import Board
from hil.transport import open_transport

# the refusals are checked against an emulated board, which runs the firmware C
pytestmark = pytest.mark.gcc

#: options whose value is a file read (in), a file or folder written (out) or a free string whose
#: bad values are the command's to refuse (value: the probes); everything else needs a domain
IN, OUT = "in", "out"
STRINGS = {
    "block": ["no_such_block"],
    "signals": ["no_such_signal"],
    "lead": ["no_such_signal"],
    "channels": ["no_such_channel", ",", "omega,omega"],
    "version": ["a.b.c", "1.2.99999", "1.2.3.4", "-1.0.0", ""],
    "name": ["x" * 40, "\u00e9t\u00e9"],
    "link": ["rs485:", "nope", "can:no_such_interface:x"],
    "set": ["pos_kp", "=1", "no_such=1", "pos_kp=nan"],
}
FILES = {
    "spec": IN,
    "scenario": IN,
    "run": IN,
    "a": IN,
    "b": IN,
    "image": IN,
    "elf": IN,
    "a2l": IN,
    "bench": IN,
    "file": "payload",
    "out": OUT,
    "write_spec": OUT,
    "c_out": OUT,
    "vhdl_out": OUT,
    "axes_out": OUT,
    "root": OUT,
    "flash": OUT,
    "rs485": OUT,
    "can": None,
}


def _leaves(parser: argparse.ArgumentParser, path=()):
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
        return
    for name, p in subs[0].choices.items():
        yield from _leaves(p, path + (name,))


def _domain_probes(domain) -> list[str]:
    """Values ``domain`` refuses: non-finite, wrong-typed, past each bound, huge."""
    probes = ["nan", "inf", "-inf", "abc", ""]
    if isinstance(domain, Int):
        probes += ["1.5", "1e400"]
        if domain.ge is not None:
            probes += [str(domain.ge - 1), str(-(10**30))]
        if domain.le is not None:
            probes += [str(domain.le + 1), str(10**30)]
    elif isinstance(domain, Real):
        probes += ["1e400"]
        for b in (domain.gt, domain.lt):
            if b is not None:
                probes.append(repr(float(b)))
        if domain.ge is not None:
            probes += [repr(domain.ge - max(1.0, abs(domain.ge))), "-1e300"]
        if domain.le is not None:
            probes += [repr(domain.le + max(1.0, abs(domain.le))), "1e300"]
    return [p for p in probes if domain.check(_try_number(p)) is not None]


def _try_number(text: str):
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


JUNK = ["nan", "inf", "-inf", "", "abc", "x=nan", "omega=inf", "omega=-1", "omega=1e400", "rs=nan", ",", "1e400"]


def _finite(v) -> bool:
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, dict):
        return all(_finite(x) for x in v.values())
    if isinstance(v, (list, tuple)):
        return all(_finite(x) for x in v)
    return True


def _cases(valid: dict, files: dict, extra: dict, failures: list):
    """(argv, what must be named) for every refused value of every option of every command."""
    for path, p in _leaves(build_parser()):
        required = [a for a in p._actions if (a.required or not a.option_strings) and a.dest != "help"]
        base, at = list(path) + list(extra.get(path, ())), {}
        for a in required:
            assert a.dest in valid, f"hilkit {' '.join(path)}: no valid value for {a.dest} in the walk"
            if a.option_strings:
                base += [a.option_strings[0], valid[a.dest]]
            else:
                at[a.dest] = len(base)
                base.append(valid[a.dest])
        for a in p._actions:
            if a.nargs == 0 or a.dest == "help" or isinstance(a, argparse._SubParsersAction):
                continue
            flag = a.option_strings[0] if a.option_strings else None
            probes: list[str] = []
            if isinstance(a.type, Arg):
                probes = _domain_probes(a.type.domain)
                assert probes, f"{flag}: a domain that refuses nothing"
            elif a.choices is not None:
                probes = ["no_such_choice", ""]
            elif callable(a.type) and a.type not in (str, Path):
                for j in JUNK:  # a hand-written type: whatever it accepts must be finite
                    try:
                        v = a.type(j)
                    except (argparse.ArgumentTypeError, ValueError, TypeError):  # argparse's refusals
                        probes.append(j)
                    else:
                        if not _finite(v):
                            failures.append(f"hilkit {' '.join(path)} {flag} {j!r} parses to {v!r}")
            elif a.dest in STRINGS:
                probes = STRINGS[a.dest]
            elif a.dest in FILES:
                kind = FILES[a.dest]
                probes = files[kind] if kind else ["nope"]
            else:
                pytest.fail(
                    f"hilkit {' '.join(path)} {flag or a.dest}: declare its domain (inputs.Arg) or "
                    "classify it in this walk"
                )
            for v in probes:
                argv = list(base)
                if flag:
                    argv.append(f"{flag}={v}")  # "=": a value such as -1e300 is not taken for an option
                else:
                    argv[at[a.dest]] = v
                yield argv, (flag, v, a.dest, path)


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    params = load_params(None)
    board = EmulatedBoard(params)
    link, pty = PtyLink.open_pty()
    with BoardThread(board, [link], speed=1.0):
        yield board, f"rs485:{pty}"


def _tree(root: Path) -> dict:
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*")}


def _board_state(url: str) -> tuple[int, int, tuple]:
    """(packets the board received, requests this look sent, the state a refused command must keep)."""
    with Board(open_transport(url), timeout=0.5, retries=3) as h:
        st = h.status()  # first: its count includes this call's own requests from here on
        _, codes = h.read_params()
        cap = h.capture_status()
        sent = h.stats["requests"]
    return st["rx_packets"], sent, (st["log_next"], st["motion"], st["capture_state"], tuple(codes), cap["crc32"])


def _alarm(*_):
    raise TimeoutError("a refused input did not return within 60 s (the command acted)")


@pytest.mark.slow
def test_every_option_refuses_bad_values(rig, tmp_path, monkeypatch):
    board, url = rig
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    fixtures = tmp_path / "fixtures"
    fixtures.mkdir()
    t = np.arange(200) * 1e-4
    tr = Trace(t, {"omega": np.sin(t * 100.0)}, {"omega": "rpm"}, {})
    trace = str(tr.save(fixtures / "a.npz"))
    payload = fixtures / "payload.bin"
    payload.write_bytes(bytes(range(256)) * 4)
    from hil import image

    img = str(
        image.Image("dsp", image.parse_version("0.1.0"), payload.read_bytes(), "walk").save(fixtures / "fw.hkimg")
    )
    bench = fixtures / "bench.toml"
    text = (Path(__file__).parents[1] / "examples" / "bench.toml").read_text()
    bench.write_text(text.replace("rs485:/tmp/hil-rs485", url).replace("../dsp_c/src/mc_fw.c", str(payload)))
    (fixtures / "empty.toml").write_bytes(b"")
    (fixtures / "garbage.toml").write_bytes(bytes(range(256)) * 3)
    (fixtures / "a_dir").mkdir()
    (fixtures / "a_file").write_text("x")
    files = {
        IN: [
            str(fixtures / "missing.toml"),
            str(fixtures / "a_dir"),
            str(fixtures / "empty.toml"),
            str(fixtures / "garbage.toml"),
        ],
        OUT: [str(fixtures / "a_file" / "below_a_file.npz")],
    }
    files["payload"] = files[IN][:3]  # any bytes are a payload: garbage is not bad input there
    from firmware_model.sim.firmware import board_image
    from hil import a2l

    a2l.write(load_params(None), fixtures / "board.a2l", board_image())  # the board's A2L: --a2l's valid value
    valid = {
        "a2l": str(fixtures / "board.a2l"),
        "scenario": "load",
        "run": "load",
        "target": "c",
        "a": trace,
        "b": trace,
        "out": str(work / "report"),
        "link": url,
        "file": str(payload),
        "image": img,
        "bench": str(bench),
    }
    root = fixtures / "root"  # a project root for gen: its refusals are about the option under test
    (root / "dsp_c" / "include").mkdir(parents=True)
    (root / "fpga_vhdl").mkdir()
    # the required group of step, and a link for emulate: a probe wrongly accepted would act (and the
    # board check or the alarm below would catch it)
    extra = {
        ("gen",): ["--root", str(root)],
        ("board", "step"): ["--velocity-rpm", "100"],
        ("board", "emulate"): ["--rs485", str(fixtures / "emulated-pty")],
        ("board", "image"): ["--target", "dsp"],
    }
    before_tree, before_board = _tree(work), _board_state(url)
    failures: list[str] = []
    old = signal.signal(signal.SIGALRM, _alarm)
    counts = {"cases": 0, "commands": set()}
    try:
        for argv, (flag, value, dest, path) in _cases(valid, files, extra, failures):
            err, out = io.StringIO(), io.StringIO()
            signal.alarm(60)
            try:
                with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
                    try:
                        rc = main(argv)
                    except SystemExit as e:
                        rc = e.code
            except Exception as e:  # a traceback: the walk goes on and names every one
                rc = f"traceback {type(e).__name__}: {e}"
            finally:
                signal.alarm(0)
            lines = err.getvalue().strip().splitlines()
            what = f"hilkit {' '.join(argv)}"
            named = flag or value
            if rc != 2:
                failures.append(f"{what}: exit {rc}, stderr {err.getvalue()!r}")
            elif len(lines) != 1:
                failures.append(f"{what}: {len(lines)} lines on stderr: {err.getvalue()!r}")
            elif not ((flag or f"argument {dest}") in lines[0] or (value and value in lines[0])):
                failures.append(f"{what}: the refusal does not name {named!r}: {lines[0]!r}")
            if _tree(work) != before_tree:
                failures.append(f"{what}: changed the working folder")
                shutil.rmtree(work)
                work.mkdir()
            counts["cases"] += 1
            counts["commands"].add(path)
    finally:
        signal.signal(signal.SIGALRM, old)
    assert not failures, f"{len(failures)} of {counts['cases']} refusals wrong:\n" + "\n".join(failures[:80])
    after = _board_state(url)
    # the walk sent nothing: the board's packet count moved by the first look's own requests only
    assert after[0] == before_board[0] + before_board[1] and after[2] == before_board[2]
    print(f"{counts['cases']} bad values over {len(counts['commands'])} commands: exit 2, one line each")
    assert counts["cases"] > 700 and len(counts["commands"]) == len(list(_leaves(build_parser())))


@pytest.mark.parametrize(
    "extra, named",
    [
        (["--pre", "500", "--length", "500"], "--pre"),
        (["--length", "100000"], "--length"),  # 3 channels x 1e5 samples: past the board's ring (after identify)
        (["--channels", "omega,omega"], "--channels"),
        (["--channels", "omega,no_such"], "--channels"),
        (["--out", "no_such_folder/cap.npz"], "--out"),
        (["--out", "cap.txt"], "--out"),
        (["--level", "1e9"], "--level"),
        (["--step-velocity-rpm=-1e7"], "--step-velocity-rpm"),
        (["--read-only", "--step-velocity-rpm", "100"], "--read-only"),
    ],
)
def test_capture_option_combinations_refused_before_arming(rig, tmp_path, monkeypatch, capsys, extra, named):
    """Refusals that need two options, the spec or the board's identify: exit 2, one line, nothing armed."""
    _, url = rig
    monkeypatch.chdir(tmp_path)
    before = _board_state(url)
    assert main(["board", "capture", "--link", url, *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0], err
    after = _board_state(url)
    assert after[2] == before[2] and not any(tmp_path.iterdir())
