"""Cross-check of the DSP blocks' C twins against the bit-true model, from
code: :func:`verify_c` (what ``hilkit verify c`` runs), plus the stimulus
generators the tests share.

Two kinds of stimulus per block, both compared with ``==`` only:

* **random vectors**: ``n`` independent (state, input) pairs -- random valid
  states, random and corner input codes -- each stepped once (the block's
  stateless part from arbitrary states, in one batch);
* **sequences**: a batch of long stateful runs from reset (steps, ramps,
  saturation, sign changes of e and sigma, long saturation then release,
  extreme codes), every state field compared after every step.

Expected values come from the Python model only.
"""

from __future__ import annotations

import time

import numpy as np

from firmware_model.dsp import BLOCKS
from firmware_model.verify import cbridge

from ..dsp._common import field_names, field_signals, state_to_words, words_to_state
from ..mc_fix import FixFmt

# --- stimulus ----------------------------------------------------------------


def codes(rng: np.random.Generator, fmt: FixFmt, n: int, specials=()) -> np.ndarray:
    """``n`` valid codes of ``fmt``: a mix of uniform, log-uniform magnitude
    (small values of both signs) and corner codes (range ends, 0, +-1, powers
    of two and their neighbours, ``specials``)."""
    lo, hi = fmt.min_code, fmt.max_code
    u = rng.integers(lo, hi, size=n, endpoint=True, dtype=np.int64)
    bits = rng.uniform(0, fmt.width - fmt.s, size=n)
    mag = np.minimum(np.floor(2.0**bits).astype(np.int64) + rng.integers(-1, 2, size=n), hi)
    mag = np.maximum(mag, 0)
    small = np.where((rng.random(n) < 0.5) & bool(fmt.s), -mag, mag)
    k = np.arange(fmt.width - fmt.s)
    corner = np.unique(
        np.clip(
            np.concatenate(
                [
                    [lo, hi, 0, 1, -1, lo + 1, hi - 1, 2, -2],
                    1 << k,
                    (1 << k) - 1,
                    (1 << k) + 1,
                    -(1 << k),
                    -(1 << k) + 1,
                    -(1 << k) - 1,
                    np.asarray(specials, dtype=np.int64),
                    -np.asarray(specials, dtype=np.int64),
                    np.asarray(specials, dtype=np.int64) + 1,
                    np.asarray(specials, dtype=np.int64) - 1,
                ]
            ),
            lo,
            hi,
        )
    )
    c = corner[rng.integers(0, len(corner), size=n)]
    pick = rng.random(n)
    out = np.where(pick < 0.4, u, np.where(pick < 0.7, small, c))
    out[: min(n, len(corner))] = corner[: min(n, len(corner))]  # every corner at least once
    return out.astype(np.int64)


def _input_fmts(m) -> list[FixFmt]:
    """The format of each input of block ``m`` (its INPUTS' signals)."""
    return [m.params.signals[signal].fmt for _, signal in m.INPUTS]


def _specials(m, fmt: FixFmt) -> list[int]:
    """Codes near the blocks' thresholds: 1.0 (table end, speed limit), the current limit."""
    out = [1 << fmt.f if fmt.f >= 0 and fmt.i >= 1 else 0]
    lim = m.params.coefs["cur_limit"]
    sh = fmt.f - lim.fmt.f
    if 0 <= sh < 40:
        out.append(lim.code << sh)
    return out


def random_state(m, rng: np.random.Generator, n: int) -> np.ndarray | None:
    """(n, words) random valid states of block ``m`` (None for a stateless block)."""
    if not m.STATEFUL:
        return None
    cols = []
    for _name, signal in field_signals(m.reset(1)):  # each field's format, declared where it is
        fmt = None if signal is None else m.params.signals[signal].fmt
        cols.append(
            rng.integers(0, 2, size=n, dtype=np.int64) if fmt is None else codes(rng, fmt, n, _specials(m, fmt))
        )
    return np.ascontiguousarray(np.stack(cols, axis=1))


def random_inputs(m, rng: np.random.Generator, n: int) -> np.ndarray:
    """(n_in, 1, n) random and corner inputs; for two-input speed/position
    blocks a third of the vectors have the second input close to the first
    (small errors: sign changes of e and sigma)."""
    fmts = _input_fmts(m)
    ins = [codes(rng, f, n, _specials(m, f)) for f in fmts]
    if m.name in ("mc_rcsmc", "mc_csmc", "mc_vel_pi", "mc_pos_pi"):
        f = fmts[1]
        near = rng.random(n) < 1 / 3
        d = (np.floor(2.0 ** rng.uniform(0, 24, size=n)) * rng.choice([-1, 1], size=n)).astype(np.int64)
        ins[1] = np.where(near, np.clip(ins[0] + d, f.min_code, f.max_code), ins[1])
    return np.stack(ins)[:, None, :]


def sequences(m, rng: np.random.Generator, steps: int, batch: int) -> np.ndarray:
    """(n_in, steps, batch) stateful scenarios from reset; sequence b has
    scenario b mod 7: 0 steps, 1 ramps, 2 long saturation then release,
    3 tiny oscillation around the reference (sign changes of e and sigma),
    4 random walk, 5 extreme codes alternating, 6 uniform random codes."""
    fmts = _input_fmts(m)
    t = np.arange(steps)[:, None]
    kind = np.arange(batch)[None, :] % 7
    f0 = fmts[0]
    one = float(1 << f0.f)
    amp = rng.uniform(0.05, 0.9, size=batch)[None, :] * one
    t0 = rng.integers(0, max(steps // 4, 1), size=batch)[None, :]
    ref = np.where(t >= t0, amp, 0.0) * np.where((t // max(steps // 3, 1)) % 2 == 0, 1, -1)  # steps
    ref = np.where(kind == 1, amp * ((t % max(steps // 2, 1)) / max(steps // 2, 1)) * 2 - amp, ref)
    ref = np.where(kind == 4, np.cumsum(rng.normal(0, one * 1e-3, size=(steps, batch)), axis=0), ref)
    ref = np.where(kind == 2, amp, ref)
    # measured value: lags the reference; stuck (saturation) then released for kind 2
    lag = np.zeros_like(ref)
    a = rng.uniform(0.001, 0.05, size=batch)
    for k in range(1, steps):
        lag[k] = lag[k - 1] + a * (ref[k - 1] - lag[k - 1])
    release = steps // 2
    meas = np.where(kind == 2, np.where(t < release, 0.0, ref - one * 1e-6 * np.sin(t / 7.0)), lag)
    meas = np.where(
        kind == 3,
        ref
        + np.round(rng.uniform(1, 2000, size=batch)[None, :] * np.sin(t * rng.uniform(0.05, 1.5, size=batch)[None, :])),
        meas,
    )
    ins = [ref, meas]
    if len(fmts) == 1:
        ins = [ref - meas]
    if m.name == "mc_eso":
        iq = m.params.signals["iq_ref"].fmt
        cur = np.where(t >= t0, rng.uniform(-0.4, 0.4, size=batch)[None, :], 0.0)
        # the measured current: the reference through a first-order lag, plus ADC-like noise
        i_q = np.zeros_like(cur)
        for k in range(1, steps):
            i_q[k] = i_q[k - 1] + 0.5 * (cur[k - 1] - i_q[k - 1])
        i_q = (i_q + rng.normal(0, 1e-3, size=(steps, batch))) * (1 << fmts[2].f)
        ins = [meas, cur * (1 << iq.f), i_q]
    if m.name == "mc_rcsmc":
        z2 = fmts[2]
        ins.append(np.cumsum(rng.normal(0, 1e-7 * (1 << z2.f), size=(steps, batch)), axis=0))
    out = []
    for x, f in zip(ins, fmts):
        x = np.clip(np.round(x), f.min_code, f.max_code).astype(np.int64)
        ext = np.where(rng.random((steps, batch)) < 0.5, f.min_code, f.max_code)
        x = np.where(kind == 5, ext, x)
        x = np.where(kind == 6, rng.integers(f.min_code, f.max_code, size=(steps, batch), endpoint=True), x)
        out.append(x)
    return np.ascontiguousarray(np.stack(out))


# --- comparison ---------------------------------------------------------------


def compare(m, got, want, what: str, limit: int = 5) -> tuple[int, str]:
    """(mismatching vectors, report) of C (outputs, trace, state) against the model's."""
    (go, gt, gs), (wo, wt, ws) = got, want
    bad = np.zeros(wo.shape[1:], dtype=bool)  # (steps, batch)
    if wo.size:
        bad |= np.any(go != wo, axis=0)
    if wt is not None:
        bad |= np.any(gt != wt, axis=2)
    n = int(bad.sum())
    if gs is not None and not np.array_equal(gs, ws):
        n = max(n, 1)
    if not n:
        return 0, ""
    lines = [f"{m.name} {what}: {n} of {bad.size} steps differ"]
    names = field_names(m.reset(1)) if m.STATEFUL else []
    for t, b in list(zip(*np.nonzero(bad)))[:limit]:
        diff = [
            f"{o}: C={int(go[j, t, b])} model={int(wo[j, t, b])}"
            for j, (o, _) in enumerate(m.OUTPUTS)
            if go[j, t, b] != wo[j, t, b]
        ]
        if wt is not None:
            diff += [
                f"{f}: C={int(gt[t, b, j])} model={int(wt[t, b, j])}"
                for j, f in enumerate(names)
                if gt[t, b, j] != wt[t, b, j]
            ]
        lines.append(f"  step {t} seq {b}: " + "; ".join(diff))
    return n, "\n".join(lines)


def model_case(m, state, inputs, trace=True):
    """Model (outputs, trace, final state) from ``state`` (not modified)."""
    st = None if state is None else state.copy()
    t0 = time.perf_counter()
    o, tr = cbridge.run_model(m, st, inputs, trace=trace)
    return (o, tr, st), time.perf_counter() - t0


def model_step_time(m, state, inputs) -> float:
    """Seconds of one batched model step (the state already in model form,
    as C's is in struct form): the throughput figure."""
    st = None if state is None else words_to_state(m.reset(1), state)
    ins = [np.ascontiguousarray(x) for x in inputs[:, 0]]
    t0 = time.perf_counter()
    m.step(st, *ins)
    return time.perf_counter() - t0


def c_case(m, state, inputs, trace=True, handle=None):
    st = None if state is None else state.copy()
    t0 = time.perf_counter()
    o, tr = cbridge.run_c(m, st, inputs, trace=trace, handle=handle)
    return (o, tr, st), time.perf_counter() - t0


def verify_c(block: str | None = None, vectors: int = 1_000_000, seed: int = 1, handle=None) -> list[dict]:
    """Cross-check the C twin of ``block`` (every block when None) against the
    model: ``vectors`` random vectors from random states, and stateful
    sequences of ``max(vectors // 10, 1000)`` steps in all.  Returns one dict
    per block: block, vectors, steps, mismatches, model_steps_per_s,
    c_steps_per_s (timed on the random vectors: one batched step of
    ``vectors`` states; C through ctypes, without trace), report."""
    names = list(BLOCKS) if block is None else [block]
    for n in names:
        if n not in BLOCKS:
            raise ValueError(f"unknown block {n!r} (known: {', '.join(BLOCKS)})")
    handle = handle or cbridge.lib()
    rng = np.random.default_rng(seed)
    out = []
    for n in names:
        m = BLOCKS[n]()
        st = random_state(m, rng, vectors)
        ins = random_inputs(m, rng, vectors)
        want, tm = model_case(m, st, ins)
        got, _ = c_case(m, st, ins, handle=handle)
        bad1, rep1 = compare(m, got, want, "random vectors")
        _, tc = c_case(m, st, ins, trace=False, handle=handle)
        tm_notrace = model_step_time(m, st, ins)
        total = max(vectors // 10, 1000)
        batch = 50 if m.STATEFUL else total
        steps = max(total // batch, 1)
        seq = sequences(m, rng, steps, batch)
        s0 = state_to_words(m.reset(batch)) if m.STATEFUL else None
        want, _ = model_case(m, s0, seq)
        got, _ = c_case(m, s0, seq, handle=handle)
        bad2, rep2 = compare(m, got, want, "sequences")
        out.append(
            {
                "block": n,
                "vectors": vectors,
                "steps": steps * batch,
                "mismatches": bad1 + bad2,
                "model_steps_per_s": vectors / tm_notrace,
                "c_steps_per_s": vectors / tc,
                "report": "\n".join(r for r in (rep1, rep2) if r),
            }
        )
    return out
