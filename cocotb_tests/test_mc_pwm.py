"""``fpga_vhdl/mc_pwm.vhd`` against ``firmware_model.fpga.mc_pwm``, every output
in every clock cycle.

The cocotb test :func:`pwm_cycles` (run inside GHDL) only drives and records:
it reads the compare inputs per cycle from ``HILKIT_PWM_STIM`` (an .npz
written by pytest), applies them, and writes what the entity output after
each rising edge to ``pwm_out.npz``; pytest compares that with the model
(the VHDL side never holds expected values) and checks that plausible
mutations of the model (dead time off by one, compares latched a cycle
early or late, ``<`` instead of ``<=`` on the down count) would be caught.
The model alone (duty, dead time, strobe; svpwm into pwm): tests/fpga/test_mc_pwm.py.
The period is scaled down through the ``period_g`` / ``dead_g`` generics
(no temporary spec), plus one run at the spec's own period and dead time.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

try:
    import cocotb
    from cocotb.clock import Clock
    from cocotb.triggers import FallingEdge, ReadOnly, RisingEdge
except ImportError:  # pragma: no cover
    cocotb = None

from firmware_model.fpga.mc_pwm import PHASES, mc_pwm
from firmware_model.verify import ghdl

pytestmark = pytest.mark.ghdl

#: (name, period, dead, cycles per segment, segments): scaled-down periods,
#: dead time 0 / 1 / longer than some pulses, and the spec's own values
CONFIGS = (
    ("p10_d3", 10, 3, 8000, 2),
    ("p7_d20", 7, 20, 1500, 2),
    ("p1_d0", 1, 0, 300, 2),
    ("p4_d1", 4, 1, 1500, 2),
    ("spec", None, None, 21000, 1),
)


# --- inside the simulator -----------------------------------------------------------

if cocotb is not None:

    @cocotb.test()
    async def pwm_cycles(dut):
        stim = np.load(os.environ["HILKIT_PWM_STIM"])
        segs = [{p: stim[f"s{j}_{p}"].tolist() for p in PHASES} for j in range(int(stim["segments"]))]
        cocotb.start_soon(Clock(dut.clk, 10, unit="ns").start())
        outs = {k: [] for k in mc_pwm.OUTPUTS}
        sig = {k: getattr(dut, k) for k in mc_pwm.OUTPUTS}
        cmp_h = [dut.cmp_a, dut.cmp_b, dut.cmp_c]
        for seg in segs:
            await FallingEdge(dut.clk)
            dut.rst.value = 1
            for h in cmp_h:
                h.value = 0
            for _ in range(3):
                await RisingEdge(dut.clk)
            for k in range(len(seg["a"])):
                await FallingEdge(dut.clk)
                dut.rst.value = 0
                for h, p in zip(cmp_h, PHASES):
                    h.value = seg[p][k]
                await RisingEdge(dut.clk)
                await ReadOnly()
                outs["cnt"].append(dut.cnt.value.to_unsigned())
                for name in mc_pwm.OUTPUTS[1:]:
                    outs[name].append(int(sig[name].value))
        np.savez("pwm_out.npz", **{k: np.array(v, dtype=np.int64) for k, v in outs.items()})


# --- pytest -----------------------------------------------------------------------------


def _stimulus(model, cycles, segments, seed):
    rng = np.random.default_rng(seed)
    return [model.stimulus(rng, cycles) for _ in range(segments)]


class _Mutant(mc_pwm):
    """The model with ``<`` on the down count as well (duty (2c - 1)/2P)."""

    _down_le = False


def _mutants(model, segs):
    """Outputs of plausibly wrong models per segment."""
    P, D = model.period, model.dead
    muts = {"dead+1": [mc_pwm(model.params, P, D + 1).run(s) for s in segs]}
    if D > 0:
        muts["dead-1"] = [mc_pwm(model.params, P, D - 1).run(s) for s in segs]
    muts["down-lt"] = [_Mutant(model.params, P, D).run(s) for s in segs]
    shift = lambda s, d: {p: np.roll(v, d) for p, v in s.items()}
    muts["latch-early"] = [model.run(shift(s, -1)) for s in segs]
    muts["latch-late"] = [model.run(shift(s, 1)) for s in segs]
    return muts


def _concat(outs):
    return {k: np.concatenate([o[k] for o in outs]) for k in outs[0]}


@pytest.mark.slow
def test_mc_pwm_vhdl_equals_model_every_cycle():
    b = ghdl.build("mc_pwm", [])
    runs, cases = [], []
    for j, (name, period, dead, cycles, segments) in enumerate(CONFIGS):
        m = mc_pwm(period=period, dead=dead)
        segs = _stimulus(m, cycles, segments, seed=j)
        path = b.build_dir / name / "stim.npz"
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, segments=segments, **{f"s{k}_{p}": s[p] for k, s in enumerate(segs) for p in PHASES})
        runs.append(
            {
                "name": name,
                "parameters": m.vhdl_generics(),
                "testcase": "pwm_cycles",
                "extra_env": {"HILKIT_PWM_STIM": str(path)},
            }
        )
        cases.append((name, m, segs, b.build_dir / name / "pwm_out.npz"))
    res = ghdl.run_many(b, "cocotb_tests.test_mc_pwm", runs)
    ghdl.check(res)
    total = 0
    for (name, m, segs, out_path), r in zip(cases, res):
        got = dict(np.load(out_path))
        want = _concat([m.run(s) for s in segs])
        n = len(want["cnt"])
        total += n
        bad = {k: int(np.sum(got[k] != want[k])) for k in m.OUTPUTS}
        assert len(got["cnt"]) == n and not any(bad.values()), (name, bad)
        # the comparison is sharp: each mutant differs from what GHDL produced
        for mut, outs in _mutants(m, segs).items():
            diff = sum(int(np.sum(got[k] != v)) for k, v in _concat(outs).items())
            assert diff > 0, f"{name}: mutant {mut} not distinguished"
        assert got["a_hi"].any() and got["a_lo"].any()
        print(
            f"\nmc_pwm {name}: P={m.period} dead={m.dead}: {n} cycles x 8 outputs, 0 mismatches, sim {r.seconds:.1f} s"
        )
    assert total >= 40_000


def test_mc_pwm_synthesises(tmp_path):
    import subprocess

    _, binary = ghdl.choose_backend()
    sources = [str(p) for p in ghdl.compile_order()]
    proc = subprocess.run(
        [binary, "--synth", "--std=08", f"--workdir={tmp_path}", *sources, "-e", "mc_pwm"],
        cwd=tmp_path,
        text=True,
        capture_output=True,
        check=False,
    )
    assert proc.returncode == 0, f"ghdl --synth mc_pwm failed:\n{proc.stderr[-4000:]}"
    assert "entity mc_pwm" in proc.stdout
