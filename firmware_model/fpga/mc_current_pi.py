"""``mc_current_pi``: d and q current PI with the voltage-circle limit and
conditional-integration anti-windup (docs/algorithms.md, current loop).

Bit-true model of ``fpga_vhdl/mc_current_pi.vhd``.  Stateful: one step per
accepted input (once per PWM period), the two integrator states cleared by
``rst``.
"""

from __future__ import annotations

import numpy as np

from ..mc_fix import (
    FixFmt,
    Ovf,
    Rnd,
    as_codes,
    mc_fix_add,
    mc_fix_add_fmt,
    mc_fix_mult,
    mc_fix_mult_fmt,
    mc_fix_resize,
    mc_fix_sub,
    mc_fix_sub_fmt,
    sgn,
    to_real,
)
from ._block import FpgaBlock


def isqrt_floor(x: np.ndarray, bits: int) -> np.ndarray:
    """``floor(sqrt(x))`` of non-negative int64 codes ``x < 2**bits``, exact
    (tests compare it with ``math.isqrt``).  The VHDL computes it by the
    restoring algorithm, one iteration per clock (:func:`isqrt_restoring`,
    the same result); here the float square root, which is within one of
    the answer for ``x < 2**62``, corrected by one exact integer step each way."""
    x = as_codes(x)
    if bits > 62:
        return isqrt_restoring(x, bits)
    r = np.floor(np.sqrt(x.astype(np.float64))).astype(np.int64)
    r -= r * r > x
    r += (r + 1) * (r + 1) <= x
    return r


def isqrt_restoring(x: np.ndarray, bits: int) -> np.ndarray:
    """``floor(sqrt(x))`` by the restoring (digit-by-digit) algorithm of the
    VHDL: two radicand bits per iteration, ``ceil(bits / 2)`` iterations."""
    x = np.asarray(x, dtype=np.int64)
    rem = np.zeros_like(x)
    root = np.zeros_like(x)
    for i in reversed(range((bits + 1) // 2)):
        rem = (rem << 2) | ((x >> (2 * i)) & 3)
        trial = (root << 2) | 1
        take = rem >= trial
        rem = np.where(take, rem - trial, rem)
        root = (root << 1) | take.astype(np.int64)
    return root


class mc_current_pi(FpgaBlock):
    """d/q current PI: ``(i_d_ref, i_q_ref, i_d, i_q)`` -> ``(v_d, v_q)``.

    Inputs of ``i_dq`` (1.0 = I_BASE), outputs of ``v_dq`` (1.0 = V_BASE =
    vdc/sqrt(3)); coefficients ``cur_kp``, ``cur_ki_ts`` and ``v_limit``.
    One step, per axis x in {d, q}, exactly in this order::

        e_x    = i_x_ref - i_x                      exact, i_err (1,2,16)
        p_x    = cur_kp * e_x                       exact product
        inc_x  = cur_ki_ts * e_x                    exact product (F = 40)
        t_x    = p_x + s_x + inc_x                  exact sum
        over   = |round(t)| > v_limit               the circle test below
        s_x   <- s_x           if over and sgn(inc_x) == sgn(t_x)
                 s_x + inc_x   otherwise            v_pi_int (1,1,40), SAT
        u_x    = p_x + s_x                          exact sum
        v      = u rounded to v_dq (HALF_UP, SAT)   if not |round(u)| > v_limit
                 u scaled onto the circle           otherwise (below)

    ``s_x`` are the integrator states (format ``v_pi_int``, all fractional
    bits of ``inc``: full precision), zero after reset; sgn(0) = 0.  The
    VHDL keeps one pair per axis (generic ``axes_g``, the bank selected by
    the ``axis`` input sampled with in_valid); this model is one axis'
    (``mc_current_loop(axes=N)`` holds one per axis).

    Circle test and limit (exact integer algorithm, identical in VHDL).  The
    exact sum is rounded (HALF_UP, SAT) to the working format ``v_pi_sum``
    ((1,19,28): holds any sum of these formats, checked below, so SAT never
    acts), then, on magnitudes ``a_x = |w_x|`` (codes, F = 28):

        k    = max(0, bitlen(max(a_d, a_q)) - (F + 1))    normalisation shift
        b_x  = a_x >> k                                   (floor; b_x < 2**(F+1))
        N    = b_d**2 + b_q**2                            exact (< 2**(2F+3))
        over = k > 0  or  N > (v_limit * 2**(F - F_vl))**2
        r    = ceil(sqrt(N)) = isqrt(N - 1) + 1           (restoring isqrt)
        v_x  = sgn(w_x) * floor(b_x * v_limit * 2**(F_out - F_vl) / r)

    ``k > 0`` means a component is at least 2.0 > v_limit, so the vector is
    outside; the shift keeps F + 1 significant bits of the larger component,
    so the direction is kept to a relative 2**-F.  Because ``r >= |b|`` and
    the quotient is floored, the limited vector is never outside the circle
    (``|v| <= v_limit`` exactly), and ``v(-u) = -v(u)`` per component.

    Scaling and overflow: every product and sum before ``w`` is exact
    (widest: the exact ``t`` (1,20,40), 61 bits); the working sum, the
    square sum (59 bits) and the division (46-bit dividend) fit the 63-bit
    budget.  The integrator stays within ``|s| <= v_limit + 2**-40`` (after
    ``s`` grows with ``inc > 0``, either ``|round(t)| <= v_limit`` and
    ``s <= t - p <= v_limit`` because p and inc have the sign of e, or t and
    inc had opposite signs and ``s < 0``; symmetrically for ``inc < 0``), so
    its SAT never acts -- tested.

    Error bound against float math from the same state (the same ``over``
    decision): unlimited output half an lsb (2**-17) per component; limited
    output per component ``2**-16 + 3 * 2**-F`` (floor of the quotient, the
    shift and the ceiling of the root).  The decision itself is exact on
    ``round(t)``, i.e. within ``2**-(F+1)`` per component of the float one.

    Pipeline (VHDL): a fixed schedule, one step every ``LATENCY`` clocks
    (II = LATENCY; in_valid is ignored while busy), with one pipelined
    multiplier for all eight products of a step (operand registers and three
    stages: the block's only multiplier, the EP2C20 budget of three axes)
    and every adder, compare and shift in a clock of its own: the errors and
    the products kp e and ki_ts e, the sums, both candidates of the
    integrator update, normalise, squares and test (clocks 0-17), the
    update (18), normalise, squares, dividends and N - 1 (19-27), isqrt
    (F + 2 clocks, two radicand bits each), r and its multiples (2), radix-4
    division (half the width of v_limit + F_out - F_vl clocks), output:
    ``29 + 30 + 9 = 68`` clocks for this spec (0.68 us at 100 MHz, of a
    50 us PWM period).  The
    isqrt and the division always run, so the latency does not depend on
    the data.
    """

    INPUTS = (("i_d_ref", "i_dq"), ("i_q_ref", "i_dq"), ("i_d", "i_dq"), ("i_q", "i_dq"))
    OUTPUTS = (("v_d", "v_dq"), ("v_q", "v_dq"))
    STATEFUL = True

    def __init__(self, params=None) -> None:
        super().__init__(params)
        c = self.params.coefs
        self.i_fmt = self.fmt("i_dq")
        self.e_fmt = self.fmt("i_err")
        self.s_fmt = self.fmt("v_pi_int")
        self.w_fmt = self.fmt("v_pi_sum")
        self.v_fmt = self.fmt("v_dq")
        self.kp, self.kp_fmt = c["cur_kp"].code, c["cur_kp"].fmt
        self.ki, self.ki_fmt = c["cur_ki_ts"].code, c["cur_ki_ts"].fmt
        self.vl, self.vl_fmt = c["v_limit"].code, c["v_limit"].fmt
        if mc_fix_sub_fmt(self.i_fmt, self.i_fmt) != self.e_fmt:
            raise ValueError(
                f"mc_current_pi: i_err must be the exact difference format "
                f"{mc_fix_sub_fmt(self.i_fmt, self.i_fmt)}, not {self.e_fmt}"
            )
        self.p_fmt = mc_fix_mult_fmt(self.kp_fmt, self.e_fmt)
        self.inc_fmt = mc_fix_mult_fmt(self.ki_fmt, self.e_fmt)
        if self.s_fmt.f != self.inc_fmt.f or self.s_fmt.s != 1:
            raise ValueError(
                f"mc_current_pi: v_pi_int must be signed with the {self.inc_fmt.f} "
                f"fractional bits of the increment (full precision), not {self.s_fmt}"
            )
        self.ps_fmt = mc_fix_add_fmt(self.p_fmt, self.s_fmt)  # p + s
        self.t_fmt = mc_fix_add_fmt(self.ps_fmt, self.inc_fmt)  # p + s + inc
        # the working format must hold every exact sum, so its SAT never acts
        worst = (
            self.kp * (1 << (self.e_fmt.i + self.e_fmt.f)) * 2 ** (self.t_fmt.f - self.p_fmt.f)
            + abs(self.s_fmt.min_code)
            + self.ki * (1 << (self.e_fmt.i + self.e_fmt.f))
        )
        if worst >> (self.t_fmt.f - self.w_fmt.f) >= self.w_fmt.max_code or self.w_fmt.f > self.t_fmt.f:
            raise ValueError(
                f"mc_current_pi: v_pi_sum {self.w_fmt} cannot hold the PI sum "
                f"(up to {worst * 2.0**-self.t_fmt.f:.6g}); widen it"
            )
        if self.vl_fmt.s != 0 or self.vl_fmt.i > 1 or self.vl_fmt.f > self.w_fmt.f or self.vl_fmt.f > self.v_fmt.f:
            raise ValueError(
                f"mc_current_pi: v_limit {self.vl_fmt} must be unsigned, below 2.0, "
                f"with at most the fractional bits of v_pi_sum and v_dq"
            )
        f = self.w_fmt.f
        self.b_bits = f + 1  # b_x < 2**(F+1)
        self.n_bits = 2 * self.b_bits + 1  # N < 2**(2F+3)
        self.vl2 = (self.vl << (f - self.vl_fmt.f)) ** 2
        self.q_shift = self.v_fmt.f - self.vl_fmt.f
        self.sqrt_iters = (self.n_bits + 1) // 2
        self.div_iters = self.vl_fmt.width + self.q_shift
        if self.n_bits > 62 or self.b_bits + self.div_iters > 62:
            raise ValueError(f"mc_current_pi: v_pi_sum {self.w_fmt} too fine for the 63-bit circle arithmetic")

    # --- timing (the VHDL's constants, from the same formats) ------------------

    @property
    def LATENCY(self) -> int:  # noqa: N802 -- the FpgaBlock attribute
        return 29 + self.sqrt_iters + (self.div_iters + 1) // 2

    @property
    def II(self) -> int:  # noqa: N802
        return self.LATENCY

    # --- the step ----------------------------------------------------------------

    def reset(self, batch: int) -> dict:
        return {"s_d": np.zeros(batch, np.int64), "s_q": np.zeros(batch, np.int64)}

    def _circle(self, w_d, w_q):
        """(over, b_d, b_q, N) of working-format codes (the normalised magnitudes)."""
        a_d, a_q = np.abs(w_d), np.abs(w_q)
        m = np.maximum(a_d, a_q)
        # bitlen(m) - (F + 1), at least 0: the shifts that bring m below 2**(F+1)
        # (frexp's exponent of m is its bit length, exactly while m < 2**53)
        if self.w_fmt.width <= 53:
            k = np.maximum(np.frexp(m.astype(np.float64))[1].astype(np.int64) - self.b_bits, 0)
        else:
            k = np.zeros_like(m)
            for j in range(1, self.w_fmt.width):
                k += (m >> (self.b_bits + j - 1)) > 0
        b_d, b_q = a_d >> k, a_q >> k
        n = b_d * b_d + b_q * b_q
        return (k > 0) | (n > self.vl2), b_d, b_q, n

    def _realise(self, u_d, u_q, u_fmt: FixFmt):
        w_d = mc_fix_resize(u_d, u_fmt, self.w_fmt, Rnd.HALF_UP, Ovf.SAT)
        w_q = mc_fix_resize(u_q, u_fmt, self.w_fmt, Rnd.HALF_UP, Ovf.SAT)
        over, b_d, b_q, n = self._circle(w_d, w_q)
        r = isqrt_floor(np.maximum(n - 1, 0), self.n_bits) + (n > 0)
        r = np.maximum(r, 1)
        scale = self.vl << self.q_shift
        lim_d = sgn(w_d) * ((b_d * scale) // r)
        lim_q = sgn(w_q) * ((b_q * scale) // r)
        v_d = mc_fix_resize(u_d, u_fmt, self.v_fmt, Rnd.HALF_UP, Ovf.SAT)
        v_q = mc_fix_resize(u_q, u_fmt, self.v_fmt, Rnd.HALF_UP, Ovf.SAT)
        return np.where(over, lim_d, v_d), np.where(over, lim_q, v_q), over

    def step(self, state, i_d_ref, i_q_ref, i_d, i_q):
        e, p, inc, t = {}, {}, {}, {}
        for x, ref, i in (("d", i_d_ref, i_d), ("q", i_q_ref, i_q)):
            e[x] = mc_fix_sub(ref, self.i_fmt, i, self.i_fmt, self.e_fmt, Rnd.FLOOR, Ovf.WRAP)  # exact
            p[x] = mc_fix_mult(self.kp, self.kp_fmt, e[x], self.e_fmt, self.p_fmt, Rnd.FLOOR, Ovf.WRAP)  # exact
            inc[x] = mc_fix_mult(self.ki, self.ki_fmt, e[x], self.e_fmt, self.inc_fmt, Rnd.FLOOR, Ovf.WRAP)
            ps = mc_fix_add(p[x], self.p_fmt, state["s_" + x], self.s_fmt, self.ps_fmt, Rnd.FLOOR, Ovf.WRAP)
            t[x] = mc_fix_add(ps, self.ps_fmt, inc[x], self.inc_fmt, self.t_fmt, Rnd.FLOOR, Ovf.WRAP)
        w_d = mc_fix_resize(t["d"], self.t_fmt, self.w_fmt, Rnd.HALF_UP, Ovf.SAT)
        w_q = mc_fix_resize(t["q"], self.t_fmt, self.w_fmt, Rnd.HALF_UP, Ovf.SAT)
        over, *_ = self._circle(w_d, w_q)
        u = {}
        for x in ("d", "q"):
            drop = over & (sgn(inc[x]) == sgn(t[x]))
            s_new = mc_fix_add(state["s_" + x], self.s_fmt, inc[x], self.inc_fmt, self.s_fmt, Rnd.FLOOR, Ovf.SAT)
            state["s_" + x] = np.where(drop, state["s_" + x], s_new)
            u[x] = mc_fix_add(p[x], self.p_fmt, state["s_" + x], self.s_fmt, self.ps_fmt, Rnd.FLOOR, Ovf.WRAP)
        v_d, v_q, lim = self._realise(u["d"], u["q"], self.ps_fmt)
        state["limited"] = lim
        return v_d, v_q

    # --- stimulus ----------------------------------------------------------------

    def e_linear(self) -> float:
        """The error (pu) at which the proportional term alone reaches v_limit."""
        return float(self.params.coefs["v_limit"].value / self.params.coefs["cur_kp"].value)

    def sequences(self, n: int, seed: int = 0, steps: int = 500) -> dict[str, np.ndarray]:
        """About ``n`` steps in sequences of ``steps``, each from reset.

        Piecewise-constant references and errors (holds of 1..150 steps), the
        error scale per hold drawn from a fraction of the linear zone
        (``e_linear``, where the proportional term alone reaches v_limit) to
        the full range, with random signs: long saturation then release,
        sign changes, integrator build-up in the linear zone.  A quarter of
        the sequences close the loop over a toy plant
        ``i += g (v - d)`` (g relative to cur_kp so the loop is stable, d a
        disturbance the integrator must supply, beyond v_limit at times:
        windup), a quarter are independent full-range codes; 1 % of the
        steps are extreme codes (full scale against most negative)."""
        rng = np.random.default_rng([seed, 0xC1])
        n_seq = max(2, -(-n // steps))
        f = self.i_fmt
        one = float(1 << f.f)
        lin = max(self.e_linear() * one, 1.0)  # linear zone, in lsb
        # error scale of a hold (both axes), in lsb: half of them inside the linear zone
        scales = lin * np.array([0.02, 0.1, 0.3, 0.5, 0.7, 1.0, 2.0, 10.0, 1e3, 1e9])
        weights = np.array([2, 2, 2, 2, 2, 1, 1, 1, 1, 1]) / 15
        mode = rng.integers(0, 4, n_seq)  # 0, 1: open loop, 2: closed, 3: random
        kp = float(self.params.coefs["cur_kp"].value)
        g = rng.uniform(0.05, 1.5, n_seq) / kp * one  # lsb of current per pu of voltage
        ins = {k: np.zeros((n_seq, steps), np.int64) for k, _ in self.INPUTS}
        st = self.reset(n_seq)
        ref = np.zeros((2, n_seq))
        err = np.zeros((2, n_seq))
        dist = np.zeros((2, n_seq))
        cur = np.zeros((2, n_seq))
        v = np.zeros((2, n_seq))
        hold = np.zeros(n_seq, np.int64)
        clip = lambda x: np.clip(np.round(x), f.min_code, f.max_code).astype(np.int64)  # noqa: E731
        for t in range(steps):
            new = hold <= 0
            hold = np.where(new, rng.integers(1, 150, n_seq), hold - 1)
            sc = rng.choice(scales, n_seq, p=weights)
            for a in range(2):
                ref[a] = np.where(
                    new, rng.uniform(-1, 1, n_seq) * rng.choice([0.0, 0.1, 0.5, 1.0], n_seq) * f.max_code, ref[a]
                )
                err[a] = np.where(new, rng.uniform(-1, 1, n_seq) * sc / np.sqrt(2), err[a])
                dist[a] = np.where(new, rng.uniform(-1.2, 1.2, n_seq), dist[a])
                cur[a] = np.where(mode == 2, cur[a] + g * (v[a] - dist[a]), ref[a] - err[a])
                cur[a] = np.where(mode == 3, rng.integers(f.min_code, f.max_code, n_seq, endpoint=True), cur[a])
                cur[a] = np.clip(cur[a], f.min_code, f.max_code)
            extreme = rng.random(n_seq) < 0.01
            ins["i_d_ref"][:, t] = np.where(extreme, f.max_code, clip(ref[0]))
            ins["i_q_ref"][:, t] = np.where(extreme, f.min_code, clip(ref[1]))
            ins["i_d"][:, t] = np.where(extreme, f.min_code, clip(cur[0]))
            ins["i_q"][:, t] = np.where(extreme, f.max_code, clip(cur[1]))
            vd, vq = self.step(st, *(ins[k][:, t] for k, _ in self.INPUTS))
            v = to_real(np.stack([vd, vq]), self.v_fmt)
        return ins
