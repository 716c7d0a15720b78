"""The manipulator's bit-true closed loop (sim.arm_loop) as one compiled kernel.

The drive's compiled loop (sim.compiled_loop) runs each drive through all its periods; the
arm couples its drives every PWM period, so here time is the outer loop and the six axes the
inner one, every state in arrays indexed by the axis.  What is traced is the same as there:

- the FPGA top: ``mc_current_loop.step`` of one axis traced once; each FPGA of the system
  time-shares its chain between its lanes with one independent state per lane (the model's
  contract: a step of lane a is the single-axis step of a's own history), so the kernel steps
  the single-axis program on each axis's state -- tests/test_arm_loop.py checks it against the
  numpy reference, which steps each FPGA's ``mc_current_loop(axes=3)`` on its lanes;
- the DSP: ``DspFirmwareModel._reference`` and ``_control`` traced once per coefficient set
  with the coefficient codes loaded per axis (each axis runs its joint's runtime codes): the
  blocks of any set, their codes made traced loads, give the same program, so one program
  serves every axis; sets whose blocks branch otherwise (another ESO input) get one program per
  distinct branching, chosen per axis;
- the plant and the arm: the float code of firmware_model.plant.drive (``sense_one``,
  ``apply_period_one``) and firmware_model.sim.manipulator (``couple``, ``joint_state``) called
  as they are; pinocchio's M^-1 and C q' + g between calls, every position period.

The order of a period is sim.modes.firmware_periods'.  The kernel runs PWM periods n0..n1-1
(one position period per call) and writes their records into a window the caller drains.
"""

from __future__ import annotations

import copy
import ctypes
import dataclasses
import hashlib
import inspect
from typing import Any

import numpy as np

from firmware_model.compiled.kernel import (
    full_reset,
    get,
    leaves,
    load_kernel,
    primed_state,
    symbolic_state,
)
from firmware_model.compiled.trace import Program, Sym, TraceError, lit
from firmware_model.mc_fix import FixFmt
from firmware_model.plant import drive as plant_drive
from firmware_model.sim import manipulator as manip
from firmware_model.sim.compiled_loop import _Locals, _word, dsp_state, trace_dsp_period

#: the C firmware's part: the board's memory, its period entry point, the loop-state words per
#: axis, the velocity periods stepped before the run and the rate (the log's clock)
C_ARGS = ("H", "F_PERIOD", "N_WORDS", "k0", "sample_hz")
#: the kernel's arguments after the tables, the FPGA state leaves and the DSP part
ARGS = (
    "SET",  # (axes,) the coefficient set each axis runs (the model's; the C's are its own)
    "X", "PRM", "IABC", "DUTY",  # plant states, parameter rows, sensed phase currents, duties
    "FO", "FW", "DW",  # per axis: FPGA outputs, FPGA state words, DSP loop-state words
    "IQA", "IQN",  # per axis: the FPGA's active iq_ref, the DSP's next
    "REF",  # (n, axes) position set-points
    "LOAD",  # (n, axes) load torques, written by the coupling
    "REC", "XS", "IQREC", "VAB",  # the window of records: (axes, n1 - n0, ...)
    "n0", "n1", "adc_bits", "adc_fs", "enc_lsb", "enc_mod", "w_min", "w_max", "period", "vdc",
    "dead_time_s", "t_pwm_s",
    "gear", "offset", "fric", "th", "v", "tau_d", "minv", "h",  # the arm's coupling (sim.manipulator)
)  # fmt: skip


@dataclasses.dataclass
class ArmKernel:
    source: str
    tables: list[np.ndarray]
    fpga_layout: list
    dsp_layout: list
    dsp_args: list[str]  # the DSP part's arguments: the model's KV, PROG and state, or C_ARGS
    records: list[tuple[str, str]]  # (record name, 'i' | 'b') in REC order
    n_fo: int
    n_fw: int
    n_dw: int
    kv: np.ndarray  # the KV argument
    prog_of: np.ndarray  # the PROG argument


def coefficient_slots(blocks: dict) -> list[tuple[str, str]]:
    """The (block prefix, attribute) of every coefficient code the DSP blocks hold: an int
    attribute beside its format (``x`` and ``x_fmt``, as the blocks read them from the spec)."""
    out = []
    for prefix, blk in blocks.items():
        for attr, v in vars(blk).items():
            if (
                isinstance(v, (int, np.integer))
                and not isinstance(v, bool)
                and isinstance(getattr(blk, f"{attr}_fmt", None), FixFmt)
            ):
                out.append((prefix, attr))
    return out


def _symbolic_blocks(prog: Program, blocks: dict, slots: list[tuple[str, str]]) -> dict:
    """Copies of ``blocks`` whose coefficient codes are the traced loads ``kv{k}`` (KV[b, k])."""
    out = {prefix: copy.copy(blk) for prefix, blk in blocks.items()}
    for k, (prefix, attr) in enumerate(slots):
        setattr(out[prefix], attr, Sym(prog, f"kv{k}", "i"))
    return out


def trace_arm(fpga: Any, dsp: Any, cur_div: int, vel_div: int) -> ArmKernel:
    """The kernel source of the arm's loop: ``fpga`` a single-axis mc_current_loop, ``dsp`` a
    numpy-engine DspFirmwareModel of the axes (any number of coefficient sets) or the firmware C
    of the axes (DspFirmwareAxesC: one call per velocity period, mc_fw_emu_period_axes)."""
    from firmware_model.sim.firmware import DspFirmwareAxesC

    is_c = isinstance(dsp, DspFirmwareAxesC)
    if not is_c and dsp.engine != "numpy":
        raise TraceError("the loop traces a numpy-engine DspFirmwareModel")
    prog = Program()
    # --- the FPGA top, one axis ---
    f_primed = primed_state(fpga)
    f_layout = leaves(f_primed)
    f_loads: list[str] = []
    f_st = symbolic_state(f_primed, prog, f_layout, f_loads, "fs", "FL")
    # the state words are the state's variables: after the update lines they hold the new state
    word_names = list(fpga.state_words(f_st))
    f_words = [_word(v, f"fpga.{name}") for name, v in fpga.state_words(f_st).items()]
    ins = {p: Sym(prog, f"in_{p}", "i") for p, _ in fpga.INPUTS}
    a = len(prog.lines)
    outs = fpga.step(f_st, *ins.values())
    f_lines = prog.lines[a:]
    ports = [p for p, _ in fpga.OUTPUTS]
    out_kinds = {p: ("b" if lit(o)[1] == "b" else "i") for p, o in zip(ports, outs)}
    f_out = [f"FO[b, {k}] = " + lit(o)[0] if out_kinds[p] == "i" else f"FO[b, {k}] = np.int64({lit(o)[0]})"
             for k, (p, o) in enumerate(zip(ports, outs))]  # fmt: skip
    f_update = _Locals(f_layout, "fs").update(f_st, "nf")
    f_store = _Locals(f_layout, "fs").store_back("FL")
    f_fw = [f"FW[b, {k}] = " + (f"np.int64({v})" if kind == "b" else v) for k, (v, kind) in enumerate(f_words)]
    k_omega, k_pos, k_iq = ports.index("omega"), ports.index("position"), ports.index("i_q")
    ind = " " * 4
    # --- the DSP: every axis's velocity period ---
    if is_c:  # one call for every axis: set-points, control step, loop-state words
        d_layout: list = []
        d_args = list(C_ARGS)
        kv, prog_of = np.zeros((1, 0), np.int64), [0]
        n_dw = len(dsp.names)
        d_kinds = ["i"] * n_dw
        d_pre = ["TH_REF, W_REF = np.zeros(nax, np.int64), np.zeros(nax, np.int64)",
                 "POS_IN, OMEGA_IN, I_Q_IN = np.zeros(nax, np.int64), np.zeros(nax, np.int64), np.zeros(nax, np.int64)"]  # fmt: skip
        d_period = [
            "for b in range(nax):",
            ind + f"OMEGA_IN[b] = min(max(FO[b, {k_omega}], w_min), w_max)",
            ind + f"POS_IN[b], I_Q_IN[b] = FO[b, {k_pos}], FO[b, {k_iq}]",
            ind + "TH_REF[b] = REF[n, b]",
            f"t_us = (k0 + n // {vel_div}) * 1000000 // sample_hz",
            "call_v_p_u64_7w_u32(F_PERIOD, H, t_us, TH_REF, W_REF, POS_IN, OMEGA_IN, I_Q_IN, IQN, DW, np.uint32(N_WORDS))",
        ]
    else:
        d_layout = leaves(dsp_state(dsp))
        # The coefficient codes are traced as loads of the axis's set's row of KV, so the blocks
        # of every set give the same program unless they branch otherwise (another ESO input):
        # one program per distinct text, PROG[set] choosing it.
        slots = coefficient_slots(dsp._sets[0])
        kv = np.array([[getattr(blocks[p], attr) for p, attr in slots] for blocks in dsp._sets], np.int64)

        def alone(blocks: dict) -> tuple:
            q = Program()
            lines = trace_dsp_period(q, dsp, _symbolic_blocks(q, blocks, slots), d_layout)[1]
            return lines, [t.tolist() for t in q.tables]

        texts: list[tuple] = []
        prog_of = []
        for blocks in dsp._sets:
            t = alone(blocks)
            if t not in texts:
                texts.append(t)
            prog_of.append(texts.index(t))
        first = [prog_of.index(i) for i in range(len(texts))]  # a set of each program
        sets = [trace_dsp_period(prog, dsp, _symbolic_blocks(prog, dsp._sets[g], slots), d_layout) for g in first]
        d_loads, _, d_words = sets[0]
        n_dw = len(d_words)
        d_kinds = [k for _, k in d_words]
        branches: list[str] = list(sets[0][1]) if len(sets) == 1 else []
        for g, (_, lines, _) in enumerate(sets if len(sets) > 1 else []):
            branches.append(("if" if g == 0 else "elif") + f" PROG[SET[b]] == {g}:")
            branches += [ind + x for x in lines]
        d_args = ["KV", "PROG", *(f"DL{j}" for j in range(len(d_layout)))]
        d_pre = []
        d_period = [
            "for b in range(nax):",
            *(ind + x for x in [
                *d_loads,
                *(f"kv{k} = KV[SET[b], {k}]" for k in range(len(slots))),
                f"omega_in = min(max(FO[b, {k_omega}], w_min), w_max)",
                f"pos_in, i_q_in = FO[b, {k_pos}], FO[b, {k_iq}]",
                "th_ref_in, w_ref_in = REF[n, b], 0",
                *branches,
                "IQN[b] = iq_next",
                *(f"DW[b, {k}] = " + (f"np.int64({v})" if kind == "b" else v) for k, (v, kind) in enumerate(d_words)),
                *_Locals(d_layout, "ds").store_back("DL"),
            ]),
        ]  # fmt: skip
    # --- records, in firmware_periods' order ---
    records = [("adc_a", "i"), ("adc_b", "i"), ("enc_count", "i")]
    records += [(f"fpga.{p}", out_kinds[p]) for p in ports]
    records += [(f"fpga.{n}", k) for n, (_, k) in zip(word_names, f_words)]
    records += [(f"dsp.{n}", k) for n, k in zip(dsp.names, d_kinds)]
    k_cmp = [ports.index(c) for c in ("cmp_a", "cmp_b", "cmp_c")]
    n_fo, n_fw = len(ports), len(f_words)
    rec_lines = ["REC[b, w, 0], REC[b, w, 1], REC[b, w, 2] = SENSE[b, 0], SENSE[b, 1], SENSE[b, 2]"]
    rec_lines += [f"REC[b, w, {3 + k}] = FO[b, {k}]" for k in range(n_fo)]
    rec_lines += [f"REC[b, w, {3 + n_fo + k}] = FW[b, {k}]" for k in range(n_fw)]
    rec_lines += [f"REC[b, w, {3 + n_fo + n_fw + k}] = DW[b, {k}]" for k in range(n_dw)]
    tables = [f"T{t}" for t in range(len(prog.tables))]
    args = [*tables, *(f"FL{j}" for j in range(len(f_layout))), *d_args, *ARGS]
    body = [
        "nax = X.shape[0]",
        "SENSE = np.zeros((nax, 3), np.int64)",
        *d_pre,
        "for n in range(n0, n1):",
        ind + "w = n - n0",
        ind + "couple(gear, tau_d, minv, h, PRM, X, LOAD[n])",
        ind + "for b in range(nax):",
        *(2 * ind + x for x in [
            "x = X[b]",
            "a_a, a_b, e_c = sense_one(x, PRM[b], adc_bits, adc_fs, enc_lsb, IABC[b])",
            "SENSE[b, 0], SENSE[b, 1], SENSE[b, 2] = np.int64(a_a), np.int64(a_b), np.int64(e_c) % enc_mod",
            f"if n % {vel_div} == 0:",
            ind + "IQA[b] = IQN[b]",
            f"if n % {cur_div} == 0:",
            *(ind + y for y in f_loads),
            ind + "in_adc_a, in_adc_b, in_enc_count = SENSE[b, 0], SENSE[b, 1], SENSE[b, 2]",
            ind + "in_i_d_ref, in_i_q_ref = 0, IQA[b]",
            *(ind + y for y in f_lines + f_out + f_update + f_fw + f_store),
        ]),
        ind + f"if n % {vel_div} == 0:",
        *(2 * ind + x for x in d_period),
        ind + "for b in range(nax):",
        *(2 * ind + x for x in [
            *rec_lines,
            "for i in range(4):",
            ind + "XS[b, w, i] = X[b, i]",
            "IQREC[b, w] = IQA[b]",
            "VAB[b, w, 0], VAB[b, w, 1] = apply_period_one(X[b], DUTY[b], IABC[b], LOAD[n, b], PRM[b], vdc, "
            "dead_time_s, t_pwm_s, 1)",
            f"if n % {cur_div} == 0:",
            *(ind + f"DUTY[b, {i}] = FO[b, {k}] / period" for i, k in enumerate(k_cmp)),
        ]),
        ind + "joint_state(X, PRM, gear, offset, fric, th, v, tau_d, minv, h)",
    ]  # fmt: skip
    deps = inspect.getsource(plant_drive) + inspect.getsource(manip)
    src = "\n".join(
        [
            f'"""The manipulator\'s bit-true closed loop, traced ({len(prog.lines)} operations)."""',
            f"# plant and arm: sha256 {hashlib.sha256(deps.encode()).hexdigest()}",
            "import math",
            "",
            "import numpy as np",
            "from numba import njit",
            "",
            "from firmware_model.compiled.ccall import call_v_p_u64_7w_u32",
            "from firmware_model.plant.drive import apply_period_one, sense_one",
            "from firmware_model.sim.manipulator import couple, joint_state",
            "",
            "",
            '@njit(cache=True, nogil=True, error_model="numpy")',
            f"def kernel({', '.join(args)}):",
            *(ind + line for line in body),
            "",
        ]
    )
    return ArmKernel(src, prog.tables, f_layout, d_layout, d_args, records, n_fo, n_fw, n_dw, kv,
                     np.array(prog_of, np.int64))  # fmt: skip


class CompiledArm:
    """The compiled arm loop of one FPGA top model and a DSP firmware model of the axes."""

    def __init__(self, fpga: Any, dsp: Any, cur_div: int, vel_div: int) -> None:
        self.kernel = trace_arm(fpga, dsp, cur_div, vel_div)
        self._fn = load_kernel(self.kernel.source)
        self.fpga = fpga

    def start(self, dsp: Any, nax: int, entry: str = "mc_fw_emu_period_axes") -> dict:
        """The kernel's state arrays: the FPGA tops at reset, the DSP's state now (the model's
        leaves; the C keeps its own in its mc_fw_t).  ``entry``: the C's period function (its
        signature; mc_fw_emu_board_period_axes: a board's, which keeps its own set-points)."""
        k = self.kernel
        f_state = full_reset(self.fpga, k.fpga_layout, nax)
        f_arrays = [np.ascontiguousarray(get(f_state, leaf.path)) for leaf in k.fpga_layout]
        iq = dsp.loop_state()["iq_ref"]
        st = {
            "f": f_arrays,
            "FO": np.zeros((nax, k.n_fo), np.int64),
            "FW": np.zeros((nax, k.n_fw), np.int64),
            "DW": np.ascontiguousarray(dsp.loop_words()),
            "IQA": iq.copy(),
            "IQN": iq.copy(),
        }
        if k.dsp_args == list(C_ARGS):
            addr = ctypes.cast(getattr(dsp.lib, entry), ctypes.c_void_p).value
            st["d"] = [dsp.h, addr, k.n_dw, dsp.k, dsp.sample_hz]
            st["SET"] = np.zeros(nax, np.int64)
        else:
            d_state = dsp_state(dsp)
            st["d"] = [
                k.kv,
                k.prog_of,
                *(np.ascontiguousarray(get(d_state, leaf.path)).copy() for leaf in k.dsp_layout),
            ]
            st["SET"] = np.ascontiguousarray(dsp.set_of, np.int64)
        return st

    def finish(self, st: dict, dsp: Any, n_steps: int, vel_div: int) -> None:
        """After a run of ``n_steps`` periods: the C firmware's clock (velocity periods stepped)."""
        if self.kernel.dsp_args == list(C_ARGS):
            dsp.k = st["d"][3] + -(-n_steps // vel_div)

    def run(self, st: dict, arm, ref, n0: int, n1: int, w_fmt, out: dict) -> None:
        """Periods n0..n1-1 on the states ``st`` (updated) and the ArmPlant ``arm``; their
        records into the window arrays of ``out`` (REC, XS, IQREC, VAB)."""
        gear, offset, fric, th, v, tau_d, minv, h = arm.cpl
        self._fn(
            *self.kernel.tables, *st["f"], *st["d"], st["SET"], arm.x, arm.prm, arm._i_abc, arm.duty,
            st["FO"], st["FW"], st["DW"], st["IQA"], st["IQN"], ref, arm.load, out["REC"], out["XS"],
            out["IQREC"], out["VAB"], n0, n1, arm.adc_bits, float(arm.adc_fs), arm.enc_lsb, 1 << arm.enc_bits,
            w_fmt.min_code, w_fmt.max_code, arm.period, arm.pp.vdc_v, arm.pp.dead_time_s, arm.t_pwm,
            gear, offset, fric, th, v, tau_d, minv, h,
        )  # fmt: skip


_LOOPS: dict = {}


def arm_loop_of(params: Any, dsp: Any, rates: dict) -> CompiledArm:
    """The CompiledArm of ``dsp``'s coefficient sets and these rates, built once per process
    (the trace and the disk cache lookup take ~1 s)."""
    from firmware_model.sim.modes import fpga_top

    cur_div = rates["pwm_hz"] // rates["current_loop_hz"]
    vel_div = rates["pwm_hz"] // rates["velocity_loop_hz"]
    sets = tuple(dsp._set_keys) if hasattr(dsp, "_set_keys") else ()  # the C's codes are its own
    key = (type(dsp).__name__, params.spec_hash, tuple(c.code for c in params.coefs.values()), sets, cur_div, vel_div)
    if key not in _LOOPS:
        _LOOPS[key] = CompiledArm(fpga_top(params), dsp, cur_div, vel_div)
    return _LOOPS[key]
