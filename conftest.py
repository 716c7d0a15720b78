"""Hooks of the whole suite (tests/ and cocotb_tests/).

Under pytest-xdist (the README's test command runs ``-n 2``) each worker simulates in a
GHDL build root of its own: a build directory, its run directories (``cosim0``, ``bench``, ...)
and the cosim work files have fixed names, so two processes sharing one root would rebuild or
overwrite each other's files under a running simulation.  The C builds and the compiled
kernels are content-addressed and written atomically: they stay shared.

The three-axis top's place and route (tests/test_fpga_timing.py, one nextpnr process, 2-4 min
of one core) starts when the tests are collected, in its own process at a lower priority, so
it runs beside the other tests; its test waits for it and checks what it wrote (the fixture
``top_pnr``).  It starts once per session: in a serial run in the process, under xdist in the
first worker (every worker collects every test), writing to a folder the session's first
process made; it writes ``rc`` when it ends, which the worker that runs the test waits for."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent
_WORKER = os.environ.get("PYTEST_XDIST_WORKER")
if _WORKER:
    from firmware_model.verify import ghdl

    os.environ["HILKIT_SIM_BUILD"] = str(ghdl.build_root() / f"xdist-{_WORKER}")

#: the test that reads the background place and route
TOP_PNR_TEST = "test_three_axis_top_closes_at_100_mhz_grade_6"
#: the session's folder of it (set by the session's first process, inherited by the workers)
TOP_PNR_ENV = "HILKIT_TEST_TOP_PNR"
#: what the background process runs: hilkit fpga timing of the top, grade 6, seed 1; rc at the end
TOP_PNR_RUN = """
import sys, traceback
from pathlib import Path
out = Path(sys.argv[1])
try:
    from firmware_model.verify import fpga_timing as ft
    ft.run_timing(out, axes=3, speed=6, seed=1, block=ft.TOP)
    rc = 0
except BaseException:
    traceback.print_exc()
    rc = 1
(out / "rc.tmp").write_text(str(rc))
(out / "rc.tmp").replace(out / "rc")
"""
_job: dict = {}


def pytest_configure(config) -> None:
    if not _WORKER:
        os.environ[TOP_PNR_ENV] = tempfile.mkdtemp(prefix="hilkit-top-pnr-")


def pytest_collection_modifyitems(session, config, items) -> None:
    if _job or _WORKER not in (None, "gw0") or not any(item.name == TOP_PNR_TEST for item in items):
        return
    out = Path(os.environ[TOP_PNR_ENV])
    log = open(out / "log.txt", "w")
    proc = subprocess.Popen(
        [sys.executable, "-c", TOP_PNR_RUN, str(out)],
        stdout=log,
        stderr=subprocess.STDOUT,
        cwd=ROOT,
        preexec_fn=lambda: os.nice(10),  # the suite's own tests first
    )
    (out / "pid").write_text(str(proc.pid))
    _job.update(log=log, proc=proc)


def _alive(pid: int) -> bool:
    """The process runs (a zombie another worker has not reaped yet has ended)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.fixture(scope="session")
def top_pnr() -> Path:
    """The folder the background place and route wrote (timing.json, timing.txt), once it ended;
    its failure fails the test with the flow's output."""
    out = Path(os.environ.get(TOP_PNR_ENV, "/nonexistent"))
    if not (out / "pid").is_file():
        pytest.fail(f"{TOP_PNR_TEST}: the place and route was not started at collection")
    pid, t0 = int((out / "pid").read_text()), time.monotonic()
    while not (out / "rc").is_file():
        if not _alive(pid) and not (out / "rc").is_file():
            pytest.fail(
                f"{TOP_PNR_TEST}: the place and route ended without a result:\n{(out / 'log.txt').read_text()[-4000:]}"
            )
        if time.monotonic() - t0 > 3600:
            pytest.fail(f"{TOP_PNR_TEST}: the place and route took over an hour")
        time.sleep(0.5)
    rc = int((out / "rc").read_text())
    assert rc == 0, f"hilkit fpga timing of the top failed (exit {rc}):\n{(out / 'log.txt').read_text()[-4000:]}"
    return out


def pytest_sessionfinish(session, exitstatus) -> None:
    """The process that started the place and route reaps it; the session's first process
    (the xdist controller, after every worker) ends it if it still runs and removes its folder."""
    if _job:
        if _job["proc"].poll() is None and not _WORKER:
            _job["proc"].kill()
        if not _WORKER:
            _job["proc"].wait()
        _job["log"].close()
        _job.clear()
    if not _WORKER and os.environ.get(TOP_PNR_ENV):
        out = Path(os.environ.pop(TOP_PNR_ENV))
        if (out / "pid").is_file() and _alive(pid := int((out / "pid").read_text())):
            os.kill(pid, 9)
        shutil.rmtree(out, ignore_errors=True)
