"""A spec accepted for the firmware: its codes derived, and every block of both targets able to
compute with its formats.

The spec's own rules bound each format alone (:mod:`firmware_model.spec`); whether a block can
compute with it depends on the formats it combines, which only the blocks know.  Every command
(gen, spec show, check, sim in any mode, board) loads its spec through :func:`load_spec` or
:func:`load_params`, so each accepts or refuses a spec for the same reason.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from firmware_model.block import Block
from firmware_model.dsp import BLOCKS
from firmware_model.fpga.mc_current_loop import mc_current_loop
from firmware_model.mc_fix import FixBudgetError, FixFmt
from firmware_model.spec import schema
from firmware_model.spec.params import Params, derive
from firmware_model.spec.schema import SCHEMA, Spec, SpecError

__all__ = ["accept", "check_blocks", "load_params", "load_spec"]


def accept(spec: Spec) -> Params:
    """The Params of ``spec`` once its codes fit (:func:`~firmware_model.spec.params.derive`) and
    every block accepts its formats (:func:`check_blocks`); SpecError otherwise.  Checked once
    per spec (kept on it, as ``derive`` keeps its Params)."""
    params = derive(spec)
    if not spec.__dict__.get("_accepted"):
        check_blocks(params)
        object.__setattr__(spec, "_accepted", True)
    return params


def load_spec(path: str | Path | None = None) -> Spec:
    """The spec at ``path`` (default: the paper's drive), accepted (:func:`accept`)."""
    spec = schema.load(path)
    accept(spec)
    return spec


def load_params(path: str | Path | None = None) -> Params:
    """The Params of the spec at ``path`` (default: the paper's drive), accepted (:func:`accept`)."""
    return accept(schema.load(path))


def check_blocks(params: Params) -> None:
    """Refuse (:class:`SpecError`) formats or sizes that a block of the firmware refuses, or that
    make a fixed-point primitive's full-precision intermediate exceed the 63-bit budget.

    The spec's own rules bound each format alone; whether a block can compute with it depends
    on the formats it combines (a 63-bit ``omega`` is legal, but ``omega_ref - omega`` needs
    64 bits).  Every block of both targets -- the FPGA's current loop and each DSP block --
    is built and stepped once on zero codes (:meth:`firmware_model.block.Block.check`): the
    blocks are straight-line numpy code, so one step makes every primitive call of every mode
    and controller, and the budget of a call depends on its formats only.  The C firmware relies on this check (mc_fix.h), and so do
    ``hilkit sim --mode fixed|sil|cosim``, which would otherwise stop inside a run."""
    blocks: tuple[type[Block], ...] = (mc_current_loop, *BLOCKS.values())
    for cls in blocks:
        try:
            cls(params).check()
        except FixBudgetError as e:
            raise SpecError(params.spec.path, *_budget_refusal(params, cls.name, e)) from None
        except ValueError as e:  # a block's own format rule, e.g. theta_mech's F = encoder_bits
            raise SpecError(params.spec.path, _key_named_in(params, str(e)), f"the firmware refuses it: {e}") from None


def _spec_keys(params: Params) -> dict[int, tuple[str, FixFmt]]:
    """id(format object) -> (spec key, format) of every format the spec declares: the blocks
    compute with the spec's own objects (as the range monitor relies on too)."""
    keys = {id(s.fmt): (f"formats.signals.{n}", s.fmt) for n, s in params.spec.signals.items()}
    keys.update({id(f): (f"formats.coefficients.{n}", f) for n, f in params.spec.coef_fmts.items()})
    return keys


def _budget_refusal(params: Params, block: str, e: FixBudgetError) -> tuple[str, str]:
    """(key, reason) of a primitive call over the budget.  The key: the widest spec format among
    the call's inputs (they make the full-precision intermediate), or its result when the
    intermediate is the shift to the result's fractional bits; when none of them is a spec
    format with the intermediate's fractional bits (the inputs are themselves intermediates),
    the widest spec format that has them."""
    keys = _spec_keys(params)
    named = [keys[id(f)] for f in e.operands if id(f) in keys]
    *inputs, result = e.operands or (None,)
    culprits = list(inputs)
    if result is not None and e.fmt is not None and e.fmt.f == result.f and all(e.fmt.f > x.f for x in inputs):
        culprits = [result]
    blame = [keys[id(f)] for f in culprits if id(f) in keys] or named
    if e.fmt is not None and not any(f.f == e.fmt.f for _, f in named):
        blame = [kf for kf in keys.values() if kf[1].f == e.fmt.f] or blame
    key = max(blame, key=lambda kf: kf[1].width)[0] if blame else "formats"
    ops = ", ".join(f"{k.rpartition('.')[2]} {f}" for k, f in dict.fromkeys(named))
    return key, f"{block} cannot compute with it: {e}{f' (with {ops})' if ops else ''}; narrow the format"


def _key_named_in(params: Params, message: str) -> str:
    """The spec key a block's refusal names first (a format or a value), else ``formats``."""
    names = {n: f"formats.signals.{n}" for n in params.spec.signals}
    names.update({n: f"formats.coefficients.{n}" for n in params.spec.coef_fmts})
    names.update({f"{sec}.{k}": f"{sec}.{k}" for sec, keys in SCHEMA.items() for k in keys})
    hits = [
        (m.start(), -len(n), key)
        for n, key in names.items()
        for m in [re.search(rf"(?<![\w.]){re.escape(n)}(?!\w)", message)]
        if m
    ]
    return min(hits)[2] if hits else "formats"
