"""``mc_svpwm``: stationary-frame voltage references to PWM compare values.

Bit-true model of ``fpga_vhdl/mc_svpwm.vhd``.
"""

from __future__ import annotations

import numpy as np

from ..mc_fix import as_codes
from ._block import FpgaBlock


class mc_svpwm(FpgaBlock):
    """Space-vector PWM by min-max (zero-sequence) injection, as the float
    reference ``control_float.svpwm_one``.

    ``v_alpha``, ``v_beta`` of ``v_alpha_beta`` ((1,1,16) here, 1.0 =
    V_BASE = vdc/sqrt(3) volts); ``cmp_a``, ``cmp_b``, ``cmp_c`` of
    ``pwm_compare`` ((0,16,0): counts of the centre-aligned up/down counter
    0 .. P .. 0, P = ``pwm_period``, the half period).

    Counter/compare convention: the high-side gate of phase x is on while
    ``counter < cmp_x`` -- exactly, as ``mc_pwm`` realises it, ``counter <
    cmp_x`` on the up count (0 .. P-1) and ``counter <= cmp_x`` on the down
    count (P .. 1), so it is on for ``2 cmp_x`` of the ``2P`` clocks of a
    period, one pulse centred on the counter's zero (``cmp_x = 0``: always
    off, ``cmp_x = P``: always on).  The duty cycle is exactly
    ``d_x = cmp_x / P``, and ``cmp_x = P/2`` gives zero phase voltage.

    Per-unit scaling.  With v in units of vdc/sqrt(3), the phase voltages
    are ``v_a = v_alpha``, ``v_b,c = -v_alpha/2 +- (sqrt(3)/2) v_beta``; the
    zero-sequence offset ``o = -(max + min)/2`` of the three.  A leg at duty
    ``d`` gives the mean pole voltage ``(d - 1/2) vdc`` about the dc-link
    midpoint, so ``(d - 1/2) vdc = (v_x + o) vdc/sqrt(3)``:
    ``d_x = 1/2 + (v_x + o)/sqrt(3)``, exactly ``svpwm_one``'s
    ``0.5 + (va + off)/vdc`` with its volts divided by V_BASE.  Linear
    (no clamping) while ``max - min <= sqrt(3)``, i.e. ``|v| <= 1``
    (the circle inscribed in the hexagon; the hexagon's corners reach
    ``2/sqrt(3)``).  In counts::

        cmp_x = P/2 + g (v_x + o),   g = P/sqrt(3)  (coefficient ``svpwm_gain``)
              = P/2 + g v_alpha              (x = a)
              = P/2 - g v_alpha/2 +- (P/2) v_beta + g o   (x = b, c)

    since ``g sqrt(3)/2 = P/2``: the only irrational constant is ``g``; the
    ``v_beta`` terms are exact (``P`` is an integer).

    Scaling and overflow: with ``A``, ``B`` the input codes (fractional bits
    ``Fv``), ``G`` the code of ``g`` (``Fg``) and ``s = Fv + Fg + 2``, the
    integers ``X = G A``, ``Y = P B 2**Fg`` give exactly (weight
    ``2**-(s-1)``) ``a = 2X``, ``b = Y - X``, ``c = -X - Y`` (``a + b + c =
    0``); then ``cmp_x = clamp((2x - max - min + (P + 1) 2**(s-1)) >> s,
    0, P)`` -- one rounding (HALF_UP) of the exact value, then the clamp
    to ``[0, P]`` (= ``pwm_compare``'s range for P <= 2**16 - 1).  Here
    (``G`` (0,16,12), 28 bits) ``|X|, |Y| < 2**45``, every intermediate
    ``< 2**49``: exact in int64 and in the VHDL's 51-bit signed words
    (``wv + max(wg, wp + Fg) + 5`` bits).

    Error bound against ``P * svpwm_one`` on the same codes (the clamp is
    1-Lipschitz, so it holds saturated too): half a count for the rounding
    plus ``1.5 |v_alpha| |g - G 2**-Fg|`` for the coefficient
    (:meth:`error_bound`).

    Pipeline (VHDL): 9 cycles, one vector per clock.  Cycles 1-4: the
    products ``X``, ``Y`` (mc_mult.vhd); cycle 5: ``a, b, c``; cycle 6: the
    pairwise compares; cycle 7: ``max + min``; cycle 8: ``2x + K - max -
    min``; cycle 9: rounding and clamping into the output registers.
    """

    INPUTS = (("v_alpha", "v_alpha_beta"), ("v_beta", "v_alpha_beta"))
    OUTPUTS = (("cmp_a", "pwm_compare"), ("cmp_b", "pwm_compare"), ("cmp_c", "pwm_compare"))
    LATENCY = 9
    II = 1

    def __init__(self, params=None) -> None:
        super().__init__(params)
        self.v_fmt = self.fmt("v_alpha_beta")
        self.c_fmt = self.fmt("pwm_compare")
        g = self.params.coefs["svpwm_gain"]
        self.g_fmt, self.g, self.g_err = g.fmt, int(g.code), abs(float(g.error))
        self.period = int(self.params.coefs["pwm_period"].code)
        self.shift = self.v_fmt.f + self.g_fmt.f + 2
        if self.period > self.c_fmt.max_code:
            raise ValueError(f"pwm_period {self.period} does not fit pwm_compare {self.c_fmt}")
        # int64 headroom (also checked by the spec's 63-bit rule in spirit)
        top = (abs(self.v_fmt.min_code) * max(self.g, self.period << self.g_fmt.f)) << 3
        if top >= 1 << 62:
            raise ValueError("mc_svpwm intermediates exceed 62 bits: narrow v_alpha_beta or svpwm_gain")

    def phases(self, v_alpha, v_beta):
        """The exact phase values ``a, b, c`` (weight ``2**-(shift - 1)`` counts)."""
        x = as_codes(v_alpha) * self.g
        y = (as_codes(v_beta) * self.period) << self.g_fmt.f
        return 2 * x, y - x, -x - y

    def exact(self, v_alpha, v_beta):
        """The numerators ``2x - max - min + P 2**(s-1)`` (weight ``2**-shift``
        counts) before rounding, in order a, b, c."""
        a, b, c = self.phases(v_alpha, v_beta)
        mm = np.maximum(np.maximum(a, b), c) + np.minimum(np.minimum(a, b), c)
        mid = self.period << (self.shift - 1)
        return tuple(2 * p - mm + mid for p in (a, b, c))

    def step(self, state, v_alpha, v_beta):
        """(cmp_a, cmp_b, cmp_c) codes of ``pwm_compare``."""
        half = 1 << (self.shift - 1)
        return tuple(np.clip((n + half) >> self.shift, 0, self.period) for n in self.exact(v_alpha, v_beta))

    # --- stimulus -------------------------------------------------------------------

    def special_inputs(self) -> dict[str, np.ndarray]:
        """The zero vector; the circle |v| = 1 (linear limit) and |v| = 2/sqrt(3)
        (hexagon corners), 1.05, 1.5 at sector boundaries (k 30 degrees, +-
        1 lsb) and between; v_alpha = 0 with v_beta = odd multiples of 1/4
        (exact rounding ties of cmp_b, cmp_c for P = 2500)."""
        one = 1 << self.v_fmt.f
        ang = np.concatenate(
            [np.arange(12) * np.pi / 6, np.arange(12) * np.pi / 6 + np.pi / 12, np.linspace(0, 2 * np.pi, 97)]
        )
        pts = [(0, 0)]
        for r in (0.5, 1.0, 1.0 + 2.0**-16, 2 / np.sqrt(3), 1.05, 1.5, 1.999):
            for t in ang:
                a0 = int(np.floor(r * np.cos(t) * one + 0.5))
                b0 = int(np.floor(r * np.sin(t) * one + 0.5))
                pts += [(a0 + da, b0 + db) for da in (-1, 0, 1) for db in (-1, 0, 1)]
        q = one >> 2
        pts += [(0, k * q) for k in (-7, -5, -3, -1, 1, 3, 5, 7)]
        pts += [(d, k * q) for k in (-3, -1, 1, 3) for d in (-1, 1)]
        arr = np.clip(np.array(pts, dtype=np.int64), self.v_fmt.min_code, self.v_fmt.max_code)
        return {"v_alpha": arr[:, 0].copy(), "v_beta": arr[:, 1].copy()}

    def corner_inputs(self):
        base = super().corner_inputs()
        sp = self.special_inputs()
        return {k: np.concatenate([base[k], sp[k]]) for k in base}

    def random_inputs(self, rng, n):
        """Half uniform over the full code range (mostly saturating), half
        uniform in the disc |v| <= 1.2 (the linear region and a little beyond)."""
        full = super().random_inputs(rng, n)
        m = n // 2
        r = 1.2 * np.sqrt(rng.random(m)) * (1 << self.v_fmt.f)
        t = rng.random(m) * 2 * np.pi
        full["v_alpha"][:m] = np.floor(r * np.cos(t)).astype(np.int64)
        full["v_beta"][:m] = np.floor(r * np.sin(t)).astype(np.int64)
        return full

    def tie_inputs(self, rng, n):
        """v_alpha = 0 and random v_beta whose cmp_b / cmp_c land on (or next
        to) half a count: ``P B / 2**(Fv+1)`` with a fraction of 1/2."""
        if n <= 0:
            return None
        d = 1 << (self.v_fmt.f + 1)
        b = []
        for num in range(d // 2, self.period * 2 * (1 << self.v_fmt.f), d):
            if num % self.period == 0:
                b.append(num // self.period)
            if len(b) > 64:
                break
        if not b:
            return None
        b = np.array(b, dtype=np.int64)
        pick = rng.choice(np.concatenate([b, -b]), n)
        pick = np.clip(pick + rng.integers(-1, 2, n), self.v_fmt.min_code, self.v_fmt.max_code)
        return {"v_alpha": np.zeros(n, dtype=np.int64), "v_beta": pick}

    def error_bound(self, v_alpha=None) -> float | np.ndarray:
        """Counts: 0.5 + 1.5 |v_alpha| e_g (``v_alpha`` codes; the format's
        largest magnitude when None)."""
        va = abs(self.v_fmt.min_code) if v_alpha is None else np.abs(np.asarray(v_alpha))
        return 0.5 + 1.5 * va * 2.0**-self.v_fmt.f * self.g_err
