"""Bulk checks of the VHDL blocks against their models in GHDL (``hilkit verify vhdl``).

For a block, :func:`stream_vectors` makes the stimulus (the model's corners,
then random codes over every input's full range, with random bubbles of
``in_valid = '0'``; for a stateful block, sequences of steps each from reset)
and the model -- only the model -- the expected codes;
:func:`write_stream_file` writes them one row per clock
(``firmware_model/verify/tb_mc_stream_pkg.vhd`` documents the format), sharded over
the cores.  The bench ``tb_mc_<block>`` is generated from the model's
``INPUTS``/``OUTPUTS`` (:func:`bench_vhdl`: the entity, the shared streaming
entity ``firmware_model/verify/tb_mc_stream.vhd`` and the port mapping,
nothing else); it streams each file through the entity in GHDL, checks every
output and its latency, and cocotb (:mod:`firmware_model.verify.harness`) waits for
``done`` and records the counters.  ``mc_pwm`` (a free-running counter, not
a valid-strobe block) is streamed the same way with a data row every clock
and all eight outputs checked in every cycle (:class:`PwmStream`,
:func:`pwm_bench_vhdl`).

:func:`run_blocks` runs the checks of several blocks over one job queue: a
thread builds the benches and writes the vector files while the cores
simulate, the longest simulations first.  Measured (perf of the standalone
benches, ``bench/bench_fpga_verify.py --profile``): the simulations are the
time, 87-91 % of it in the blocks' own processes (numeric_std arithmetic),
the bench's file reading and scoreboard 1-5 %, its port conversions 0.5-4 %,
GHDL's kernel the rest; builds (~1-3 s a bench) and vector generation (~0.3
s per 1e5 vectors, 3-4 s for the PI and the top) overlap the simulations.

The bench's integer columns hold at most 31 bits (an input of a signed
format 32) and a row at most ``tb_max_cols_c`` = 8 outputs: a block with a
wider output (``mc_encoder``'s 33-bit ``position``) or more outputs
(``mc_current_loop``'s ten) has its outputs packed into *lanes*
(:func:`out_lanes`): the two's-complement bits of all output ports
concatenated (the first port in the low bits) and cut into 31-bit unsigned
integers, the same packing on both sides (:func:`pack_outputs`,
:func:`bench_vhdl`), so a mismatch of any bit of any output is one
mismatch of the vector.  Every other block keeps one column per port.

Needs GHDL and the VHDL sources (``fpga_vhdl/``: the installed package's
copy or the checkout's, :mod:`firmware_model.verify.sources`); the runner
and its environment variables (``HILKIT_GHDL_BACKEND``, ``HILKIT_SIM_JOBS``,
``HILKIT_SIM_BUILD``, ``HILKIT_WAVES``) are those of
:mod:`firmware_model.verify.ghdl`.
"""

from __future__ import annotations

import itertools
import json
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from queue import PriorityQueue

import numpy as np

from ..fpga import BLOCKS
from ..fpga._block import FpgaBlock
from firmware_model.spec.params import default_params
from . import ghdl
from .bench import STREAM_ENTITY, STREAM_PKG, bench_vhdl, pwm_bench_vhdl  # noqa: F401
from .sources import FPGA_VHDL, require
from .stream import LANE_BITS, MAX_OUT_COLS, _check_input_widths, out_lanes, pack_outputs, write_stream_file  # noqa: F401
from .stimulus import BUBBLE_RATE, LATE_MAX, RESET_CYCLES, PwmStream, Stream, bubbles, stream_vectors  # noqa: F401

#: the cocotb module (inside the simulator) with the mc_stream / mc_per_vector tests
COCOTB_MODULE = "firmware_model.verify.harness"
#: default vectors per block (CI)
DEFAULT_VECTORS = 100_000
#: PWM periods checked of the top, mc_current_loop, unless --periods says
#: otherwise (and at most --vectors): issue 4's ">= 1e5 consecutive periods"
DEFAULT_PERIODS = 100_000


def check_package_current(params=None) -> None:
    """Refuse to compare against a ``mc_params_pkg.vhd`` generated from another spec."""
    params = params or default_params()
    pkg = (require(FPGA_VHDL, "the VHDL checks") / "mc_params_pkg.vhd").read_text()
    m = re.search(r'mc_params_spec_hash32_c\s*:\s*std_logic_vector\(31 downto 0\)\s*:=\s*x"([0-9a-f]{8})"', pkg)
    if not m or int(m[1], 16) != params.spec_hash32:
        raise RuntimeError("fpga_vhdl/mc_params_pkg.vhd is not generated from this spec "
                           f"(package hash {m[1] if m else '?'}, spec {params.spec_hash32:08x}): run `hilkit gen`")


# --- running --------------------------------------------------------------------------------

#: what a row of each block counts
UNITS = {"mc_current_loop": "periods", "mc_pwm": "cycles"}


def known_blocks() -> list[str]:
    """The blocks ``verify vhdl`` checks, in pipeline order: BLOCKS and mc_pwm."""
    return list(BLOCKS) + ["mc_pwm"]


def _model(block: str):
    return PwmStream() if block == "mc_pwm" else BLOCKS[block]()


def write_bench(block: str) -> Path:
    """``tb_<block>.vhd`` (:func:`bench_vhdl`, :func:`pwm_bench_vhdl`) in
    ``<build root>/benches``; rewritten only when it changes."""
    path = ghdl.build_root() / "benches" / f"tb_{block}.vhd"
    text = pwm_bench_vhdl(PwmStream()) if block == "mc_pwm" else bench_vhdl(BLOCKS[block]())
    if not path.is_file() or path.read_text() != text:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{threading.get_ident()}")
        tmp.write_text(text)
        tmp.replace(path)        # atomic: builds of several benches run at once
    return path


def build_bench(block: str, backend: str | None = None):
    """tb_<block> analysed and elaborated (compile order, the stream package
    and entity, the generated bench)."""
    return ghdl.build(f"tb_{block}", [STREAM_PKG, STREAM_ENTITY, write_bench(block)], backend=backend)


def stream_run_kwargs(model, name: str, path: Path, count: int, errors: int = 0,
                      generics: dict | None = None) -> dict:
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
    cost: int                 # clocks: the longest simulations start first
    path: Path
    count: int
    kwargs: dict
    bench: object = None


class _BlockRun:
    """What one block's check collected (its build, vectors, simulations)."""

    def __init__(self, block: str, n: int) -> None:
        self.block, self.n = block, n
        self.model = _model(block)
        self.bench = None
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
            self.jobs.append(_Job(self.block, clocks, path, count,
                                  stream_run_kwargs(self.model, name, path, count, generics=generics), self.bench))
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
                errors.append(f"{r.name}: {r.error or ''} tests={r.num_tests} failed={r.num_failed} "
                              f"(log {r.log})\n{r.log_tail()}")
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


def run_blocks(plan: list[tuple[str, int]], seed: int = 0, backend: str | None = None,
               shards: int | None = None, keep_files: bool = False, tag: str = "bulk",
               workers: int | None = None) -> tuple[list[dict], float]:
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
                queue.put((float("inf"), next(seq), None))   # after every job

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
    threads = [threading.Thread(target=produce, daemon=True)] + \
              [threading.Thread(target=work, daemon=True) for _ in range(workers)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    wall = time.perf_counter() - t0
    if failure:
        raise failure[0]
    return [runs[b].result(keep_files) for b, _ in plan], wall


def run_stream(block: str, vectors: int = DEFAULT_VECTORS, seed: int = 0, backend: str | None = None,
               shards: int | None = None, keep_files: bool = False, tag: str = "bulk") -> dict:
    """One block's bulk check; returns its result dict (see :func:`verify_vhdl`)."""
    (res,), _ = run_blocks([(block, vectors)], seed, backend, shards, keep_files, tag)
    return res


def verify_plan(block: str | None = None, vectors: int = DEFAULT_VECTORS,
                periods: int | None = None) -> list[tuple[str, int]]:
    """(block, vectors) per block checked: ``vectors`` each, except the top's
    PWM periods (``periods``; default the smaller of ``vectors`` and
    :data:`DEFAULT_PERIODS`)."""
    names = known_blocks() if block is None else [block]
    for n in names:
        if n not in known_blocks():
            raise KeyError(f"unknown FPGA block {n!r} (known: {', '.join(known_blocks())})")
    top = periods if periods is not None else min(vectors, DEFAULT_PERIODS)
    return [(n, top if n == "mc_current_loop" else vectors) for n in names]


def verify_vhdl(block: str | None = None, vectors: int = DEFAULT_VECTORS, seed: int = 0,
                backend: str | None = None, periods: int | None = None,
                timing: dict | None = None) -> list[dict]:
    """Bulk-check one block (``"mc_park"``) or all (``None``: BLOCKS and
    mc_pwm) in GHDL, all simulations in one queue over the cores
    (:func:`run_blocks`).

    Returns one dict per block: ``block``, ``unit`` (what ``vectors``
    counts: ``vectors``; ``periods`` for the top; ``cycles`` for mc_pwm),
    ``vectors`` (streamed), ``checked`` (outputs the bench compared),
    ``mismatches`` (0 when VHDL == model; -1 when a simulation gave no
    counters), ``ok``, ``backend``, ``shards``, ``latency`` (cycles, checked
    for every vector), ``clocks`` (simulated), ``build_s``, ``gen_s``
    (vector generation + files), ``sim_s`` (the seconds of its simulations
    summed: core-seconds, several run at once), ``sim_wall_s`` (its first
    simulation's start to its last's end), ``vectors_per_s`` (``vectors /
    sim_s``: per core), ``errors`` (log tails of failed simulations).
    ``timing``, when given, receives ``wall_s``: the whole run.
    """
    check_package_current()
    # own test directories: the per-block pytest benches use "bulk" in the same build dirs
    rows, wall = run_blocks(verify_plan(block, vectors, periods), seed, backend, tag="verify")
    if timing is not None:
        timing["wall_s"] = wall
    return rows
