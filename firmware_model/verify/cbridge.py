"""The C twins of the DSP blocks (dsp_c/src/mc_<block>.c), built by gcc and
called through the host-side arrays-in/arrays-out check entry point
``mc_dsp_run`` (dsp_c/host/mc_dsp_check.c; ctypes, one call per batch of
sequences), and the standalone runner ``mc_dsp_runner`` for sanitizer builds.

Array layout (also the model side of :func:`run_model`): ``state`` is the C
array of structs as int64 ``(batch, words)``; ``inputs`` ``(n_in, steps,
batch)``; ``outputs`` ``(n_out, steps, batch)``; ``trace`` ``(steps, batch,
words)`` = every state after every step.  The blocks that take coefficient codes
(``uses_coefs``) get the model's own set (:func:`._common.coef_words` of ``model.params``),
so a model built from :func:`._common.retuned` Params is checked against C running the same
codes; ``default_coefs=True`` passes null instead (C's compiled-in set, mc_params.h).
"""

from __future__ import annotations

import ctypes
import os
import subprocess
from pathlib import Path

import numpy as np

from firmware_model.dsp import BLOCKS
from firmware_model.dsp._common import coef_words, state_to_words, state_words, words_to_state
from firmware_model.verify import gcc

SRC = gcc.DSP_C / "src"
#: Firmware sources of the blocks (portable C99).
DSP_SOURCES = tuple(SRC / f"{name}.c" for name in BLOCKS)
#: The check library: the host-side entry point mc_dsp_run over the blocks.
CHECK_SOURCES = (gcc.HOST / "mc_dsp_check.c", *DSP_SOURCES)
RUNNER_SOURCES = (gcc.HOST / "mc_dsp_runner.c", *CHECK_SOURCES)
#: Block ids of mc_dsp_run (MC_<BLOCK>_ID of dsp_c/host/mc_dsp_check.h).
BLOCK_ID = {name: k for k, name in enumerate(BLOCKS)}

_I64P = np.ctypeslib.ndpointer(dtype=np.int64, flags="C_CONTIGUOUS")
_libs: dict[Path, ctypes.CDLL] = {}


def build_lib(extra_flags=(), sources=CHECK_SOURCES, name: str = "mc_dsp") -> Path:
    return gcc.build_shared(sources, name, extra_flags=extra_flags)


def lib(path: Path | None = None) -> ctypes.CDLL:
    """ctypes handle of the DSP blocks' shared library (built on demand)."""
    path = path or build_lib()
    h = _libs.get(path)
    if h is None:
        h = ctypes.CDLL(str(path))
        h.mc_dsp_run.restype = ctypes.c_int32
        h.mc_dsp_run.argtypes = [
            ctypes.c_int32,
            ctypes.c_void_p,
            ctypes.c_void_p,
            ctypes.c_int64,
            ctypes.c_int64,
            _I64P,
            ctypes.c_void_p,
            ctypes.c_void_p,
        ]
        _libs[path] = h
    return h


def _ptr(a: np.ndarray | None):
    return None if a is None else a.ctypes.data_as(ctypes.c_void_p)


def _words(model) -> int:
    return state_words(model.reset(1)) if model.STATEFUL else 0


def run_c(
    model, state: np.ndarray | None, inputs: np.ndarray, trace: bool = True, handle=None, default_coefs: bool = False
):
    """The C block over ``inputs`` (n_in, steps, batch) from ``state``
    (batch, words) -- updated in place, with the model's coefficient set (C's compiled-in
    one when ``default_coefs``).  Returns (outputs, trace or None)."""
    h = handle or lib()
    inputs = np.ascontiguousarray(inputs, dtype=np.int64)
    n_in, steps, batch = inputs.shape
    if n_in != len(model.INPUTS):
        raise ValueError(f"{model.name}: {n_in} inputs, expected {len(model.INPUTS)}")
    out = np.zeros((max(len(model.OUTPUTS), 1), steps, batch), dtype=np.int64)
    w = _words(model)
    if not model.STATEFUL:
        state = None  # the stateless block has no state and no trace
    elif state is None or state.shape != (batch, w) or state.dtype != np.int64 or not state.flags.c_contiguous:
        raise ValueError(f"{model.name}: state must be C-contiguous int64 ({batch}, {w})")
    tr = np.zeros((steps, batch, w), dtype=np.int64) if trace and model.STATEFUL else None
    cw = coef_words(model.params) if model.USES_COEFS and not default_coefs else None  # held until the call returns
    status = h.mc_dsp_run(
        BLOCK_ID[model.name], _ptr(state), _ptr(cw), batch, steps, inputs.reshape(-1), _ptr(out), _ptr(tr)
    )
    if status:
        raise RuntimeError(f"mc_dsp_run({model.name}) returned {status}")
    return out[: len(model.OUTPUTS)], tr


def run_model(model, state_words_: np.ndarray | None, inputs: np.ndarray, trace: bool = True):
    """The model over the same arrays as :func:`run_c` (state updated in place)."""
    inputs = np.asarray(inputs, dtype=np.int64)
    n_in, steps, batch = inputs.shape
    out = np.zeros((len(model.OUTPUTS), steps, batch), dtype=np.int64)
    if not model.STATEFUL:
        res = model.step(None, *inputs.reshape(n_in, -1))
        for j, o in enumerate(res):
            out[j] = o.reshape(steps, batch)
        return out, None
    if state_words_ is None:
        raise ValueError(f"{model.name}: a stateful block needs its state words")
    st = words_to_state(model.reset(batch), state_words_)
    tr = np.zeros((steps, batch, state_words_.shape[1]), dtype=np.int64) if trace else None
    for t in range(steps):
        res = model.step(st, *inputs[:, t])
        for j, o in enumerate(res):
            out[j, t] = o
        if tr is not None:
            tr[t] = state_to_words(st)
    state_words_[...] = state_to_words(st)
    return out, tr


# --- the sanitizer runner ---------------------------------------------------------

_MARKER = 0x0102030405060708


def build_runner(sanitize: bool = True, extra_flags=()) -> Path:
    return gcc.build_exe(RUNNER_SOURCES, "mc_dsp_runner", sanitize=sanitize, extra_flags=extra_flags)


def run_runner(exe, records, workdir, env=None, timeout: float = 600):
    """``records``: list of (model, state (batch, words) or None, inputs); each block that
    takes coefficients runs with its model's set.  Returns (process, [(status, outputs, trace, final state)])."""
    workdir = Path(workdir)
    fin, fout = workdir / "dsp_in.bin", workdir / "dsp_out.bin"
    shapes = []
    with open(fin, "wb") as fp:
        fp.write(b"MCDSPIN2")
        np.array([_MARKER, len(records)], dtype=np.int64).tofile(fp)
        for model, state, inputs in records:
            inputs = np.ascontiguousarray(inputs, dtype=np.int64)
            n_in, steps, batch = inputs.shape
            w = _words(model)
            st = np.zeros((batch, 0), dtype=np.int64) if state is None else np.ascontiguousarray(state)
            n_out = len(model.OUTPUTS)
            coefs = coef_words(model.params) if model.USES_COEFS else np.zeros(0, dtype=np.int64)
            np.array([BLOCK_ID[model.name], batch, steps, w, n_in, n_out, 1, len(coefs)], dtype=np.int64).tofile(fp)
            coefs.tofile(fp)
            st.tofile(fp)
            inputs.tofile(fp)
            shapes.append((n_out, steps, batch, w))
    proc = subprocess.run([str(exe), str(fin), str(fout)], capture_output=True, text=True, env=env, timeout=timeout)
    results = []
    try:
        data = np.fromfile(fout, dtype=np.int64, offset=8)
        pos = 2
        for n_out, steps, batch, w in shapes:
            status = int(data[pos])
            pos += 1
            o = data[pos : pos + n_out * steps * batch].reshape(n_out, steps, batch)
            pos += o.size
            t = data[pos : pos + steps * batch * w].reshape(steps, batch, w)
            pos += t.size
            s = data[pos : pos + batch * w].reshape(batch, w)
            pos += s.size
            results.append((status, o, t, s))
    except (OSError, ValueError, IndexError):
        results = []
    return proc, results


def sanitizer_env() -> dict:
    return dict(
        os.environ,
        ASAN_OPTIONS="halt_on_error=1:detect_leaks=1:abort_on_error=0",
        UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1",
    )
