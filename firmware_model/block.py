"""The one protocol of every bit-true block model, DSP and FPGA alike.

A block model is a class named like its C function or VHDL entity (``mc_eso`` models
``dsp_c/src/mc_eso.c``, ``mc_park`` models ``fpga_vhdl/mc_park.vhd``), as open-logic's
``olo_fix`` names its models.  It computes on integer codes only (numpy int64,
vectorised over a batch), with the formats of the spec it is built from:

    name       the stem (the C file / VHDL entity)
    INPUTS     ((port, format name), ...): the data inputs, in argument order
    OUTPUTS    ((port, format name), ...): the data outputs, in result order
    STATEFUL   True when an output depends on earlier inputs
    LATENCY    clock cycles from input to output (FPGA entities); None on the DSP,
               where a block computes within its caller's step
    reset(batch)          the state after reset of ``batch`` independent elements
                          (None for a stateless block)
    step(state, *inputs)  one step of every element: updates ``state`` in place and
                          returns the output codes, a tuple ordered like OUTPUTS
    block(*inputs)        a stateless block's step (no state to pass)
    run(inputs)           named input codes -> named output codes (a stateful block
                          runs them as one sequence from reset)
    run_sequences(inputs) (sequences, steps) input codes -> outputs of the same shape

Port names are the C arguments / VHDL ports; a format name is a signal of the spec's
``[formats.signals]`` (a block may add formats of its own, :meth:`Block.fmt`).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from firmware_model.mc_fix import FixFmt, unmonitored
from firmware_model.spec.params import Params, default_params

Ports = tuple[tuple[str, str], ...]


class Block:
    """Base of the block models (see the module doc)."""

    def __init_subclass__(cls, **kw: Any) -> None:
        super().__init_subclass__(**kw)
        cls.name = cls.__name__  # the stem, by construction

    name: ClassVar[str]
    INPUTS: Ports = ()  # class attributes (an instance may widen them: mc_current_loop's axes)
    OUTPUTS: Ports = ()
    STATEFUL: ClassVar[bool] = False
    LATENCY: Any = None  # a class attribute, or a property where the formats fix it

    def __init__(self, params: Params | None = None) -> None:
        self.params = params if params is not None else default_params()

    # --- formats -----------------------------------------------------------------------

    def fmt(self, name: str) -> FixFmt:
        """The format of a port's format name (a spec signal)."""
        return self.params.signals[name].fmt

    def in_fmts(self) -> dict[str, FixFmt]:
        return {port: self.fmt(f) for port, f in self.INPUTS}

    def out_fmts(self) -> dict[str, FixFmt]:
        return {port: self.fmt(f) for port, f in self.OUTPUTS}

    # --- computing ---------------------------------------------------------------------

    def reset(self, batch: int) -> Any:
        """The state after reset for ``batch`` elements; None for a stateless block."""
        if self.STATEFUL:  # pragma: no cover - every stateful block defines it
            raise NotImplementedError
        return None

    def step(self, state: Any, *inputs: Any) -> tuple:  # pragma: no cover - abstract
        raise NotImplementedError

    def __call__(self, *inputs: Any) -> tuple:
        """A stateless block's step."""
        if self.STATEFUL:
            raise TypeError(f"{self.name} is stateful: call step(state, ...)")
        return self.step(None, *inputs)

    def check(self) -> None:
        """One step on zero codes: a block is straight-line numpy code, so this makes every
        fixed-point primitive call it can make and checks its formats against the 63-bit
        budget (raises :class:`firmware_model.mc_fix.FixBudgetError`).  Blocks run it when
        built; a range monitor does not see its zeros."""
        with unmonitored():
            self.step(self.reset(1), *(np.zeros(1, np.int64) for _ in self.INPUTS))

    def run(self, inputs: dict[str, Any]) -> dict[str, np.ndarray]:
        """:meth:`step` on named input codes, returning named output codes; a stateful block
        runs the vectors as one sequence of steps from reset."""
        if self.STATEFUL:
            out = self.run_sequences({k: np.asarray(v, dtype=np.int64)[None, :] for k, v in inputs.items()})
            return {k: v[0] for k, v in out.items()}
        res = self.step(None, *(np.asarray(inputs[port], dtype=np.int64) for port, _ in self.INPUTS))
        return {port: np.asarray(o, dtype=np.int64) for (port, _), o in zip(self.OUTPUTS, res)}

    def run_sequences(self, inputs: dict[str, Any]) -> dict[str, np.ndarray]:
        """Input codes of shape (sequences, steps), each sequence from reset: the output
        codes, same shape (a loop over steps, numpy over sequences)."""
        args = [np.asarray(inputs[port], dtype=np.int64) for port, _ in self.INPUTS]
        n_seq, n_steps = args[0].shape
        st = self.reset(n_seq)
        out = {port: np.zeros((n_seq, n_steps), dtype=np.int64) for port, _ in self.OUTPUTS}
        for t in range(n_steps):
            res = self.step(st, *[a[:, t] for a in args])
            for (port, _), o in zip(self.OUTPUTS, res):
                out[port][:, t] = o
        return out
