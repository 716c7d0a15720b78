"""``mc_current_loop``: the FPGA's work of one current-loop period, the whole
chain from the sensor codes to the PWM compares.

Bit-true model of ``fpga_vhdl/mc_current_loop.vhd``: the composition of the
block models, so it holds no arithmetic of its own but one conversion (the
DSP's 32-bit current references to ``i_dq``).
"""

from __future__ import annotations

import numpy as np

from ..mc_fix import FixFmt, Ovf, Rnd, as_codes, mc_fix_resize, to_real
from ._block import FpgaBlock
from .mc_adc_scale import mc_adc_scale
from .mc_clarke import mc_clarke
from .mc_current_pi import mc_current_pi
from .mc_encoder import mc_encoder
from .mc_ipark import mc_ipark
from .mc_park import mc_park
from .mc_sincos import mc_sincos
from .mc_svpwm import mc_svpwm


class mc_current_loop(FpgaBlock):
    """One period: ``(adc_a, adc_b, enc_count, i_d_ref, i_q_ref)`` -> compares,
    the measured currents, the voltages and the encoder outputs::

        theta_elec, omega, position = mc_encoder(enc_count)
        sin, cos        = mc_sincos(theta_elec)
        i_a, i_b        = mc_adc_scale(adc_a, adc_b)
        i_alpha, i_beta = mc_clarke(i_a, i_b)
        i_d, i_q        = mc_park(i_alpha, i_beta, sin, cos)
        v_d, v_q        = mc_current_pi(ref_d, ref_q, i_d, i_q)
        v_alpha, v_beta = mc_ipark(v_d, v_q, sin, cos)        the same angle as Park
        cmp_a, cmp_b, cmp_c = mc_svpwm(v_alpha, v_beta)

    with ``ref_x`` = ``i_x_ref`` (the DSP's ``iq_ref`` format, 32 bits on the
    DSP bus) rounded HALF_UP and saturated to ``i_dq``.  The compares take
    effect in the next PWM period (the inverter's zero-order hold and one
    period of computation delay, as sim.py).

    State (cleared by ``rst``): ``enc`` (mc_encoder) and ``pi`` (mc_current_pi).
    The VHDL runs Park and inverse Park on one rotator (mc_park_ipark.vhd,
    the same codes as mc_park / mc_ipark, the same latency), so the model is
    the composition of the two block models.

    Axes (``axes``, the VHDL generic ``axes_g``): one chain time-shared by
    several drive axes.  With ``axes > 1`` the first input is ``axis`` (an
    unsigned code 0 .. axes - 1, :func:`axis_width` bits) and the last output
    ``out_axis`` (the same code, returned with the results); the state is one
    independent single-axis state per axis (``{"axis": [state_0, ...]}``), so
    a step of axis a is exactly the single-axis step of a's own history,
    whatever the other axes were fed.  With ``axes = 1`` the ports and the
    state are the single-axis ones (the VHDL's axis port left open).
    Timing: ``LATENCY`` clocks from ``in_valid`` to ``out_valid`` (the angle
    and current paths in parallel, then Park, the PI, inverse Park and
    SVPWM), ``II`` = ``LATENCY`` (one period in flight; the PWM period is
    thousands of clocks).
    """

    INPUTS: tuple[tuple[str, str], ...] = (
        ("adc_a", "adc_code"),
        ("adc_b", "adc_code"),
        ("enc_count", "theta_mech"),
        ("i_d_ref", "iq_ref"),
        ("i_q_ref", "iq_ref"),
    )
    OUTPUTS: tuple[tuple[str, str], ...] = (
        ("cmp_a", "pwm_compare"),
        ("cmp_b", "pwm_compare"),
        ("cmp_c", "pwm_compare"),
        ("i_d", "i_dq"),
        ("i_q", "i_dq"),
        ("v_d", "v_dq"),
        ("v_q", "v_dq"),
        ("theta_elec", "theta_elec"),
        ("omega", "omega"),
        ("position", "position"),
    )
    STATEFUL = True

    def __init__(self, params=None, axes: int = 1) -> None:
        super().__init__(params)
        if axes < 1:
            raise ValueError(f"mc_current_loop: axes must be at least 1, not {axes}")
        self.axes = axes
        self.axis_fmt = FixFmt(0, axis_width(axes), 0)
        if axes > 1:
            self.INPUTS = (("axis", "axis"),) + type(self).INPUTS
            self.OUTPUTS = type(self).OUTPUTS + (("out_axis", "axis"),)
        p = self.params
        self.encoder, self.sincos = mc_encoder(p), mc_sincos(p)
        self.adc_scale, self.clarke = mc_adc_scale(p), mc_clarke(p)
        self.park, self.pi, self.ipark, self.svpwm = mc_park(p), mc_current_pi(p), mc_ipark(p), mc_svpwm(p)
        self.ref_fmt, self.i_fmt = self.fmt("iq_ref"), self.fmt("i_dq")

    @property
    def LATENCY(self) -> int:  # noqa: N802 -- the FpgaBlock attribute
        front = max(self.encoder.LATENCY + self.sincos.LATENCY, self.adc_scale.LATENCY + self.clarke.LATENCY)
        return front + self.park.LATENCY + self.pi.LATENCY + self.ipark.LATENCY + self.svpwm.LATENCY

    @property
    def II(self) -> int:  # noqa: N802
        return self.LATENCY

    def fmt(self, name: str) -> FixFmt:
        return self.axis_fmt if name == "axis" else super().fmt(name)

    def vhdl_generics(self) -> dict:
        return {"axes_g": self.axes} if self.axes > 1 else {}

    def random_inputs(self, rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
        out = super().random_inputs(rng, n)
        if self.axes > 1:
            out["axis"] = rng.integers(0, self.axes, n, dtype=np.int64)
        return out

    def reset(self, batch: int) -> dict:
        if self.axes > 1:
            return {"axis": [self._reset_one(batch) for _ in range(self.axes)]}
        return self._reset_one(batch)

    def _reset_one(self, batch: int) -> dict:
        return {"enc": self.encoder.reset(batch), "pi": self.pi.reset(batch)}

    def step(self, state, *inputs):
        if self.axes == 1:
            return self._step_one(state, *inputs)
        axis, ins = np.asarray(inputs[0], np.int64), [np.asarray(x, np.int64) for x in inputs[1:]]
        if ((axis < 0) | (axis >= self.axes)).any():
            raise ValueError(f"mc_current_loop: axis codes must be 0 .. {self.axes - 1}")
        outs = [np.zeros(axis.shape, np.int64) for _ in type(self).OUTPUTS]
        for a in range(self.axes):
            idx = np.flatnonzero(axis == a)
            if idx.size == 0:
                continue
            sub = _take(state["axis"][a], idx)
            res = self._step_one(sub, *[x[idx] for x in ins])
            _put(state["axis"][a], idx, sub)
            for o, r in zip(outs, res):
                o[idx] = r
        return (*outs, axis.copy())

    def _step_one(self, state, adc_a, adc_b, enc_count, i_d_ref, i_q_ref):
        theta_elec, omega, position = self.encoder.step(state["enc"], enc_count)
        sin, cos = self.sincos(theta_elec)
        i_a, i_b = self.adc_scale(adc_a, adc_b)
        i_alpha, i_beta = self.clarke(i_a, i_b)
        i_d, i_q = self.park(i_alpha, i_beta, sin, cos)
        ref_d = mc_fix_resize(as_codes(i_d_ref), self.ref_fmt, self.i_fmt, Rnd.HALF_UP, Ovf.SAT)
        ref_q = mc_fix_resize(as_codes(i_q_ref), self.ref_fmt, self.i_fmt, Rnd.HALF_UP, Ovf.SAT)
        v_d, v_q = self.pi.step(state["pi"], ref_d, ref_q, i_d, i_q)
        v_alpha, v_beta = self.ipark(v_d, v_q, sin, cos)
        cmp_a, cmp_b, cmp_c = self.svpwm(v_alpha, v_beta)
        return cmp_a, cmp_b, cmp_c, i_d, i_q, v_d, v_q, theta_elec, omega, position

    @staticmethod
    def state_words(state, axis: int = 0) -> dict[str, np.ndarray]:
        """The state (of ``axis`` when there are several) as named int64
        arrays (batch,): ``enc.hist[k]``, ``enc.primed``, ``enc.position``,
        ``pi.s_d``, ``pi.s_q`` (what the VHDL exposes for the lock-step
        comparison)."""
        if "axis" in state:
            state = state["axis"][axis]
        enc = state["enc"]
        out = {f"enc.hist[{k}]": enc["hist"][k] for k in range(enc["hist"].shape[0])}
        out["enc.primed"], out["enc.position"] = enc["primed"], enc["position"]
        out["pi.s_d"], out["pi.s_q"] = state["pi"]["s_d"], state["pi"]["s_q"]
        return out

    def sequences(self, n: int, seed: int = 0, steps: int = 2000) -> dict[str, np.ndarray]:
        """Single axis: :meth:`axis_sequences`.  Several axes: about ``n``
        periods per axis, in sequences of ``steps`` periods per axis (each
        from reset): each axis its own independent drive
        (:meth:`axis_sequences` of the single-axis chain), interleaved in
        rounds in which every axis has one period, in a random order per
        round (so an axis follows itself at times and each axis' periods
        stay consecutive in its own history)."""
        if self.axes == 1:
            return self.axis_sequences(n, seed, steps)
        one = self.axis_sequences(n * self.axes, seed, steps)
        n_seq = one["adc_a"].shape[0] // self.axes
        rng = np.random.default_rng([seed, 0xA8E5])
        out = {k: np.zeros((n_seq, steps * self.axes), np.int64) for k, _ in self.INPUTS}
        for q in range(n_seq):
            order = np.argsort(rng.random((steps, self.axes)), axis=1).ravel()  # a permutation per round
            out["axis"][q] = order
            for a in range(self.axes):
                cols = np.flatnonzero(order == a)
                for k, v in one.items():
                    out[k][q, cols] = v[q * self.axes + a]
        return out

    def axis_sequences(self, n: int, seed: int = 0, steps: int = 2000) -> dict[str, np.ndarray]:
        """About ``n`` consecutive periods in sequences of ``steps``, each from
        reset: the ADC codes and encoder counts of a drive -- currents of a
        random amplitude and phase rotating with a shaft whose speed is the
        encoder's random walk (mc_encoder.sequences), plus ADC noise -- and
        current references held for random stretches (full scale either way
        at times: the PI saturates, winds and releases)."""
        rng = np.random.default_rng([seed, 0xC0C])
        enc = self.encoder.sequences(n, seed, steps)["enc_count"]
        n_seq = enc.shape[0]
        adc = self.fmt("adc_code")
        mid, amp_max = (adc.max_code + 1) // 2, adc.max_code // 2
        th_e = 2 * np.pi * to_real(enc, self.encoder.c_fmt) * float(self.params.coefs["pole_pairs"].code)
        amp = rng.uniform(0, 1, (n_seq, 1)) * rng.choice([0.05, 0.3, 1.0, 1.2], (n_seq, 1)) * amp_max
        phi = rng.uniform(0, 2 * np.pi, (n_seq, 1))
        noise = rng.normal(0, 2.0, (2, n_seq, steps))
        a = np.clip(np.round(mid + amp * np.cos(th_e + phi) + noise[0]), 0, adc.max_code).astype(np.int64)
        b = np.clip(np.round(mid + amp * np.cos(th_e + phi - 2 * np.pi / 3) + noise[1]), 0, adc.max_code).astype(
            np.int64
        )
        r = self.ref_fmt
        refs = np.zeros((2, n_seq, steps), np.int64)
        for k in range(2):
            level = rng.uniform(-1, 1, (n_seq, steps // 50 + 1)) * rng.choice([0.1, 0.5, 1.0], (n_seq, 1))
            level[rng.random(level.shape) < 0.05] = 1.0
            refs[k] = np.clip(np.round(np.repeat(level, 50, axis=1)[:, :steps] * r.max_code), r.min_code, r.max_code)
        return {"adc_a": a, "adc_b": b, "enc_count": enc, "i_d_ref": refs[0], "i_q_ref": refs[1]}


def axis_width(axes: int) -> int:
    """Bits of the axis code (``mc_axis_width`` of fpga_vhdl/mc_axes_pkg.vhd):
    ceil(log2(axes)), at least 1."""
    return max(1, (axes - 1).bit_length())


def _take(tree, idx):
    """The batch elements ``idx`` (the last dimension) of a state."""
    if isinstance(tree, dict):
        return {k: _take(v, idx) for k, v in tree.items()}
    return np.asarray(tree)[..., idx].copy()


def _put(tree: dict, idx, sub: dict) -> None:
    """Write the stepped elements back (keys a step added are created)."""
    for k, v in sub.items():
        if isinstance(v, dict):
            _put(tree.setdefault(k, {}), idx, v)
            continue
        if k not in tree:
            ref = next(x for x in tree.values() if isinstance(x, np.ndarray))
            tree[k] = np.zeros(np.shape(v)[:-1] + ref.shape[-1:], np.asarray(v).dtype)
        tree[k][..., idx] = v
