"""Bulk checks of the VHDL blocks against their models in GHDL (``hilkit verify vhdl``).

For a block, :func:`stream_vectors` makes the stimulus (the model's corners,
then random codes over every input's full range, with random bubbles of
``in_valid = '0'``) and the model -- only the model -- the expected codes;
:func:`write_stream_file` writes them one row per clock
(``cocotb_tests/tb_mc_stream_pkg.vhd`` documents the format), sharded over
the cores; ``cocotb_tests/tb_mc_<block>.vhd`` streams each file through the
entity in GHDL, checks every output and its latency, and cocotb
(``cocotb_tests/mc_stream.py``) waits for ``done`` and records the counters.

Needs a source checkout (``fpga_vhdl/``, ``cocotb_tests/``) and GHDL; the
runner and its environment variables (``HILKIT_GHDL_BACKEND``,
``HILKIT_SIM_JOBS``, ``HILKIT_WAVES``) are those of ``cocotb_tests/ghdl.py``.
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import numpy as np

from . import BLOCKS
from ._block import FpgaBlock, default_params

REPO_ROOT = Path(__file__).resolve().parents[2]
#: the cocotb module (inside the simulator) with the mc_stream / mc_per_vector tests
COCOTB_MODULE = "cocotb_tests.mc_stream"
#: bench-only VHDL shared by the streaming benches
STREAM_PKG = REPO_ROOT / "cocotb_tests" / "tb_mc_stream_pkg.vhd"
#: default vectors per block (CI)
DEFAULT_VECTORS = 100_000
#: fraction of rows with in_valid = '0' in the streams (exercises the valid strobe)
BUBBLE_RATE = 1 / 16


def ghdl_runner():
    """``cocotb_tests/ghdl.py`` of the checkout (and the checkout on sys.path,
    so the simulator's cocotb can import :data:`COCOTB_MODULE`)."""
    if not (REPO_ROOT / "cocotb_tests" / "ghdl.py").is_file() or not (REPO_ROOT / "fpga_vhdl").is_dir():
        raise RuntimeError(f"verify vhdl needs a hilkit source checkout with fpga_vhdl/ and cocotb_tests/ "
                           f"(looked in {REPO_ROOT})")
    if str(REPO_ROOT) not in sys.path:
        sys.path.insert(0, str(REPO_ROOT))
    from cocotb_tests import ghdl

    return ghdl


def check_package_current(params=None) -> None:
    """Refuse to compare against a ``mc_params_pkg.vhd`` generated from another spec."""
    params = params or default_params()
    pkg = (REPO_ROOT / "fpga_vhdl" / "mc_params_pkg.vhd").read_text()
    m = re.search(r'mc_params_spec_hash32_c\s*:\s*std_logic_vector\(31 downto 0\)\s*:=\s*x"([0-9a-f]{8})"', pkg)
    if not m or int(m[1], 16) != params.spec_hash32:
        raise RuntimeError("fpga_vhdl/mc_params_pkg.vhd is not generated from this spec "
                           f"(package hash {m[1] if m else '?'}, spec {params.spec_hash32:08x}): run `hilkit gen`")


# --- vectors ---------------------------------------------------------------------------


def bubbles(n: int, rng: np.random.Generator, rate: float = BUBBLE_RATE) -> np.ndarray:
    """in_valid per row for ``n`` valid vectors: ones, with a zero before a
    vector at ``rate`` (the first 64 back to back)."""
    gaps = rng.random(n) < rate
    gaps[:64] = False
    valid = np.ones(n + int(gaps.sum()), dtype=np.int64)
    valid[np.flatnonzero(gaps) + np.arange(int(gaps.sum()))] = 0
    return valid


def stream_vectors(model: FpgaBlock, n: int, seed: int = 0, shards: int = 1):
    """``shards`` independent streams covering ``max(n, corners)`` vectors:
    a list of (valid, inputs per row, expected per row).  A stateful block
    starts every stream from reset (the bench resets before each)."""
    stim = model.stimulus(n, seed)
    total = len(next(iter(stim.values())))
    out = []
    for j in range(shards):
        lo, hi = j * total // shards, (j + 1) * total // shards
        part = {k: v[lo:hi] for k, v in stim.items()}
        exp = model.run(part)
        rng = np.random.default_rng([seed, j, 0xB0B])
        valid = bubbles(hi - lo, rng)
        rows = len(valid)
        idx = np.cumsum(valid) - 1  # vector of each valid row
        ins, exps = {}, {}
        junk = model.random_inputs(rng, rows)
        for k in part:
            ins[k] = np.where(valid == 1, part[k][np.clip(idx, 0, None)] if hi > lo else 0, junk[k])
        for k in exp:
            exps[k] = np.where(valid == 1, exp[k][np.clip(idx, 0, None)] if hi > lo else 0, 0)
        out.append((valid, ins, exps))
    return out


def write_stream_file(path: Path, model: FpgaBlock, valid, inputs, expected, end: bool = True) -> int:
    """Rows ``v inputs... expected...`` (decimal codes) and the end line;
    returns the number of valid rows."""
    cols = [valid] + [inputs[p] for p, _ in model.INPUTS] + [expected[p] for p, _ in model.OUTPUTS]
    mat = np.stack([np.asarray(c, dtype=np.int64) for c in cols], axis=1)
    count = int(np.sum(valid))
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        names = " ".join(["v"] + [p for p, _ in model.INPUTS] + [p for p, _ in model.OUTPUTS])
        fh.write(f"# {type(model).__name__} vectors from firmware_model.fpga: {names}\n")
        np.savetxt(fh, mat, fmt="%d")
        if end:
            fh.write(f"E {count}\n")
    return count


# --- running --------------------------------------------------------------------------------


def build_bench(block: str, backend: str | None = None):
    """tb_<block> analysed and elaborated (compile order + the stream package + the bench)."""
    ghdl = ghdl_runner()
    return ghdl.build(f"tb_{block}", [STREAM_PKG, ghdl.BENCH_DIR / f"tb_{block}.vhd"], backend=backend)


def stream_run_kwargs(model: FpgaBlock, name: str, path: Path, count: int, errors: int = 0) -> dict:
    """Keyword arguments of ``ghdl.run`` for one streaming simulation."""
    generics = model.vhdl_generics() if hasattr(model, "vhdl_generics") else {}
    return dict(
        name=name,
        parameters={"vector_file_g": str(path), "latency_g": model.LATENCY, **generics},
        extra_env={"HILKIT_EXPECTED_VECTORS": str(count), "HILKIT_EXPECTED_ERRORS": str(errors)},
        testcase="mc_stream",
    )


def run_stream(block: str, vectors: int = DEFAULT_VECTORS, seed: int = 0, backend: str | None = None,
               shards: int | None = None, keep_files: bool = False, tag: str = "bulk") -> dict:
    """One block's bulk check; returns its result dict (see :func:`verify_vhdl`)."""
    ghdl = ghdl_runner()
    model = BLOCKS[block]()
    bench = build_bench(block, backend)
    shards = shards or ghdl.jobs()
    t0 = time.perf_counter()
    streams = stream_vectors(model, vectors, seed, shards)
    runs, paths, total = [], [], 0
    for j, (valid, ins, exp) in enumerate(streams):
        name = f"{tag}-shard{j}"
        path = bench.build_dir / name / "vectors.txt"
        count = write_stream_file(path, model, valid, ins, exp)
        total += count
        runs.append(stream_run_kwargs(model, name, path, count))
        paths.append(path)
    gen_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    results = ghdl.run_many(bench, COCOTB_MODULE, runs)
    sim_s = time.perf_counter() - t1
    mismatches, checked, errors = 0, 0, []
    for r in results:
        counters = r.test_dir / "mc_stream.json"
        if counters.is_file():
            c = json.loads(counters.read_text())
            mismatches += c["errors"]
            checked += c["checked"]
        else:
            mismatches = mismatches or -1
        if not r.ok:
            errors.append(f"{r.name}: {r.error or ''} tests={r.num_tests} failed={r.num_failed} (log {r.log})\n"
                          f"{r.log_tail()}")
    ok = not errors and mismatches == 0 and checked == total
    if ok and not keep_files:
        for p in paths:
            p.unlink(missing_ok=True)
    return {
        "block": block,
        "vectors": total,
        "checked": checked,
        "mismatches": mismatches,
        "ok": ok,
        "backend": bench.backend,
        "shards": len(runs),
        "latency": model.LATENCY,
        "gen_s": round(gen_s, 3),
        "sim_s": round(sim_s, 3),
        "vectors_per_s": round(total / sim_s) if sim_s > 0 else None,
        "errors": errors,
    }


def verify_vhdl(block: str | None = None, vectors: int = DEFAULT_VECTORS, seed: int = 0,
                backend: str | None = None) -> list[dict]:
    """Bulk-check one block (``"mc_park"``) or all (``None``) in GHDL.

    Returns one dict per block: ``block``, ``vectors`` (streamed), ``checked``
    (outputs the bench compared), ``mismatches`` (0 when VHDL == model; -1
    when a simulation gave no counters), ``ok``, ``backend``, ``shards``,
    ``latency`` (cycles, checked for every vector), ``gen_s`` (vector
    generation + files), ``sim_s`` (wall time of the simulations),
    ``vectors_per_s``, ``errors`` (log tails of failed simulations).
    """
    check_package_current()
    names = list(BLOCKS) if block is None else [block]
    for n in names:
        if n not in BLOCKS:
            raise KeyError(f"unknown FPGA block {n!r} (known: {', '.join(BLOCKS)})")
    return [run_stream(n, vectors, seed, backend) for n in names]
