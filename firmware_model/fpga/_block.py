"""What every bit-true FPGA block model shares.

One class per VHDL entity, with the entity's name (``mc_park`` models
``fpga_vhdl/mc_park.vhd``), as in en_cl_fix / open-logic ``olo_fix``.  A block
computes on integer codes only (numpy int64, vectorised over a batch); its
ports, their formats (spec signal names) and its pipeline timing are class
attributes, so the benches drive and read the VHDL ports by the same names as
the model's arguments, in the same order.

Timing contract of every block entity (stated here once, tested per block):
    ``clk`` rising edge, synchronous active-high ``rst``.  The entity samples
    its inputs in every cycle in which ``in_valid = '1'`` and presents the
    result ``LATENCY`` cycles later, with ``out_valid = '1'`` for exactly that
    one cycle (a valid-strobe pipeline without back-pressure: the current loop
    needs one result per PWM period, thousands of clocks apart).  It accepts a
    new input every ``II`` cycles (``II = 1``: one result per clock when fed
    back to back; a block with ``II > 1`` ignores ``in_valid`` while busy).
    Outputs hold their last value while ``out_valid = '0'``.

    A stateful block (``STATEFUL``: the current PI) computes one step per
    accepted input from its state, which ``rst`` clears; its model holds the
    state explicitly (:meth:`Block.reset`, :meth:`Block.step`) and runs a
    batch of independent sequences side by side, each from reset
    (:meth:`Block.run_sequences`, vectorised over the sequences).
"""

from __future__ import annotations

import itertools

import numpy as np

from firmware_model.block import Block
from firmware_model.mc_fix import FixFmt


def corner_codes(fmt: FixFmt) -> list[int]:
    """Interesting codes of ``fmt``: the extremes, their neighbours, around zero."""
    c = {fmt.min_code, fmt.min_code + 1, fmt.max_code, fmt.max_code - 1, 0, 1, fmt.max_code // 2, fmt.max_code // 2 + 1}
    if fmt.s:
        c |= {-1, fmt.min_code // 2, fmt.min_code // 2 - 1}
    return sorted(x for x in c if fmt.min_code <= x <= fmt.max_code)


class FpgaBlock(Block):
    """Base of the FPGA block models (:class:`firmware_model.block.Block`): the timing
    contract above and the stimulus every VHDL check draws from the port formats."""

    # LATENCY and II: read-only; a block sets them as class attributes, or as properties
    # where its formats fix them (mc_current_pi, mc_current_loop)
    @property
    def LATENCY(self) -> int:  # noqa: N802 -- the VHDL generic's name
        """Clock cycles from an input cycle (in_valid = '1') to its output cycle (out_valid = '1')."""
        return 1

    @property
    def II(self) -> int:  # noqa: N802
        """Initiation interval: clock cycles between accepted inputs at full rate."""
        return 1

    # --- stateful blocks -------------------------------------------------------------

    def sequences(self, n: int, seed: int = 0) -> dict[str, np.ndarray]:
        """About ``n`` steps of stimulus for a stateful block as (sequences,
        steps) arrays; by default random codes in sequences of 500."""
        rng = np.random.default_rng([seed, 0x5E9])
        n_seq = max(1, -(-n // 500))
        flat = self.random_inputs(rng, n_seq * 500)
        return {k: v.reshape(n_seq, 500) for k, v in flat.items()}

    # --- stimulus ----------------------------------------------------------------------

    def random_inputs(self, rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
        """``n`` input vectors, every port uniform over its format's full code range."""
        return {
            port: rng.integers(f.min_code, f.max_code, n, endpoint=True, dtype=np.int64)
            for port, f in self.in_fmts().items()
        }

    def corner_inputs(self) -> dict[str, np.ndarray]:
        """Every combination of the corner codes of the inputs (extremes,
        most negative code, zero)."""
        fmts = list(self.in_fmts().values())
        rows = np.array(list(itertools.product(*[corner_codes(f) for f in fmts])), dtype=np.int64)
        return {port: rows[:, k].copy() for k, (port, _) in enumerate(self.INPUTS)}

    def tie_inputs(self, rng: np.random.Generator, n: int) -> dict[str, np.ndarray] | None:
        """``n`` random vectors whose exact results fall on (or next to) a
        rounding tie, where HALF_UP differs from HALF_EVEN or a wrong
        constant -- uniform random codes reach ties only about once in
        2**(dropped bits).  None when the block has no reachable ties."""
        return None

    def stimulus(self, n: int, seed: int = 0) -> dict[str, np.ndarray]:
        """Corners first, then rounding ties (1/8 of ``n``), then uniform
        random vectors: ``max(n, corners)`` vectors."""
        rng = np.random.default_rng([seed, 0x4D43])
        parts = [self.corner_inputs()]
        left = n - len(next(iter(parts[0].values())))
        ties = self.tie_inputs(rng, max(0, left) // 8) if left > 0 else None
        if ties is not None:
            parts.append(ties)
            left -= len(next(iter(ties.values())))
        parts.append(self.random_inputs(rng, max(0, left)))
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
