"""Runtime retuning: a parameter set written to the firmware retunes the running loops,
bit-true with the model.

The retuned set comes from a modified spec (c2 doubled, lambda1, c0, the position kp and
the current limit changed) through firmware_model.spec.params.derive: only runtime DSP gains
differ, so its build hash (formats, tables, rates, sizes, FPGA codes) is the firmware's and it
is written under its own (its spec hash differs; the codes are the tuning).
Checked with ``==`` only:

* each DSP block's C twin running a given mc_dsp_coefs_t equals the model built from the same
  codes (and null gives the compiled-in set);
* DspFirmwareModel and DspFirmwareC after write_params: the same table, the same running set,
  identical iq_ref and loop state every step -- and not the untuned run's;
* refused writes (hash, table range, busy, format range) refused identically, nothing applied;
* over the protocol (host client, RS485 pty and CAN) to the emulated board: the board's loop
  then follows the retuned model step for step, closed loop with its plant.
"""

from __future__ import annotations

import ctypes
import re

import numpy as np
import pytest

from firmware_model.build import build_hash, build_hash32, load_params
from firmware_model.dsp import BLOCKS
from firmware_model.dsp._common import (
    coef_words,
    dsp_coef_names,
    retuned,
    state_to_words,
)
from firmware_model.sim.firmware import (
    CONTROLLERS,
    ERR_BAD_ARGUMENT,
    ERR_BUSY,
    ERR_HASH_MISMATCH,
    ERR_OK,
    ERR_RANGE,
    DspFirmwareC,
    DspFirmwareModel,
)
from firmware_model.spec.params import default_params
from firmware_model.spec.schema import default_spec_path, uniform_spec_path
from firmware_model.verify import cbridge
from firmware_model.verify.c import c_case, compare, model_case, sequences

from .test_dsp_firmware import BATCH, check_step, run_lockstep

P = default_params()
N_STEPS = 1500
#: spec keys set for the retuned set (each a runtime code of the default spec's build)
EDITS = {
    "c2": 4000.0,  # CSMC proportional
    "c0": 1500.0,  # RCSMC terminal gain
    "lambda1": 22500.0,  # ESO w0 = 150 rad/s
    "position_kp": 150.0,
    "current_limit_a": 7.0,
}


def spec_set(text: str, edits: dict) -> str:
    """``text`` (a spec) with each key's value replaced (its one ``key = value`` line)."""
    for key, value in edits.items():
        v = f'"{value}"' if isinstance(value, str) else repr(float(value))
        text, n = re.subn(rf'^({key} = )("[^"]*"|[-+0-9._e]+)', rf"\g<1>{v}", text, count=1, flags=re.M)
        assert n == 1, key
    return text


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    """Params of the modified spec (its own spec hash, the firmware's build hash)."""
    text = spec_set(default_spec_path().read_text(), EDITS)
    path = tmp_path_factory.mktemp("retune") / "retuned.toml"
    path.write_text(text)
    q = load_params(path)
    changed = {n for n in q.coefs if q.coefs[n].code != P.coefs[n].code}
    assert {"csmc_c2", "csmc_c2_ts", "eso_l1_ts2", "rcsmc_c0", "rcsmc_c0_ts", "pos_kp", "cur_limit"} <= changed
    assert all(q.coefs[n].fmt == P.coefs[n].fmt for n in q.coefs)
    assert q.spec_hash32 != P.spec_hash32 and build_hash(q) == build_hash(P)
    return q


def table_codes(q) -> list[int]:
    return [c.code for c in q.coefs.values()]


# --- the Python override --------------------------------------------------------------------


def test_retuned_params(tuned):
    r = retuned(P, {n: tuned.coefs[n].code for n in dsp_coef_names(P)})
    assert r.spec_hash == P.spec_hash and np.array_equal(coef_words(r), coef_words(tuned))
    assert BLOCKS["mc_csmc"](r).c2 == tuned.coefs["csmc_c2"].code
    assert coef_words(P).tolist() == [P.coefs[n].code for n in dsp_coef_names(P)]
    with pytest.raises(ValueError, match="unknown coefficient"):
        retuned(P, {"c2": 1})
    f = P.coefs["csmc_c2"].fmt
    for bad in (f.max_code + 1, f.min_code - 1):
        with pytest.raises(ValueError, match="outside its format"):
            retuned(P, {"csmc_c2": bad})
    with pytest.raises(TypeError):
        retuned(P, {"csmc_c2": 1.5})


# --- the blocks' C twins with a given set ---------------------------------------------------


@pytest.mark.gcc
@pytest.mark.parametrize("name", [n for n, c in BLOCKS.items() if c.USES_COEFS])
def test_c_block_runs_the_given_set(name, tuned):
    m_def, m_new = BLOCKS[name](P), BLOCKS[name](retuned(P, {n: tuned.coefs[n].code for n in dsp_coef_names(P)}))
    rng = np.random.default_rng(11)
    seq = sequences(m_new, rng, 400, 21)
    s0 = state_to_words(m_new.reset(21))
    want = model_case(m_new, s0, seq)[0]
    n, report = compare(m_new, c_case(m_new, s0, seq)[0], want, "retuned set")
    assert n == 0, report
    untuned = model_case(m_def, s0, seq)[0]
    assert not (np.array_equal(want[0], untuned[0]) and np.array_equal(want[1], untuned[1])), (
        "the retuned set changes nothing: the test does not test"
    )
    st = s0.copy()  # null coefs: the compiled-in set, which is the default model's
    out, tr = cbridge.run_c(m_def, st, seq, default_coefs=True)
    assert compare(m_def, (out, tr, st), untuned, "default set")[0] == 0


# --- the firmware twins ----------------------------------------------------------------------


def _pair(batch=BATCH):
    return DspFirmwareModel(P, batch), DspFirmwareC(P, batch)


def _write_both(model, fw, *args, **kw) -> np.ndarray:
    em, ec = model.write_params(*args, **kw), fw.write_params(*args, **kw)
    assert np.array_equal(em, ec), f"write_params: model {em.tolist()} != C {ec.tolist()}"
    assert np.array_equal(model.param_table(), fw.param_table())
    assert np.array_equal(model.coefs(), fw.coefs())
    return em


@pytest.mark.slow
@pytest.mark.gcc
@pytest.mark.parametrize("controller", list(CONTROLLERS))
@pytest.mark.parametrize("mode", ["velocity", "position"])
def test_lockstep_after_retune(controller, mode, tuned):
    model, fw = _pair()
    assert (_write_both(model, fw, table_codes(tuned)) == ERR_OK).all()
    assert (fw.coefs() == coef_words(tuned)).all() and (fw.param_table() == table_codes(tuned)).all()
    iq_new, iq_old = [], []
    run_lockstep(
        controller, mode, N_STEPS, seed=21, model=model, fw=fw, on_step=lambda k, m: iq_new.append(m.iq_ref.copy())
    )
    run_lockstep(controller, mode, N_STEPS, seed=21, on_step=lambda k, m: iq_old.append(m.iq_ref.copy()))
    assert not np.array_equal(np.array(iq_new), np.array(iq_old)), "the retune changed no iq_ref"


@pytest.mark.gcc
def test_write_refused_while_running_and_per_element(tuned):
    """A write during a motion is refused (busy) on that element only; the others take it and
    run the new set, the busy ones keep theirs -- and the twins stay equal."""
    model, fw = _pair()
    target = np.array([2**24, -(2**25), 2**23, 2**31])  # the last is refused: no motion
    for impl in (model, fw):
        assert impl.motion_start("velocity", "csmc", target).tolist() == [ERR_OK] * 3 + [ERR_BAD_ARGUMENT]
    before = model.param_table()
    err = _write_both(model, fw, table_codes(tuned))
    assert err.tolist() == [ERR_BUSY] * 3 + [ERR_OK]
    assert np.array_equal(model.param_table()[:3], before[:3])
    assert (fw.coefs()[3] == coef_words(tuned)).all() and (fw.coefs()[:3] == coef_words(P)).all()
    target[3] = -(2**24)
    rng = np.random.default_rng(4)
    for impl in (model, fw):
        impl.motion_stop()
        assert (impl.motion_start("velocity", "csmc", target) == ERR_OK).all()
    for k in range(600):  # elements 0 .. 2 run the spec's set, element 3 the retuned one
        w = rng.integers(-(2**27), 2**27, BATCH)
        check_step(k, model, fw, model.control_step(0, w), fw.control_step(0, w))


@pytest.mark.gcc
def test_bad_writes_refused_identically(tuned):
    model, fw = _pair()
    table0, coefs0 = fw.param_table(), fw.coefs()
    codes = table_codes(tuned)
    n = len(codes)
    j = list(P.coefs).index("csmc_c2")
    over = list(codes)
    over[j] = P.coefs["csmc_c2"].fmt.max_code + 1
    under = list(codes)
    under[-1] = -1  # an unsigned format
    cases = [
        ((codes,), {"build_hash32": build_hash32(P) ^ 1}, ERR_HASH_MISMATCH),
        ((codes,), {"build_hash32": P.spec_hash32}, ERR_HASH_MISMATCH),  # the spec hash is not the build's
        ((over,), {"build_hash32": build_hash32(P) ^ 1}, ERR_HASH_MISMATCH),  # the hash is checked first
        ((codes,), {"first": 1}, ERR_BAD_ARGUMENT),  # one past the table
        ((codes[:1],), {"first": n + 1}, ERR_BAD_ARGUMENT),
        ((over,), {}, ERR_RANGE),
        ((under,), {}, ERR_RANGE),
        ((over[j : j + 1],), {"first": j}, ERR_RANGE),
    ]
    for args, kw, want in cases:
        assert (_write_both(model, fw, *args, **kw) == want).all(), (kw, want)
        assert np.array_equal(fw.param_table(), table0) and np.array_equal(fw.coefs(), coefs0)
    # busy outranks the code range, not the hash
    for impl in (model, fw):
        impl.motion_start("velocity", "rcsmc", 1000)
    assert (_write_both(model, fw, over) == ERR_BUSY).all()
    assert (_write_both(model, fw, codes, build_hash32=0) == ERR_HASH_MISMATCH).all()
    assert np.array_equal(fw.param_table(), table0) and np.array_equal(fw.coefs(), coefs0)
    # a partial write (the csmc codes only) is accepted and applied alone
    for impl in (model, fw):
        impl.motion_stop()
    k = list(P.coefs).index("csmc_c2")
    assert (_write_both(model, fw, codes[k : k + 3], first=k) == ERR_OK).all()
    names = dsp_coef_names(P)
    got = dict(zip(names, fw.coefs()[0].tolist()))
    assert all(got[x] == (tuned if x.startswith("csmc_") else P).coefs[x].code for x in names)
    with pytest.raises(TypeError):
        model.write_params([1.5])
    with pytest.raises(ValueError):
        fw.write_params(codes, first=-1)


@pytest.mark.gcc
def test_retuned_params_at_construction(tuned):
    """Params with other codes (same spec): both twins start with them."""
    r = retuned(P, {n: tuned.coefs[n].code for n in dsp_coef_names(P)})
    model, fw = DspFirmwareModel(r, 2), DspFirmwareC(r, 2)
    assert np.array_equal(model.coefs(), fw.coefs()) and (fw.coefs() == coef_words(tuned)).all()
    run_lockstep("rcsmc", "velocity", 300, seed=5, model=DspFirmwareModel(r, BATCH), fw=DspFirmwareC(r, BATCH))
    # the retuned spec's own Params: the firmware's build, so accepted and written at construction
    fw2 = DspFirmwareC(tuned, 2)
    assert (fw2.coefs() == coef_words(tuned)).all() and (fw2.param_table() == table_codes(tuned)).all()


@pytest.mark.gcc
def test_set_of_another_build_refused_by_the_twins_and_run_by_its_own_firmware():
    """Params of another build (the uniform reading: alpha 0.5, another x^alpha table) are
    refused by both twins' write_params (their build hash) and by a library of the default
    build; the firmware built from their own headers (the build cache, not the committed ones)
    runs them, model == C in lock step."""
    from firmware_model.build.axes import drive_build
    from firmware_model.sim.firmware import SpecMismatchError, firmware_include

    q = load_params(uniform_spec_path())
    assert build_hash32(q) != build_hash32(P)
    model, fw = _pair(2)
    assert (_write_both(model, fw, q) == ERR_HASH_MISMATCH).all()
    assert (fw.param_table() == table_codes(P)).all()
    with pytest.raises(SpecMismatchError, match="build hash32"):
        DspFirmwareC(q, lib=fw.lib)
    assert firmware_include(drive_build(P)) is None  # the default spec: the committed headers
    assert firmware_include(drive_build(q)) is not None
    own = DspFirmwareC(q, BATCH)
    assert own.lib.mc_fw_emu_build_hash32() == build_hash32(q) and (own.param_table() == table_codes(q)).all()
    for controller in CONTROLLERS:
        run_lockstep(controller, "velocity", 300, seed=3, params=q)


# --- over the protocol to the emulated board ---------------------------------------------------


@pytest.mark.gcc
@pytest.mark.parametrize("kind", ["rs485", "can"])
def test_protocol_write_retunes_the_board(kind, tuned):
    from hil.emulator import BoardThread
    from hil.host import Board, BoardError
    from hil.transport import open_transport

    from .test_hil_board import _start

    board, link, url = _start(kind)
    codes = table_codes(tuned)
    with BoardThread(board, [link], speed=2.0):
        with Board(open_transport(url), timeout=0.2, retries=3) as host:
            bad = list(codes)
            bad[list(P.coefs).index("csmc_c2")] = -1
            with pytest.raises(BoardError) as e:
                host.write_params(bad, build_hash32(tuned))
            assert e.value.name == "range" and board.params_table() == table_codes(P)
            assert host.write_param_set(tuned) == len(codes)  # a gains-only retune: the same build
            assert host.read_params() == (build_hash32(P), codes)
            host.start("velocity", 1 << 26, "csmc")
            with pytest.raises(BoardError) as e:  # no retune under a running motion
                host.write_param_set(P)
            assert e.value.name == "busy"
            host.stop()
    assert board.params_table() == codes
    got = np.zeros(len(dsp_coef_names(P)), dtype=np.int64)
    board.lib.mc_fw_emu_coefs(board.h, got.ctypes.data_as(ctypes.c_void_p))
    assert np.array_equal(got, coef_words(tuned))

    # the board's closed loop (its plant) against the retuned model fed the same measurements
    new, old = DspFirmwareModel(P, 1), DspFirmwareModel(P, 1)
    assert new.write_params(tuned)[0] == ERR_OK  # its own build hash: the firmware's
    # one idle period: the motion takes theta_ref from the last measurement; the measured i_q
    # is what the board's plant hands the firmware with them (the ESO's input when measured)
    th, w, i_q = *board.codes(), board.plant.i_q()
    board.run(1)
    for impl in (new, old):
        impl.control_step(th, w, i_q)
    target = 1 << 26
    assert board.lib.mc_fw_emu_motion_start(board.h, 1, CONTROLLERS["csmc"], target) == ERR_OK
    for impl in (new, old):
        impl.motion_start("velocity", "csmc", target)
    words = np.zeros((1, len(new.names)), dtype=np.int64)
    differs = False
    for k in range(800):
        th, w, i_q = *board.codes(), board.plant.i_q()
        board.run(1)
        iq = new.control_step(th, w, i_q)
        assert iq[0] == board.iq_ref_code, f"step {k}: model {iq[0]} != board {board.iq_ref_code}"
        board.lib.mc_fw_emu_loop_state(board.h, words.ctypes.data_as(ctypes.c_void_p), words.shape[1])
        assert np.array_equal(words, new.loop_words()), f"step {k}: loop state differs"
        differs = differs or old.control_step(th, w, i_q)[0] != iq[0]
    assert differs, "the untuned model predicts the board as well: the retune did nothing"


@pytest.mark.gcc
def test_sanitized_runner_takes_the_set(tuned, tmp_path):
    """The standalone runner (UBSan + ASan) passes each record's set to the blocks."""
    r = retuned(P, {n: tuned.coefs[n].code for n in dsp_coef_names(P)})
    recs = []
    for cls in BLOCKS.values():
        if cls.USES_COEFS:
            m = cls(r)
            seq = sequences(m, np.random.default_rng(2), 200, 14)
            recs.append((m, state_to_words(m.reset(14)), seq))
    proc, results = cbridge.run_runner(cbridge.build_runner(sanitize=True), recs, tmp_path, env=cbridge.sanitizer_env())
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr[-2000:]
    for (m, s0, seq), (status, o, t, s) in zip(recs, results, strict=True):
        want = model_case(m, s0, seq)[0]
        assert status == 0
        n, report = compare(m, (o[: len(m.OUTPUTS)], t, s), want, "sanitized runner, retuned set")
        assert n == 0, report


def test_coef_struct_is_the_dsp_coefficients():
    """mc_dsp_coefs_t (generated) has one int64_t field per dsp coefficient, in spec order."""
    import re

    from firmware_model.verify import gcc

    h = (gcc.INCLUDE / "mc_params.h").read_text()
    body = re.search(r"typedef struct \{(.*?)\} mc_dsp_coefs_t;", h, flags=re.DOTALL).group(1)
    assert re.findall(r"int64_t (\w+);", body) == dsp_coef_names(P)
    assert f"#define MC_DSP_N_COEFS {len(dsp_coef_names(P))}\n" in h


@pytest.mark.gcc
@pytest.mark.parametrize("w0", [1000.0, 5000.0, 10000.0])
def test_the_eso_is_retuned_at_run_time_up_to_10000_rad_s(w0, tmp_path):
    """The ESO's gains (eso_l1_ts2 = (w0 Ts)^2, eso_l2_ts = 2 w0 Ts) have formats for any w0 up
    to 10 000 rad/s: a spec at w0 derives with the firmware's build hash, the write is taken by
    model and C alike, and the RCSMC with that observer runs identically on both."""
    text = spec_set(default_spec_path().read_text(), {"lambda1": w0**2, "lambda2": 2 * w0})
    path = tmp_path / "eso.toml"
    path.write_text(text)
    q = load_params(path)
    assert build_hash(q) == build_hash(P)
    ts = P.derived.ts_velocity_s
    for name, value in (("eso_l1_ts2", (w0 * ts) ** 2), ("eso_l2_ts", 2 * w0 * ts)):
        c = q.coefs[name]
        assert c.code != P.coefs[name].code and c.code <= c.fmt.max_code
        assert abs(c.code * 2.0**-c.fmt.f - value) <= 2.0 ** -(c.fmt.f + 1)  # the nearest code
    model, fw = _pair()
    assert (_write_both(model, fw, table_codes(q)) == ERR_OK).all()
    iq_new, iq_old = [], []
    run_lockstep(
        "rcsmc", "velocity", 600, seed=5, model=model, fw=fw, on_step=lambda k, m: iq_new.append(m.iq_ref.copy())
    )
    run_lockstep("rcsmc", "velocity", 600, seed=5, on_step=lambda k, m: iq_old.append(m.iq_ref.copy()))
    assert not np.array_equal(np.array(iq_new), np.array(iq_old)), "the observer's retune changed no iq_ref"


@pytest.mark.gcc
def test_the_eso_input_is_a_run_time_choice(tmp_path):
    """dsp.eso_input = "aligned" (with a fast observer, w0 = 5000 rad/s) derives with the
    firmware's build hash: the choice is the coefficient eso_input, written with the gains;
    model and C take it alike and run the RCSMC identically, every loop-state word -- and the
    aligned input changes what the observer does."""
    fast = spec_set(default_spec_path().read_text(), {"lambda1": 25e6, "lambda2": 1e4, "eso_input": "iq_ref"})
    aligned = spec_set(fast, {"eso_input": "aligned"})
    (tmp_path / "fast.toml").write_text(fast)
    (tmp_path / "aligned.toml").write_text(aligned)
    q_fast, q_al = load_params(tmp_path / "fast.toml"), load_params(tmp_path / "aligned.toml")
    assert (
        build_hash(q_al) == build_hash(P) and q_al.coefs["eso_input"].code == 1 and q_fast.coefs["eso_input"].code == 0
    )
    runs = {}
    for name, q in (("iq_ref", q_fast), ("aligned", q_al)):
        model, fw = _pair()
        assert (_write_both(model, fw, table_codes(q)) == ERR_OK).all()
        words = []
        run_lockstep(
            "rcsmc", "velocity", 600, seed=5, model=model, fw=fw, on_step=lambda k, m: words.append(m.loop_words())
        )
        runs[name] = np.array(words)
    assert not np.array_equal(runs["iq_ref"], runs["aligned"]), "the ESO's input choice changed nothing"
