"""The compiled engine (firmware_model.compiled) == the numpy models, block by block.

Each block's step is traced from its own code and compiled with numba; here both run the
same stimulus from the same state and every output and every state word is compared with
``==``.  ``$HILKIT_ENGINE_VECTORS`` vectors per block (default 100000; the full check:
``HILKIT_ENGINE_VECTORS=1000000 pytest tests/test_compiled.py``): DSP blocks one step from
random valid states (the C check's stimulus) plus stateful sequences that run into the
limits and out; FPGA blocks corners, rounding ties and uniform codes, stateful ones in
sequences from reset.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware_model import mc_fix
from firmware_model.compiled import TraceError, compile_block, trace_block
from firmware_model.compiled.kernel import CompiledBlock, get
from firmware_model.dsp import BLOCKS as DSP
from firmware_model.dsp._common import words_to_state
from firmware_model.fpga import BLOCKS as FPGA
from firmware_model.verify.c import random_inputs, random_state, sequences

N = int(os.environ.get("HILKIT_ENGINE_VECTORS", "100000"))


def _same_state(m, c, sa, sb) -> int:
    return sum(
        int(np.sum(np.asarray(get(sa, leaf.path)) != np.asarray(get(sb, leaf.path)))) for leaf in c.kernel.layout
    )


def _diff(ra, rb) -> int:
    assert len(ra) == len(rb)
    return sum(int(np.sum(np.asarray(a) != np.asarray(b))) for a, b in zip(ra, rb))


@pytest.mark.parametrize("name", list(DSP))
def test_dsp_block_compiled_equals_model_from_random_states(name):
    m = DSP[name]()
    c = compile_block(m)
    rng = np.random.default_rng([11, len(name)])
    ins = random_inputs(m, rng, N)
    n = ins.shape[2]
    assert n >= N
    words = random_state(m, rng, n)
    sa = None if words is None else words_to_state(m.reset(1), words)
    sb = None if words is None else words_to_state(m.reset(1), words)
    args = [ins[k, 0] for k in range(ins.shape[0])]
    assert _diff(m.step(sa, *args), c.step(sb, *args)) == 0
    if m.STATEFUL:
        assert _same_state(m, c, sa, sb) == 0


@pytest.mark.parametrize("name", [n for n, cls in DSP.items() if cls.STATEFUL])
def test_dsp_block_compiled_equals_model_in_sequences(name):
    m = DSP[name]()
    c = compile_block(m)
    rng = np.random.default_rng([12, len(name)])
    batch = 100
    seq = sequences(m, rng, max(N // batch, 200), batch)
    sa, sb = m.reset(batch), c.reset(batch)
    bad = 0
    for t in range(seq.shape[1]):
        args = [seq[k, t] for k in range(seq.shape[0])]
        bad += _diff(m.step(sa, *args), c.step(sb, *args)) + _same_state(m, c, sa, sb)
    assert bad == 0


@pytest.mark.parametrize("name", list(FPGA))
def test_fpga_block_compiled_equals_model(name):
    m = FPGA[name]()
    c = compile_block(m)
    if not m.STATEFUL:
        ins = m.stimulus(N, seed=3)
        assert len(next(iter(ins.values()))) >= N
        args = [ins[p] for p, _ in m.INPUTS]
        assert _diff(m(*args), c(*args)) == 0
        return
    seq = m.sequences(N, seed=3)
    n_seq, steps = next(iter(seq.values())).shape
    assert n_seq * steps >= N
    assert _sequence_mismatches(m, c, seq) == 0


def _sequence_mismatches(m, c, seq: dict) -> int:
    """Outputs and state words that differ between the model ``m`` and its compiled ``c`` stepped
    through the input sequences ``seq`` ({port: (sequences, steps)})."""
    n_seq, steps = next(iter(seq.values())).shape
    sa, sb = m.reset(n_seq), c.reset(n_seq)
    bad = 0
    for t in range(steps):
        args = [seq[p][:, t] for p, _ in m.INPUTS]
        bad += _diff(m.step(sa, *args), c.step(sb, *args)) + _same_state(m, c, sa, sb)
    return bad


def test_a_wide_format_shifts_by_64_or_more_as_numpy_does(tmp_path):
    """v_pi_sum at the 63-bit budget: mc_current_pi's rounding then shifts by 64 and more, which
    numpy defines (the sign, or 0) and LLVM's shift does not; the compiled block equals the
    model (before the fix it returned 0 where the model saturated)."""
    from firmware_model.spec.params import derive
    from firmware_model.spec.schema import default_spec_path, load

    text = default_spec_path().read_text(encoding="utf-8")
    old = "v_pi_sum       = { sif = [1, 19, 28]"
    assert old in text
    spec = tmp_path / "wide.toml"
    spec.write_text(text.replace(old, "v_pi_sum       = { sif = [1, 34, 28]"), encoding="utf-8")
    m = FPGA["mc_current_pi"](derive(load(spec)))
    c = compile_block(m)
    assert any(">> 63" in ln for ln in c.kernel.source.splitlines())  # the clamped shift is in it
    assert _sequence_mismatches(m, c, m.sequences(20000, seed=3)) == 0


def test_a_changed_rounding_in_one_compiled_primitive_is_caught(monkeypatch):
    """The kernel of mc_eso traced with its first HALF_UP rounding turned into FLOOR (a
    mutant of one primitive call): the equality check above must see it."""
    m = DSP["mc_eso"]()
    real, calls = mc_fix.round_shift_code, []

    def mutant(x, sh, rnd, fast_half):
        calls.append(rnd)
        if len(calls) == 1 and rnd == mc_fix.Rnd.HALF_UP:
            rnd = mc_fix.Rnd.FLOOR
        return real(x, sh, rnd, fast_half)

    monkeypatch.setattr(mc_fix, "round_shift_code", mutant)
    kernel = trace_block(m)
    monkeypatch.setattr(mc_fix, "round_shift_code", real)
    assert calls and calls[0] == mc_fix.Rnd.HALF_UP
    c = CompiledBlock(m, kernel)
    rng = np.random.default_rng(5)
    ins = random_inputs(m, rng, 10000)
    words = random_state(m, rng, ins.shape[2])
    sa, sb = words_to_state(m.reset(1), words), words_to_state(m.reset(1), words)
    m.step(sa, *ins[:, 0])
    c.step(sb, *ins[:, 0])
    assert _same_state(m, c, sa, sb) > 0


def test_python_control_flow_on_a_traced_value_is_refused():
    class Branchy(FPGA["mc_clarke"]):
        def step(self, state, i_a, i_b):
            if i_a > 0:  # data-dependent Python: nothing a kernel could record
                return i_a, i_b
            return i_b, i_a

    with pytest.raises(TraceError, match="control flow"):
        trace_block(Branchy())


def test_a_compiled_block_keeps_the_protocol():
    m = FPGA["mc_current_loop"]()
    c = compile_block(m)
    assert (c.name, c.INPUTS, c.OUTPUTS, c.STATEFUL, c.LATENCY) == (m.name, m.INPUTS, m.OUTPUTS, m.STATEFUL, m.LATENCY)
    with pytest.raises(TypeError, match="stateful"):
        c(*(np.zeros(1, np.int64) for _ in c.INPUTS))
    st = c.reset(4)
    with pytest.raises(TypeError, match="inputs"):
        c.step(st, np.zeros(4, np.int64))


PAPER_RUNS = [(s, c) for s in ("step", "load", "noise") for c in ("rcsmc", "csmc", "pi")]


@pytest.fixture(scope="module")
def paper_spec():
    from firmware_model.build import accept
    from firmware_model.spec import schema

    sp = schema.load()
    return sp, accept(sp)


@pytest.mark.parametrize("scenario_name,controller", PAPER_RUNS)
def test_the_paper_runs_in_fixed_mode_are_identical_on_both_engines(paper_spec, scenario_name, controller):
    from firmware_model.sim import modes, scenario

    sp, p = paper_spec
    sc = scenario.load(scenario_name)
    a = modes.run(sp, sc, controller, mode="fixed", params=p, engine="numpy")
    b = modes.run(sp, sc, controller, mode="fixed", params=p, engine="compiled")
    assert (a.meta["engine"], b.meta["engine"]) == ("numpy", "compiled")
    assert sorted(a.signals) == sorted(b.signals) and len(a.signals) > 60
    assert [k for k in a.signals if not np.array_equal(a[k], b[k], equal_nan=True)] == []


def _same_traces(a, b) -> list[str]:
    """The signals that differ between two traces (values or dtype), or a name set that does."""
    if list(a.signals) != list(b.signals):
        return ["<signal names or order>"]
    return [k for k in a.signals if a[k].dtype != b[k].dtype or not np.array_equal(a[k], b[k], equal_nan=True)]


def test_a_position_move_in_fixed_mode_is_identical_on_both_engines(paper_spec):
    """The position loop (mc_pos_pi every other velocity period, the streamed reference) in the
    compiled closed loop: 0.1 s of the trajectory scenario, every signal."""
    import dataclasses

    from firmware_model.sim import modes, scenario

    sp, p = paper_spec
    sc = dataclasses.replace(scenario.load("trajectory"), duration_s=0.1)
    a = modes.run(sp, sc, "rcsmc", mode="fixed", params=p, engine="numpy")
    b = modes.run(sp, sc, "rcsmc", mode="fixed", params=p, engine="compiled")
    assert np.ptp(a["dsp.omega_ref"]) > 0 and np.ptp(a["theta"]) > 1.0  # it moves
    assert _same_traces(a, b) == []


def test_a_monte_carlo_batch_in_fixed_mode_is_identical_on_both_engines(paper_spec):
    """Drives 2..4 of a Monte Carlo (J and Rs spread, feedback noise): each drive its own plant
    and noise column in the compiled loop, as in the numpy one."""
    import dataclasses

    from firmware_model.sim import modes, scenario

    sp, p = paper_spec
    sc = dataclasses.replace(scenario.load("noise"), duration_s=0.02, j_spread=0.3, rs_spread=0.2)
    a = modes.run(sp, sc, "csmc", mode="fixed", params=p, engine="numpy", batch=3, first=2)
    b = modes.run(sp, sc, "csmc", mode="fixed", params=p, engine="compiled", batch=3, first=2)
    assert a["omega"].shape[1] == 3 and not np.array_equal(a["omega"][:, 0], a["omega"][:, 1])
    assert _same_traces(a, b) == []


#: a subset a caller may ask for: SI signals of one record (w_ref), of several (t_e, e), of
#: the voltages (v_q_applied), of the controller's state (s1), codes of the FPGA and the DSP
SOME = ("w_ref", "t_e", "e", "v_q_applied", "s1", "fpga.enc.primed", "dsp.eso.z2")


@pytest.mark.parametrize(
    "mode,engine",
    [("fixed", "numpy"), ("fixed", "compiled"), pytest.param("sil", "compiled", marks=pytest.mark.gcc)],
)
def test_a_trace_of_some_signals_equals_those_of_the_whole_trace(paper_spec, mode, engine):
    """modes.run(..., signals=): the trace holds those signals only, in the whole trace's order,
    each equal (values and dtype) to the whole trace's; the compiled loop recorded only the
    records they read, and the whole trace is the numpy engine's."""
    import dataclasses

    from firmware_model.sim import modes, scenario
    from firmware_model.sim.compiled_loop import CompiledLoop

    sp, p = paper_spec
    sc = dataclasses.replace(scenario.load("load"), duration_s=0.01, j_spread=0.3)
    whole = modes.run(sp, sc, "rcsmc", mode=mode, params=p, engine="numpy", batch=2)
    rows = []
    run = CompiledLoop.run

    def counting(self, *a):
        out = run(self, *a)
        rows.append(sorted(out))
        return out

    mp = pytest.MonkeyPatch()
    mp.setattr(CompiledLoop, "run", counting)
    try:
        part = modes.run(sp, sc, "rcsmc", mode=mode, params=p, engine=engine, batch=2, signals=SOME)
    finally:
        mp.undo()
    assert list(part.signals) == [k for k in whole.signals if k in SOME]
    assert [k for k in SOME if part[k].dtype != whole[k].dtype or not np.array_equal(part[k], whole[k])] == []
    if engine == "compiled":  # what the formulas read, and the codes asked for: no other row
        assert rows == [
            sorted(["dsp.omega_ref", "dsp.omega", "dsp.rcsmc.s1", "dsp.eso.z2", "fpga.enc.primed"]
                   + ["x.i_d", "x.i_q", "x.theta", "v_alpha", "v_beta"])
        ]  # fmt: skip


@pytest.mark.parametrize("signals", [("omega", "nope"), ("sigma",), (), "omega"])
def test_unknown_signals_are_refused_before_anything_runs(paper_spec, signals):
    from firmware_model.sim import modes, scenario

    sp, p = paper_spec
    with pytest.raises(ValueError, match="^signals: "):
        modes.run(sp, scenario.load("load"), "pi", mode="fixed", params=p, signals=signals)


def test_the_loop_kernel_is_recompiled_when_the_plant_changes(paper_spec):
    """numba's disk cache watches only the kernel's own file: the loop's source carries the
    plant module's hash, so a changed plant is a new kernel file, never a stale machine code."""
    import hashlib
    import inspect

    from firmware_model.fpga.mc_current_loop import mc_current_loop
    from firmware_model.plant import drive
    from firmware_model.sim.compiled_loop import trace_loop
    from firmware_model.sim.firmware import DspFirmwareModel

    _, p = paper_spec
    src = trace_loop(mc_current_loop(p), DspFirmwareModel(p), 1, 2).source
    assert hashlib.sha256(inspect.getsource(drive).encode()).hexdigest() in src
    assert "sense_one(" in src and "apply_period_one(" in src


@pytest.mark.gcc
def test_sil_runs_identically_on_both_engines(paper_spec):
    from firmware_model.sim import modes, scenario

    sp, p = paper_spec
    sc = scenario.load("load")
    a = modes.run(sp, sc, "rcsmc", mode="sil", params=p, engine="numpy")
    b = modes.run(sp, sc, "rcsmc", mode="sil", params=p, engine="compiled")
    assert _same_traces(a, b) == []


@pytest.mark.gcc
@pytest.mark.parametrize("scenario_name,controller", [("trajectory", "pi"), ("noise", "csmc")])
def test_sil_batches_and_moves_identically_on_both_engines(paper_spec, scenario_name, controller):
    """The compiled loop calls the C firmware board by board (mc_fw_emu_step, _set_reference,
    _loop_state by address): a batch of three spread drives and a position move give the traces
    of the numpy engine's batched calls -- no state shared between boards."""
    import dataclasses

    from firmware_model.sim import modes, scenario

    sp, p = paper_spec
    sc = dataclasses.replace(scenario.load(scenario_name), duration_s=0.05, j_spread=0.3)
    a = modes.run(sp, sc, controller, mode="sil", params=p, engine="numpy", batch=3)
    b = modes.run(sp, sc, controller, mode="sil", params=p, engine="compiled", batch=3)
    assert not np.array_equal(a["omega"][:, 0], a["omega"][:, 2])
    assert _same_traces(a, b) == []


def test_an_unknown_engine_is_refused_before_anything_runs(tmp_path, capsys):
    from firmware_model.cli import main

    out = tmp_path / "out"
    with pytest.raises(SystemExit) as e:
        main(["sim", "load", "--mode", "fixed", "--engine", "fast", "--out", str(out)])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--engine" in err[0] and "fast" in err[0]
    assert not out.exists()


def test_a_compiled_block_refuses_to_run_under_a_range_monitor():
    """The monitor sees values inside the numpy primitives; a kernel's never pass there, so
    ranges must run on numpy (analysis.ranges does) and a compiled step says so."""
    m = DSP["mc_eso"]()
    c = compile_block(m)
    with mc_fix.RangeMonitor({"eso_z1": m.z1_fmt}) as mon:
        with pytest.raises(RuntimeError, match="range monitor"):
            c.step(c.reset(2), np.zeros(2, np.int64), np.zeros(2, np.int64), np.zeros(2, np.int64))
        m.step(m.reset(2), np.array([5, -5]), np.array([100, -100]), np.array([3, -3]))
    assert "eso_z1" in mon.stats


def test_a_changed_dependency_drops_the_stale_numba_cache(tmp_path):
    """numba keys a cached kernel on its own file only: a kernel calling a jitted function of
    another file keeps the old code when that file changes (shown: run 2).  drop_stale, called
    at import with the files the kernels depend on, removes such a cache (run 3)."""
    (tmp_path / "dep.py").write_text("from numba import njit\n\n@njit(cache=True)\ndef f():\n    return 1\n")
    (tmp_path / "loop.py").write_text(
        "import os\nfrom numba import njit\nimport dep\n"
        "from firmware_model.compiled.numba_cache import drop_stale\n\n"
        "@njit(cache=True)\ndef k():\n    return dep.f()\n\n"
        "if os.environ.get('DROP'):\n    drop_stale(k.py_func, [dep.__file__])\n"
        "print(k())\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}  # numba's in-tree cache
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), str(Path(__file__).resolve().parents[1])])

    def run(drop: bool) -> str:
        e = {**env, **({"DROP": "1"} if drop else {})}
        return subprocess.run(
            [sys.executable, str(tmp_path / "loop.py")], env=e, capture_output=True, text=True, check=True
        ).stdout.strip()

    assert run(True) == "1"
    (tmp_path / "dep.py").write_text("from numba import njit\n\n@njit(cache=True)\ndef f():\n    return 2\n")
    assert run(False) == "1"  # numba's own cache: the old dep
    assert run(True) == "2"
