"""``mc_pwm``: centre-aligned PWM generator with dead time and ADC strobe.

Cycle-accurate model of ``fpga_vhdl/mc_pwm.vhd``.  Not a valid-strobe block
of ``_block.py``'s contract (it produces outputs in every clock), so it is
not in ``BLOCKS``; ``cocotb_tests/test_mc_pwm.py`` and ``hilkit verify vhdl``
(``firmware_model/verify/vhdl.py``, streamed) compare every cycle.
"""

from __future__ import annotations

import numpy as np

from firmware_model.spec.params import default_params

PHASES = ("a", "b", "c")


class mc_pwm:
    """Centre-aligned up/down counter, shadowed compares, complementary gates.

    Parameters: ``period`` P (``pwm_period``, the half period in clocks) and
    ``dead`` (``dead_time`` in clocks); the VHDL generics ``period_g``,
    ``dead_g`` default to the generated constants.

    Behaviour, per rising edge of ``clk`` with ``rst = '0'`` (pre-edge state
    on the right-hand sides; after ``rst``: ``cnt = 0``, counting up, active
    compares 0, all gates off, ``adc_sample = '0'``):

    * counter ``cnt``: 0, 1, ..., P, P-1, ..., 1, 0, 1, ... (period 2P clocks);
    * compares: the inputs ``cmp_a/b/c`` (``pwm_compare`` codes, any value)
      are loaded into the active compares at the edge where the counter
      becomes 0 -- they take effect from the cycle with ``cnt = 0`` and
      hold for the whole period (inputs may change at any time);
    * raw leg state ``r_x`` = ``cnt < act_x`` while counting up (``cnt`` =
      0 .. P-1), ``cnt <= act_x`` while counting down (``cnt`` = P .. 1):
      on for exactly ``2 min(act_x, P)`` of the 2P clocks, one pulse centred
      on the counter's zero, so the duty is exactly ``cmp_x / P`` (the
      convention of ``mc_svpwm``: "on while counter < compare");
    * dead time: ``run`` = clocks since ``r_x`` last changed (0 in the first
      clock after reset), saturated at ``dead``; registered gates
      ``x_hi = r_x and run >= dead``, ``x_lo = not r_x and run >= dead``:
      each turn-on delayed by ``dead`` clocks, turn-off immediate, never
      both on (a pulse shorter than the dead time vanishes);
    * ``adc_sample`` = '1' for the one clock in which ``cnt = 0`` (the
      centre of the high-side pulses, where the compares change).

    The gates lag the counter state they derive from by one clock (registered).
    """

    OUTPUTS = ("cnt", "adc_sample", "a_hi", "a_lo", "b_hi", "b_lo", "c_hi", "c_lo")
    #: ``<=`` on the down count (False only for the benches' mutation test)
    _down_le = True

    def __init__(self, params=None, period: int | None = None, dead: int | None = None) -> None:
        self.params = params if params is not None else default_params()
        self.period = int(self.params.coefs["pwm_period"].code) if period is None else int(period)
        self.dead = int(self.params.coefs["dead_time"].code) if dead is None else int(dead)
        if self.period < 1 or self.dead < 0:
            raise ValueError("mc_pwm needs period >= 1, dead >= 0")

    def vhdl_generics(self) -> dict:
        return {"period_g": self.period, "dead_g": self.dead}

    def counter(self, k: np.ndarray) -> np.ndarray:
        """The counter value after ``k`` edges from reset (vectorised)."""
        t = np.asarray(k, dtype=np.int64) % (2 * self.period)
        return np.where(t <= self.period, t, 2 * self.period - t)

    def run(self, cmp: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Outputs after each of the ``n`` edges following reset, for the
        compare inputs present at each edge (``cmp['a'|'b'|'c']``, length n)."""
        n = len(cmp["a"])
        k = np.arange(n, dtype=np.int64)
        pre = self.counter(k)  # counter before edge k
        up = (k % (2 * self.period)) < self.period
        post = self.counter(k + 1)
        # edges where the counter becomes 0 load the compares: k = 2P m - 1
        loads = np.flatnonzero(post == 0)
        # active compare before edge k: last load at an edge j < k (0 before any)
        last = np.searchsorted(loads, k, side="left") - 1
        out = {"cnt": post, "adc_sample": (post == 0).astype(np.int64)}
        for ph in PHASES:
            c = np.asarray(cmp[ph], dtype=np.int64)
            act = np.where(last >= 0, c[loads[np.maximum(last, 0)]] if len(loads) else 0, 0)
            r = np.where(up, pre < act, (pre <= act) if self._down_le else (pre < act))
            change = np.ones(n, dtype=bool)
            change[1:] = r[1:] != r[:-1]
            since = k - np.maximum.accumulate(np.where(change, k, 0))
            ok = np.minimum(since, self.dead) >= self.dead
            out[f"{ph}_hi"] = (r & ok).astype(np.int64)
            out[f"{ph}_lo"] = (~r & ok).astype(np.int64)
        return out

    def run_scalar(self, cmp: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The same, as the literal state machine (one edge at a time): the
        reference for :meth:`run`."""
        n = len(cmp["a"])
        out = {k: np.zeros(n, dtype=np.int64) for k in self.OUTPUTS}
        cnt, up, first = 0, True, True
        act = {p: 0 for p in PHASES}
        rp = {p: False for p in PHASES}
        run = {p: 0 for p in PHASES}
        for k in range(n):
            for p in PHASES:
                r = cnt < act[p] if up else cnt <= act[p]
                run[p] = 0 if (first or r != rp[p]) else min(run[p] + 1, self.dead)
                rp[p] = r
                out[f"{p}_hi"][k] = int(r and run[p] >= self.dead)
                out[f"{p}_lo"][k] = int((not r) and run[p] >= self.dead)
            first = False
            if up:
                cnt += 1
                up = cnt != self.period
            else:
                cnt -= 1
                up = cnt == 0
            if cnt == 0:
                for p in PHASES:
                    act[p] = int(cmp[p][k])
            out["cnt"][k] = cnt
            out["adc_sample"][k] = int(cnt == 0)
        return out

    # --- stimulus ---------------------------------------------------------------

    def compares(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` compare codes: uniform 0 .. P+1, the corners 0, 1, P-1, P
        (30 %), and now and then (2 %) a code far beyond P."""
        period = self.period
        c = rng.integers(0, period + 2, n)
        pick = rng.random(n)
        corners = np.array([0, 1, max(period - 1, 0), period])
        c = np.where(pick < 0.3, corners[rng.integers(0, 4, n)], c)
        c = np.where(pick > 0.98, rng.integers(period, 65536, n), c)
        return c.astype(np.int64)

    def stimulus(self, rng: np.random.Generator, cycles: int) -> dict[str, np.ndarray]:
        """Compare inputs per cycle for ``cycles`` edges after a reset: per
        cycle, half the time a new code (the inputs change at any time, so a
        compare latched one edge early or late differs), else the code of
        the period's first cycle (held for whole periods, so pulses of every
        width appear)."""
        out = {}
        two_p = 2 * self.period
        for p in PHASES:
            c = self.compares(rng, cycles)
            hold = rng.random(cycles) < 0.5
            out[p] = np.where(hold, c[(np.arange(cycles) // two_p) * two_p % max(cycles, 1)], c)
        return out
