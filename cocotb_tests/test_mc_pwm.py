"""``fpga_vhdl/mc_pwm.vhd`` against ``firmware_model.fpga.mc_pwm``, every output
in every clock cycle.

The cocotb test :func:`pwm_cycles` (run inside GHDL) only drives and records:
it reads the compare inputs per cycle from ``HILKIT_PWM_STIM`` (an .npz
written by pytest), applies them, and writes what the entity output after
each rising edge to ``pwm_out.npz``; pytest compares that with the model
(the VHDL side never holds expected values) and checks that plausible
mutations of the model (dead time off by one, compares latched a cycle
early or late, ``<`` instead of ``<=`` on the down count) would be caught.
The period is scaled down through the ``period_g`` / ``dead_g`` generics
(no temporary spec), plus one run at the spec's own period and dead time.
"""

from __future__ import annotations

import os

import numpy as np

try:
    import cocotb
    from cocotb.clock import Clock
    from cocotb.triggers import FallingEdge, ReadOnly, RisingEdge
except ImportError:  # pragma: no cover
    cocotb = None

from firmware_model.fpga.mc_pwm import PHASES, mc_pwm
from firmware_model.verify import ghdl

#: (name, period, dead, cycles per segment, segments): scaled-down periods,
#: dead time 0 / 1 / longer than some pulses, and the spec's own values
CONFIGS = (("p10_d3", 10, 3, 8000, 2), ("p7_d20", 7, 20, 1500, 2), ("p1_d0", 1, 0, 300, 2),
           ("p4_d1", 4, 1, 1500, 2), ("spec", None, None, 21000, 1))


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


def _compares(rng, period, n):
    return mc_pwm(period=period, dead=0).compares(rng, n)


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


def test_vectorised_model_equals_state_machine():
    rng = np.random.default_rng(1)
    for period, dead in ((1, 0), (2, 1), (5, 0), (10, 3), (13, 5), (6, 20)):
        m = mc_pwm(period=period, dead=dead)
        cmp = {p: _compares(rng, period, 3000) for p in PHASES}
        a, b = m.run(cmp), m.run_scalar(cmp)
        assert all(np.array_equal(a[k], b[k]) for k in m.OUTPUTS), (period, dead)


def test_duty_dead_time_and_strobe():
    """Held compares: exactly 2c clocks on per period (duty c/P), each gate
    edge delayed by the dead time, never both gates on, one ADC strobe per
    period at cnt = 0, compares taking effect at cnt = 0."""
    P, D = 50, 4
    m = mc_pwm(period=P, dead=D)
    n = 2 * P * 6
    for c in (0, 1, 3, 17, 25, 49, 50, 60):
        o = m.run({p: np.full(n, c) for p in PHASES})
        per = slice(2 * P * 2 + 1, 2 * P * 3 + 1)    # one full period after the first load
        r = o["a_hi"][per] + 0
        # raw on time 2c; each on-pulse loses D clocks, each off-pulse too
        c_eff = min(c, P)
        on = 0 if c_eff == 0 else max(0, 2 * c_eff - D) if c_eff < P else 2 * P
        off = 0 if c_eff == P else max(0, 2 * (P - c_eff) - D) if c_eff > 0 else 2 * P
        assert r.sum() == on, (c, r.sum(), on)
        assert o["a_lo"][per].sum() == off, (c, o["a_lo"][per].sum(), off)
        assert not np.any(o["a_hi"] & o["a_lo"])
        assert np.array_equal(np.flatnonzero(o["adc_sample"]), np.flatnonzero(o["cnt"] == 0))
        assert o["adc_sample"].sum() == n // (2 * P)


def test_mc_pwm_vhdl_equals_model_every_cycle():
    b = ghdl.build("mc_pwm", [])
    runs, cases = [], []
    for j, (name, period, dead, cycles, segments) in enumerate(CONFIGS):
        m = mc_pwm(period=period, dead=dead)
        segs = _stimulus(m, cycles, segments, seed=j)
        path = b.build_dir / name / "stim.npz"
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, segments=segments, **{f"s{k}_{p}": s[p] for k, s in enumerate(segs) for p in PHASES})
        runs.append({"name": name, "parameters": m.vhdl_generics(), "testcase": "pwm_cycles",
                     "extra_env": {"HILKIT_PWM_STIM": str(path)}})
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
        print(f"\nmc_pwm {name}: P={m.period} dead={m.dead}: {n} cycles x 8 outputs, 0 mismatches, "
              f"sim {r.seconds:.1f} s")
    assert total >= 40_000


def test_mc_pwm_synthesises(tmp_path):
    import subprocess

    _, binary = ghdl.choose_backend()
    sources = [str(p) for p in ghdl.compile_order()]
    proc = subprocess.run([binary, "--synth", "--std=08", f"--workdir={tmp_path}", *sources, "-e", "mc_pwm"],
                          cwd=tmp_path, text=True, capture_output=True, check=False)
    assert proc.returncode == 0, f"ghdl --synth mc_pwm failed:\n{proc.stderr[-4000:]}"
    assert "entity mc_pwm" in proc.stdout


def test_svpwm_into_pwm_realises_the_voltage():
    """mc_svpwm's compares through mc_pwm (dead time 0): the high-side on time
    per period is 2 cmp clocks, so the mean line voltages over a period give
    back (v_alpha, v_beta) within the compares' rounding (1/P per leg)."""
    from firmware_model.fpga.mc_svpwm import mc_svpwm

    sv = mc_svpwm()
    pw = mc_pwm(sv.params, period=sv.period, dead=0)
    P = sv.period
    rng = np.random.default_rng(3)
    for _ in range(5):
        r, t = np.sqrt(rng.random()), rng.random() * 2 * np.pi
        a = np.array([int(np.floor(r * np.cos(t) * 2**16))])
        b = np.array([int(np.floor(r * np.sin(t) * 2**16))])
        cmps = [int(c[0]) for c in sv.process(a, b)]
        n = 5 * P
        o = pw.run({p: np.full(n, c) for p, c in zip(PHASES, cmps)})
        per = slice(2 * P, 4 * P)             # the second period: the first with the loaded compares
        on = [int(o[f"{p}_hi"][per].sum()) for p in PHASES]
        assert on == [2 * c for c in cmps]
        d = np.array(on) / (2 * P)            # duties; pole voltages (d - 1/2) vdc
        v_alpha = (2 * d[0] - d[1] - d[2]) / 3 * np.sqrt(3)
        v_beta = d[1] - d[2]
        assert abs(v_alpha - a[0] / 2**16) <= np.sqrt(3) / P + 1e-9
        assert abs(v_beta - b[0] / 2**16) <= 1 / P + 1e-9
