"""Driving ``fpga_vhdl/mc_current_loop.vhd`` one PWM period at a time from a
cocotb test (the closed-loop co-simulation and ``test_mc_current_loop.py``).

Import inside a cocotb test whose toplevel is ``mc_current_loop``::

    from firmware_model.verify import mc_current_loop_io as io

    await io.reset(dut)                      # starts the clock once, rst for a few cycles
    out = await io.step(dut, {"adc_a": .., "adc_b": .., "enc_count": .., "i_d_ref": .., "i_q_ref": ..})
    state = io.read_state(dut)               # keys of mc_current_loop.state_words

With the top elaborated with ``axes_g`` = N > 1 (the chain time-shared by N
axes), call :func:`use_axes` first: :func:`step` then also drives ``axis``
(``inputs["axis"]``) and returns ``out_axis``, and ``read_state(dut, a)``
reads axis a's bank.

:func:`step` costs a handful of simulator callbacks per period, not one per
clock: it drives the inputs, pulses ``in_valid`` for one clock and then
awaits the rising edge of ``out_valid`` itself (with a timeout), so the
``mc_current_loop_latency_c`` clocks in between run inside GHDL.

:func:`read_state` reads the state by hierarchy (GHDL 2.0's VPI reaches
signals of instantiated entities; the encoder's history is one flat vector
for that reason): ``u_enc.hist_r`` (axis a's count k in bits
(aW+k+1)B-1 .. (aW+k)B), ``u_enc.primed_r`` (bit a), ``u_enc.position_r``,
``u_pi.s_d_r``, ``u_pi.s_q_r`` (axis a in slice a).
Between periods the state is the model's after the last :func:`step`
(the encoder updates it in the input cycle, the PI in the middle of the
period).
"""

from __future__ import annotations

from cocotb.clock import Clock
from cocotb.triggers import FallingEdge, First, ReadOnly, RisingEdge, Timer
from cocotb.utils import get_sim_time

from firmware_model.fpga.mc_current_loop import mc_current_loop

#: clock period of the simulation (ns); the PWM period is thousands of these in hardware
CLK_NS = 10
#: reset cycles of :func:`reset`
RESET_CYCLES = 3

_MODEL: mc_current_loop | None = None
_CLOCK = None  # the clock task of the running cocotb test (cocotb ends it with the test)
#: latency of the last :func:`step` in clocks, counted like the streaming bench
#: (out_valid in cycle L after the input cycle 0)
last_latency: int | None = None


def model() -> mc_current_loop:
    """The model of the shipped spec (the one the package is generated from)."""
    global _MODEL
    if _MODEL is None:
        _MODEL = mc_current_loop()
    return _MODEL


def use_axes(axes: int) -> mc_current_loop:
    """Drive a top elaborated with ``axes_g = axes``; returns its model."""
    global _MODEL
    if _MODEL is None or _MODEL.axes != axes:
        _MODEL = mc_current_loop(axes=axes)
    return _MODEL


def _ensure_clock(dut) -> None:
    global _CLOCK
    if _CLOCK is None or _CLOCK.done():
        _CLOCK = Clock(dut.clk, CLK_NS, unit="ns").start()


def _code(handle, signed: bool) -> int:
    v = handle.value
    return v.to_signed() if signed else v.to_unsigned()


class Instance:
    """One mc_current_loop inside a simulation wrapper with several (a generated wrapper's
    instance ``u_f{k}``, its ports ``f{k}_<port>``, one reset for all and the wrapper's own
    clock ``clk`` of :data:`CLK_NS`): passed as ``dut`` to :func:`reset`, :func:`step` and
    :func:`read_state` with its ``model``."""

    def __init__(self, dut, k: int, model: mc_current_loop) -> None:
        self._dut, self._pre, self._inst, self.model = dut, f"f{k}_", getattr(dut, f"u_f{k}"), model

    def __getattr__(self, name: str):
        if name in ("clk", "rst"):
            return getattr(self._dut, name)
        if name.startswith("u_"):
            return getattr(self._inst, name)
        return getattr(self._dut, self._pre + name)


def _model_of(dut) -> mc_current_loop:
    return dut.model if isinstance(dut, Instance) else model()


async def reset(dut, *more) -> None:
    """Start the clock (once), hold ``rst`` for :data:`RESET_CYCLES` clocks
    with ``in_valid = '0'`` and the inputs at zero; returns after a falling
    edge with ``rst = '0'``: the state is cleared (the model's reset).
    ``more``: further :class:`Instance` s of the same clock and reset."""
    duts = (dut, *more)
    if not isinstance(dut, Instance):  # (a wrapper clocks its instances itself)
        _ensure_clock(dut)
    await FallingEdge(dut.clk)
    dut.rst.value = 1
    for d in duts:
        d.in_valid.value = 0
        for port in _model_of(d).in_fmts():
            getattr(d, port).value = 0
    for _ in range(RESET_CYCLES):
        await FallingEdge(dut.clk)
    dut.rst.value = 0


async def step(dut, inputs: dict[str, int]) -> dict[str, int]:
    """One period: drive the five inputs (and ``axis``), ``in_valid = '1'``
    for one clock, await ``out_valid``; returns the ten outputs (and
    ``out_axis``; ints, signed where the format is).  Call after :func:`reset`; back-to-back calls start a period
    every ``mc_current_loop_latency_c`` clocks (II = LATENCY)."""
    return (await step_all([dut], [inputs]))[0]


async def step_all(duts: list, inputs: list[dict[str, int]]) -> list[dict[str, int]]:
    """:func:`step` of several tops of one clock at once (each its own inputs, all in the same
    input cycle): the outputs of each, in the cycle of their ``out_valid``."""
    ms = [_model_of(d) for d in duts]
    await FallingEdge(duts[0].clk)
    for d, m, ins in zip(duts, ms, inputs):
        for port, f in m.in_fmts().items():
            getattr(d, port).value = int(ins[port]) & ((1 << f.width) - 1)
        d.in_valid.value = 1
    await RisingEdge(duts[0].clk)
    t_in = get_sim_time(unit="ns")
    for d in duts:
        d.in_valid.value = 0
    lat = ms[0].LATENCY  # the tops of one spec: one latency, out_valid in the same cycle
    edge = RisingEdge(duts[0].out_valid)
    got = await First(edge, Timer((lat + 4) * CLK_NS, unit="ns"))
    if got is not edge:
        raise AssertionError(f"mc_current_loop: no out_valid within {lat + 4} clocks of in_valid")
    global last_latency
    last_latency = round((get_sim_time(unit="ns") - t_in) / CLK_NS) + 1
    await ReadOnly()
    late = [k for k, d in enumerate(duts) if int(d.out_valid.value) != 1]
    if late:
        raise AssertionError(f"mc_current_loop: tops {late} without out_valid in the cycle of top 0's")
    return [{port: _code(getattr(d, port), f.s == 1) for port, f in m.out_fmts().items()} for d, m in zip(duts, ms)]


def _slice(handle, axis: int, width: int, signed: bool) -> int:
    v = (handle.value.to_unsigned() >> (axis * width)) & ((1 << width) - 1)
    return v - (1 << width) if signed and v >> (width - 1) else v


def read_state(dut, axis: int = 0) -> dict[str, int]:
    """The state words of ``axis`` by hierarchy, keyed like
    ``mc_current_loop.state_words``."""
    m = _model_of(dut)
    enc = dut.u_enc
    b, w = m.encoder.c_fmt.width, m.encoder.window
    out = {f"enc.hist[{k}]": _slice(enc.hist_r, axis * w + k, b, False) for k in range(w)}
    out["enc.primed"] = _slice(enc.primed_r, axis, 1, False)
    out["enc.position"] = _slice(enc.position_r, axis, m.encoder.pos_fmt.width, True)
    s_w = m.pi.s_fmt.width
    out["pi.s_d"] = _slice(dut.u_pi.s_d_r, axis, s_w, True)
    out["pi.s_q"] = _slice(dut.u_pi.s_q_r, axis, s_w, True)
    return out
