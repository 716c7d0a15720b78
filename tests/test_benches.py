"""Every benchmark in bench/ still runs against the library as it is (a benchmark is evidence for
a figure in the README: one that no longer runs cannot be re-measured).  Each runs with the
smallest arguments it takes; its figures are not judged here (speed targets are measured by the
benchmarks themselves, side by side, not by timed tests).  Left out for their length, each run
on request as the README's Benchmarks table gives it: bench_fpga_timing.py (place and route),
bench_fpga_resources.py (synthesis; tests/test_fpga_resources.py synthesises the same),
bench_manipulator.py (a cuboid cycle of every controller in three modes) and bench_qemu.py
(images at two optimisation levels under QEMU)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"

RUNS = [
    ("bench_cosim.py", ["--repeats", "1", "--no-cosim"]),
    ("bench_dsp.py", ["--n", "1000", "--repeat", "1", "--no-callgrind"]),
    pytest.param("bench_engine.py", ["--repeats", "1", "--duration", "0.02", "--no-blocks"], marks=pytest.mark.slow),
    ("bench_eso_input.py", ["--w0", "2000"]),
    pytest.param(
        "bench_fpga_verify.py",
        ["--vectors", "200", "--blocks", "mc_clarke", "--no-suite"],
        marks=pytest.mark.ghdl,
    ),
    ("bench_hil.py", ["--n", "20"]),
    (
        "bench_mc_fix.py",
        ["--n", "1000", "--repeat", "1", "--repeat-slow", "1", "--scalar-sample", "100", "--no-fxpmath"],
    ),
    ("bench_run.py", ["--batch", "8", "--duration", "0.02", "--no-dask", "--workers", "1"]),
    ("bench_sim.py", ["--repeats", "1"]),
    ("bench_xcp_daq.py", ["--seconds", "0.2", "--signals", "1"]),
    ("bench_xcp_sxi.py", ["--seconds", "0.2", "--signals", "1"]),
    ("paper_readings.py", []),
    ("rcsmc_search.py", ["--samples", "10"]),
]


def test_every_benchmark_is_listed_or_left_out_by_name():
    """A new benchmark gets a run here or a reason in the module's doc."""
    listed = {(r.values[0] if hasattr(r, "values") else r[0]) for r in RUNS}
    left_out = {p.name for p in BENCH.glob("*.py") if p.name in (__doc__ or "")}
    assert {p.name for p in BENCH.glob("*.py")} == listed | left_out


@pytest.mark.parametrize("script, args", RUNS)
def test_the_benchmark_runs(script, args):
    r = subprocess.run(
        [sys.executable, str(BENCH / script), *args], capture_output=True, text=True, timeout=600, cwd=BENCH.parent
    )
    assert r.returncode == 0, (r.stdout[-1000:], r.stderr[-3000:])
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    assert any(c.isdigit() for c in r.stdout), r.stdout  # it printed figures
