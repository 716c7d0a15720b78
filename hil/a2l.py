"""The board's calibration description: an ASAM MCD-2 MC (A2L) file generated from the spec
(``hilkit a2l``).

What it declares, each from its one definition:

* every entry of each axis's parameter table (``param_write``'s, ``mc_fw_t.axis[a].param[k]`` in
  :data:`~firmware_model.spec.params.COEFFICIENTS` order) as a CHARACTERISTIC: an int64 code with
  a LINEAR COMPU_METHOD ``physical = code * 2**-F`` of its ``(S,I,F)`` format, the coefficient's
  unit, and limits the format's code range (the FPGA's entries READ_ONLY: the FPGA takes its codes
  from ``mc_params_pkg``; the table only stores them);
* every word of the outer-loop state (:func:`~firmware_model.sim.firmware.loop_state_signals`,
  each axis's ``mc_fw_axis_t`` members of ``mc_fw_loop_state``) as a MEASUREMENT with its signal format's
  conversion (flags and counts: IDENTICAL), sampled at the velocity-loop event; and the XCP
  slave's DAQ counters (DTOs queued, DTOs lost to overload);
* the XCP IF_DATA of CAN and SxI (``[xcp]`` of ``hil/protocol.toml``, the default node; SxI's
  frame :data:`hil.xcp_daq.SXI_HEADER` / :data:`~hil.xcp_daq.SXI_CHECKSUM` on the RS485 link), the
  commands the board's slave answers on both (``dsp_c/src/mc_xcp.c``) and its DAQ as the slave reports it: dynamic lists from pools of the sizes
  ``mc_xcp.h`` defines, absolute ODT numbers, overload in the PID's MSB, prescaler, DTO CTR,
  a 4-byte 1 us timestamp, and the velocity-loop EVENT at the spec's rate (the current loop runs in
  the FPGA: no DSP event samples it); and its PGM (flash through the bootloader): absolute access
  mode, master block mode, the two SECTORs of :func:`pgm_sectors` (each bank's image file at the
  flash region's address as the Cortex-M3 board maps it, ``mc_xcp.h``'s, not restated here).

* the build's identification, MOD_PAR's EPK (:func:`~firmware_model.sim.firmware.board_epk`:
  "hilkit mc_fw <version> build <build hash32>", the firmware's ``mc_fw_epk``) and its address
  ADDR_EPK: a calibration tool reads the board's EPK there at CONNECT and refuses an A2L whose
  EPK differs (the A2L of another build); and the A2L's name, the MODULE's
  (:func:`~firmware_model.sim.firmware.board_a2l_name`: "mc_fw_<version>_<build hash32>"), which
  the slave answers to GET_ID type 1 (the file name without path and extension): written as
  ``<name>.a2l`` the file is found by it, and the MODULE name matches it whatever the file's name.

Addresses are not computed here: each object carries a SYMBOL_LINK into the board image's one
firmware instance (``mc_fw_board``, ``dsp_c/host/mc_fw_board.c``) and ``a2ltool -e ELF --update``
fills address and type from the ELF's DWARF, in its strict update mode (a symbol the ELF lacks
is an error, not a zero address).  ADDR_EPK has no SYMBOL_LINK in A2L: it is the ELF's symbol
``mc_fw_epk`` (``nm``), and the image's bytes there must be the spec's EPK (an image of another
build is refused).  The result must pass ``a2ltool --check --strict``.

Axes: the A2L of a drive spec describes the committed one-axis build (objects named as above);
the A2L of a system spec (a manipulator's six joints, one build) every axis's table and loop
state, named ``NAME_axisK`` (:func:`axis_suffix`: ``pos_kp_axis3`` is
``mc_fw_board.axis[3].param[k]``), from the system's board image
(:func:`~firmware_model.sim.firmware.axes_board_image`); XCP calibrates every axis's table
(``dsp_c/include/mc_fw.h``).
"""

from __future__ import annotations

import math
import os
import re
import shutil
import struct
import subprocess
import sys
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from firmware_model.build import identity
from firmware_model.inputs import InputError
from firmware_model.mc_fix import FixFmt
from firmware_model.sim.firmware import (
    BOARD_SYMBOL,
    EPK_SYMBOL,
    board_a2l_name,
    board_axis_symbol,
    board_epk,
    board_symbol_address,
    loop_state_signals,
)
from firmware_model.spec.params import Params
from firmware_model.verify.gcc import INCLUDE

from . import xcp_daq
from .protocol import PROTO

#: the C type of each loop-state word that is not int64_t (mc_fw_t, dsp_c/include/mc_fw.h);
#: a2ltool's strict update refuses a type that differs from the DWARF's
_NOT_INT64 = {"pos_div": "ULONG"}
#: XCP TIME_UNIT codes (UNIT_1NS = 0 ...) and their length in ns, for an EVENT's cycle
_TIME_UNITS_NS = (1, 10, 100, 1_000, 10_000, 100_000, 1_000_000, 10_000_000, 100_000_000, 1_000_000_000)
#: what the board's XCP slave (dsp_c/src/mc_xcp.c) answers besides the mandatory CONNECT,
#: DISCONNECT, GET_STATUS, SYNCH (DOWNLOAD: the runtime entries of param[], whole codes; DAQ:
#: dynamic configuration)
_OPTIONAL_CMDS = (
    "GET_COMM_MODE_INFO",
    "GET_ID",
    "SET_MTA",
    "UPLOAD",
    "SHORT_UPLOAD",
    "DOWNLOAD",
    "SET_DAQ_PTR",
    "WRITE_DAQ",
    "SET_DAQ_LIST_MODE",
    "GET_DAQ_LIST_MODE",
    "START_STOP_DAQ_LIST",
    "START_STOP_SYNCH",
    "GET_DAQ_CLOCK",
    "GET_DAQ_PROCESSOR_INFO",
    "GET_DAQ_RESOLUTION_INFO",
    "GET_DAQ_EVENT_INFO",
    "FREE_DAQ",
    "ALLOC_DAQ",
    "ALLOC_ODT",
    "ALLOC_ODT_ENTRY",
    "DTO_CTR_PROPERTIES",
    # PGM: the bootloader's commands behind XCP's (mc_xcp.h)
    "PROGRAM_START",
    "PROGRAM_CLEAR",
    "PROGRAM",
    "PROGRAM_RESET",
    "GET_PGM_PROCESSOR_INFO",
    "GET_SECTOR_INFO",
    "PROGRAM_NEXT",
    "PROGRAM_VERIFY",
)
#: the slave's header: its CTO/DTO sizes and DAQ pools are read from it, not restated
_XCP_H = INCLUDE / "mc_xcp.h"


def xcp_limits() -> dict[str, int]:
    """The slave's compile-time sizes as ``mc_xcp.h`` defines them (MAX_CTO, MAX_DTO, the DAQ pools,
    event channels, timestamp bytes): ``{"MAX_DTO": 8, "DAQ_LISTS": 4, ...}``."""
    text = _XCP_H.read_text()
    out = {}
    for key in (
        "MAX_CTO",
        "MAX_DTO",
        "DAQ_LISTS",
        "DAQ_ODTS",
        "DAQ_ENTRIES",
        "DAQ_EVENTS",
        "TIMESTAMP_SIZE",
        "PGM_MAX_BS",
    ):
        m = re.search(rf"^#define MC_XCP_{key} (\d+)u$", text, re.M)
        if m is None:
            raise RuntimeError(f"{_XCP_H}: no '#define MC_XCP_{key} <n>u'")
        out[key] = int(m.group(1))
    return out


def event_names() -> tuple[str, ...]:
    """The slave's event channel names in channel order, ``mc_xcp.h``'s MC_XCP_EVENT_NAMES (C string
    literals, NUL-separated): what GET_DAQ_EVENT_INFO answers and the A2L's EVENT names."""
    m = re.search(r'^#define MC_XCP_EVENT_NAMES ((?:"[^"\\]*"|"\\0"|\s)+)$', _XCP_H.read_text(), re.M)
    if m is None:
        raise RuntimeError(f'{_XCP_H}: no \'#define MC_XCP_EVENT_NAMES "<name>" ["\\0" "<name>" ...]\'')
    text = "".join("\0" if lit == "\\0" else lit for lit in re.findall(r'"([^"]*)"', m.group(1)))
    return tuple(text.split("\0"))


def _c_defines(*headers: Path) -> dict[str, int]:
    """The object-like ``#define NAME <integer expression>`` of ``headers`` whose expressions are
    integers, ``u`` suffixes, ``UINT32_C()``, + - * and names defined before: their values."""
    import ast

    out: dict[str, int] = {}
    for h in headers:
        for name, expr in re.findall(r"^#define (MC_\w+) ([^\n/]+?)\s*(?:/\*.*)?$", h.read_text(), re.M):
            e = re.sub(r"UINT32_C\((\w+)\)", r"\1", expr)
            e = re.sub(r"\b(0x[0-9A-Fa-f]+|\d+)u\b", r"\1", e)
            e = re.sub(r"\bMC_\w+\b", lambda m: str(out.get(m.group(0), m.group(0))), e)
            try:
                tree = ast.parse(e, mode="eval")
            except SyntaxError:
                continue
            ok = (ast.Expression, ast.BinOp, ast.Constant, ast.Add, ast.Sub, ast.Mult)
            # integers only (a string macro, MC_XCP_EVENT_NAMES, is no value here)
            if all(
                isinstance(n, ok) and not (isinstance(n, ast.Constant) and type(n.value) is not int)
                for n in ast.walk(tree)
            ):
                out[name] = int(eval(compile(tree, h.name, "eval")))  # noqa: S307 -- integers and + - * only
    return out


def pgm_sectors() -> list[tuple[str, int, int]]:
    """The slave's PGM sectors as ``mc_xcp.h`` defines them (its GET_SECTOR_INFO answers): (name,
    start address, bytes) of bank A's and bank B's image file."""
    d = _c_defines(INCLUDE / "mc_boot.h", _XCP_H)
    return [
        (f"bank {'AB'[k]}", d["MC_XCP_PGM_SECTOR0"] + k * d["MC_BOOT_BANK_STRIDE"], d["MC_XCP_PGM_SECTOR_BYTES"])
        for k in range(d["MC_XCP_PGM_SECTORS"])
    ]


class A2lToolError(RuntimeError):
    """a2ltool is missing, or failed on a file this module wrote (the message has its output)."""

    def __init__(self, message: str, output: str = ""):
        super().__init__(message)
        self.output = output


@dataclass(frozen=True)
class A2lObject:
    """One CHARACTERISTIC or MEASUREMENT: its name, the C object it links to, its conversion."""

    name: str
    symbol: str  # member path in the image (mc_fw_board.axis[0].param[3], mc_fw_board.axis[0].eso.z1)
    fmt: FixFmt | None  # None: an integer shown as is (IDENTICAL)
    lo: int  # code range (limits: lo * 2**-F .. hi * 2**-F)
    hi: int
    unit: str
    doc: str
    datatype: str = "A_INT64"
    read_only: bool = False

    @property
    def compu_method(self) -> str:
        return "IDENTICAL" if self.fmt is None else f"CM_{_ident(self.name)}"


def _ident(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", name)


def _q(text: str) -> str:
    """An A2L string: double quotes and backslashes escaped, on one line."""
    return '"' + " ".join(text.split()).replace("\\", "\\\\").replace('"', '\\"') + '"'


def _num(x: float) -> str:
    """A float exactly as A2L reads it back (2**-F and the limits are binary fractions: repr is
    exact)."""
    return repr(float(x))


def axis_suffix(axis: int, n_axes: int) -> str:
    """What an object's name carries of its axis: nothing on a board of one axis, ``_axisK`` on
    one of several (``pos_kp_axis3``: axis 3's pos_kp)."""
    return "" if n_axes == 1 else f"_axis{axis}"


def characteristics(params: Params, axis: int = 0, n_axes: int = 1) -> list[A2lObject]:
    """Axis ``axis``'s parameter table (``params``: that axis's), in its order (index k at
    ``mc_fw_board.axis[axis].param[k]``), named with :func:`axis_suffix`."""
    out, sfx = [], axis_suffix(axis, n_axes)
    for k, c in enumerate(params.coefs.values()):
        out.append(
            A2lObject(
                c.name + sfx,
                f"{board_axis_symbol(axis)}.param[{k}]",
                c.fmt,
                c.fmt.min_code,
                c.fmt.max_code,
                c.unit,
                f"{c.doc} ({c.target}; {c.fmt}; spec code {c.code})",
                read_only=not c.runtime,
            )
        )
    return out


def measurements(params: Params, axis: int = 0, n_axes: int = 1) -> list[A2lObject]:
    """Axis ``axis``'s outer-loop state words, in ``mc_fw_loop_state`` order, named with
    :func:`axis_suffix`."""
    ratio = params.derived.position_per_velocity_ratio
    ranges = {"sat": (-1, 1), "pos_div": (0, ratio - 1)}
    out, sfx = [], axis_suffix(axis, n_axes)
    for name, signal in loop_state_signals(params):
        leaf = name.rsplit(".", 1)[-1]
        if signal is None:
            lo, hi = ranges.get(name, (0, 1))  # the w_ref_primed flags: 0 after reset, then 1
            doc = {
                "sat": "limit flag of the last step: -1, 0 or 1",
                "pos_div": f"velocity periods 0..{ratio - 1} of the position loop",
            }
            out.append(
                A2lObject(
                    name + sfx,
                    f"{board_axis_symbol(axis)}.{name}",
                    None,
                    lo,
                    hi,
                    "",
                    doc.get(name, f"{leaf}: 0 after reset, 1 once the previous reference is held"),
                    _NOT_INT64.get(name, "A_INT64"),
                )
            )
            continue
        sig = params.signals[signal]
        unit = sig.one.split(" (")[0]  # what 1.0 means, without the remark
        out.append(
            A2lObject(
                name + sfx,
                f"{board_axis_symbol(axis)}.{name}",
                sig.fmt,
                sig.fmt.min_code,
                sig.fmt.max_code,
                unit,
                f"{signal} {sig.fmt}: 1.0 = {sig.one}",
                _NOT_INT64.get(name, "A_INT64"),
            )
        )
    return out


#: the XCP slave's own counters (mc_xcp_t of mc_fw_t.xcp): what a tool watches beside its samples
_SLAVE_COUNTERS = (
    ("xcp_daq_dtos", "daq_dtos", "DTOs the XCP slave queued since power-on"),
    ("xcp_daq_overloads", "daq_overloads", "DTOs lost to a full CAN transmit queue since power-on (DAQ overload)"),
)


def slave_measurements() -> list[A2lObject]:
    """The XCP slave's DAQ counters (32-bit, wrapping), readable like any MEASUREMENT."""
    return [
        A2lObject(name, f"{BOARD_SYMBOL}.xcp.{member}", None, 0, 2**32 - 1, "", doc, "ULONG")
        for name, member, doc in _SLAVE_COUNTERS
    ]


def _display(fmt: FixFmt | None) -> str:
    """FORMAT "%L.P": every fractional bit shown (P decimals resolve 2**-F), L the widest value."""
    if fmt is None:
        return '"%6.0"'
    p = max(0, math.ceil(fmt.f * math.log10(2)))
    int_digits = max(1, math.ceil(max(fmt.i, 1) * math.log10(2)) + 1)
    return f'"%{int_digits + p + 2}.{p}"'


def _limits(o: A2lObject) -> tuple[str, str]:
    scale = 1.0 if o.fmt is None else 2.0**-o.fmt.f
    return _num(o.lo * scale), _num(o.hi * scale)


def event_cycle(hz: int) -> tuple[int, int]:
    """(TIME_CYCLE, TIME_UNIT) of a period of 1/hz s: the finest unit whose cycle is a whole number
    up to 255, else the first whose cycle fits a byte, rounded half up (the slave's
    ``mc_xcp_daq_event_period`` answers GET_DAQ_EVENT_INFO by the same rule)."""
    period_ns = Fraction(10**9, hz)
    for unit, ns in enumerate(_TIME_UNITS_NS):
        cycle = period_ns / ns
        if cycle <= 255 and cycle.denominator == 1:
            return int(cycle), unit
    for unit, ns in enumerate(_TIME_UNITS_NS):
        if period_ns / ns <= 255:
            return max(1, math.floor(period_ns / ns + Fraction(1, 2))), unit
    return 255, len(_TIME_UNITS_NS) - 1


def _protocol_layer(max_cto: int, max_dto: int, indent: str) -> list[str]:
    t1_ms = round(PROTO.timeout_s * 1000)
    lines = [
        f"{indent}/begin PROTOCOL_LAYER",
        # version, T1..T7 [ms] (T1 the bench's request timeout), MAX_CTO, MAX_DTO, byte order, granularity
        f"{indent}  0x0104 {t1_ms} {10 * t1_ms} 0 {10 * t1_ms} 0 0 0 {max_cto} {max_dto} "
        "BYTE_ORDER_MSB_LAST ADDRESS_GRANULARITY_BYTE",
    ]
    lines += [f"{indent}  OPTIONAL_CMD {c}" for c in _OPTIONAL_CMDS]
    lines.append(f"{indent}/end PROTOCOL_LAYER")
    return lines


def _if_data_xcp(params: Params) -> list[str]:
    lim = xcp_limits()
    # (name, short name <= 8 chars, rate): the DSP's step, mc_fw_control_step; the current loop
    # runs in the FPGA, whose signals are not in the DSP's RAM: no event of the slave.  The name is
    # the slave's (GET_DAQ_EVENT_INFO), the rate the spec's (the EVENT's cycle says it)
    events = ((event_names()[0], "vel_loop", int(params.spec["rates"]["velocity_loop_hz"])),)
    assert len(events) == lim["DAQ_EVENTS"] == len(event_names()), "mc_xcp.h's event channels and the A2L's EVENTs"
    ts = {1: "SIZE_BYTE", 2: "SIZE_WORD", 4: "SIZE_DWORD"}[lim["TIMESTAMP_SIZE"]]
    x, node = PROTO.xcp, PROTO.node_default
    cto, dto = lim["MAX_CTO"], lim["MAX_DTO"]
    lines = ["    /begin IF_DATA XCP", *_protocol_layer(cto, dto, "      ")]
    lines += [
        "      /begin DAQ",
        # dynamic lists: MAX_DAQ (the pool), MAX_EVENT_CHANNEL, MIN_DAQ, optimisation, one address
        # extension (0), PID = absolute ODT number, byte granularity, an ODT entry up to a DTO
        # after its PID, overload in the PID's MSB
        f"        DYNAMIC {lim['DAQ_LISTS']} {len(events)} 0 OPTIMISATION_TYPE_DEFAULT ADDRESS_EXTENSION_DAQ "
        f"IDENTIFICATION_FIELD_TYPE_ABSOLUTE GRANULARITY_ODT_ENTRY_SIZE_DAQ_BYTE {dto - 1} OVERLOAD_INDICATION_PID",
        "        PRESCALER_SUPPORTED",
        f"        /begin TIMESTAMP_SUPPORTED 0x1 {ts} UNIT_1US /end TIMESTAMP_SUPPORTED",
        "        DTO_CTR_FIELD_SUPPORTED",
    ]
    for k, (name, short, hz) in enumerate(events):
        cycle, unit = event_cycle(hz)
        # MAX_DAQ_LIST: the pool; priority 0; every list of the event sampled in the same step
        lines += [
            f"        /begin EVENT {_q(name)} {_q(short)} {k} DAQ {lim['DAQ_LISTS']} {cycle} {unit} 0",
            "          CONSISTENCY EVENT",
            "        /end EVENT",
        ]
    lines += [
        "      /end DAQ",
        # PGM: absolute access mode, the sectors (the bank that runs answers no sequence:
        # GET_SECTOR_INFO), master block mode of MAX_BS_PGM packets
        f"      /begin PGM PGM_MODE_ABSOLUTE {len(pgm_sectors())} {cto}",
    ]
    for k, (name, start, size) in enumerate(pgm_sectors()):
        # number, address, length, CLEAR_SEQUENCE_NUMBER, PROGRAM_SEQUENCE_NUMBER, PROGRAM_METHOD (sequential)
        lines.append(f"        /begin SECTOR {_q(name)} {k} 0x{start:08X} 0x{size:X} 0 1 0 /end SECTOR")
    lines += [
        f"        COMMUNICATION_MODE_SUPPORTED BLOCK MASTER {lim['PGM_MAX_BS']} 0",
        "      /end PGM",
        "      /begin XCP_ON_CAN",
        "        0x0100",
        f"        CAN_ID_MASTER 0x{x['can_id_master_base'] + node:X}",
        f"        CAN_ID_SLAVE 0x{x['can_id_slave_base'] + node:X}",
        f"        BAUDRATE {x['can_bitrate']}",
        *_protocol_layer(cto, dto, "        "),
        "      /end XCP_ON_CAN",
        "      /begin XCP_ON_SxI",
        f"        0x0100 {x['sxi_baudrate']}",
        "        ASYNCH_FULL_DUPLEX_MODE PARITY_NONE ONE_STOP_BIT",
        f"        {xcp_daq.SXI_HEADER} {xcp_daq.SXI_CHECKSUM}",
        # the slave's packets are those of CAN on SxI too (mc_xcp.h): MAX_CTO = MAX_DTO = 8
        *_protocol_layer(cto, dto, "        "),
        "      /end XCP_ON_SxI",
        "    /end IF_DATA",
    ]
    return lines


def render(params: Params, addr_epk: int = 0, axes: list[Params] | None = None) -> str:
    """The A2L text before a2ltool fills in addresses (every ECU_ADDRESS / address 0; ADDR_EPK
    ``addr_epk``).  ``axes``: every axis's Params of a system's build (one build: ``params`` is
    axis 0's), each axis's objects named with :func:`axis_suffix`; None: one axis."""
    axes = axes or [params]
    n = len(axes)
    chars = [o for k, p in enumerate(axes) for o in characteristics(p, k, n)]
    meas = [o for k, p in enumerate(axes) for o in measurements(p, k, n)]
    slave = slave_measurements()
    h32 = identity.build_hash32(params)
    if any(identity.build_hash32(p) != h32 for p in axes):
        raise ValueError("the axes of one A2L are of one build (one board image)")
    what = "one axis" if n == 1 else f"{n} axes (objects NAME_axisK)"
    lines = [
        f"/* Generated by hilkit a2l from spec {Path(params.spec.path).name} (sha256 {params.spec_hash}),",
        f"   build hash32 0x{h32:08x} -- DO NOT EDIT; regenerate: hilkit a2l --out FILE [--spec SPEC] [--elf ELF];",
        f"   the board's GET_ID name (the MODULE's): {board_a2l_name(params)}, found as {board_a2l_name(params)}.a2l */",
        "ASAP2_VERSION 1 71",
        f"/begin PROJECT hilkit {_q(f'servo drive: {what} of the DSP firmware (dsp_c/src/mc_fw.c)')}",
        f"  /begin MODULE {board_a2l_name(params)} {_q(f'parameter table and outer-loop state of {BOARD_SYMBOL}, build 0x{h32:08x}')}",
        f"    /begin MOD_PAR {_q(f'the firmware build; the EPK is {EPK_SYMBOL} of the image')}",
        f"      ADDR_EPK 0x{addr_epk:X}",
        f"      EPK {_q(board_epk(params))}",
        "    /end MOD_PAR",
        '    /begin MOD_COMMON "" BYTE_ORDER MSB_LAST ALIGNMENT_BYTE 1 ALIGNMENT_WORD 2 ALIGNMENT_LONG 4',
        "      ALIGNMENT_INT64 8 ALIGNMENT_FLOAT32_IEEE 4 ALIGNMENT_FLOAT64_IEEE 8",
        "    /end MOD_COMMON",
        *_if_data_xcp(params),
    ]
    for dt in sorted({o.datatype for o in chars}):
        lines.append(f"    /begin RECORD_LAYOUT RL_{dt} FNC_VALUES 1 {dt} ROW_DIR DIRECT /end RECORD_LAYOUT")
    lines.append('    /begin COMPU_METHOD IDENTICAL "an integer as it is" IDENTICAL "%6.0" "" /end COMPU_METHOD')
    for o in chars + meas:
        if o.fmt is not None:
            lines.append(
                f"    /begin COMPU_METHOD {o.compu_method} {_q(f'{o.fmt}: physical = code * 2^-{o.fmt.f}')} LINEAR "
                f"{_display(o.fmt)} {_q(o.unit)} COEFFS_LINEAR {_num(2.0**-o.fmt.f)} 0 /end COMPU_METHOD"
            )
    for o in chars:
        lo, hi = _limits(o)
        lines += [
            f"    /begin CHARACTERISTIC {o.name} {_q(o.doc)} VALUE 0x0 RL_{o.datatype} 0 {o.compu_method} {lo} {hi}",
            f"      FORMAT {_display(o.fmt)}",
            *(["      READ_ONLY"] if o.read_only else []),
            f'      SYMBOL_LINK "{o.symbol}" 0',
            "    /end CHARACTERISTIC",
        ]
    for o in meas + slave:
        lo, hi = _limits(o)
        lines += [
            f"    /begin MEASUREMENT {o.name} {_q(o.doc)} {o.datatype} {o.compu_method} 0 0 {lo} {hi}",
            f"      FORMAT {_display(o.fmt)}",
            "      ECU_ADDRESS 0x0",
            f'      SYMBOL_LINK "{o.symbol}" 0',
            "      /begin IF_DATA XCP /begin DAQ_EVENT FIXED_EVENT_LIST EVENT 0 /end DAQ_EVENT /end IF_DATA",
            "    /end MEASUREMENT",
        ]
    groups = (
        (
            "parameters_dsp",
            "runtime DSP coefficients (param_write retunes them)",
            "REF_CHARACTERISTIC",
            [o for o in chars if not o.read_only],
        ),
        (
            "parameters_fpga",
            "FPGA coefficients (stored in the table; the FPGA runs mc_params_pkg's)",
            "REF_CHARACTERISTIC",
            [o for o in chars if o.read_only],
        ),
        ("loop_state", "outer-loop state (mc_fw_loop_state), at the velocity-loop event", "REF_MEASUREMENT", meas),
        ("xcp_slave", "the XCP slave's DAQ counters", "REF_MEASUREMENT", slave),
    )
    for name, doc, ref, objs in groups:
        lines += [f"    /begin GROUP {name} {_q(doc)} ROOT", f"      /begin {ref}"]
        lines += [f"        {o.name}" for o in objs]
        lines += [f"      /end {ref}", "    /end GROUP"]
    lines += ["  /end MODULE", "/end PROJECT", ""]
    return "\n".join(lines)


# --- a2ltool -----------------------------------------------------------------------------


def a2ltool() -> str:
    """The a2ltool executable: beside this Python (a venv's bin/), else on PATH."""
    here = Path(sys.executable).with_name("a2ltool")
    if here.is_file():
        return str(here)
    path = shutil.which("a2ltool")
    if path is None:
        raise A2lToolError("a2ltool not found (pip install 'hilkit[calibration]')")
    return path


def run_a2ltool(*args: str) -> str:
    """Run a2ltool; its output (stdout and stderr), or :class:`A2lToolError` when it fails."""
    cmd = [a2ltool(), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    out = (proc.stdout + proc.stderr).strip()
    if proc.returncode != 0:
        raise A2lToolError(f"a2ltool failed (exit {proc.returncode}): {' '.join(cmd)}: {out}", out)
    return out


def check(path: str | os.PathLike) -> str:
    """``a2ltool --check --strict`` of ``path``: its output, or :class:`A2lToolError`."""
    return run_a2ltool(str(path), "--check", "--strict")


def check_elf(elf: str | os.PathLike, option: str = "--elf") -> Path:
    """``elf`` if it is a readable ELF file (:class:`InputError` naming ``option`` otherwise)."""
    p = Path(elf)
    try:
        with open(p, "rb") as f:
            magic = f.read(4)
    except IsADirectoryError:
        raise InputError(option, "", f"{p}: is a folder") from None
    except OSError as e:
        raise InputError(option, "", f"{p}: {e.strerror}") from None
    if magic != b"\x7fELF":
        raise InputError(option, "", f"{p}: not an ELF file")
    return p


_MOD_PAR_EPK = re.compile(r'/begin MOD_PAR .*?ADDR_EPK (0x[0-9A-Fa-f]+).*?EPK "((?:[^"\\]|\\.)*)".*?/end MOD_PAR', re.S)


def module_name(text: str) -> str:
    """An A2L's MODULE name: what the board it describes answers to GET_ID type 1 (the A2L's name)."""
    m = re.search(r"^\s*/begin MODULE (\S+)", text, re.M)
    if m is None:
        raise ValueError("the A2L has no MODULE")
    return m.group(1)


def event_channels(text: str) -> dict[int, str]:
    """An A2L's XCP EVENTs: channel number -> name (what GET_DAQ_EVENT_INFO names)."""
    return {int(k): name for name, k in re.findall(r'/begin EVENT "([^"]*)" "[^"]*" (\d+) ', text)}


def measurement_addresses(text: str) -> dict[str, int]:
    """Each MEASUREMENT's ECU_ADDRESS in an A2L's text (what a DAQ list is configured from)."""
    return {n: q.address for n, q in measured(text).items()}


@dataclass(frozen=True)
class Quantity:
    """A CHARACTERISTIC or MEASUREMENT as a master reads it from an A2L: address, data type, LINEAR
    conversion ``physical = factor * code + offset`` (IDENTICAL: 1, 0) with its ``(S,I,F)`` format
    when the COMPU_METHOD names one, limits (physical), unit, READ_ONLY."""

    name: str
    address: int
    datatype: str
    factor: float
    offset: float
    lower: float
    upper: float
    unit: str
    fmt: str  # "(S,I,F)" of a fixed-point conversion, "" for an integer as it is
    read_only: bool = False

    @property
    def size(self) -> int:
        """Bytes of one value."""
        return _DATATYPE_BYTES[self.datatype.removeprefix("A_")]

    @property
    def signed(self) -> bool:
        return self.datatype.removeprefix("A_") in ("SBYTE", "SWORD", "SLONG", "INT64")

    def code_range(self) -> tuple[int, int]:
        """The codes inside the limits."""
        return math.ceil((self.lower - self.offset) / self.factor), math.floor((self.upper - self.offset) / self.factor)

    def physical(self, code):
        return code * self.factor + self.offset


_DATATYPE_BYTES = {"UBYTE": 1, "SBYTE": 1, "UWORD": 2, "SWORD": 2, "ULONG": 4, "SLONG": 4, "UINT64": 8, "INT64": 8}
_STR = r'"(?:[^"\\]|\\.)*"'
_CHARACTERISTIC = re.compile(
    rf"/begin CHARACTERISTIC (\S+) {_STR} VALUE (0x[0-9A-Fa-f]+) (\S+) \S+ (\S+) (\S+) (\S+)(.*?)/end CHARACTERISTIC",
    re.S,
)
_MEASUREMENT = re.compile(
    rf"/begin MEASUREMENT (\S+) {_STR} (\S+) (\S+) \S+ \S+ (\S+) (\S+)(.*?)/end MEASUREMENT", re.S
)
_COMPU_METHOD = re.compile(
    rf'/begin COMPU_METHOD (\S+) ({_STR}) (\S+) "[^"]*" "((?:[^"\\]|\\.)*)"(?: COEFFS_LINEAR (\S+) (\S+))? /end COMPU_METHOD'
)


def _quantity(cms: dict, name: str, addr: int, datatype: str, cm: str, lo: str, hi: str, body: str) -> Quantity:
    if cm not in cms:
        raise ValueError(f"{name}: no COMPU_METHOD {cm}")
    doc, kind, unit, a, b = cms[cm]
    factor, offset = (float(a), float(b)) if kind == "LINEAR" else (1.0, 0.0)
    if kind not in ("LINEAR", "IDENTICAL") or factor == 0:
        raise ValueError(f"COMPU_METHOD {cm}: {kind} with factor {factor} (LINEAR or IDENTICAL expected)")
    dt = datatype.removeprefix("A_")
    if dt not in _DATATYPE_BYTES and not dt.startswith("RL_"):
        raise ValueError(f"{name}: data type {datatype} (an integer expected)")
    fmt = re.match(r'"(\(\d+,-?\d+,\d+\))', doc)
    return Quantity(
        name,
        addr,
        datatype,
        factor,
        offset,
        float(lo),
        float(hi),
        unit,
        fmt[1] if fmt else "",
        "READ_ONLY" in body.split(),
    )


def _compu_methods(text: str) -> dict:
    return {m[1]: (m[2], m[3], m[4], m[5], m[6]) for m in _COMPU_METHOD.finditer(text)}


def calibrations(text: str) -> dict[str, Quantity]:
    """Every CHARACTERISTIC of an A2L's text by name (what ``hilkit board params --protocol xcp``
    resolves names through; the board's are int64 codes, RL_A_INT64); ValueError naming what is
    missing or not understood."""
    cms = _compu_methods(text)
    out = {}
    for m in _CHARACTERISTIC.finditer(text):
        layout = m[3]
        if layout != "RL_A_INT64":
            raise ValueError(f"CHARACTERISTIC {m[1]}: record layout {layout} (RL_A_INT64 expected)")
        out[m[1]] = _quantity(cms, m[1], int(m[2], 16), "A_INT64", m[4], m[5], m[6], m[7])
    if not out:
        raise ValueError("the A2L has no CHARACTERISTIC")
    return out


def measured(text: str) -> dict[str, Quantity]:
    """Every MEASUREMENT of an A2L's text by name, with its ECU_ADDRESS (what ``hilkit board daq``
    configures its DAQ list from); ValueError naming what is missing or not understood."""
    cms = _compu_methods(text)
    out = {}
    for m in _MEASUREMENT.finditer(text):
        addr = re.search(r"ECU_ADDRESS (0x[0-9A-Fa-f]+)", m[6])
        if addr is None:
            raise ValueError(f"MEASUREMENT {m[1]}: no ECU_ADDRESS")
        out[m[1]] = _quantity(cms, m[1], int(addr[1], 16), m[2], m[3], m[4], m[5], m[6])
    if not out:
        raise ValueError("the A2L has no MEASUREMENT")
    return out


def mod_par_epk(text: str) -> tuple[str, int]:
    """(EPK, ADDR_EPK) of an A2L's MOD_PAR: what a calibration tool compares with the bytes it
    reads from the board at ADDR_EPK (ValueError if the A2L has none)."""
    m = _MOD_PAR_EPK.search(text)
    if m is None:
        raise ValueError("the A2L has no MOD_PAR with ADDR_EPK and EPK")
    return re.sub(r"\\(.)", r"\1", m.group(2)), int(m.group(1), 16)


def elf_bytes(elf: str | os.PathLike, address: int, n: int) -> bytes:
    """``n`` bytes of ``elf``'s loaded image at ``address`` (from the file contents of its
    PT_LOAD segments; ELF32 or ELF64, either byte order).  ValueError if no segment holds them."""
    data = Path(elf).read_bytes()
    if data[:4] != b"\x7fELF" or data[4] not in (1, 2) or data[5] not in (1, 2):
        raise ValueError(f"{elf}: not an ELF file")
    bo = "<" if data[5] == 1 else ">"
    if data[4] == 1:  # ELF32: (type, offset, vaddr, paddr, filesz, ...)
        phoff, phentsize, phnum = struct.unpack_from(bo + "I", data, 28)[0], *struct.unpack_from(bo + "HH", data, 42)
        ph = lambda at: struct.unpack_from(bo + "IIIII", data, at)  # noqa: E731
        seg = lambda p: (p[0], p[1], p[2], p[4])  # noqa: E731
    else:  # ELF64: (type, flags, offset, vaddr, paddr, filesz, ...)
        phoff, phentsize, phnum = struct.unpack_from(bo + "Q", data, 32)[0], *struct.unpack_from(bo + "HH", data, 54)
        ph = lambda at: struct.unpack_from(bo + "IIQQQQ", data, at)  # noqa: E731
        seg = lambda p: (p[0], p[2], p[3], p[5])  # noqa: E731
    for k in range(phnum):
        ptype, offset, vaddr, filesz = seg(ph(phoff + k * phentsize))
        if ptype == 1 and vaddr <= address and address + n <= vaddr + filesz:
            return data[offset + address - vaddr : offset + address - vaddr + n]
    raise ValueError(f"{elf}: no loaded segment holds 0x{address:X} .. 0x{address + n:X}")


def image_epk(elf: str | os.PathLike, length: int) -> tuple[bytes, int]:
    """(the ``length`` bytes at the image's EPK symbol, its address): :class:`InputError` of
    ``--elf`` if the image has no EPK."""
    try:
        addr = board_symbol_address(Path(elf), EPK_SYMBOL)
        return elf_bytes(elf, addr, length), addr
    except ValueError as e:
        raise InputError("--elf", "", f"{elf}: no EPK ({e})") from None


def write(params: Params, out: str | os.PathLike, elf: str | os.PathLike, axes: list[Params] | None = None) -> str:
    """Write the A2L of ``params`` to ``out`` with every address from ``elf``'s DWARF
    (``a2ltool --update FULL --update-mode STRICT``) and ADDR_EPK its EPK symbol's address,
    checked ``--check --strict``; ``out`` is replaced only by a file that passed.  Returns
    a2ltool's check output.  An image of another build -- its EPK is not the one of ``params``,
    or it lacks a symbol -- is an :class:`InputError` of ``--elf``."""
    out = Path(out)
    epk = board_epk(params)
    got, addr_epk = image_epk(elf, len(epk))
    if got != epk.encode():
        raise InputError(
            "--elf",
            "",
            f"{elf}: its EPK {got.decode(errors='replace')!r} is not the spec's {epk!r}: an image of another "
            "build (give its spec, or the image built from this one)",
        )
    draft = out.with_name(f".{out.name}.{os.getpid()}.draft")
    done = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        draft.write_text(render(params, addr_epk, axes))
        try:
            run_a2ltool(
                str(draft), "--insert-a2ml", "-e", str(elf), "--update", "FULL", "--update-mode", "STRICT",
                "--strict", "-o", str(done),
            )  # fmt: skip
        except A2lToolError as e:
            raise InputError(
                "--elf", "", f"{elf}: a2ltool cannot fill the addresses: {' '.join(e.output.split())}"
            ) from None
        report = check(done)
        os.replace(done, out)
        return report
    finally:
        draft.unlink(missing_ok=True)
        done.unlink(missing_ok=True)
