"""The C twins of the DSP blocks (dsp_c/src/mc_<block>.c, gcc) equal the
bit-true Python model (firmware_model/dsp) -- outputs and every state field
after every step, with ``==`` only.

Per block: ``$HILKIT_VECTORS`` (default 1000000) random + corner vectors from
random states, stepped once in one batch; stateful sequences from reset of
``max($HILKIT_VECTORS // 10, 1000)`` steps in all (default 100000: 50
sequences of 2000 steps -- steps, ramps, long saturation then release, tiny
oscillations (sign changes of e and sigma), random walks, extreme codes).
The sanitizer runner (UBSan + ASan) checks ``$HILKIT_SAN_VECTORS`` (default
100000) random vectors and 20000 sequence steps per block.

The per-block checks are parametrised with the block stem as id (``-k mc_eso``); what
each block means is tests/dsp/test_mc_<block>.py.
"""

from __future__ import annotations

import ctypes
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from firmware_model.dsp import BLOCKS, _common
from firmware_model.mc_fix import FixFmt
from firmware_model.spec.schema import ESO_INPUTS
from firmware_model.verify import cbridge, gcc
from firmware_model.verify.c import c_case, compare, model_case, random_inputs, random_state, sequences, verify_c

from ..strict_c import EXTRA_WARNINGS

N_VECTORS = int(os.environ.get("HILKIT_VECTORS", "1000000"))
N_STEPS = max(N_VECTORS // 10, 1000)
N_SAN = int(os.environ.get("HILKIT_SAN_VECTORS", "100000"))
SEQ_BATCH = 50
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wconversion", "-Wsign-conversion", "-Wpedantic", "-Werror"]
NAMES = list(BLOCKS)
C_FILES = [gcc.DSP_C / "src" / f"{n}.c" for n in NAMES]
H_FILES = [gcc.INCLUDE / f"{n}.h" for n in NAMES] + [gcc.INCLUDE / "mc_dsp_util.h"]


@pytest.fixture(scope="module")
def lib():
    return cbridge.lib()


@pytest.fixture(scope="module")
def model():
    return {n: cls() for n, cls in BLOCKS.items()}


def _seq(m, seed, total):
    rng = np.random.default_rng(seed)
    batch = SEQ_BATCH if m.STATEFUL else total
    steps = max(total // batch, 1)
    return (_common.state_to_words(m.reset(batch)) if m.STATEFUL else None), sequences(m, rng, steps, batch)


# --- 1. random + corner vectors from random states --------------------------------


@pytest.mark.gcc
@pytest.mark.parametrize("name", NAMES)
def test_c_equals_model_random(lib, model, name):
    m = model[name]
    rng = np.random.default_rng(11)
    st, ins = random_state(m, rng, N_VECTORS), random_inputs(m, rng, N_VECTORS)
    assert ins.shape[2] >= N_VECTORS
    want, _ = model_case(m, st, ins)
    got, _ = c_case(m, st, ins, handle=lib)
    n, report = compare(m, got, want, "random vectors")
    assert n == 0, report


@pytest.mark.gcc
@pytest.mark.parametrize("eso_input", ESO_INPUTS)
def test_c_equals_model_with_each_eso_input(lib, eso_input):
    """mc_eso driven by each input (coefficient eso_input: 0 iq_ref, 1 aligned, 2 measured,
    the FPGA's i_q), what a spec's dsp.eso_input or a run-time write sets: random vectors and
    sequences, every state field, == -- and the input really changes z1 (against the next one)."""
    base = BLOCKS["mc_eso"]()
    k = ESO_INPUTS.index(eso_input)
    m = BLOCKS["mc_eso"](_common.retuned(base.params, {"eso_input": k}))
    other = BLOCKS["mc_eso"](_common.retuned(base.params, {"eso_input": (k + 1) % len(ESO_INPUTS)}))
    assert m.input == k and other.input != k
    rng = np.random.default_rng(12 + k)
    st, ins = random_state(m, rng, N_VECTORS), random_inputs(m, rng, N_VECTORS)
    want, _ = model_case(m, st, ins)
    got, _ = c_case(m, st, ins, handle=lib)
    n, report = compare(m, got, want, f"random vectors, {eso_input} input")
    assert n == 0, report
    s0, seq = _seq(m, 13 + k, N_STEPS)
    want, _ = model_case(m, s0, seq)
    got, _ = c_case(m, s0, seq, handle=lib)
    n, report = compare(m, got, want, f"sequences, {eso_input} input")
    assert n == 0, report
    (_, trace_other, _), _ = model_case(other, s0, seq)
    assert not np.array_equal(trace_other, want[1])  # the other input gives other estimates


# --- 2. stateful sequences: every state field after every step --------------------


@pytest.mark.gcc
@pytest.mark.parametrize("name", NAMES)
def test_c_equals_model_sequences(lib, model, name):
    m = model[name]
    s0, seq = _seq(m, 12, N_STEPS)
    assert seq.shape[1] * seq.shape[2] >= N_STEPS
    want, _ = model_case(m, s0, seq)
    got, _ = c_case(m, s0, seq, handle=lib)
    n, report = compare(m, got, want, "sequences")
    assert n == 0, report
    if m.STATEFUL:  # the sequences really exercise the limit and its release
        for j, (o, _) in enumerate(m.OUTPUTS):
            if o == "sat":
                assert (want[0][j] != 0).any() and (want[0][j] == 0).any()


# --- 3. the standalone runner under UBSan + ASan -----------------------------------


def _runner_records(model):
    recs = []
    for k, (_name, m) in enumerate(model.items()):
        rng = np.random.default_rng(100 + k)
        recs.append((m, random_state(m, rng, N_SAN), random_inputs(m, rng, N_SAN)))
        recs.append((m, *_seq(m, 200 + k, 20000)))
    return recs


def _check_runner(exe, model, tmp_path):
    recs = _runner_records(model)
    proc, results = cbridge.run_runner(exe, recs, tmp_path, env=cbridge.sanitizer_env())
    assert proc.returncode == 0 and "runtime error" not in proc.stderr and "Sanitizer" not in proc.stderr, proc.stderr[
        -3000:
    ]
    assert len(results) == len(recs)
    for (m, st, ins), (status, out, tr, fin) in zip(recs, results):
        assert status == 0
        want = model_case(m, st, ins)[0]
        got = (out, tr if m.STATEFUL else None, fin if m.STATEFUL else None)
        n, report = compare(m, got, want, "sanitized runner")
        assert n == 0, report


@pytest.mark.gcc
def test_sanitized_runner_equals_model(model, tmp_path):
    _check_runner(cbridge.build_runner(sanitize=True), model, tmp_path)


# --- 4. strict builds, portability, contract, layout --------------------------------


@pytest.mark.gcc
def test_sources_compile_strict(tmp_path):
    """Every block source alone, -O0/-O2/-O3, with extra warnings; and for a
    32-bit target when this gcc can (the meaning must not depend on `int`)."""
    extra = [*EXTRA_WARNINGS, "-Wvla"]
    for opt in ("-O0", "-O2", "-O3"):
        for src in C_FILES:
            cmd = ["gcc", *STRICT, *extra, opt, f"-I{gcc.INCLUDE}", "-c", str(src), "-o", str(tmp_path / "x.o")]
            p = subprocess.run(cmd, capture_output=True, text=True)
            assert p.returncode == 0 and p.stderr == "", f"{' '.join(cmd)}\n{p.stderr}"
    probe = subprocess.run(
        ["gcc", "-m32", "-ffreestanding", "-c", "-x", "c", "/dev/null", "-o", str(tmp_path / "p.o")],
        capture_output=True,
    )
    if probe.returncode == 0:
        for src in C_FILES:
            cmd = [
                "gcc",
                *STRICT,
                "-O2",
                "-m32",
                "-ffreestanding",
                f"-I{gcc.INCLUDE}",
                "-c",
                str(src),
                "-o",
                str(tmp_path / "x32.o"),
            ]
            p = subprocess.run(cmd, capture_output=True, text=True)
            assert p.returncode == 0 and p.stderr == "", f"{' '.join(cmd)}\n{p.stderr}"
    # (no C++ check: the generated mc_params.h uses C99 compound literals for formats)


def test_check_table_is_the_models(model):
    """mc_dsp_run's table: per block id (BLOCK_ID) the model's state words, inputs, outputs
    and whether it reads coefficients."""
    raw = ctypes.CDLL(str(cbridge.build_lib()))  # own handle: argtypes of its own
    raw.mc_dsp_shape.argtypes = [ctypes.c_int32, ctypes.c_void_p]
    shape = np.zeros(4, dtype=np.int64)
    for name, k in cbridge.BLOCK_ID.items():
        m = model[name]
        assert raw.mc_dsp_shape(k, shape.ctypes.data) == 0
        assert shape.tolist() == [cbridge._words(m), len(m.INPUTS), len(m.OUTPUTS), int(m.USES_COEFS)], name
    assert raw.mc_dsp_shape(len(BLOCKS), shape.ctypes.data) == -1 and raw.mc_dsp_shape(-1, shape.ctypes.data) == -1


def test_check_entry_point_refuses_bad_arguments(model):
    """-1 for an unknown block, -3 for a negative count or a null array the block uses;
    mc_power needs no state and mc_eso no outputs."""
    raw = ctypes.CDLL(str(cbridge.build_lib()))
    fn = raw.mc_dsp_run
    fn.restype = ctypes.c_int32
    fn.argtypes = [
        ctypes.c_int32,
        ctypes.c_void_p,
        ctypes.c_void_p,
        ctypes.c_int64,
        ctypes.c_int64,
        ctypes.c_void_p,
        ctypes.c_void_p,
        ctypes.c_void_p,
    ]
    buf = np.zeros(4096, dtype=np.int64)
    p = buf.ctypes.data
    ids = cbridge.BLOCK_ID
    assert fn(len(BLOCKS), p, None, 1, 1, p, p, None) == -1
    for name, k in ids.items():
        assert fn(k, p, None, 1, 1, p, p, p) == 0, name
        assert fn(k, p, None, -1, 1, p, p, None) == -3 and fn(k, p, None, 1, -1, p, p, None) == -3, name
        assert fn(k, p, None, 1, 1, None, p, None) == -3, name
        assert fn(k, None, None, 1, 1, p, p, None) == (-3 if model[name].STATEFUL else 0), name
        assert fn(k, p, None, 1, 1, p, None, None) == (-3 if model[name].OUTPUTS else 0), name


def test_src_holds_the_firmware_only():
    """dsp_c/src is exactly the firmware build; host-only C lives in dsp_c/host."""
    from firmware_model.sim.firmware import FW_SOURCES

    assert sorted((gcc.DSP_C / "src").glob("*.c")) == sorted(FW_SOURCES)


def _code(path: Path) -> str:
    code = re.sub(r"/\*.*?\*/", " ", path.read_text(), flags=re.S)
    return re.sub(r"//[^\n]*", " ", code)


@pytest.mark.parametrize("path", C_FILES + H_FILES, ids=lambda p: p.name)
def test_portability_rules(path):
    """No float, no malloc, no type whose width varies (`int`, `long`, ...),
    no mutable globals; `char` only in compile-time checks."""
    code = _code(path)
    words = re.findall(r"\b[A-Za-z_]\w*\b", code)
    for w in ("float", "double", "malloc", "calloc", "free", "int", "long", "short", "unsigned", "signed", "printf"):
        assert w not in words, f"{path.name} uses `{w}`"
    assert all(
        re.match(r"\s*typedef char mc_\w+_check\[", ln) for ln in code.splitlines() if re.search(r"\bchar\b", ln)
    )
    assert set(re.findall(r"#include\s*<([^>]+)>", code)) <= {"stdint.h"}
    # file scope: only types, macros, prototypes and functions -- no object definitions
    assert not re.search(
        r"^(static\s+)?(const\s+)?(int64_t|int32_t|uint\w+|mc_\w+_t)\s+\w+\s*(=|;|\[)", code, flags=re.M
    ), f"{path.name} defines a global"


def _contract(text: str, prefix: str) -> list[str]:
    lines = [
        ln[len(prefix) :] if ln.startswith(prefix) else ln.replace(prefix.rstrip(), "", 1).strip()
        for ln in text.splitlines()
    ] + [""]
    start = next(i for i, ln in enumerate(lines) if ln.startswith("Scaling and overflow"))
    end = next(i for i in range(start + 1, len(lines)) if lines[i].strip() in ("", "/"))  # blank or */
    return [ln.rstrip() for ln in lines[start:end]]


@pytest.mark.parametrize("name", NAMES)
def test_contract_paragraph_identical(name):
    import importlib

    py = _contract(importlib.import_module(f"firmware_model.dsp.{name}").__doc__, "")
    c = _contract((gcc.INCLUDE / f"{name}.h").read_text(), " * ")
    assert len(py) > 4 and py == c


def _c_fields(name: str, headers: dict[str, str]) -> list[str]:
    body = re.search(r"typedef struct \{(.*?)\}\s*" + name + r"_t;", headers[name], flags=re.S).group(1)
    body = re.sub(r"/\*.*?\*/", "", body, flags=re.S)
    out = []
    for typ, field, arr in re.findall(r"(\w+)\s+(\w+)(\[\w+\])?;", body):
        if typ.startswith("mc_") and typ != "int64_t":
            out += [f"{field}.{f}" for f in _c_fields(typ[:-2], headers)]
        else:
            assert typ == "int64_t", f"{name}.{field}: {typ}"
            out += [f"{field}[{j}]" for j in range(_len(arr))] if arr else [field]
    return out


def _len(arr: str) -> int:
    from firmware_model.spec.params import default_params

    assert arr == "[MC_MOVING_AVERAGE_LEN]", arr
    return int(default_params().spec["dsp"]["moving_average_len"])


@pytest.mark.parametrize("name", [n for n in NAMES if BLOCKS[n].STATEFUL])
def test_struct_fields_equal_dataclass(model, name):
    headers = {n: (gcc.INCLUDE / f"{n}.h").read_text() for n in NAMES}
    assert _c_fields(name, headers) == _common.field_names(model[name].reset(1))


# --- 5. the checks catch a wrong model; the budget check refuses wide formats --------


class _WrongLimit:
    """The current limit one iq_ref LSB too high."""

    @staticmethod
    def apply(m):
        m.lim += 1 << (m.u_fmt.f - m.iq_fmt.f)


@pytest.mark.gcc
@pytest.mark.parametrize(
    "name,mutate",
    [
        ("mc_power", lambda m: m.tab.__setitem__(7, m.tab[7] + 1)),  # one table entry off by one
        ("mc_ma_deriv", lambda m: setattr(m, "de_fmt", FixFmt(1, 1, 39))),  # one fractional bit short
        ("mc_eso", lambda m: setattr(m, "l1", m.l1 + 1)),  # coefficient off by one code
        ("mc_rcsmc", _WrongLimit.apply),
        ("mc_csmc", lambda m: setattr(m, "c3ts", m.c3ts - 1)),
        ("mc_vel_pi", lambda m: setattr(m, "c5ts_fmt", FixFmt(0, -4, 33))),  # wrong coefficient scaling
        ("mc_pos_pi", lambda m: setattr(m, "kp", m.kp + 1)),
    ],
)
def test_wrong_model_is_caught(lib, name, mutate):
    m = BLOCKS[name]()
    mutate(m)
    rng = np.random.default_rng(5)
    n_vec = min(N_VECTORS, 200000)
    st, ins = random_state(m, rng, n_vec), random_inputs(m, rng, n_vec)
    bad_random = compare(m, c_case(m, st, ins, handle=lib)[0], model_case(m, st, ins)[0], "random")[0]
    s0, seq = _seq(m, 6, min(N_STEPS, 20000))
    bad_seq = compare(m, c_case(m, s0, seq, handle=lib)[0], model_case(m, s0, seq)[0], "seq")[0]
    assert bad_random + bad_seq > 0


def test_budget_refuses_too_wide_formats(tmp_path):
    from firmware_model.build import load_params
    from firmware_model.spec.schema import SpecError, default_spec_path

    for name in NAMES:  # the shipped formats pass the 63-bit check (done in every constructor)
        BLOCKS[name]()
    spec = tmp_path / "wide.toml"
    spec.write_text(
        default_spec_path()
        .read_text()
        .replace("pi_c4          = { sif = [0, 12, 16] }", "pi_c4          = { sif = [0, 16, 16] }")
    )
    # the loader builds every block once, so the spec is refused there, naming the coefficient
    with pytest.raises(SpecError, match=r"mc_vel_pi cannot compute.*mc_fix_mult.*65 bits.*pi_c4 \(0,16,16\)"):
        load_params(spec)


# --- 6. verify_c, as `hilkit verify c` calls it ----------------------------------------


@pytest.mark.gcc
def test_verify_c_api(lib):
    res = verify_c(None, vectors=20000, handle=lib)
    assert [r["block"] for r in res] == NAMES
    for r in res:
        assert r["mismatches"] == 0, r["report"]
        assert r["vectors"] == 20000 and r["steps"] >= 2000
        assert r["model_steps_per_s"] > 0 and r["c_steps_per_s"] > 0
    with pytest.raises(ValueError, match="unknown block"):
        verify_c("mc_nope", 10)
