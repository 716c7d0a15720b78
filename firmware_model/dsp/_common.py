"""Shared pieces of the bit-true DSP blocks: formats from the params, state
layout (the C struct as int64 words), the conditional-integration tail of the
velocity controllers.

Every block keeps its state in a dataclass whose fields are int64 arrays of
shape ``(batch,)`` (a history of ``N`` samples is one field of shape
``(N, batch)``; a sub-block's state is a nested dataclass).  The C struct
``mc_<block>_t`` has the same fields, in the same order, all ``int64_t``, so
an array of structs is exactly an int64 matrix ``(batch, words)``:
:func:`state_to_words` / :func:`words_to_state` convert between the two.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from firmware_model.block import Block
from firmware_model.spec.params import Params

from ..mc_fix import FixFmt, Ovf, Rnd, mc_fix_add, mc_fix_resize, mc_fix_sub

FLOOR, HALF_UP = Rnd.FLOOR, Rnd.HALF_UP
SAT, WRAP = Ovf.SAT, Ovf.WRAP
#: Sign codes (-1, 0, +1) as a fixed-point value: (1,1,0) holds -2..1.
SGN_FMT = FixFmt(1, 1, 0)
#: The integer 1 as a format/code pair (for "1.0 in format X" via mc_fix_resize).
ONE_FMT = FixFmt(0, 1, 0)


class DspBlock(Block):
    """Base of the DSP block models (:class:`firmware_model.block.Block`).  A DSP block
    computes within its caller's step (``LATENCY`` None); ``USES_COEFS``: its C step takes
    an ``mc_dsp_coefs_t`` (the run-time coefficient set); the format ``"sign"`` is a
    {-1, 0, +1} output (``sat``)."""

    USES_COEFS: bool = True

    def fmt(self, name: str) -> FixFmt:
        return SGN_FMT if name == "sign" else super().fmt(name)


def sig(p: Params, name: str) -> FixFmt:
    return p.signals[name].fmt


def coef(p: Params, name: str) -> tuple[int, FixFmt]:
    c = p.coefs[name]
    return c.code, c.fmt


# --- run-time coefficient sets (mc_dsp_coefs_t) -------------------------------


def dsp_coef_names(p: Params) -> list[str]:
    """The fields of the C ``mc_dsp_coefs_t`` in order: every ``dsp`` coefficient, spec order."""
    return [c.name for c in p.coefs.values() if c.target == "dsp"]


def coef_words(p: Params) -> np.ndarray:
    """``p``'s ``mc_dsp_coefs_t`` as int64 words (what the C ``mc_dsp_run`` takes)."""
    return np.array([p.coefs[n].code for n in dsp_coef_names(p)], dtype=np.int64)


def retuned(p: Params, codes: Mapping[str, int]) -> Params:
    """``p`` with the coefficient codes of ``codes`` (name -> code) replaced: what a parameter
    write does to the firmware.  Formats (the datapath contract) and the spec hash (the
    firmware's identity) stay; every code must be inside its format.  The models built from
    the result run with the new codes."""
    new = dict(p.coefs)
    for name, code in codes.items():
        if name not in new:
            raise ValueError(f"unknown coefficient {name!r} (known: {', '.join(new)})")
        c = new[name]
        if isinstance(code, bool) or not isinstance(code, (int, np.integer)):
            raise TypeError(f"{name}: integer code expected, got {code!r}")
        if not c.fmt.min_code <= int(code) <= c.fmt.max_code:
            raise ValueError(f"{name} code {int(code)} outside its format {c.fmt}")
        new[name] = dataclasses.replace(c, code=int(code))
    return dataclasses.replace(p, coefs=new)


def zeros(batch: int) -> np.ndarray:
    return np.zeros(batch, dtype=np.int64)


def ref_delta(w_ref, w_ref_prev, w_ref_primed, w_fmt: FixFmt, d_fmt: FixFmt):
    """Delta omega_ref[k] = omega_ref[k] - omega_ref[k-1], zero at the first step after reset."""
    d = mc_fix_sub(w_ref, w_fmt, w_ref_prev, w_fmt, d_fmt, FLOOR, SAT)
    return np.where(w_ref_primed != 0, d, 0)


def cond_integrate(base, base_fmt: FixFmt, s1, inc, s1_fmt: FixFmt, lim: int, u_fmt: FixFmt):
    """The conditional integration of docs/algorithms.md, on codes.

    ``base`` = every term but the integrator (in ``base_fmt``), ``s1`` the
    integrator, ``inc`` this step's increment (both in ``s1_fmt``), ``lim``
    the limit's code in ``u_fmt``.  Returns (new s1, u, sat) with ``u`` the
    realised unlimited output in ``u_fmt`` and ``sat`` in {-1, 0, +1}."""
    s1_try = mc_fix_add(s1, s1_fmt, inc, s1_fmt, s1_fmt, FLOOR, SAT)
    u_try = mc_fix_add(base, base_fmt, s1_try, s1_fmt, u_fmt, FLOOR, SAT)
    hold = ((u_try > lim) & (inc > 0)) | ((u_try < -lim) & (inc < 0))
    s1_new = np.where(hold, s1, s1_try)
    u = np.where(hold, mc_fix_add(base, base_fmt, s1, s1_fmt, u_fmt, FLOOR, SAT), u_try)
    sat = (u > lim).astype(np.int64) - (u < -lim)
    return s1_new, u, sat


def limit_code(code: int, fmt: FixFmt, u_fmt: FixFmt) -> int:
    """A non-negative limit's code in ``u_fmt`` (exact when u_fmt has at least fmt's fractional bits)."""
    return int(mc_fix_resize(code, fmt, u_fmt, FLOOR, SAT))


# --- state layout ---------------------------------------------------------------


def state_words(state) -> int:
    """int64 words of one element of the C struct."""
    n = 0
    for f in dataclasses.fields(state):
        v = getattr(state, f.name)
        if dataclasses.is_dataclass(v):
            n += state_words(v)
        else:
            n += 1 if v.ndim == 1 else v.shape[0]
    return n


def state_field(signal: str | None) -> Any:
    """A state field holding codes of the spec signal format ``signal`` (None: a flag or count,
    no format): the format is declared once, where the field is, for whoever reads the state by
    name (:func:`field_signals`: the A2L's measurements)."""
    return dataclasses.field(metadata={"signal": signal})


def field_signals(state, prefix: str = "") -> list[tuple[str, str | None]]:
    """(flat field name, signal format of :func:`state_field`) in C order (``ma.e_hist[3]``, ``s1`` ...)."""
    out: list[tuple[str, str | None]] = []
    for f in dataclasses.fields(state):
        v = getattr(state, f.name)
        if dataclasses.is_dataclass(v):
            out += field_signals(v, f"{prefix}{f.name}.")
            continue
        signal = f.metadata["signal"]
        if v.ndim == 1:
            out.append((prefix + f.name, signal))
        else:
            out += [(f"{prefix}{f.name}[{j}]", signal) for j in range(v.shape[0])]
    return out


def field_names(state, prefix: str = "") -> list[str]:
    """Flat field names, C order (``ma.e_hist[3]``, ``s1`` ...)."""
    return [name for name, _ in field_signals(state, prefix)]


def state_columns(state) -> list[np.ndarray]:
    cols = []
    for f in dataclasses.fields(state):
        v = getattr(state, f.name)
        if dataclasses.is_dataclass(v):
            cols += state_columns(v)
        elif v.ndim == 1:
            cols.append(v)
        else:
            cols += list(v)
    return cols


def state_to_words(state) -> np.ndarray:
    """The state as the C array of structs: int64 ``(batch, words)``."""
    return np.ascontiguousarray(np.stack(state_columns(state), axis=1), dtype=np.int64)


def words_to_state(template, words: np.ndarray):
    """A state like ``template`` (any batch) filled from ``(batch, words)``."""
    words = np.asarray(words, dtype=np.int64)
    pos = 0

    def build(t):
        nonlocal pos
        kw = {}
        for f in dataclasses.fields(t):
            v = getattr(t, f.name)
            if dataclasses.is_dataclass(v):
                kw[f.name] = build(v)
            elif v.ndim == 1:
                kw[f.name] = words[:, pos].copy()
                pos += 1
            else:
                m = v.shape[0]
                kw[f.name] = np.ascontiguousarray(words[:, pos : pos + m].T)
                pos += m
        return type(t)(**kw)

    st = build(template)
    if pos != words.shape[1]:
        raise ValueError(f"{words.shape[1]} words, the state has {pos}")
    return st
