"""Bulk checks of the VHDL blocks against their models in GHDL (``hilkit verify vhdl``).

For a block, :mod:`.stimulus` makes the stimulus (the model's corners,
then random codes over every input's full range, with random bubbles of
``in_valid = '0'``; for a stateful block, sequences of steps each from reset)
and the model -- only the model -- the expected codes; :mod:`.stream`
writes them one row per clock (``firmware_model/verify/tb_mc_stream_pkg.vhd``
documents the format, wide outputs packed into lanes), sharded over the
cores.  The bench ``tb_mc_<block>`` is generated from the model's
``INPUTS``/``OUTPUTS`` (:mod:`.bench`: the entity, the shared streaming
entity ``firmware_model/verify/tb_mc_stream.vhd`` and the port mapping,
nothing else); it streams each file through the entity in GHDL, checks every
output and its latency, and cocotb (:mod:`firmware_model.verify.harness`) waits for
``done`` and records the counters.  ``mc_pwm`` (a free-running counter, not
a valid-strobe block) is streamed the same way with a data row every clock
and all eight outputs checked in every cycle (:class:`~.stimulus.PwmStream`,
:func:`~.bench.pwm_bench_vhdl`).  :mod:`.jobs` runs the simulations of all
the blocks in one queue over the cores; this module is the entry point (which
blocks, how many vectors, the spec check) and keeps the names of the parts
importable from here.

Needs GHDL and the VHDL sources (``fpga_vhdl/``: the installed package's
copy or the checkout's, :mod:`firmware_model.verify.sources`); the runner
and its environment variables (``HILKIT_GHDL_BACKEND``, ``HILKIT_SIM_JOBS``,
``HILKIT_SIM_BUILD``, ``HILKIT_WAVES``) are those of
:mod:`firmware_model.verify.ghdl`.
"""

from __future__ import annotations

import re

from firmware_model.spec.params import default_params

from ..fpga import BLOCKS

# the parts' names stay importable from here: the block benches and bench/ use them
from .bench import STREAM_ENTITY, STREAM_PKG, bench_vhdl, pwm_bench_vhdl  # noqa: F401
from .jobs import (  # noqa: F401
    COCOTB_MODULE,
    DEFAULT_VECTORS,
    UNITS,
    _clocks,
    _estimate_clocks,
    _model,
    build_bench,
    run_blocks,
    run_stream,
    stream_run_kwargs,
    write_bench,
)
from .sources import FPGA_VHDL, require
from .stimulus import BUBBLE_RATE, LATE_MAX, RESET_CYCLES, PwmStream, Stream, bubbles, stream_vectors  # noqa: F401
from .stream import LANE_BITS, MAX_OUT_COLS, out_lanes, pack_outputs, write_stream_file  # noqa: F401

#: PWM periods checked of the top, mc_current_loop, unless --periods says
#: otherwise (and at most --vectors): issue 4's ">= 1e5 consecutive periods"
DEFAULT_PERIODS = 100_000


def check_package_current(params=None) -> None:
    """Refuse to compare against a ``mc_params_pkg.vhd`` generated from another spec."""
    params = params or default_params()
    pkg = (require(FPGA_VHDL, "the VHDL checks") / "mc_params_pkg.vhd").read_text()
    m = re.search(r'mc_params_spec_hash32_c\s*:\s*std_logic_vector\(31 downto 0\)\s*:=\s*x"([0-9a-f]{8})"', pkg)
    if not m or int(m[1], 16) != params.spec_hash32:
        raise RuntimeError(
            "fpga_vhdl/mc_params_pkg.vhd is not generated from this spec "
            f"(package hash {m[1] if m else '?'}, spec {params.spec_hash32:08x}): run `hilkit gen`"
        )


def known_blocks() -> list[str]:
    """The blocks ``verify vhdl`` checks, in pipeline order: BLOCKS and mc_pwm."""
    return list(BLOCKS) + ["mc_pwm"]


def verify_plan(
    block: str | None = None, vectors: int = DEFAULT_VECTORS, periods: int | None = None
) -> list[tuple[str, int]]:
    """(block, vectors) per block checked: ``vectors`` each, except the top's
    PWM periods (``periods``; default the smaller of ``vectors`` and
    :data:`DEFAULT_PERIODS`)."""
    names = known_blocks() if block is None else [block]
    for n in names:
        if n not in known_blocks():
            raise KeyError(f"unknown FPGA block {n!r} (known: {', '.join(known_blocks())})")
    top = periods if periods is not None else min(vectors, DEFAULT_PERIODS)
    return [(n, top if n == "mc_current_loop" else vectors) for n in names]


def verify_vhdl(
    block: str | None = None,
    vectors: int = DEFAULT_VECTORS,
    seed: int = 0,
    backend: str | None = None,
    periods: int | None = None,
    timing: dict | None = None,
) -> list[dict]:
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
