"""The VHDL checks over GHDL: the benches built, the simulations in one job queue.

:func:`run_blocks` runs the checks of several blocks over one job queue: a
thread builds the benches (:func:`build_bench`) and writes the vector files
while the cores simulate, the longest simulations first; cocotb
(:mod:`firmware_model.verify.harness`, :data:`COCOTB_MODULE`) waits for each
bench's ``done`` and records the counters.  Measured (perf of the standalone
benches, ``bench/bench_fpga_verify.py --profile``): the simulations are the
time, 87-91 % of it in the blocks' own processes (numeric_std arithmetic),
the bench's file reading and scoreboard 1-5 %, its port conversions 0.5-4 %,
GHDL's kernel the rest; builds (~1-3 s a bench) and vector generation (~0.3
s per 1e5 vectors, 3-4 s for the PI and the top) overlap the simulations.
"""

from __future__ import annotations

import itertools
import json
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from queue import PriorityQueue

from ..fpga import BLOCKS
from . import ghdl
from .bench import STREAM_ENTITY, STREAM_PKG, bench_vhdl, pwm_bench_vhdl
from .stimulus import PwmStream, Stream, stream_vectors
from .stream import write_stream_file

#: the cocotb module (inside the simulator) with the mc_stream / mc_per_vector tests
COCOTB_MODULE = "firmware_model.verify.harness"
#: default vectors per block (CI)
DEFAULT_VECTORS = 100_000
#: what a row of each block counts
UNITS = {"mc_current_loop": "periods", "mc_pwm": "cycles"}


def _model(block: str):
    return PwmStream() if block == "mc_pwm" else BLOCKS[block]()


def write_bench(block: str) -> Path:
    """``tb_<block>.vhd`` (:func:`bench_vhdl`, :func:`pwm_bench_vhdl`) in
    ``<build root>/benches``; rewritten only when it changes."""
    path = ghdl.build_root() / "benches" / f"tb_{block}.vhd"
    model = _model(block)
    text = pwm_bench_vhdl(model) if block == "mc_pwm" else bench_vhdl(model)
    if not path.is_file() or path.read_text() != text:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{threading.get_ident()}")
        tmp.write_text(text)
        tmp.replace(path)  # atomic: builds of several benches run at once
    return path


def build_bench(block: str, backend: str | None = None) -> ghdl.Build:
    """tb_<block> analysed and elaborated (compile order, the stream package
    and entity, the generated bench)."""
    return ghdl.build(f"tb_{block}", [STREAM_PKG, STREAM_ENTITY, write_bench(block)], backend=backend)


def stream_run_kwargs(model, name: str, path: Path, count: int, errors: int = 0, generics: dict | None = None) -> dict:
    """Keyword arguments of ``ghdl.run`` for one streaming simulation."""
    if generics is None:
        generics = model.vhdl_generics() if hasattr(model, "vhdl_generics") else {}
    return dict(
        name=name,
        parameters={"vector_file_g": str(path), "latency_g": model.LATENCY, **generics},
        extra_env={"HILKIT_EXPECTED_VECTORS": str(count), "HILKIT_EXPECTED_ERRORS": str(errors)},
        testcase="mc_stream",
    )


def _clocks(st: Stream) -> int:
    return len(st.valid) + int(st.wait.sum()) + int(st.reset.sum())


def _estimate_clocks(model, n: int) -> int:
    """Simulated clocks of about ``n`` vectors (the scheduling order)."""
    return n * (model.II + (model.II > 1)) + n // 16


@dataclass
class _Job:
    block: str
    cost: int  # clocks: the longest simulations start first
    path: Path
    count: int
    kwargs: dict
    bench: object = None


class _BlockRun:
    """What one block's check collected (its build, vectors, simulations)."""

    def __init__(self, block: str, n: int) -> None:
        self.block, self.n = block, n
        self.model = _model(block)
        self.bench: ghdl.Build | None = None
        self.build_s = self.gen_s = 0.0
        self.jobs: list[_Job] = []
        self.results: list = []
        self.clocks = 0
        self.t_first = self.t_last = None

    def prepare(self, seed: int, backend: str | None, shards: int, tag: str) -> None:
        """Build the bench, make the vectors (the model only), write the shard files."""
        t0 = time.perf_counter()
        self.bench = build_bench(self.block, backend)
        self.build_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        if self.block == "mc_pwm":
            parts = self.model.streams(self.n, seed)
        else:
            parts = [(None, st) for st in stream_vectors(self.model, self.n, seed, shards)]
        for j, (generics, st) in enumerate(parts):
            name = f"{tag}-shard{j}"
            path = self.bench.build_dir / name / "vectors.txt"
            count = write_stream_file(path, self.model, st)
            clocks = _clocks(st)
            self.clocks += clocks
            self.jobs.append(
                _Job(
                    self.block,
                    clocks,
                    path,
                    count,
                    stream_run_kwargs(self.model, name, path, count, generics=generics),
                    self.bench,
                )
            )
        self.gen_s = time.perf_counter() - t0

    def result(self, keep_files: bool) -> dict:
        mismatches, checked, errors = 0, 0, []
        total = sum(j.count for j in self.jobs)
        for r in self.results:
            counters = r.test_dir / "mc_stream.json"
            if counters.is_file():
                c = json.loads(counters.read_text())
                mismatches += c["errors"]
                checked += c["checked"]
            else:
                mismatches = mismatches or -1
            if not r.ok:
                errors.append(
                    f"{r.name}: {r.error or ''} tests={r.num_tests} failed={r.num_failed} (log {r.log})\n{r.log_tail()}"
                )
        if len(self.results) != len(self.jobs):
            errors.append(f"{len(self.jobs) - len(self.results)} simulations did not run")
        ok = not errors and mismatches == 0 and checked == total
        if ok and not keep_files:
            for j in self.jobs:
                j.path.unlink(missing_ok=True)
        sim_s = sum(r.seconds for r in self.results)
        return {
            "block": self.block,
            "unit": UNITS.get(self.block, "vectors"),
            "vectors": total,
            "checked": checked,
            "mismatches": mismatches,
            "ok": ok,
            "backend": self.bench.backend if self.bench else None,
            "shards": len(self.jobs),
            "latency": self.model.LATENCY,
            "clocks": self.clocks,
            "build_s": round(self.build_s, 3),
            "gen_s": round(self.gen_s, 3),
            "sim_s": round(sim_s, 3),
            "sim_wall_s": round(self.t_last - self.t_first, 3) if self.t_first is not None else 0.0,
            "vectors_per_s": round(total / sim_s) if sim_s > 0 else None,
            "errors": errors,
        }


def run_blocks(
    plan: list[tuple[str, int]],
    seed: int = 0,
    backend: str | None = None,
    shards: int | None = None,
    keep_files: bool = False,
    tag: str = "bulk",
    workers: int | None = None,
) -> tuple[list[dict], float]:
    """The checks of ``plan`` ((block, vectors) pairs) over one job queue;
    returns (one result dict per block, in plan order; wall seconds).

    One thread builds each bench and writes its vector files while
    ``workers`` (default ``ghdl.jobs()``, the cores) simulations run: the
    simulations of all blocks share one queue, the longest (in clocks)
    first, so a long block does not leave a core idle at its end and the
    builds and vector generation overlap the simulations.  The first block
    prepared is the cheapest, so the cores start at once."""
    workers = workers or ghdl.jobs()
    shards = shards or workers
    runs = {b: _BlockRun(b, n) for b, n in plan}
    order = sorted(runs, key=lambda b: -_estimate_clocks(runs[b].model, runs[b].n))
    order = order[-1:] + order[:-1]
    queue: PriorityQueue = PriorityQueue()
    seq = itertools.count()
    failure: list[BaseException] = []
    lock = threading.Lock()

    def produce():
        try:
            for b in order:
                runs[b].prepare(seed, backend, shards, tag)
                for j in runs[b].jobs:
                    queue.put((-j.cost, next(seq), j))
        except BaseException as e:  # noqa: BLE001 -- re-raised in the caller
            failure.append(e)
        finally:
            for _ in range(workers):
                queue.put((float("inf"), next(seq), None))  # after every job

    def work():
        while True:
            _, _, job = queue.get()
            if job is None:
                return
            # counters of an earlier run in this directory must not count for this one
            (job.bench.build_dir / job.kwargs["name"] / "mc_stream.json").unlink(missing_ok=True)
            t = time.perf_counter()
            res = ghdl.run(job.bench, COCOTB_MODULE, **job.kwargs)
            with lock:
                br = runs[job.block]
                br.results.append(res)
                br.t_first = t if br.t_first is None else min(br.t_first, t)
                br.t_last = max(br.t_last or 0.0, time.perf_counter())

    t0 = time.perf_counter()
    # daemons: Ctrl-C ends the run (the simulators get the SIGINT of the terminal too)
    threads = [threading.Thread(target=produce, daemon=True)] + [
        threading.Thread(target=work, daemon=True) for _ in range(workers)
    ]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    wall = time.perf_counter() - t0
    if failure:
        raise failure[0]
    return [runs[b].result(keep_files) for b, _ in plan], wall


def run_stream(
    block: str,
    vectors: int = DEFAULT_VECTORS,
    seed: int = 0,
    backend: str | None = None,
    shards: int | None = None,
    keep_files: bool = False,
    tag: str = "bulk",
) -> dict:
    """One block's bulk check; returns its result dict (see :func:`.vhdl.verify_vhdl`)."""
    (res,), _ = run_blocks([(block, vectors)], seed, backend, shards, keep_files, tag)
    return res
