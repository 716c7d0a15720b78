"""The stimulus of the VHDL checks: the vector streams a block's bench reads.

:func:`stream_vectors` makes a block's streams from its model: the model's
corners, then random codes over every input's full range, with random
bubbles of ``in_valid = '0'`` (:func:`bubbles`); for a stateful block,
sequences of steps each from reset.  The expected codes come from the model
only.  ``mc_pwm`` (a free-running counter, not a valid-strobe block) is
streamed with a data row every clock (:class:`PwmStream`).
:mod:`.stream` writes a :class:`Stream` to a vector file.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..fpga._block import FpgaBlock

#: fraction of rows with in_valid = '0' in the streams (exercises the valid strobe)
BUBBLE_RATE = 1 / 16
#: reset cycles before each sequence of a stateful block
RESET_CYCLES = 2
#: an input of a block with II > 1 arrives late (at BUBBLE_RATE) by 1 ..
#: LATE_MAX clocks: once the block is idle every further clock is the same
#: idle clock (it was 1 .. 2 II - 1, ~6 % of the PI's simulated clocks)
LATE_MAX = 8


def bubbles(n: int, rng: np.random.Generator, rate: float = BUBBLE_RATE) -> np.ndarray:
    """in_valid per row for ``n`` valid vectors: ones, with a zero before a
    vector at ``rate`` (the first 64 back to back)."""
    gaps = rng.random(n) < rate
    gaps[:64] = False
    valid = np.ones(n + int(gaps.sum()), dtype=np.int64)
    valid[np.flatnonzero(gaps) + np.arange(int(gaps.sum()))] = 0
    return valid


@dataclass
class Stream:
    """One vector file: per row ``valid``, the input codes (junk where
    ``valid = 0``) and the expected codes, ``reset`` cycles of ``rst = '1'``
    before the row (an ``R`` line) and ``wait`` idle cycles after it (a ``W``
    line, inputs held)."""

    valid: np.ndarray
    inputs: dict
    expected: dict
    reset: np.ndarray
    wait: np.ndarray

    @property
    def count(self) -> int:
        return int(np.sum(self.valid))

    def valid_inputs(self) -> dict:
        return {k: v[self.valid == 1] for k, v in self.inputs.items()}

    def valid_expected(self) -> dict:
        return {k: v[self.valid == 1] for k, v in self.expected.items()}


def _rows(model: FpgaBlock, vin: dict, vexp: dict, rng: np.random.Generator):
    """Rows for consecutive valid vectors (one sequence): bubbles (junk
    inputs with ``in_valid = '0'``) at :data:`BUBBLE_RATE`, and for a block
    with ``II > 1`` one junk row and then a ``W`` run after every vector, so
    inputs change while the block is busy but arrive every ``II`` cycles at
    the fastest (and 1 .. :data:`LATE_MAX` cycles later at random)."""
    n = len(next(iter(vin.values())))
    if model.II == 1:
        valid = bubbles(n, rng)
    else:
        valid = np.ones(n, dtype=np.int64)
    rows = len(valid)
    idx = np.clip(np.cumsum(valid) - 1, 0, None)
    junk = model.random_inputs(rng, rows)
    ins = {k: np.where(valid == 1, vin[k][idx] if n else 0, junk[k]) for k in vin}
    exps = {k: np.where(valid == 1, vexp[k][idx] if n else 0, 0) for k in vexp}
    wait = np.zeros(rows, dtype=np.int64)
    if model.II > 1:
        # a junk row after each vector, then the rest of II, sometimes more
        j_ins = model.random_inputs(rng, rows)
        ins = {k: np.stack([ins[k], j_ins[k]], axis=1).ravel() for k in ins}
        exps = {k: np.stack([exps[k], np.zeros(rows, np.int64)], axis=1).ravel() for k in exps}
        valid = np.stack([valid, np.zeros(rows, np.int64)], axis=1).ravel()
        extra = np.where(rng.random(rows) < BUBBLE_RATE, rng.integers(1, LATE_MAX + 1, rows), 0)
        wait = np.stack([np.zeros(rows, np.int64), model.II - 2 + extra], axis=1).ravel()
    return valid, ins, exps, wait


def stream_vectors(model: FpgaBlock, n: int, seed: int = 0, shards: int = 1) -> list[Stream]:
    """``shards`` independent streams covering ``max(n, corners)`` vectors
    (a stateless block) or the model's :meth:`~FpgaBlock.sequences` of
    about ``n`` steps (a stateful block: every sequence starts from reset,
    ``R`` lines, and is drained before the next)."""
    out = []
    if not model.STATEFUL:
        stim = model.stimulus(n, seed)
        total = len(next(iter(stim.values())))
        for j in range(shards):
            lo, hi = j * total // shards, (j + 1) * total // shards
            part = {k: v[lo:hi] for k, v in stim.items()}
            rng = np.random.default_rng([seed, j, 0xB0B])
            valid, ins, exps, wait = _rows(model, part, model.run(part), rng)
            out.append(Stream(valid, ins, exps, np.zeros(len(valid), np.int64), wait))
        return out
    seqs = model.sequences(n, seed)
    exp = model.run_sequences(seqs)
    n_seq = len(next(iter(seqs.values())))
    for j in range(shards):
        rng = np.random.default_rng([seed, j, 0xB0B])
        parts = []
        for q in range(j * n_seq // shards, (j + 1) * n_seq // shards):
            valid, ins, exps, wait = _rows(
                model, {k: v[q] for k, v in seqs.items()}, {k: v[q] for k, v in exp.items()}, rng
            )
            reset = np.zeros(len(valid), np.int64)
            reset[0] = RESET_CYCLES
            wait[-1] = max(wait[-1], model.LATENCY + 1)  # drained before the next reset
            parts.append((valid, ins, exps, reset, wait))
        cols = list(zip(*parts))  # valid, ins, exps, reset, wait: each over the sequences
        out.append(
            Stream(
                np.concatenate(cols[0]),
                _cat_ports(list(cols[1])),
                _cat_ports(list(cols[2])),
                np.concatenate(cols[3]),
                np.concatenate(cols[4]),
            )
        )
    return out


# --- mc_pwm: a free-running counter, every cycle checked --------------------------------------


def _cat_ports(segments: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Per port, the segments' arrays end to end."""
    return {key: np.concatenate([seg[key] for seg in segments]) for key in segments[0]}


class PwmStream:
    """``mc_pwm`` (``firmware_model/fpga/mc_pwm.py``) seen as a streamed
    block: every clock a data row (the compares sampled at the edge that
    ends it, the eight outputs the model gives after that edge), checked in
    the cycle after the edge; ``R`` lines restart the counter.  The
    generated bench (:func:`.bench.pwm_bench_vhdl`) marks that cycle with a
    registered ``in_valid and not rst``, so the shared scoreboard checks
    every output of every cycle (``LATENCY`` 1: the outputs are registered)
    and that none is missing or extra."""

    NAME = "mc_pwm"
    INPUTS = (("cmp_a", "pwm_compare"), ("cmp_b", "pwm_compare"), ("cmp_c", "pwm_compare"))
    OUTPUTS = tuple(
        (k, "pwm_compare" if k == "cnt" else "bit")
        for k in ("cnt", "adc_sample", "a_hi", "a_lo", "b_hi", "b_lo", "c_hi", "c_lo")
    )
    LATENCY = 1
    II = 1
    STATEFUL = True
    #: (period_g, dead_g, share of the cycles): the spec's own period and
    #: dead time (None), and scaled-down ones (many periods, dead time 0, 1,
    #: longer than some pulses, P = 1) -- the configurations of test_mc_pwm.py
    CONFIGS = ((None, None, 0.5), (10, 3, 0.2), (7, 20, 0.1), (1, 0, 0.1), (4, 1, 0.1))

    def __init__(self, params=None) -> None:
        from ..fpga.mc_pwm import mc_pwm
        from ..mc_fix import FixFmt

        self.model = mc_pwm(params)
        self.params = self.model.params
        self._fmt = {"pwm_compare": self.params.signals["pwm_compare"].fmt, "bit": FixFmt(0, 1, 0)}

    def in_fmts(self) -> dict:
        return {p: self._fmt[s] for p, s in self.INPUTS}

    def out_fmts(self) -> dict:
        return {p: self._fmt[s] for p, s in self.OUTPUTS}

    def streams(self, cycles: int, seed: int = 0) -> list[tuple[dict, Stream]]:
        """(generics, stream) per configuration: about ``cycles`` checked
        cycles in all, each configuration in segments from reset."""
        from ..fpga.mc_pwm import PHASES, mc_pwm

        out = []
        for j, (period, dead, share) in enumerate(self.CONFIGS):
            m = mc_pwm(self.params, period, dead)
            n = max(1, round(cycles * share))
            seg_len = min(n, max(4000, 16 * m.period))  # several resets, >= 8 periods each
            rng = np.random.default_rng([seed, j, 0x9A3])
            parts = []
            for lo in range(0, n, seg_len):
                k = min(seg_len, n - lo)
                cmp = m.stimulus(rng, k)
                exp = m.run(cmp)
                reset = np.zeros(k, np.int64)
                reset[0] = RESET_CYCLES
                wait = np.zeros(k, np.int64)
                wait[-1] = self.LATENCY + 1  # drained before the next reset
                parts.append(({f"cmp_{p}": cmp[p] for p in PHASES}, exp, reset, wait))
            st = Stream(
                np.ones(sum(len(q[2]) for q in parts), np.int64),
                _cat_ports([q[0] for q in parts]),
                _cat_ports([q[1] for q in parts]),
                np.concatenate([q[2] for q in parts]),
                np.concatenate([q[3] for q in parts]),
            )
            out.append((m.vhdl_generics(), st))
        return out
