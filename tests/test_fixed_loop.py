"""A short closed loop of the bit-true velocity controllers
(firmware_model/sim/fixed_loop.py): the paper's velocity step (scenarios/step.toml,
1000 rpm) with an ideal or first-order current loop and the exact rigid-rotor
mechanics, fixed point against the float step functions in the SAME loop
(run_outer with a pluggable controller), issue 5 part 3.

Results (overshoot %, RCSMC / CSMC / PI; fixed = float to the digits shown
unless two are given):

    current "lag" (wc = kp/Lq):  0.052 (float 0.042) / 2.678 / 3.241   ranking holds
    current "ideal":             0.065 (float 0.061) / 0.060 / 0.765   RCSMC ~ CSMC
    sim.run_float (full drive):  0.138 / 0.564 / 1.14

With an ideal current loop the CSMC's overshoot vanishes like the RCSMC's
(both below 0.07 %, 0.7 rpm: a seventh of one encoder speed count), so the
RCSMC < CSMC part of the ranking is not resolvable there -- the CSMC's
overshoot comes from the current loop's lag, which the "lag" model restores;
the PI overshoots most with either.  The ranking is asserted with "lag", and
the "ideal" outcome is pinned as what it is.

A 90 degree position step (the bit-true position PI over each velocity
controller) checks the position path of the same loop.

Fixed against float, in the same loop (stated bound, with its reason):

- PI (no sign decisions): the two loops read the same encoder count at every
  step, and the true speeds differ by at most PI_SPEED_BOUND_RPM = 1e-3 rpm:
  the controllers differ by coefficient quantisation (relative error <= 1.7e-7,
  pi_c4) and ~2**-31 pu roundings, on a 1000 rpm response, amplified by the
  closed loop by a few (observed 3.4e-4 rpm);
- the sliding-mode controllers: sgn(sigma) chatters about 0 on the sliding
  surface, so a rounding-level difference can flip one step's sign or move a
  sampled angle across an encoder edge; the trajectories then differ by whole
  encoder counts of measured speed (one count = 2 pi / 2**17 / Ts = 4.58 rpm),
  each perturbing iq_ref by ~c2 * count / g = 0.32 A for one period (0.9 rpm
  of true speed), which the stable loop returns.  Bound: the true speeds stay
  within ONE encoder speed count (observed max 1.4 rpm), so the overshoots
  within 0.46 % -- less than the ranking's gaps under "lag" (2.6 % and 0.56 %).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from firmware_model.analysis import experiments as ex
from firmware_model.build import load_params
from firmware_model.plant.drive import PlantParams
from firmware_model.sim import fixed_loop as fl
from firmware_model.sim import float_loop as sim
from firmware_model.sim import scenario as scen
from firmware_model.spec.schema import uniform_spec_path

#: the uniform reading of the printed gains (docs/paper_gains.md sections 3-7), by name: the
#: figures below are of it
PARAMS = load_params(uniform_spec_path())
SPEC = PARAMS.spec
TS = 1.0 / SPEC["rates"]["velocity_loop_hz"]
ENC_COUNT_RPM = 2 * math.pi / 2 ** SPEC["sensors"]["encoder_bits"] / TS / fl.RPM  # 4.58 rpm
PI_SPEED_BOUND_RPM = 1e-3
CONTROLLERS = ("rcsmc", "csmc", "pi")


@pytest.fixture(scope="module")
def runs():
    sc = scen.load("step")
    t0 = time.monotonic()
    out = {
        (cur, c, impl): fl.run_fixed(SPEC, sc, c, cur, params=PARAMS)
        if impl == "fixed"
        else fl.run_float_outer(SPEC, sc, c, cur)
        for cur in fl.CURRENT_MODELS
        for c in CONTROLLERS
        for impl in ("fixed", "float")
    }
    elapsed = time.monotonic() - t0
    return sc, out, elapsed


def overshoot(runs, cur, c, impl):
    sc, out, _ = runs
    return ex.metrics("step", out[(cur, c, impl)], sc)["overshoot_pct"]


def test_runtime_and_trace_signals(runs):
    sc, out, elapsed = runs
    assert elapsed < 20.0, elapsed
    tr = out[("ideal", "rcsmc", "fixed")]
    assert len(tr.t) == round(sc.duration_s / TS) and tr.t[1] - tr.t[0] == pytest.approx(TS)
    for name, unit in tr.units.items():
        assert sim.SIGNALS[name] == unit, name  # the same names and units as sim.py's
    assert tr["w_ref"][-1] == 1000.0 and abs(tr["omega"][-1] - 1000.0) < 2 * ENC_COUNT_RPM
    # one period of delay: the first step's iq_ref acts one period after the step
    k0 = int(np.argmax(tr["w_ref"] > 0))
    assert tr["iq_ref"][k0] == 0.0 and tr["iq_ref"][k0 + 1] > 0.0
    assert np.array_equal(tr["i_q"], tr["iq_ref"])  # ideal current loop


def test_overshoot_ranking_with_the_current_loop_lag(runs):
    for impl in ("fixed", "float"):
        o = [overshoot(runs, "lag", c, impl) for c in CONTROLLERS]
        assert o[0] < o[1] < o[2], (impl, o)
        # each gap larger than the fixed-vs-float bound on the overshoot (one encoder count)
        gap = ENC_COUNT_RPM / 1000.0 * 100.0
        assert o[1] - o[0] > gap and o[2] - o[1] > gap, (impl, o, gap)


def test_ideal_current_loop_pi_overshoots_most_rcsmc_csmc_unresolved(runs):
    for impl in ("fixed", "float"):
        o = dict(zip(CONTROLLERS, (overshoot(runs, "ideal", c, impl) for c in CONTROLLERS)))
        assert o["pi"] > 5 * max(o["rcsmc"], o["csmc"]), (impl, o)
        # RCSMC and CSMC: both overshoot by under a fifth of one encoder speed count (rpm)
        assert max(o["rcsmc"], o["csmc"]) / 100.0 * 1000.0 < ENC_COUNT_RPM / 5, (impl, o)


@pytest.mark.parametrize("cur", fl.CURRENT_MODELS)
@pytest.mark.parametrize("c", CONTROLLERS)
def test_fixed_loop_follows_the_float_loop(runs, cur, c):
    _, out, _ = runs
    a, b = out[(cur, c, "fixed")], out[(cur, c, "float")]
    dw = np.abs(a["omega"] - b["omega"])
    assert dw.max() <= ENC_COUNT_RPM, (cur, c, dw.max())
    d_over = abs(overshoot(runs, cur, c, "fixed") - overshoot(runs, cur, c, "float"))
    assert d_over <= ENC_COUNT_RPM / 1000.0 * 100.0
    if c == "pi":
        assert np.array_equal(a["omega_meas"], b["omega_meas"])  # the same encoder counts throughout
        assert dw.max() <= PI_SPEED_BOUND_RPM, (cur, dw.max())
        assert dw.max() >= PI_SPEED_BOUND_RPM / 10  # tight-ish: a wrong bit-true model shows


def test_period_map_is_the_exact_solution():
    """The matrix exponential against the closed forms: a held current (ideal)
    and the first-order lag's current after one period."""
    pp = PlantParams.of(SPEC)
    h, iq, tl, w0, th0 = 1e-4, 3.0, 0.2, 50.0, 1.0
    x = fl.period_map(pp, h, "ideal") @ np.array([iq, w0, th0, iq, tl])
    j, bb = pp.j_kgm2, pp.b_nms_per_rad
    w_inf, tau = (pp.kt_nm_per_a * iq - tl) / bb, j / bb
    w1 = w_inf + (w0 - w_inf) * math.exp(-h / tau)
    th1 = th0 + w_inf * h + (w0 - w_inf) * tau * (1 - math.exp(-h / tau))
    assert x[fl.X_W] == pytest.approx(w1, rel=1e-13) and x[fl.X_TH] == pytest.approx(th1, rel=1e-13)
    assert x[fl.X_IQ] == iq and x[fl.X_IQREF] == iq and x[fl.X_TL] == tl
    wc = 6000.0
    y = fl.period_map(pp, h, "lag", wc) @ np.array([0.0, 0.0, 0.0, iq, 0.0])
    assert y[fl.X_IQ] == pytest.approx(iq * (1 - math.exp(-wc * h)), rel=1e-13)


POSITION_STEP = """
[scenario]
name = "position_step"
duration_s = 0.04
[reference]
kind = "position"
interp = "step"
points = [[0.001, 90.0]]
"""


@pytest.mark.parametrize("c", CONTROLLERS)
def test_position_loop_fixed_follows_float(tmp_path, c):
    """The bit-true position PI (mc_pos_pi, every second velocity period, on the
    encoder angle) over each velocity controller, lag current model, a 90 degree
    step: the fixed and float loops' speeds agree within one encoder speed count
    (the reason above; observed <= 1.6 rpm), their angles within the integral of
    that over the run (observed 0.03 deg against 1.1 deg), and the angle heads to
    the reference (the chosen position PI overshoots it by 8-13 %)."""
    p = tmp_path / "position_step.toml"
    p.write_text(POSITION_STEP)
    sc = scen.load(p)
    a, b = fl.run_fixed(SPEC, sc, c, "lag", params=PARAMS), fl.run_float_outer(SPEC, sc, c, "lag")
    assert np.abs(a["omega"] - b["omega"]).max() <= ENC_COUNT_RPM
    assert np.abs(a["theta"] - b["theta"]).max() <= ENC_COUNT_RPM * 6.0 * sc.duration_s  # rpm -> deg/s: x6
    for tr in (a, b):
        assert 90.0 < tr["theta"].max() < 90.0 * 1.15 and abs(tr["theta"][-1] - 90.0) < 90.0 * 0.15
        assert np.abs(tr["w_ref"]).max() < 6000.0  # the +-1.0 pu limit never reached
    # the position output takes effect one velocity period later: zero at the step's first period
    k0 = int(np.argmax(a.t >= 0.001))
    assert a["w_ref"][k0] == 0.0 and a["w_ref"][k0 + 1] > 0.0


def test_to_code_saturates_to_valid_codes_of_any_width():
    """Beyond 2**53 the float bounds of a clip round up: a saturated reference of a 62-bit code
    range came out as 2**62, one past max_code (an invalid code for every block after it)."""
    from firmware_model.mc_fix import FixFmt

    for fmt in (FixFmt(1, 15, 47), FixFmt(0, 40, 23), FixFmt(1, 1, 30), FixFmt(1, -2, 14)):
        c = fl.to_code([1e300, -1e300, np.inf, -np.inf, 0.5], fmt)
        assert c.tolist()[:4] == [fmt.max_code, fmt.min_code, fmt.max_code, fmt.min_code], fmt
        assert c[4] == min(1 << (fmt.f - 1), fmt.max_code) and c.dtype == np.int64
