"""Every block model, DSP and FPGA, keeps the one protocol of firmware_model.block: named
by its C/VHDL stem, ports with formats its outputs really lie in, one kind of step result."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from firmware_model.block import Block
from firmware_model.dsp import BLOCKS as DSP_BLOCKS
from firmware_model.fpga import BLOCKS as FPGA_BLOCKS

ROOT = Path(__file__).resolve().parents[1]
ALL = {**{f"dsp/{n}": c for n, c in DSP_BLOCKS.items()}, **{f"fpga/{n}": c for n, c in FPGA_BLOCKS.items()}}


@pytest.mark.parametrize("key", list(ALL))
def test_block_is_named_by_its_stem_on_both_sides(key):
    side, name = key.split("/")
    cls = ALL[key]
    assert issubclass(cls, Block) and cls.name == cls.__name__ == name
    assert cls.__module__ == f"firmware_model.{side}.{name}"
    twin = ROOT / ("dsp_c/src" if side == "dsp" else "fpga_vhdl") / (name + (".c" if side == "dsp" else ".vhd"))
    assert twin.is_file(), twin


@pytest.mark.parametrize("key", list(ALL))
def test_step_returns_one_tuple_within_the_output_formats(key):
    m = ALL[key]()
    rng = np.random.default_rng(7)
    n = 400
    ins = {p: rng.integers(f.min_code, f.max_code, n, endpoint=True, dtype=np.int64) for p, f in m.in_fmts().items()}
    if key == "fpga/mc_current_loop":
        ins = m.random_inputs(rng, n)
    st = m.reset(n)
    assert (st is None) == (not m.STATEFUL)
    for _ in range(3):
        res = m.step(st, *(ins[p] for p, _ in m.INPUTS))
        assert isinstance(res, tuple) and len(res) == len(m.OUTPUTS)
        for (port, _), o, f in zip(m.OUTPUTS, res, m.out_fmts().values()):
            o = np.asarray(o)
            assert o.shape == (n,) and o.dtype == np.int64, port
            assert o.min() >= f.min_code and o.max() <= f.max_code, (port, f, int(o.min()), int(o.max()))
    assert (m.LATENCY is None) == key.startswith("dsp/")


@pytest.mark.parametrize("key", [k for k, c in ALL.items() if not c.STATEFUL])
def test_a_stateless_block_is_called_and_run_like_its_step(key):
    m = ALL[key]()
    rng = np.random.default_rng(8)
    ins = {p: rng.integers(f.min_code, f.max_code, 50, endpoint=True, dtype=np.int64) for p, f in m.in_fmts().items()}
    args = [ins[p] for p, _ in m.INPUTS]
    direct = m.step(None, *args)
    assert all(np.array_equal(a, b) for a, b in zip(m(*args), direct))
    assert all(np.array_equal(m.run(ins)[p], o) for (p, _), o in zip(m.OUTPUTS, direct))


@pytest.mark.parametrize("key", [k for k, c in ALL.items() if c.STATEFUL])
def test_a_stateful_block_refuses_a_stateless_call(key):
    m = ALL[key]()
    with pytest.raises(TypeError, match="stateful"):
        m(*(np.zeros(1, np.int64) for _ in m.INPUTS))
