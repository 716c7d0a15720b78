"""``mc_encoder``: encoder acquisition -- the absolute single-turn count to the
electrical angle, the multi-turn position and a filtered speed estimate.

Bit-true model of ``fpga_vhdl/mc_encoder.vhd``.  Stateful: one step per
current-loop period (the paper puts position and velocity acquisition in the
FPGA; the DSP reads ``omega`` and ``position`` at its own, slower rate).
"""

from __future__ import annotations

import numpy as np

from ..mc_fix import FixFmt, Ovf, Rnd, as_codes, mc_fix_add, mc_fix_mult, mc_fix_mult_fmt, mc_fix_sub
from ._block import FpgaBlock


class mc_encoder(FpgaBlock):
    """``enc_count`` (``theta_mech``, unsigned turns (0,0,B), B = encoder_bits)
    -> ``theta_elec``, ``omega``, ``position``.  One step, in this order::

        theta_elec = frac(enc_count * pole_pairs)       exact product, FLOOR to theta_elec, WRAP
        d1         = enc_count - hist[0]                exact, WRAP to (1,-1,B): shortest way round
        position   = position + d1                      WRAP to ``position`` (a multi-turn counter)
        dw         = enc_count - hist[W-1]              exact, WRAP to (1,-1,B)
        omega      = enc_speed_gain * dw                HALF_UP, SAT to ``omega``
        hist       = [enc_count, hist[0], ..., hist[W-2]]

    ``W`` = ``velocity_per_current`` (current-loop periods per velocity
    period): ``omega`` is the count difference over one velocity period,
    i.e. the mean of the last W per-period differences (a W-tap moving
    average), which is what the float reference measures (sim.py: the
    encoder difference over one velocity period), and ``enc_speed_gain`` =
    velocity_loop_hz * 60 / speed_rpm turns it into ``omega`` per unit (100
    exactly for the paper's spec, so the product is exact and HALF_UP never
    acts).  The first step after ``rst`` fills the history with the count
    and sets position = enc_count (the turn the shaft is in is unknown:
    turn 0): ``omega`` = 0 in that step and, until W steps have passed,
    the difference to that first count (k steps' worth at step k < W).  A speed above half a
    turn per velocity period (300 000 rpm here) aliases: out of any drive's
    range.

    State (cleared by ``rst``): ``hist`` (W, batch), ``primed``, ``position``.
    The VHDL keeps one such state per axis (generic ``axes_g``, the bank
    selected by the ``axis`` input); this model is one axis' state
    (``mc_current_loop(axes=N)`` holds one per axis).
    Pipeline (VHDL): ``LATENCY`` = 6 cycles (the speed product on mc_mult.vhd), one count per clock.
    """

    INPUTS = (("enc_count", "theta_mech"),)
    OUTPUTS = (("theta_elec", "theta_elec"), ("omega", "omega"), ("position", "position"))
    LATENCY = 6
    II = 1
    STATEFUL = True

    def __init__(self, params=None) -> None:
        super().__init__(params)
        p = self.params
        self.c_fmt = self.fmt("theta_mech")
        if self.c_fmt.s != 0 or self.c_fmt.i != 0:
            raise ValueError(f"mc_encoder: theta_mech must be unsigned turns (0,0,B), not {self.c_fmt}")
        if self.c_fmt.f != p.spec["sensors"]["encoder_bits"]:
            raise ValueError(
                f"mc_encoder: theta_mech {self.c_fmt} must have encoder_bits = "
                f"{p.spec['sensors']['encoder_bits']} fractional bits (one count per lsb)"
            )
        self.pos_fmt = self.fmt("position")
        if self.pos_fmt.s != 1 or self.pos_fmt.f != self.c_fmt.f:
            raise ValueError(
                f"mc_encoder: position {self.pos_fmt} must be signed with the "
                f"{self.c_fmt.f} fractional bits of theta_mech (one count per lsb)"
            )
        self.th_fmt = self.fmt("theta_elec")
        self.w_fmt = self.fmt("omega")
        # a count difference the shortest way round: half a turn either way, B bits
        # ((1,0,B) would hold +-1 turn, so the WRAP never acted and a wrap of the
        # count made position jump by a turn and omega by a full turn's speed)
        self.d_fmt = FixFmt(1, -1, self.c_fmt.f)
        self.pp, self.pp_fmt = p.coefs["pole_pairs"].code, p.coefs["pole_pairs"].fmt
        self.g, self.g_fmt = p.coefs["enc_speed_gain"].code, p.coefs["enc_speed_gain"].fmt
        self.w_prod_fmt = mc_fix_mult_fmt(self.g_fmt, self.d_fmt)
        self.window = p.derived.velocity_per_current_ratio

    def reset(self, batch: int) -> dict:
        return {
            "hist": np.zeros((self.window, batch), np.int64),
            "primed": np.zeros(batch, np.int64),
            "position": np.zeros(batch, np.int64),
        }

    def step(self, state, enc_count):
        c = as_codes(enc_count)
        first = state["primed"] == 0
        hist = np.where(first, c, state["hist"])
        theta_elec = mc_fix_mult(c, self.c_fmt, self.pp, self.pp_fmt, self.th_fmt, Rnd.FLOOR, Ovf.WRAP)
        d1 = mc_fix_sub(c, self.c_fmt, hist[0], self.c_fmt, self.d_fmt, Rnd.FLOOR, Ovf.WRAP)
        pos = mc_fix_add(state["position"], self.pos_fmt, d1, self.d_fmt, self.pos_fmt, Rnd.FLOOR, Ovf.WRAP)
        position = np.where(first, c, pos)
        dw = mc_fix_sub(c, self.c_fmt, hist[-1], self.c_fmt, self.d_fmt, Rnd.FLOOR, Ovf.WRAP)
        omega = mc_fix_mult(self.g, self.g_fmt, dw, self.d_fmt, self.w_fmt, Rnd.HALF_UP, Ovf.SAT)
        state["hist"] = np.concatenate([c[None, :], hist[:-1]])
        state["primed"] = np.ones_like(state["primed"])
        state["position"] = position
        return theta_elec, omega, position

    def sequences(self, n: int, seed: int = 0, steps: int = 500) -> dict[str, np.ndarray]:
        """About ``n`` steps in sequences of ``steps``, each from reset: a
        shaft whose speed is a random walk between standstill and far beyond
        the speed range in both directions (wrap of the count every few
        steps at the top, SAT of ``omega``), with holds, reversals, and a few
        independent random counts (the speed jumps, as after an encoder
        glitch)."""
        rng = np.random.default_rng([seed, 0xE7C])
        n_seq = max(2, -(-n // steps))
        full = 1 << self.c_fmt.f
        w_max = full / 2 / self.window  # counts per step at the alias limit
        speed = rng.uniform(-1, 1, n_seq) * rng.choice([0.0, 1e-3, 0.05, 0.5, 0.99], n_seq) * w_max
        x = rng.uniform(0, full, n_seq)
        counts = np.zeros((n_seq, steps), np.int64)
        for t in range(steps):
            jump = rng.random(n_seq) < 0.002
            speed = np.clip(speed + rng.normal(0, 0.002 * w_max, n_seq), -0.99 * w_max, 0.99 * w_max)
            speed = np.where(rng.random(n_seq) < 0.01, -speed, speed)
            x = np.where(jump, rng.uniform(0, full, n_seq), x + speed)
            counts[:, t] = np.floor(x).astype(np.int64) % full
        return {"enc_count": counts}
