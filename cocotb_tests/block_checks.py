"""pytest helpers shared by ``test_mc_<block>.py`` (one FPGA block each).

Every block gets the same four GHDL checks, so they live here:

* :func:`bulk` -- the file-streaming check of ``HILKIT_VECTORS`` vectors
  (default 100 000; corners + random over the full input ranges, random
  bubbles of ``in_valid``), sharded over the cores
  (:func:`firmware_model.verify.vhdl.run_stream`): zero mismatches, and every
  output exactly ``LATENCY`` cycles after its input;
* :func:`per_vector` -- cocotb drives the entity itself one vector per
  clock (``firmware_model/verify/harness.py:mc_per_vector``): latency, one result
  per clock back to back, the valid strobe, held outputs, values;
* :func:`bench_can_fail` -- expected codes off by one lsb, a wrong stated
  latency and a truncated file are each caught by the streaming bench;
* :func:`synthesises` -- ``ghdl --synth`` of the entity.
"""

from __future__ import annotations

import os
import re
import subprocess

import numpy as np

from firmware_model.fpga import BLOCKS
from firmware_model.verify import ghdl, vhdl

#: the vectors per block of the bulk check when HILKIT_VECTORS is unset
DEFAULT_VECTORS = vhdl.DEFAULT_VECTORS


def package_latency() -> int:
    """``mc_current_loop_latency_c`` of the generated package."""
    text = (ghdl.FPGA_DIR / "mc_params_pkg.vhd").read_text()
    return int(re.search(r"mc_current_loop_latency_c\s*:\s*natural\s*:=\s*(\d+)", text)[1])


def n_vectors() -> int:
    return int(float(os.environ.get("HILKIT_VECTORS", DEFAULT_VECTORS)))


def _generics(model) -> dict:
    return model.vhdl_generics() if hasattr(model, "vhdl_generics") else {}


def bulk(block: str) -> dict:
    res = vhdl.run_stream(block, n_vectors())
    print(
        f"\n{block}: {res['vectors']} vectors on {res['backend']}, {res['shards']} sims: "
        f"{res['mismatches']} mismatches, gen {res['gen_s']:.1f} s, sim {res['sim_s']:.1f} s "
        f"({res['vectors_per_s']:,} vectors/s)"
    )
    assert res["ok"], "\n".join(res["errors"]) or res
    assert res["mismatches"] == 0 and res["checked"] == res["vectors"] >= min(n_vectors(), 1)
    return res


def per_vector(block: str) -> None:
    model = BLOCKS[block]()
    b = ghdl.build(block, [])
    r = ghdl.run(
        b,
        vhdl.COCOTB_MODULE,
        "per-vector",
        parameters=_generics(model),
        extra_env={"HILKIT_BLOCK": block},
        testcase="mc_per_vector",
    )
    ghdl.check([r])
    print("\n" + "\n".join(s for s in r.log.read_text(errors="replace").splitlines() if "latency:" in s))


def bench_can_fail(block: str) -> None:
    """The bench reports what is wrong: off-by-one expected codes (each once),
    a wrong latency (every vector), a truncated file (one error); for a
    stateful block also a state that leaks across a reset (the expected
    codes of the next sequences computed without the reset: at least one
    error) -- so the bench checks every step, not only the first."""
    model = BLOCKS[block]()
    bench = vhdl.build_bench(block)
    (st,) = vhdl.stream_vectors(model, 6000 if model.STATEFUL else 3000, seed=5, shards=1)
    rng = np.random.default_rng(3)
    rows = np.flatnonzero(st.valid == 1)
    hit = rng.choice(rows, 7, replace=False)
    port, _ = model.OUTPUTS[-1]
    f = model.out_fmts()[port]
    bad = {k: v.copy() for k, v in st.expected.items()}
    bad[port][hit] = np.where(bad[port][hit] < f.max_code, bad[port][hit] + 1, bad[port][hit] - 1)
    cases = [
        ("mutated", bad, True, model.LATENCY, len(hit)),
        ("latency", st.expected, True, model.LATENCY + 1, None),
        ("truncated", st.expected, False, model.LATENCY, 1),
    ]
    if model.STATEFUL:
        # the model run over the whole stream as one sequence: the state of
        # each sequence carried into the next, as if rst were ignored
        leak = model.run(st.valid_inputs())
        e = {k: v.copy() for k, v in st.expected.items()}
        for k in e:
            e[k][st.valid == 1] = leak[k]
        n_diff = int(np.sum(np.any([leak[k] != st.valid_expected()[k] for k in leak], axis=0)))
        assert n_diff > 0, "stimulus too weak: a leaking state would not be noticed"
        cases.append(("no-reset", e, True, model.LATENCY, -n_diff))
    runs, paths = [], []
    for name, e, end, lat, want in cases:
        path = bench.build_dir / name / "vectors.txt"
        mutated = vhdl.Stream(st.valid, st.inputs, e, st.reset, st.wait)
        count = vhdl.write_stream_file(path, model, mutated, end=end)
        errors = count if want is None else abs(want)
        kw = vhdl.stream_run_kwargs(model, name, path, count, errors=errors)
        kw["parameters"]["latency_g"] = lat
        runs.append(kw)
        paths.append(path)
    ghdl.check(ghdl.run_many(bench, vhdl.COCOTB_MODULE, runs))
    for p in paths:
        p.unlink()


def synthesises(block: str, tmp_path) -> None:
    _, binary = ghdl.choose_backend()
    sources = [str(p) for p in ghdl.compile_order()]
    proc = subprocess.run(
        [binary, "--synth", "--std=08", f"--workdir={tmp_path}", *sources, "-e", block],
        cwd=tmp_path,
        text=True,
        capture_output=True,
    )
    assert proc.returncode == 0, f"ghdl --synth {block} failed:\n{proc.stderr[-4000:]}"
    assert f"entity {block}" in proc.stdout
