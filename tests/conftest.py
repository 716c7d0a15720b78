"""Session hooks of the test suite.

The three-axis top's place and route (tests/test_fpga_timing.py, one nextpnr process, 2-4 min
of one core) starts when the session's tests are collected, in its own process at a lower
priority, so it runs beside the suite's single-threaded tests on the core they leave idle; its
test waits for it and checks what it wrote (the fixture ``top_pnr``)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: the test that reads the background place and route
TOP_PNR_TEST = "test_three_axis_top_closes_at_100_mhz_grade_6"
#: what the background process runs: hilkit fpga timing of the top, grade 6, seed 1
TOP_PNR_RUN = (
    "import sys; from pathlib import Path; from firmware_model.verify import fpga_timing as ft; "
    "ft.run_timing(Path(sys.argv[1]), axes=3, speed=6, seed=1, block=ft.TOP)"
)
_job: dict = {}


def pytest_collection_modifyitems(session, config, items) -> None:
    if _job or not any(item.name == TOP_PNR_TEST for item in items):
        return
    out = Path(tempfile.mkdtemp(prefix="hilkit-top-pnr-"))
    log = open(out / "log.txt", "w")
    proc = subprocess.Popen(
        [sys.executable, "-c", TOP_PNR_RUN, str(out)],
        stdout=log,
        stderr=subprocess.STDOUT,
        cwd=ROOT,
        preexec_fn=lambda: os.nice(10),  # the suite's own tests first
    )
    _job.update(out=out, log=log, proc=proc)


@pytest.fixture(scope="session")
def top_pnr() -> Path:
    """The folder the background place and route wrote (timing.json, timing.txt), once it ended;
    its failure fails the test with the flow's output."""
    if not _job:
        pytest.fail(f"{TOP_PNR_TEST}: the place and route was not started at collection")
    proc, out = _job["proc"], _job["out"]
    rc = proc.wait(timeout=3600)
    _job["log"].close()
    assert rc == 0, f"hilkit fpga timing of the top failed (exit {rc}):\n{(out / 'log.txt').read_text()[-4000:]}"
    return out


def pytest_sessionfinish(session, exitstatus) -> None:
    if not _job:
        return
    if _job["proc"].poll() is None:
        _job["proc"].kill()
        _job["proc"].wait()
    _job["log"].close()
    shutil.rmtree(_job["out"], ignore_errors=True)
    _job.clear()


@pytest.fixture(scope="module")
def system():
    """The paper's manipulator system spec (tests of the manipulator)."""
    from firmware_model.spec.system import load_system

    return load_system()


@pytest.fixture(scope="module")
def scenario():
    """The built-in cuboid scenario of the manipulator."""
    from firmware_model.sim import trajectory

    return trajectory.load("manipulator")
