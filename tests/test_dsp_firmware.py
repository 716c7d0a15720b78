"""Software-in-the-loop DSP: the bit-true model of the firmware's outer loops
(firmware_model.sim.firmware.DspFirmwareModel) and the gcc-built firmware C (DspFirmwareC,
mc_fw.c as the emulated board runs it) in lock step -- iq_ref and every loop-state word equal
(``==``) after every step, for each controller and both motion modes, under a stateful random
stimulus (random-walk codes with extremes, streamed references, a restart, a stop).

``$HILKIT_SIL_STEPS`` (default 3000) steps per case.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

from firmware_model.build import build_hash32
from firmware_model.dsp._common import retuned, sig
from firmware_model.sim.firmware import (
    CONTROLLERS,
    ERR_BAD_ARGUMENT,
    ERR_NOT_READY,
    ERR_OK,
    ERR_RANGE,
    MODES,
    DspFirmwareC,
    DspFirmwareModel,
    SpecMismatchError,
    loop_state_names,
)
from firmware_model.spec.params import default_params
from firmware_model.spec.schema import ESO_INPUTS

N_STEPS = int(os.environ.get("HILKIT_SIL_STEPS", "3000"))
BATCH = 4
P = default_params()
TH, W, IQ = sig(P, "position"), sig(P, "omega"), sig(P, "i_dq")


def first_divergence(k: int, names, words_m: np.ndarray, words_c: np.ndarray) -> str | None:
    """'step k: word <name> element <i>: model <a> != C <b>' for the first differing word, or None."""
    diff = np.argwhere(words_m != words_c)
    if not len(diff):
        return None
    i, j = diff[0]
    return (
        f"step {k}: word {names[j]} element {i}: model {words_m[i, j]} != C {words_c[i, j]} ({len(diff)} words differ)"
    )


def check_step(k: int, model, fw, iq_m: np.ndarray, iq_c: np.ndarray) -> None:
    assert np.array_equal(iq_m, iq_c), f"step {k}: iq_ref model {iq_m.tolist()} != C {iq_c.tolist()}"
    wm, wc = model.loop_words(), fw.loop_words()
    msg = first_divergence(k, model.names, wm, wc)
    assert msg is None, msg


class Stimulus:
    """Random-walk measurements (omega steps from 1 LSB to a quarter of full scale, now and then
    an extreme code), theta following omega with noise, references drawn with extremes."""

    def __init__(self, seed: int):
        self.rng = np.random.default_rng(seed)
        self.theta = np.zeros(BATCH, dtype=np.int64)
        self.omega = np.zeros(BATCH, dtype=np.int64)
        self.i_q = np.zeros(BATCH, dtype=np.int64)

    def _extreme(self, fmt, n):
        return self.rng.choice([fmt.min_code, fmt.max_code, -fmt.max_code, 0, 1, -1], n)

    def measure(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r = self.rng
        step = np.round(r.standard_normal(BATCH) * 2.0 ** r.uniform(0, 15, BATCH)).astype(np.int64)
        self.i_q = np.clip(self.i_q + step, IQ.min_code, IQ.max_code)
        jump = r.random(BATCH) < 0.01
        self.i_q[jump] = self._extreme(IQ, int(jump.sum()))
        step = np.round(r.standard_normal(BATCH) * 2.0 ** r.uniform(0, 29, BATCH)).astype(np.int64)
        self.omega = np.clip(self.omega + step, W.min_code, W.max_code)
        jump = r.random(BATCH) < 0.01
        self.omega[jump] = self._extreme(W, int(jump.sum()))
        dth = (self.omega >> 14) + r.integers(-50, 51, BATCH)
        self.theta = np.clip(self.theta + dth, TH.min_code, TH.max_code)
        jump = r.random(BATCH) < 0.003
        self.theta[jump] = self._extreme(TH, int(jump.sum()))
        return self.theta.copy(), self.omega.copy(), self.i_q.copy()

    def reference(self, fmt) -> np.ndarray:
        r = self.rng
        x = np.round(r.standard_normal(BATCH) * 2.0 ** r.uniform(0, fmt.i + fmt.f - 1, BATCH)).astype(np.int64)
        x = np.clip(x, -fmt.max_code, fmt.max_code)
        ext = r.random(BATCH) < 0.2
        x[ext] = r.choice([fmt.max_code, -fmt.max_code, 0], int(ext.sum()))
        return x

    def bad(self, fmt) -> np.ndarray:
        """Codes outside the accepted range (omega also refuses its min code: |omega| <= max)."""
        lo = fmt.min_code - 1 if fmt is TH else fmt.min_code
        return self.rng.choice([fmt.max_code + 1, lo, 2**62, -(2**62)], BATCH)


def run_lockstep(controller: str, mode: str, n: int, seed: int, model=None, fw=None, on_step=None, params=P) -> dict:
    model = model or DspFirmwareModel(params, BATCH)
    fw = fw or DspFirmwareC(params, BATCH)
    stim = Stimulus(seed)
    ref_fmt = TH if mode == "position" else W
    seen_sat, seen_iq = set(), False
    for impl in (model, fw):  # no motion yet: streamed references are refused
        assert (impl.set_reference(0, 0) == ERR_NOT_READY).all()

    def start(target):
        em, ec = model.motion_start(mode, controller, target), fw.motion_start(mode, controller, target)
        assert np.array_equal(em, ec), f"motion_start({target.tolist()}): model {em.tolist()} != C {ec.tolist()}"
        return em

    def stream(theta_ref, omega_ref, k):
        em, ec = model.set_reference(theta_ref, omega_ref), fw.set_reference(theta_ref, omega_ref)
        assert np.array_equal(em, ec), f"step {k}: set_reference model {em.tolist()} != C {ec.tolist()}"
        return em

    target = stim.reference(ref_fmt)
    target[-1] = ref_fmt.max_code + 1  # the last element is refused: it stays without motion
    assert start(target).tolist() == [ERR_OK] * (BATCH - 1) + [ERR_BAD_ARGUMENT]
    for k in range(n):
        if k == n // 2:  # restart mid-run: element 0 refused, it keeps its running motion and state
            target = stim.reference(ref_fmt)
            target[0] = stim.bad(ref_fmt)[0]
            assert start(target)[0] == ERR_BAD_ARGUMENT
        elif k == 4 * n // 5:
            model.motion_stop()
            fw.motion_stop()
        elif k == 17 * n // 20:
            assert (start(stim.reference(ref_fmt)) == ERR_OK).all()
        elif k % 97 == 50:  # a streamed set-point; now and then an out-of-format one
            good = stim.reference(TH), stim.reference(W)
            if k % 3 == 0:
                bad = stim.bad(TH) if mode == "position" else stim.bad(W)
                args = (bad, good[1]) if mode == "position" else (good[0], bad)
                before = model.loop_state()
                err = stream(*args, k)
                if model.motion.any():
                    assert (err[model.motion != 0] == ERR_RANGE).all()
                after = model.loop_state()
                assert all(np.array_equal(before[x], after[x]) for x in ("theta_ref", "omega_ref")), (
                    f"step {k}: a refused reference changed the references"
                )
            else:
                err = stream(*good, k)
                assert (err[model.motion != 0] == ERR_OK).all()
        theta, omega, i_q = stim.measure()
        iq_m, iq_c = model.control_step(theta, omega, i_q), fw.control_step(theta, omega, i_q)
        if on_step:
            on_step(k, model)
        check_step(k, model, fw, iq_m, iq_c)
        seen_sat.update(model.loop_state()["sat"].tolist())
        seen_iq = seen_iq or bool(iq_m.any())
    return {"sat": seen_sat, "iq": seen_iq}


@pytest.mark.gcc
@pytest.mark.parametrize("mode", list(MODES))
@pytest.mark.parametrize("controller", list(CONTROLLERS))
def test_lockstep_model_equals_c(controller, mode):
    seed = 1000 * CONTROLLERS[controller] + MODES[mode]
    seen = run_lockstep(controller, mode, N_STEPS, seed)
    # the stimulus must have driven the loop into both current limits, not only idled
    assert seen["iq"], "iq_ref stayed 0: the motion never ran"
    assert {-1, 1} <= seen["sat"], f"sat values seen {sorted(seen['sat'])}: the limits were never reached"


@pytest.mark.gcc
@pytest.mark.parametrize("eso_input", ESO_INPUTS)
def test_lockstep_model_equals_c_with_each_eso_input(eso_input):
    """The ESO driven by each input (eso_input 0 iq_ref, 1 aligned, 2 the measured i_q: a
    retuned set the C firmware takes by its parameter write): every word, every step, ==;
    and the input acts (the ESO's estimates differ from those of the next input)."""
    k = ESO_INPUTS.index(eso_input)
    params = retuned(P, {"eso_input": k})
    z1: dict[str, list] = {"this": [], "next": []}
    for name, p in (("this", params), ("next", retuned(P, {"eso_input": (k + 1) % len(ESO_INPUTS)}))):
        run_lockstep(
            "rcsmc", "velocity", N_STEPS // 4, 77, params=p, on_step=lambda k, m, z=z1[name]: z.append(m.st["eso"].z1)
        )
    assert not np.array_equal(np.array(z1["this"]), np.array(z1["next"]))


@pytest.mark.gcc
def test_lockstep_reports_first_divergence():
    """The comparison catches a one-LSB difference in one state word and names it."""

    def nudge(k, model):
        if k == 123:
            model.st["eso"].z2[2] += 1

    with pytest.raises(AssertionError, match=r"step 123: word eso\.z2 element 2: model") as exc:
        run_lockstep("rcsmc", "velocity", 200, 7, on_step=nudge)
    assert "!= C" in str(exc.value)


@pytest.mark.gcc
def test_loop_state_layout():
    model, fw = DspFirmwareModel(P, 2), DspFirmwareC(P, 2)
    names = loop_state_names(P)
    assert names[:7] == ["theta_ref", "omega_ref", "theta", "omega", "iq_ref", "sat", "pos_div"]
    assert list(model.loop_state()) == list(fw.loop_state()) == names == model.names
    ma = P.spec["dsp"]["moving_average_len"]
    assert names[7:] == (
        ["pos.s"]
        + [f"rcsmc.ma.e_hist[{j}]" for j in range(ma)]
        + ["rcsmc.w_ref_prev", "rcsmc.w_ref_primed", "rcsmc.s1"]
        + [f"csmc.ma.e_hist[{j}]" for j in range(ma)]
        + ["csmc.w_ref_prev", "csmc.w_ref_primed", "csmc.s1"]
        + ["vel_pi.w_ref_prev", "vel_pi.w_ref_primed", "vel_pi.s1", "eso.z1", "eso.z2", "eso.u"]
    )
    assert all(v.dtype == np.int64 and v.shape == (2,) for v in fw.loop_state().values())


@pytest.mark.gcc
def test_bad_arguments_refused_identically():
    model, fw = DspFirmwareModel(P, 4), DspFirmwareC(P, 4)
    for impl in (model, fw):
        with pytest.raises(ValueError, match="motion mode"):
            impl.motion_start("torque", "rcsmc", 0)
        with pytest.raises(ValueError, match="controller"):
            impl.motion_start("velocity", "tcsmc", 0)
        with pytest.raises(TypeError, match="integer codes"):
            impl.set_reference(0.5, 0)
        with pytest.raises(ValueError, match="outside its format"):
            impl.control_step(0, W.max_code + 1)
    ok, bad_arg = [ERR_OK] * 2, [ERR_BAD_ARGUMENT] * 2
    cases = [
        ("position", [TH.max_code + 1, TH.min_code - 1, TH.min_code, TH.max_code], bad_arg + ok),
        ("velocity", [W.max_code, -W.max_code, W.min_code, W.max_code + 1], ok + bad_arg),
    ]
    for mode, target, expect in cases:
        em = model.motion_start(mode, "pi", np.array(target))
        ec = fw.motion_start(mode, "pi", np.array(target))
        assert em.tolist() == ec.tolist() == expect, mode
        model.control_step(0, 12345)
        fw.control_step(0, 12345)
        assert np.array_equal(model.loop_words(), fw.loop_words())
    # elements 0, 1 in velocity motion; 2, 3 still in the position motion of the first start
    before = model.loop_words()
    bad = [(TH.max_code + 1, 0), (0, W.min_code), (TH.min_code - 1, W.max_code), (0, W.max_code + 1)]
    for th, w in bad:
        em, ec = model.set_reference(th, w), fw.set_reference(th, w)
        assert em.tolist() == ec.tolist() == [ERR_RANGE] * 4, (th, w)
    assert np.array_equal(model.loop_words(), before) and np.array_equal(fw.loop_words(), before)
    em = model.set_reference(np.array([1, 2, 3, 4]), np.array([5, 6, 7, 8]))
    ec = fw.set_reference(np.array([1, 2, 3, 4]), np.array([5, 6, 7, 8]))
    assert em.tolist() == ec.tolist() == [ERR_OK] * 4
    # velocity elements take omega_ref, position elements theta_ref; the other stays
    st_m, st_c = model.loop_state(), fw.loop_state()
    wr, tr = before[:, model.names.index("omega_ref")], before[:, model.names.index("theta_ref")]
    assert st_m["omega_ref"].tolist() == st_c["omega_ref"].tolist() == [5, 6, *wr[2:]]
    assert st_m["theta_ref"].tolist() == st_c["theta_ref"].tolist() == [*tr[:2], 3, 4]
    for impl in (model, fw):
        impl.motion_stop()
    assert model.set_reference(0, 0).tolist() == fw.set_reference(0, 0).tolist() == [ERR_NOT_READY] * 4


def test_error_codes_are_the_protocol_s():
    from hil.protocol import PROTO

    assert (ERR_OK, ERR_BAD_ARGUMENT, ERR_RANGE, ERR_NOT_READY) == tuple(
        PROTO.errors[k] for k in ("ok", "bad_argument", "range", "not_ready")
    )


@pytest.mark.gcc
def test_build_hash_mismatch_refused():
    sin = P.tables["sin_table"]
    codes = sin.codes.copy()
    codes[1] += 1
    other = dataclasses.replace(P, tables={**P.tables, "sin_table": dataclasses.replace(sin, codes=codes)})
    assert build_hash32(other) != build_hash32(P) and other.spec_hash32 == P.spec_hash32
    # Params not of their spec's build (an in-memory table): the firmware is built from the
    # spec's headers, so they are refused, both hashes named
    with pytest.raises(SpecMismatchError, match=r"build hash32") as exc:
        DspFirmwareC(other)
    assert f"0x{build_hash32(P):08x}" in str(exc.value) and f"0x{build_hash32(other):08x}" in str(exc.value)
    DspFirmwareC(P)  # the committed header's own build is accepted
    # another spec hash of the same build (a gains-only retune) is accepted too
    DspFirmwareC(dataclasses.replace(P, spec_hash="%08x" % (P.spec_hash32 ^ 1) + P.spec_hash[8:]))
    DspFirmwareModel(other)  # the model has no compiled-in coefficients


@pytest.mark.gcc
def test_batch_elements_independent():
    """One C board per element: element i of a batch run equals a batch-1 run of its inputs."""
    rng = np.random.default_rng(3)
    fw4, fw1 = DspFirmwareC(P, 4), DspFirmwareC(P, 1)
    target = np.array([100000, -200000, 300000, 0])
    fw4.motion_start("velocity", "csmc", target)
    fw1.motion_start("velocity", "csmc", target[2])
    for _ in range(200):
        w = rng.integers(-(2**26), 2**26, 4)
        iq4, iq1 = fw4.control_step(0, w), fw1.control_step(0, w[2])
        assert iq4[2] == iq1[0]
    assert np.array_equal(fw4.loop_words()[2], fw1.loop_words()[0])
