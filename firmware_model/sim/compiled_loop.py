"""The whole closed loop of ``hilkit sim --mode fixed`` as one compiled kernel.

Per PWM period the bit-true loop (:func:`firmware_model.sim.modes.firmware_loop`) senses the
plant, steps the FPGA top, every velocity period steps the DSP firmware, records every code
and advances the plant.  Run from Python that is ~100 calls per period whatever the
engine; here the period is one numba function over all periods and drives:

- the FPGA top: ``mc_current_loop.step`` traced (firmware_model.compiled.trace), as firmware_model.compiled.kernel does for a
  block, its state words (``state_words``) read from the traced state;
- the DSP: ``DspFirmwareModel._reference`` and ``_control`` -- the firmware model's own
  code -- traced with every block step masked (a block steps on the elements whose mask is
  set; the others keep their state and read 0), the motion mode and the controller traced
  values like the rest of the state, so one kernel serves every controller and motion;
- the plant: the float kernels of :mod:`firmware_model.plant.drive` (``sense_one``,
  ``apply_period_one``) called as they are.

What this module writes itself is the order of one period, the same as ``firmware_loop``'s
(its module doc gives it); the equality of the two engines on the paper's runs is tested
(tests/test_compiled.py).  The kernel's source hashes the plant module's text too, so a change
to the plant recompiles it (numba's own cache watches only the kernel's file).
"""

from __future__ import annotations

import copy
import ctypes
import dataclasses
import hashlib
import inspect
from collections.abc import Collection
from typing import Any

import numpy as np

from firmware_model.compiled.kernel import Leaf, get, leaves, load_kernel, primed_state, store_line, symbolic_state
from firmware_model.compiled.trace import Program, Rows, Sym, TraceError, lit
from firmware_model.dsp._common import state_columns
from firmware_model.mc_fix import monitor
from firmware_model.plant import drive as plant_drive
from firmware_model.sim.firmware import BLOCK_STATES, SCALARS
from firmware_model.sim.modes import RAW_PLANT, RAW_VOLTS

#: the kernel's arguments after the tables and the state leaves
ARGS = (
    "X",  # (batch, 4) plant states, updated
    "PRM",  # (batch, 7) plant parameter rows
    "REF",  # (n,) reference codes (position or omega)
    "LOAD",  # (n,) load torque, N m
    "NOISE",  # (n_noise, batch) feedback noise, omega codes
    "REC",  # (rows, width) int64: the recorded codes, row r's drive b at [r, b * n_steps:] (_rows)
    "RS",  # (int records,) the REC row of each (LoopKernel.records); a record not kept: the sink row
    "FREC",  # (rows, width) float64: the plant state at each period's start, the applied voltage
    "FS",  # (float records,) the FREC row of each (LoopKernel.floats)
    "n_steps",
    "noise_hold",
    "is_position",
    "adc_bits",
    "adc_fs",
    "enc_lsb",
    "enc_mod",
    "w_min",
    "w_max",
    "period",
    "vdc",
    "dead_time_s",
    "t_pwm_s",
    "P",  # (probes, 5) int64: the range monitor's stats per probed format (Program.probe)
)


def _copy_structure(state: Any) -> Any:
    """The dataclass / dict structure of a traced state, leaves shared (histories copied)."""
    if dataclasses.is_dataclass(state) and not isinstance(state, type):
        return dataclasses.replace(
            state, **{f.name: _copy_structure(getattr(state, f.name)) for f in dataclasses.fields(state)}
        )
    if isinstance(state, dict):
        return {k: _copy_structure(v) for k, v in state.items()}
    if isinstance(state, Rows):
        return Rows(state.prog, state.rows)
    return state


def _select(mask: Any, new: Any, old: Any) -> Any:
    """Leaf by leaf: ``new`` where ``mask``, else ``old``."""
    if dataclasses.is_dataclass(new) and not isinstance(new, type):
        return dataclasses.replace(
            new, **{f.name: _select(mask, getattr(new, f.name), getattr(old, f.name)) for f in dataclasses.fields(new)}
        )
    if isinstance(new, dict):
        return {k: _select(mask, v, old[k]) for k, v in new.items()}
    return np.where(mask, new, old)


def _program_of(*xs: Any) -> Program | None:
    for x in xs:
        if isinstance(x, (list, tuple)):
            p = _program_of(*x)
            if p is not None:
                return p
        elif isinstance(x, (Sym, Rows)):
            return x.prog
    return None


def masked_step(fw: Any, blocks: dict):
    """``DspFirmwareModel._step`` for a trace: block ``prefix`` steps where ``mask`` holds;
    elsewhere its state is kept and its outputs are 0."""

    def step(prefix: str, mask: Any, *inputs: Any) -> tuple:
        blk = blocks[prefix]
        old = fw.st[prefix]
        new = _copy_structure(old)
        prog = _program_of(mask, inputs)
        if prog is not None:  # a range probe inside counts where the block steps
            prog.guards.append(mask)
        try:
            res = blk.step(new, *inputs)
        finally:
            if prog is not None:
                prog.guards.pop()
        fw.st[prefix] = _select(mask, new, old)
        return tuple(np.where(mask, r, 0) for r in res)

    return step


class _Locals:
    """The lines that make one traced state's variables the next state (two phases, so a
    history shifting into itself reads the old values)."""

    def __init__(self, layout: list[Leaf], var: str) -> None:
        self.layout, self.var = layout, var

    def names(self, j: int) -> list[str]:
        leaf = self.layout[j]
        return [f"{self.var}{j}"] if leaf.rows == 0 else [f"{self.var}{j}_{r}" for r in range(leaf.rows)]

    def update(self, state: Any, tag: str) -> list[str]:
        first, second = [], []
        for j, leaf in enumerate(self.layout):
            v = get(state, leaf.path)
            vals = [v] if leaf.rows == 0 else list(v) if isinstance(v, Rows) else None
            if vals is None or len(vals) != max(1, leaf.rows):
                raise TraceError(f"state {'.'.join(map(str, leaf.path))}: a history of {leaf.rows} rows expected")
            for name, x in zip(self.names(j), vals):
                first.append(store_line(f"{tag}_{name}", x, leaf.dtype))
                second.append(f"{name} = {tag}_{name}")
        return first + second

    def store_back(self, arr: str) -> list[str]:
        out = []
        for j, leaf in enumerate(self.layout):
            if leaf.rows == 0:
                out.append(f"{arr}{j}[b] = {self.var}{j}")
            else:
                out += [f"{arr}{j}[{r}, b] = {self.var}{j}_{r}" for r in range(leaf.rows)]
        return out


def _word(x: Any, what: str) -> tuple[str, str]:
    if not isinstance(x, Sym):
        raise TraceError(f"{what}: a state word that is not a state variable")
    return x.name, x.kind


@dataclasses.dataclass
class LoopKernel:
    source: str
    tables: list[np.ndarray]
    fpga_layout: list[Leaf]
    dsp: _DspPart
    records: list[tuple[str, str]]  # (record name, 'i' | 'b'), the int records in RS order
    floats: list[str]  # the float records' names, in FS order
    probes: list[str]  # the range monitor's names, in P order (empty: traced without a monitor)


def dsp_state(dsp: Any) -> dict:
    """The DSP firmware model's state as one structure of leaves: its scalars, the motion and
    the controller, the block states."""
    sc = {name: getattr(dsp, name) for name in (*SCALARS, "motion", "controller")}
    return {"sc": sc, "st": dict(dsp.st)}


@dataclasses.dataclass
class _DspPart:
    """The DSP's share of the kernel: its arguments, the lines at the start of a drive, the
    lines of a velocity period (reading th_ref_in, w_ref_in, pos_in, omega_in, i_q_in; setting
    iq_next), its loop-state words as (variable, kind) and the lines storing its state back."""

    args: list[str]
    loads: list[str]
    lines: list[str]
    words: list[tuple[str, str]]
    store_back: list[str]


def trace_dsp_period(prog: Program, dsp: Any, blocks: dict, layout: list[Leaf]) -> tuple[list[str], list[str], list]:
    """``dsp``'s velocity period (DspFirmwareModel._reference and _control) with the block models
    ``blocks`` traced: (the loads of its state, the lines of a period -- reading th_ref_in,
    w_ref_in, pos_in, omega_in, i_q_in; ending in the new state's variables and iq_next --, the
    loop-state words as (variable, kind))."""
    primed = dsp_state(dsp)
    loads: list[str] = []
    sym = symbolic_state(primed, prog, layout, loads, "ds", "DL")
    fw = copy.copy(dsp)
    for name, v in sym["sc"].items():
        setattr(fw, name, v)
    fw.st = sym["st"]
    fw._step = masked_step(fw, blocks)
    words = [_word(sym["sc"][n], f"dsp.{n}") for n in SCALARS]
    for prefix, _ in BLOCK_STATES:
        words += [_word(c, f"dsp.{prefix}") for c in state_columns(sym["st"][prefix])]
    if len(words) != len(dsp.names):
        raise TraceError(f"{len(words)} DSP state words traced, {len(dsp.names)} in the loop state")
    a = len(prog.lines)
    fw._reference(Sym(prog, "th_ref_in", "i"), Sym(prog, "w_ref_in", "i"))
    iq = fw._control(Sym(prog, "pos_in", "i"), Sym(prog, "omega_in", "i"), Sym(prog, "i_q_in", "i"))
    lines = prog.lines[a:]
    new = {"sc": {n: getattr(fw, n) for n in primed["sc"]}, "st": fw.st}
    lines += _Locals(layout, "ds").update(new, "nd") + [store_line("iq_next", iq, np.dtype(np.int64))]
    return loads, lines, words


def _dsp_model_part(prog: Program, dsp: Any) -> _DspPart:
    """DspFirmwareModel._reference and _control traced (see the module doc)."""
    if dsp.engine != "numpy" or len(dsp._sets) != 1:
        raise TraceError("the loop traces a numpy-engine DspFirmwareModel with one coefficient set")
    layout = leaves(dsp_state(dsp))
    loads, lines, words = trace_dsp_period(prog, dsp, dsp._sets[0], layout)
    return _DspPart([f"DL{j}" for j in range(len(layout))], loads, lines, words, _Locals(layout, "ds").store_back("DL"))


#: the C firmware's part: the boards' memory, the entry points' addresses, the step count
C_ARGS = ("H", "SIZE", "F_REF", "F_STEP", "F_STATE", "N_WORDS", "k0", "sample_hz")
C_ENTRIES = ("mc_fw_emu_set_reference", "mc_fw_emu_step", "mc_fw_emu_loop_state")


def _dsp_c_part(dsp: Any) -> _DspPart:
    """The gcc-built firmware (DspFirmwareC): mc_fw_emu_set_reference, mc_fw_emu_step and
    mc_fw_emu_loop_state per velocity period and board, as its set_reference, control_step
    and loop_state call them (the time stamp as control_step's)."""
    state = "call_u32_p_words_u32(F_STATE, board, W, np.uint32(N_WORDS))"
    return _DspPart(
        list(C_ARGS),
        ["board = H + b * SIZE", "W = np.zeros(N_WORDS, np.int64)", state],
        [
            "call_i32_p_i64_i64(F_REF, board, th_ref_in, w_ref_in)",
            "t_us = (k0 + n // VEL) * 1000000 // sample_hz",
            "iq_next = call_i64_p_i64_i64_i64_i64(F_STEP, board, t_us, pos_in, omega_in, i_q_in)",
            state,
        ],
        [(f"W[{j}]", "i") for j in range(len(dsp.names))],
        [],
    )


def trace_loop(fpga: Any, dsp: Any, cur_div: int, vel_div: int) -> LoopKernel:
    """The kernel source of the closed loop of ``fpga`` (mc_current_loop, numpy) and ``dsp``
    (DspFirmwareModel with the numpy engine and one coefficient set, or DspFirmwareC)."""
    from firmware_model.sim.firmware import DspFirmwareC

    mon = monitor()
    prog = Program(probing=mon is not None)
    if mon is not None:
        mon.tracing = prog
    try:
        return _trace_loop(prog, fpga, dsp, cur_div, vel_div, isinstance(dsp, DspFirmwareC))
    finally:
        if mon is not None:
            mon.tracing = None


def _trace_loop(prog: Program, fpga: Any, dsp: Any, cur_div: int, vel_div: int, is_c: bool) -> LoopKernel:
    # --- the FPGA top ---
    f_primed = primed_state(fpga)
    f_layout = leaves(f_primed)
    f_loads: list[str] = []
    f_st = symbolic_state(f_primed, prog, f_layout, f_loads, "fs", "FL")
    f_words = {name: _word(v, f"fpga.{name}") for name, v in fpga.state_words(f_st).items()}
    ins = {p: Sym(prog, f"in_{p}", "i") for p, _ in fpga.INPUTS}
    a = len(prog.lines)
    outs = fpga.step(f_st, *ins.values())
    if not isinstance(outs, tuple) or len(outs) != len(fpga.OUTPUTS):
        raise TraceError(f"{fpga.name}.step returned {type(outs).__name__}, not a tuple like OUTPUTS")
    f_lines = prog.lines[a:]
    f_out_lines = []
    out_kinds = {}
    for (port, _), o in zip(fpga.OUTPUTS, outs):
        e, k = lit(o)
        out_kinds[port] = "b" if k == "b" else "i"
        f_out_lines.append(store_line(f"fo_{port}", o, np.dtype(np.bool_) if k == "b" else np.dtype(np.int64)))
    f_loc = _Locals(f_layout, "fs")
    f_update = f_loc.update(f_st, "nf")
    # --- the DSP firmware ---
    dp = _dsp_c_part(dsp) if is_c else _dsp_model_part(prog, dsp)
    d_words = dp.words
    # --- records, in firmware_loop's order ---
    records = [("adc_a", "adc_a"), ("adc_b", "adc_b"), ("enc_count", "enc_count")]
    records += [(f"fpga.{p}", f"fo_{p}") for p, _ in fpga.OUTPUTS]
    records += [(f"fpga.{n}", v) for n, (v, _) in f_words.items()]
    records += [(f"dsp.{n}", v) for n, (v, _) in zip(dsp.names, d_words)]
    records.append(("iq_active", "iq_active"))
    kinds = {"adc_a": "i", "adc_b": "i", "enc_count": "i", "iq_active": "i"}
    kinds.update({f"fo_{p}": k for p, k in out_kinds.items()})
    kinds.update({v: k for v, k in f_words.values()})
    kinds.update({v: k for v, k in d_words})
    floats = [*RAW_PLANT, *RAW_VOLTS]  # x[0..3] at the period's start, then (va, vb) of apply_period_one

    def rec(k: int, var: str) -> str:
        return f"REC[r{k}, o + n] = " + (f"np.int64({var})" if kinds[var] == "b" else var)

    plant_src = inspect.getsource(plant_drive)
    tables = [f"T{t}" for t in range(len(prog.tables))]
    args = [*tables, *(f"FL{j}" for j in range(len(f_layout))), *dp.args, *ARGS]
    ind = " " * 4
    body = [
        "batch = X.shape[0]",
        *(f"r{k} = RS[{k}]" for k in range(len(records))),
        *(f"q{k} = FS[{k}]" for k in range(len(floats))),
        "for b in range(batch):",
        *(ind + s for s in ["x = X[b]", "prm = PRM[b]", "i_abc = np.zeros(3)", "duty = np.full(3, 0.5)"]),
        ind + "o = b * n_steps",
        *(ind + s for s in f_loads + dp.loads),
        *(ind + f"fo_{p} = {'False' if out_kinds[p] == 'b' else '0'}" for p, _ in fpga.OUTPUTS),
        ind + "iq_next = 0",
        ind + "iq_active = 0",
        ind + "for n in range(n_steps):",
        *(
            2 * ind + s
            for s in [
                "a_a, a_b, e_c = sense_one(x, prm, adc_bits, adc_fs, enc_lsb, i_abc)",
                "adc_a, adc_b, enc_count = np.int64(a_a), np.int64(a_b), np.int64(e_c) % enc_mod",
                f"if n % {vel_div} == 0:",
                ind + "iq_active = iq_next",
                f"if n % {cur_div} == 0:",
                ind + "in_adc_a, in_adc_b, in_enc_count = adc_a, adc_b, enc_count",
                ind + "in_i_d_ref, in_i_q_ref = 0, iq_active",
                *(ind + s for s in f_lines + f_out_lines + f_update),
                f"if n % {vel_div} == 0:",
                ind + f"omega_in = min(max(fo_omega + NOISE[(n // {vel_div}) // noise_hold, b], w_min), w_max)",
                ind + "pos_in, i_q_in = fo_position, fo_i_q",
                ind + "th_ref_in, w_ref_in = (REF[n], 0) if is_position else (0, REF[n])",
                *(ind + s.replace("VEL", str(vel_div)) for s in dp.lines),
                *(rec(k, var) for k, (_, var) in enumerate(records)),
                *(f"FREC[q{i}, o + n] = x[{i}]" for i in range(4)),
                "va, vb = apply_period_one(x, duty, i_abc, LOAD[n], prm, vdc, dead_time_s, t_pwm_s, 1)",
                "FREC[q4, o + n], FREC[q5, o + n] = va, vb",
                f"if n % {cur_div} == 0:",
                ind + "duty[0], duty[1], duty[2] = fo_cmp_a / period, fo_cmp_b / period, fo_cmp_c / period",
            ]
        ),
        *(ind + s for s in f_loc.store_back("FL") + dp.store_back),
    ]
    src = "\n".join(
        [
            f'"""The closed loop of hilkit\'s bit-true firmware and plant, traced ({len(prog.lines)} operations)."""',
            f"# plant: firmware_model.plant.drive sha256 {hashlib.sha256(plant_src.encode()).hexdigest()}",
            "import math",
            "",
            "import numpy as np",
            "from numba import njit",
            "",
            "from firmware_model.compiled.ccall import call_i32_p_i64_i64, call_i64_p_i64_i64_i64_i64, call_u32_p_words_u32",
            "from firmware_model.plant.drive import apply_period_one, sense_one",
            "",
            "",
            '@njit(cache=True, nogil=True, error_model="numpy")',
            f"def kernel({', '.join(args)}):",
            *(ind + line for line in body),
            "",
        ]
    )
    recs = [(name, kinds[var]) for name, var in records]
    return LoopKernel(src, prog.tables, f_layout, dp, recs, floats, list(prog.probes))


class CompiledLoop:
    """The compiled closed loop of one FPGA model and DSP firmware model (see the module doc)."""

    def __init__(self, fpga: Any, dsp: Any, cur_div: int, vel_div: int) -> None:
        self.kernel = trace_loop(fpga, dsp, cur_div, vel_div)
        self.vel_div = vel_div
        self._fn = load_kernel(self.kernel.source)

    def run(
        self,
        fpga_state: Any,
        dsp: Any,
        plant: Any,
        ref: np.ndarray,
        load: np.ndarray,
        noise: np.ndarray,
        noise_hold: int,
        is_position: bool,
        n_steps: int,
        w_fmt: Any,
        record: Collection[str] | None = None,
    ) -> dict[str, np.ndarray]:
        """``n_steps`` periods from the states of ``fpga_state``, the DSP model ``dsp`` and ``plant``
        (all updated); returns the records ``record`` (None: all; modes.raw_records' keys but
        t_load), each (n, batch) as firmware_loop keeps them."""
        batch = plant.x.shape[0]
        f_arrays = [get(fpga_state, leaf.path) for leaf in self.kernel.fpga_layout]
        checked = list(zip(self.kernel.fpga_layout, f_arrays))
        if self.kernel.dsp.args == list(C_ARGS):  # the C firmware: its boards and entry points
            if dsp.batch != batch:
                raise ValueError(f"{dsp.batch} firmware boards for {batch} drives")
            lib = dsp.lib
            addr = [ctypes.cast(getattr(lib, f), ctypes.c_void_p).value for f in C_ENTRIES]
            d_args: list = [dsp.h, dsp.size, *addr, len(dsp.names), dsp.k, dsp.sample_hz]
        else:
            d_state = dsp_state(dsp)
            d_layout = leaves(d_state)
            d_args = [get(d_state, leaf.path) for leaf in d_layout]
            checked += zip(d_layout, d_args)
        for leaf, arr in checked:
            want = (batch,) if leaf.rows == 0 else (leaf.rows, batch)
            if not (
                isinstance(arr, np.ndarray) and arr.shape == want and arr.dtype == leaf.dtype and arr.flags.c_contiguous
            ):
                raise ValueError(f"state {'.'.join(map(str, leaf.path))} is not a {leaf.dtype} {want} array")
        ints, floats = [n for n, _ in self.kernel.records], self.kernel.floats
        unknown = sorted(set(record or ()) - set(ints) - set(floats))
        if unknown:
            raise ValueError(f"no record {', '.join(unknown)} in the loop")
        rs, rec, int_rows = _rows(ints, record, batch, n_steps, np.int64)
        fs, frec, float_rows = _rows(floats, record, batch, n_steps, np.float64)
        mon = monitor()
        if bool(self.kernel.probes) != (mon is not None):
            raise RuntimeError("a range monitor is active only for a loop traced under one")
        probes = np.zeros((len(self.kernel.probes), 5), np.int64)
        probes[:, 0], probes[:, 1] = np.iinfo(np.int64).max, np.iinfo(np.int64).min
        self._fn(
            *self.kernel.tables, *f_arrays, *d_args,
            plant.x, plant.prm, np.ascontiguousarray(ref, np.int64), np.ascontiguousarray(load, np.float64),
            np.ascontiguousarray(noise, np.int64), rec, rs, frec, fs,
            n_steps, noise_hold, bool(is_position), plant.adc_bits, float(plant.adc_fs), plant.enc_lsb,
            1 << plant.enc_bits, w_fmt.min_code, w_fmt.max_code, plant.period, plant.pp.vdc_v, plant.pp.dead_time_s,
            plant.t_pwm, probes,
        )  # fmt: skip
        if mon is not None:
            for name, row in zip(self.kernel.probes, probes.tolist()):
                mon.merge(name, *row)
        if self.kernel.dsp.args == list(C_ARGS):
            dsp.k += len(range(0, n_steps, self.vel_div))
        # (n, batch) views, each a contiguous (batch, n) block: the conversion reads them in one pass
        kinds = dict(self.kernel.records)
        size = batch * n_steps

        def view(buf, r):
            return buf[r, :size].reshape(batch, n_steps).T

        out = {name: (view(rec, r) != 0 if kinds[name] == "b" else view(rec, r)) for name, r in int_rows.items()}
        out.update({name: view(frec, r) for name, r in float_rows.items()})
        return out


def _rows(
    names: list[str], record: Collection[str] | None, batch: int, n_steps: int, dtype
) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """The kernel's row of each of ``names`` (RS, FS), the buffer (rows, width) and the kept
    names' rows: those of ``record`` (None: all) in order, then one sink row the others all
    write into when some are not kept.  A row holds drive b's periods at [b * n_steps:]; its
    width is a multiple of 4 KiB plus one cache line, so the rows the kernel writes at once
    fall into different cache sets (rows 2 MiB apart, as 64 drives x 4000 periods make them,
    all map to one set and evict each other: twice the kernel's time)."""
    kept = [n for n in names if record is None or n in record]
    rows = {n: k for k, n in enumerate(kept)}
    sink = len(kept)
    index = np.array([rows.get(n, sink) for n in names], np.int64)
    width = -(-batch * n_steps // 512) * 512 + 8
    # every kept row is written at every period: no need to clear it
    return index, np.empty((sink + (len(kept) < len(names)), width), dtype), rows
