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
    store_line,
    symbolic_state,
)
from firmware_model.compiled.trace import Program, Sym, TraceError, lit
from firmware_model.dsp._common import state_columns
from firmware_model.mc_fix import FixFmt
from firmware_model.plant import drive as plant_drive
from firmware_model.sim import manipulator as manip
from firmware_model.sim.compiled_loop import _Locals, _word, dsp_state, masked_step
from firmware_model.sim.firmware import BLOCK_STATES, SCALARS

#: the kernel's arguments after the tables and the state leaves
ARGS = (
    "SET",  # (axes,) the coefficient set each axis runs
    "KV",  # (sets, slots) each set's coefficient codes
    "PROG",  # (sets,) the program each set runs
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


def _dsp_set_lines(prog: Program, dsp: Any, blocks: dict, layout) -> tuple[list[str], list[str], list[tuple[str, str]]]:
    """``dsp``'s velocity period with the block models ``blocks`` traced: (loads, the lines of
    a velocity period ending in the new state's variables and iq_next, the loop-state words as
    (variable, kind))."""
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
    iq = fw._control(Sym(prog, "pos_in", "i"), Sym(prog, "omega_in", "i"))
    lines = prog.lines[a:]
    new = {"sc": {n: getattr(fw, n) for n in primed["sc"]}, "st": fw.st}
    lines += _Locals(layout, "ds").update(new, "nd") + [store_line("iq_next", iq, np.dtype(np.int64))]
    return loads, lines, words


def trace_arm(fpga: Any, dsp: Any, cur_div: int, vel_div: int) -> ArmKernel:
    """The kernel source of the arm's loop: ``fpga`` a single-axis mc_current_loop, ``dsp`` a
    numpy-engine DspFirmwareModel of the axes (any number of coefficient sets)."""
    if dsp.engine != "numpy":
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
    # --- the DSP, one program per coefficient set ---
    d_layout = leaves(dsp_state(dsp))
    # The coefficient codes are traced as loads of the axis's set's row of KV, so the blocks of
    # every set give the same program unless they branch otherwise (another ESO input): one
    # program per distinct text, PROG[set] choosing it.
    slots = coefficient_slots(dsp._sets[0])
    kv = np.array([[getattr(blocks[p], attr) for p, attr in slots] for blocks in dsp._sets], np.int64)

    def alone(blocks: dict) -> tuple:
        q = Program()
        lines = _dsp_set_lines(q, dsp, _symbolic_blocks(q, blocks, slots), d_layout)[1]
        return lines, [t.tolist() for t in q.tables]

    texts: list[tuple] = []
    prog_of = []
    for blocks in dsp._sets:
        t = alone(blocks)
        if t not in texts:
            texts.append(t)
        prog_of.append(texts.index(t))
    first = [prog_of.index(i) for i in range(len(texts))]  # a set of each program
    sets = [_dsp_set_lines(prog, dsp, _symbolic_blocks(prog, dsp._sets[g], slots), d_layout) for g in first]
    kv_loads = [f"kv{k} = KV[SET[b], {k}]" for k in range(len(slots))]
    d_loads, _, d_words = sets[0]
    d_dw = [f"DW[b, {k}] = " + (f"np.int64({v})" if kind == "b" else v) for k, (v, kind) in enumerate(d_words)]
    d_store = _Locals(d_layout, "ds").store_back("DL")
    # --- records, in firmware_periods' order ---
    records = [("adc_a", "i"), ("adc_b", "i"), ("enc_count", "i")]
    records += [(f"fpga.{p}", out_kinds[p]) for p in ports]
    records += [(f"fpga.{n}", k) for n, (_, k) in zip(word_names, f_words)]
    records += [(f"dsp.{n}", k) for n, (_, k) in zip(dsp.names, d_words)]
    k_omega, k_pos = ports.index("omega"), ports.index("position")
    k_cmp = [ports.index(c) for c in ("cmp_a", "cmp_b", "cmp_c")]
    n_fo, n_fw, n_dw = len(ports), len(f_words), len(d_words)

    ind = " " * 4
    dsp_branches: list[str] = list(sets[0][1]) if len(sets) == 1 else []
    for g, (_, lines, _) in enumerate(sets if len(sets) > 1 else []):
        dsp_branches.append(("if" if g == 0 else "elif") + f" PROG[SET[b]] == {g}:")
        dsp_branches += [ind + s for s in lines]
    rec_lines = ["REC[b, w, 0], REC[b, w, 1], REC[b, w, 2] = SENSE[b, 0], SENSE[b, 1], SENSE[b, 2]"]
    rec_lines += [f"REC[b, w, {3 + k}] = FO[b, {k}]" for k in range(n_fo)]
    rec_lines += [f"REC[b, w, {3 + n_fo + k}] = FW[b, {k}]" for k in range(n_fw)]
    rec_lines += [f"REC[b, w, {3 + n_fo + n_fw + k}] = DW[b, {k}]" for k in range(n_dw)]
    tables = [f"T{t}" for t in range(len(prog.tables))]
    args = [*tables, *(f"FL{j}" for j in range(len(f_layout))), *(f"DL{j}" for j in range(len(d_layout))), *ARGS]
    body = [
        "nax = X.shape[0]",
        "SENSE = np.zeros((nax, 3), np.int64)",
        "for n in range(n0, n1):",
        ind + "w = n - n0",
        ind + "couple(gear, tau_d, minv, h, PRM, X, LOAD[n])",
        ind + "for b in range(nax):",
        *(2 * ind + s for s in [
            "x = X[b]",
            "a_a, a_b, e_c = sense_one(x, PRM[b], adc_bits, adc_fs, enc_lsb, IABC[b])",
            "SENSE[b, 0], SENSE[b, 1], SENSE[b, 2] = np.int64(a_a), np.int64(a_b), np.int64(e_c) % enc_mod",
            f"if n % {vel_div} == 0:",
            ind + "IQA[b] = IQN[b]",
            f"if n % {cur_div} == 0:",
            *(ind + s for s in f_loads),
            ind + "in_adc_a, in_adc_b, in_enc_count = SENSE[b, 0], SENSE[b, 1], SENSE[b, 2]",
            ind + "in_i_d_ref, in_i_q_ref = 0, IQA[b]",
            *(ind + s for s in f_lines + f_out + f_update + f_fw + f_store),
        ]),
        ind + f"if n % {vel_div} == 0:",
        2 * ind + "for b in range(nax):",
        *(3 * ind + s for s in [
            *d_loads,
            *kv_loads,
            f"omega_in = min(max(FO[b, {k_omega}], w_min), w_max)",
            f"pos_in = FO[b, {k_pos}]",
            "th_ref_in, w_ref_in = REF[n, b], 0",
            *dsp_branches,
            "IQN[b] = iq_next",
            *d_dw,
            *d_store,
        ]),
        ind + "for b in range(nax):",
        *(2 * ind + s for s in [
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
    return ArmKernel(src, prog.tables, f_layout, d_layout, records, n_fo, n_fw, n_dw, kv, np.array(prog_of, np.int64))


class CompiledArm:
    """The compiled arm loop of one FPGA top model and a DSP firmware model of the axes."""

    def __init__(self, fpga: Any, dsp: Any, cur_div: int, vel_div: int) -> None:
        self.kernel = trace_arm(fpga, dsp, cur_div, vel_div)
        self._fn = load_kernel(self.kernel.source)
        self.fpga = fpga

    def start(self, dsp: Any, nax: int):
        """The kernel's state arrays: the FPGA tops at reset, the DSP model's state now."""
        k = self.kernel
        f_state = full_reset(self.fpga, k.fpga_layout, nax)
        d_state = dsp_state(dsp)
        f_arrays = [np.ascontiguousarray(get(f_state, leaf.path)) for leaf in k.fpga_layout]
        d_arrays = [np.ascontiguousarray(get(d_state, leaf.path)).copy() for leaf in k.dsp_layout]
        words = dsp.loop_words()
        iq = dsp.loop_state()["iq_ref"]
        return {
            "f": f_arrays,
            "d": d_arrays,
            "FO": np.zeros((nax, k.n_fo), np.int64),
            "FW": np.zeros((nax, k.n_fw), np.int64),
            "DW": np.ascontiguousarray(words),
            "IQA": iq.copy(),
            "IQN": iq.copy(),
            "SET": np.ascontiguousarray(dsp.set_of, np.int64),
        }

    def run(self, st: dict, arm, ref, n0: int, n1: int, w_fmt, out: dict) -> None:
        """Periods n0..n1-1 on the states ``st`` (updated) and the ArmPlant ``arm``; their
        records into the window arrays of ``out`` (REC, XS, IQREC, VAB)."""
        gear, offset, fric, th, v, tau_d, minv, h = arm.cpl
        self._fn(
            *self.kernel.tables, *st["f"], *st["d"], st["SET"], self.kernel.kv, self.kernel.prog_of, arm.x, arm.prm, arm._i_abc, arm.duty,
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
    key = (params.spec_hash, tuple(c.code for c in params.coefs.values()), tuple(dsp._set_keys), cur_div, vel_div)
    if key not in _LOOPS:
        _LOOPS[key] = CompiledArm(fpga_top(params), dsp, cur_div, vel_div)
    return _LOOPS[key]
