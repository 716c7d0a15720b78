"""The DSP firmware's outer loops for software-in-the-loop: one interface, two
implementations that must agree bit for bit (``==``, outputs and every state word, every step).

- :class:`DspFirmwareModel`: the bit-true Python twin of ``mc_fw_control_step`` and the
  motion functions of ``dsp_c/src/mc_fw.c``, on the block models of this package,
  vectorised over a batch of drives.
- :class:`DspFirmwareC`: the firmware C itself (``mc_fw.c`` + the DSP blocks, the code the
  emulated board runs), built by gcc (:mod:`firmware_model.verify.gcc`) and called through the
  emulated board's ctypes entry points (``mc_fw_hal_emu.c``), one ``mc_fw_t`` per batch
  element.

Interface (codes are int64 arrays of shape ``(batch,)``; a scalar broadcasts):

- ``motion_start(mode, controller, target, hold=0)``: mode "position" (target in ``position``
  codes) or "velocity" (``omega`` codes); controller "rcsmc", "csmc" or "pi".  Resets the
  loops.  ``hold`` (iq_ref codes; mc_fw_motion_start_hold: the model and the axes' C handle,
  DspFirmwareAxesC): the motion holds that torque from its first step -- a brake release with
  the load's torque fed forward: iq_ref = hold and the
  velocity controller's memory of it, the RCSMC's through the ESO's disturbance estimate
  z2 = -(eso_g_ts * hold) (HALF_UP, SAT, then negated with SAT: the disturbance hold balances
  at rest, the ESO's own equilibrium), the CSMC's and the PI's through their integral
  s1 = hold (exact in the integrator's format).  Returns the firmware's error code per element
  (0, or ``ERR_BAD_ARGUMENT`` for a target or hold out of its format: that element keeps its
  previous motion).
- ``motion_stop()``: loops reset, iq_ref 0 from the next step.
- ``set_reference(theta_ref, omega_ref)``: a streamed set-point without loop reset; position
  motions take theta_ref, velocity motions omega_ref (both must be in format).  Returns 0,
  ``ERR_NOT_READY`` (no motion) or ``ERR_RANGE`` per element; refused elements are unchanged.
- ``control_step(theta, omega, i_q=0) -> iq_ref``: one velocity-loop period (``position``,
  ``omega`` and ``i_dq`` codes in -- the FPGA's encoder position and speed and its Park output
  i_q of the same current-loop period, which the ESO reads when eso_input is 2, measured --,
  ``iq_ref`` codes out).
- ``loop_state() -> {name: codes}``: the outer-loop state in ``mc_fw_loop_state`` order
  (:func:`loop_state_names`): theta_ref, omega_ref, theta, omega, iq_ref, sat (of the last
  step), pos_div, then ``pos.*``, ``rcsmc.*``, ``csmc.*``, ``vel_pi.*``, ``eso.*``.
- ``write_params(codes, build_hash32=None, first=0)``: runtime retuning, the core of the
  param_write command (``mc_fw_param_write``): ``codes`` (a sequence, parameter-table order
  from ``first``; or a Params: its whole table) replace the table entries and the running
  coefficient set of every element that accepts them.  ``build_hash32``
  (:func:`~firmware_model.build.build_hash32`: formats, tables, rates, sizes, FPGA
  codes) defaults to the firmware's own; a Params passed as ``codes`` brings its own.  Returns per element 0, or ``ERR_HASH_MISMATCH``, ``ERR_BAD_ARGUMENT``
  (outside the table), ``ERR_BUSY`` (a motion runs), ``ERR_RANGE`` (a code outside its
  format), checked in that order; a refused element is unchanged.
- ``param_table()`` (batch, parameters) and ``coefs()`` (batch, ``mc_dsp_coefs_t`` words):
  the written table and the set the loops run with.

The C library's formats and default codes are compiled in from the generated headers of the
Params' spec (:func:`firmware_include`: the committed ``dsp_c/include/mc_params.h`` for the
default spec, the spec's own rendered into the build cache for another build); a library given
explicitly of another build is refused (build hash, :class:`SpecMismatchError`); Params of the
same build with other runtime codes (:func:`._common.retuned`, or a spec that
differs only in DSP gains) are written at construction, so both twins start from the same set.
"""

from __future__ import annotations

import ctypes
import re
import subprocess
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from firmware_model.build import identity
from firmware_model.build.axes import SystemBuild, drive_build, firmware_headers
from firmware_model.dsp._common import (
    coef_words,
    dsp_coef_names,
    field_signals,
    retuned,
    sig,
    state_to_words,
    words_to_state,
    zeros,
)
from firmware_model.dsp.mc_csmc import mc_csmc
from firmware_model.dsp.mc_eso import mc_eso
from firmware_model.dsp.mc_pos_pi import mc_pos_pi
from firmware_model.dsp.mc_rcsmc import mc_rcsmc
from firmware_model.dsp.mc_vel_pi import mc_vel_pi
from firmware_model.mc_fix import Ovf, Rnd, mc_fix_mult, mc_fix_neg, mc_fix_resize, unmonitored
from firmware_model.spec.params import Params, default_params
from firmware_model.verify import gcc
from firmware_model.verify.cbridge import DSP_SOURCES

SRC = gcc.DSP_C / "src"
#: The firmware proper (portable C99): protocol handler, bootloader, outer loops, DSP blocks.
FW_SOURCES = (SRC / "mc_fw.c", SRC / "mc_proto.c", SRC / "mc_boot.c", SRC / "mc_xcp.c", *DSP_SOURCES)
#: the XCP slave alone (its PGM runs the bootloader's commands: mc_xcp.h)
XCP_SOURCES = (SRC / "mc_xcp.c", SRC / "mc_boot.c", SRC / "mc_proto.c")
#: The emulated board: the firmware behind the host HAL and its ctypes entry points.
EMU_SOURCES = (*FW_SOURCES, gcc.HOST / "mc_fw_hal_emu.c")
#: The board image: the firmware with one global instance, what a calibration tool addresses.
BOARD_SOURCES = (*FW_SOURCES, gcc.HOST / "mc_fw_board.c", gcc.DSP_C / "bsp" / "mc_fw_hal_mute.c")
#: The global ``mc_fw_t`` of the board image (dsp_c/host/mc_fw_board.c).
BOARD_SYMBOL = "mc_fw_board"


def board_axis_symbol(axis: int = 0) -> str:
    """Axis ``axis`` of the board image (its parameter table and loop state) as a member path."""
    return f"{BOARD_SYMBOL}.axis[{axis}]"


#: The firmware's identification string, the XCP EPK (dsp_c/src/mc_fw.c): the A2L's ADDR_EPK.
EPK_SYMBOL = "mc_fw_epk"

#: motion_start arguments -> the firmware's codes (MC_FW_MODE_*, MC_FW_CTRL_* of mc_fw.h)
MODES = {"position": 0, "velocity": 1}
CONTROLLERS = {"rcsmc": 0, "csmc": 1, "pi": 2}
#: MC_PROTO_ERR_* returned by the motion functions (hil/protocol.toml [errors])
ERR_OK, ERR_BAD_ARGUMENT, ERR_HASH_MISMATCH, ERR_BUSY, ERR_RANGE, ERR_NOT_READY = 0, 3, 4, 5, 6, 7

#: loop_state scalars (mc_fw_t fields) and the signal format of their codes (None: sat is -1, 0
#: or 1, pos_div counts velocity periods), then the block states: (prefix, model class)
SCALAR_SIGNALS = {
    "theta_ref": "position",
    "omega_ref": "omega",
    "theta": "position",
    "omega": "omega",
    "iq_ref": "iq_ref",
    "sat": None,
    "pos_div": None,
}
SCALARS = tuple(SCALAR_SIGNALS)
BLOCK_STATES = (("pos", mc_pos_pi), ("rcsmc", mc_rcsmc), ("csmc", mc_csmc), ("vel_pi", mc_vel_pi), ("eso", mc_eso))
#: the velocity controller of each CONTROLLERS code (its BLOCK_STATES prefix)
CONTROLLER_BLOCK = ("rcsmc", "csmc", "vel_pi")

_lib_cache: dict[Path, ctypes.CDLL] = {}


def firmware_include(sb: SystemBuild) -> Path | None:
    """The include root the firmware of ``sb`` compiles against: None (the committed
    dsp_c/include) when ``sb``'s generated headers are the committed ones, else a copy with its
    own rendered into the content-addressed build cache (:func:`~firmware_model.verify.gcc.generated_include`).
    Every firmware build goes through it, so a spec of another build runs its own firmware
    and the committed headers stay the default spec's."""
    headers = firmware_headers(sb)
    committed = all(
        (gcc.INCLUDE / name).is_file() and (gcc.INCLUDE / name).read_text(encoding="utf-8") == text
        for name, text in headers.items()
    )
    return None if committed else gcc.generated_include(headers)


def firmware_lib(path: Path | None = None, params: Params | None = None) -> ctypes.CDLL:
    """ctypes handle of the emulated board's shared library (built on demand): the library at
    ``path``, or the one-axis firmware of ``params``'s spec (default: the default spec's)."""
    path = path or emu_lib_path(drive_build(params or default_params()))
    lib = _lib_cache.get(path)
    if lib is None:
        lib = ctypes.CDLL(str(path))
        i32, u32, i64, u64, vp = ctypes.c_int32, ctypes.c_uint32, ctypes.c_int64, ctypes.c_uint64, ctypes.c_void_p
        sig_ = {
            "mc_fw_emu_sizeof": (u32, []),
            "mc_fw_emu_xcp_base": (None, [vp, u32, u32]),
            "mc_fw_emu_init": (None, [vp, u32, u32]),
            "mc_fw_emu_set_time_us": (None, [vp, u64]),
            "mc_fw_emu_rx_uart": (None, [vp, ctypes.c_char_p, u32]),
            "mc_fw_emu_rx_can": (None, [vp, u32, ctypes.c_char_p, u32]),
            "mc_fw_emu_step": (i64, [vp, u64, i64, i64, i64]),
            "mc_fw_emu_take_uart": (u32, [vp, vp, u32]),
            "mc_fw_emu_take_can": (u32, [vp, vp, vp, vp, u32]),
            "mc_fw_emu_overflows": (u32, [vp]),
            "mc_fw_emu_reset_due": (u32, [vp]),
            "mc_fw_emu_read_params": (None, [vp, vp]),
            "mc_fw_emu_n_params": (u32, []),
            "mc_fw_emu_flash_bytes": (u32, []),
            "mc_fw_emu_boot": (None, [vp, vp, u32]),
            "mc_fw_emu_flash_fault": (None, [vp, u32]),
            "mc_fw_emu_flash_counts": (u32, [vp, vp]),
            "mc_fw_emu_spec_hash32": (u32, []),
            "mc_fw_emu_build_hash32": (u32, []),
            "mc_fw_emu_motion_start": (i32, [vp, u32, u32, i64]),
            "mc_fw_emu_motion_stop": (None, [vp]),
            "mc_fw_emu_set_reference": (i32, [vp, i64, i64]),
            "mc_fw_emu_loop_state": (u32, [vp, vp, u32]),
            "mc_fw_emu_step_n": (None, [vp, u32, u64, vp, vp, vp, vp]),
            "mc_fw_emu_set_reference_n": (None, [vp, u32, vp, vp, vp]),
            "mc_fw_emu_loop_state_n": (u32, [vp, u32, vp, u32]),
            "mc_fw_emu_param_write": (i32, [vp, u32, u32, u32, vp]),
            "mc_fw_emu_coefs": (u32, [vp, vp]),
            "mc_fw_emu_xcp_daq_counts": (u32, [vp, vp]),
            # every axis of one board (DspFirmwareAxesC)
            "mc_fw_emu_axes": (u32, []),
            "mc_fw_emu_axis_coefs": (u32, [vp, u32, vp]),
            "mc_fw_emu_step_axes": (None, [vp, u64, vp, vp, vp, vp]),
            "mc_fw_emu_axis_motion_start": (i32, [vp, u32, u32, u32, i64, i64]),
            "mc_fw_emu_axis_motion_stop": (i32, [vp, u32]),
            "mc_fw_emu_axis_motion": (u32, [vp, u32]),
            "mc_fw_emu_axis_set_reference": (i32, [vp, u32, i64, i64]),
            "mc_fw_emu_set_reference_axes": (None, [vp, vp, vp, vp]),
            "mc_fw_emu_axis_param_write": (i32, [vp, u32, u32, u32, u32, vp]),
            "mc_fw_emu_loop_state_axes": (u32, [vp, vp, u32]),
            "mc_fw_emu_axis_loop_state": (u32, [vp, u32, vp, u32]),
            "mc_fw_emu_read_params_axes": (None, [vp, vp]),
        }
        for name, (res, args) in sig_.items():
            fn = getattr(lib, name)
            fn.restype, fn.argtypes = res, args
        _lib_cache[path] = lib
    return lib


class SpecMismatchError(ValueError):
    """The compiled firmware's coefficients (mc_params.h) are of another spec than the Params."""


def board_image(params: Params | None = None) -> Path:
    """The board image as an ELF with DWARF (``-g``), built by gcc on demand: the firmware of
    ``params``'s spec (default: the default spec) with its one instance :data:`BOARD_SYMBOL`
    (:func:`axes_board_image` of its one-axis build)."""
    return axes_board_image(drive_build(params or default_params()))


def axes_board_image(sb: SystemBuild) -> Path:
    """The board image of the axes of ``sb`` (one mc_fw_t of ``sb.system.axes`` axes, compiled
    against :func:`firmware_include`), at the spec's velocity-loop rate: the ELF whose DWARF
    the system's A2L takes its addresses from (``mc_fw_board.axis[k]``)."""
    hz = int(sb.axes[0].spec["rates"]["velocity_loop_hz"])
    name = "mc_fw_board" if sb.system.axes == 1 else f"mc_fw_board_axes{sb.system.axes}"
    return gcc.build_exe(
        BOARD_SOURCES,
        name,
        include_root=firmware_include(sb),
        extra_flags=("-g", f"-DMC_FW_BOARD_SAMPLE_HZ={hz}u"),
    )


def firmware_version() -> str:
    """MC_FW_VERSION_MAJOR.MINOR.PATCH of dsp_c/include/mc_fw.h (the default image version)."""
    text = (gcc.INCLUDE / "mc_fw.h").read_text()
    parts = [re.search(rf"#define MC_FW_VERSION_{k} (\d+)u", text) for k in ("MAJOR", "MINOR", "PATCH")]
    return ".".join(m.group(1) if m else "0" for m in parts)


def board_epk(params: Params | None = None) -> str:
    """The EPK of the firmware built from ``params`` (``mc_fw_epk`` of dsp_c/src/mc_fw.c): "hilkit
    mc_fw <version> build <build hash32 as 8 hex digits>".  What the A2L's MOD_PAR EPK says and
    what a calibration tool compares with the board's."""
    p = params or default_params()
    return f"hilkit mc_fw {firmware_version()} build {identity.build_hash32(p):08x}"


def board_a2l_name(params: Params | None = None) -> str:
    """The A2L's name of the firmware built from ``params`` (the second string of ``mc_fw_epk``,
    GET_ID type 1, the A2L's MODULE name): "mc_fw_<version>_<build hash32 as 8 hex digits>", the
    EPK's two parts, so it names one build as the EPK does.  A tool that looks the A2L up by
    GET_ID finds the file written as ``<name>.a2l``."""
    p = params or default_params()
    return f"mc_fw_{firmware_version()}_{identity.build_hash32(p):08x}"


def board_symbol_address(elf: Path, symbol: str = BOARD_SYMBOL) -> int:
    """The link address of ``symbol`` in ``elf`` (binutils' ``nm``, beside gcc): the XCP address
    of the firmware instance an A2L made from ``elf`` points into."""
    try:
        out = subprocess.run(["nm", "--defined-only", str(elf)], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        raise gcc.CBuildError(f"nm {elf}: {e}") from e
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2] == symbol:
            return int(parts[0], 16)
    raise ValueError(f"{elf}: no symbol {symbol}")


def loop_state_signals(params: Params | None = None) -> list[tuple[str, str | None]]:
    """(name, signal format of its codes or None) of the loop-state words, in
    ``mc_fw_loop_state`` order; each name is also the ``mc_fw_t`` member path of the word."""
    p = params or default_params()
    out = list(SCALAR_SIGNALS.items())
    for prefix, blk in block_set(p, tuple(coef_words(p).tolist())).items():
        out += field_signals(blk.reset(1), f"{prefix}.")
    return out


def loop_state_names(params: Params | None = None) -> list[str]:
    """The names of the loop-state words, in ``mc_fw_loop_state`` order."""
    return [name for name, _ in loop_state_signals(params)]


_BLOCK_SETS: dict[tuple, tuple[Params, dict]] = {}


def block_set(params: Params, codes: tuple[int, ...]) -> dict:
    """The DSP block models (BLOCK_STATES order) running the dsp coefficient ``codes`` with the
    formats of ``params``; built once per Params object (the blocks hold no state: a run's
    state is its own), so a simulation does not pay their construction and checks every run.
    Per object, not per spec: a range monitor knows formats by identity, the object's own."""
    key = (id(params), codes)
    hit = _BLOCK_SETS.get(key)
    if hit is None or hit[0] is not params:
        p = retuned(params, dict(zip(dsp_coef_names(params), codes)))
        with unmonitored():  # a block's constants (its limits) are not the run's ranges
            hit = _BLOCK_SETS[key] = (params, {prefix: cls(p) for prefix, cls in BLOCK_STATES})
        while len(_BLOCK_SETS) > 32:  # the oldest first
            del _BLOCK_SETS[next(iter(_BLOCK_SETS))]
    return hit[1]


class _DspFirmware:
    """What both implementations share: argument checks, the loop-state naming."""

    def __init__(self, params: Params | None, batch: int):
        if batch < 1:
            raise ValueError(f"batch = {batch}: at least 1")
        self.params = params or default_params()
        self.batch = batch
        self.th_fmt, self.w_fmt = sig(self.params, "position"), sig(self.params, "omega")
        self.iq_fmt, self.i_fmt = sig(self.params, "iq_ref"), sig(self.params, "i_dq")
        self.names = loop_state_names(self.params)
        self.param_names = list(self.params.coefs)  # the parameter table (MC_PROTO_PARAMS order)
        self.coef_names = dsp_coef_names(self.params)  # mc_dsp_coefs_t fields
        self._coef_cols = [self.param_names.index(n) for n in self.coef_names]

    def _codes(self, x, what: str) -> np.ndarray:
        a = np.asarray(x)
        if a.dtype.kind not in "iu":
            raise TypeError(f"{what}: integer codes expected, got {a.dtype}")
        return np.ascontiguousarray(np.broadcast_to(a.astype(np.int64), (self.batch,)))

    @staticmethod
    def _mode(mode: str, controller: str) -> tuple[int, int]:
        if mode not in MODES:
            raise ValueError(f"motion mode {mode!r} (known: {', '.join(MODES)})")
        if controller not in CONTROLLERS:
            raise ValueError(f"controller {controller!r} (known: {', '.join(CONTROLLERS)})")
        return MODES[mode], CONTROLLERS[controller]

    def _position_ok(self, theta: np.ndarray) -> np.ndarray:
        return (theta >= self.th_fmt.min_code) & (theta <= self.th_fmt.max_code)

    def _omega_ok(self, omega: np.ndarray) -> np.ndarray:
        """|omega| <= max code (mc_fw_omega_ok): symmetric, so -omega_ref exists."""
        return (omega >= -self.w_fmt.max_code) & (omega <= self.w_fmt.max_code)

    def _measured(self, theta, omega, i_q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Measurements must be codes of their formats (what a sensor edge can produce)."""
        theta, omega, i_q = self._codes(theta, "theta"), self._codes(omega, "omega"), self._codes(i_q, "i_q")
        for name, v, f in (("theta", theta, self.th_fmt), ("omega", omega, self.w_fmt), ("i_q", i_q, self.i_fmt)):
            bad = (v < f.min_code) | (v > f.max_code)
            if bad.any():
                raise ValueError(f"{name} code {int(v[bad][0])} outside its format {f}")
        return theta, omega, i_q

    def _write_args(self, codes, build_hash32, first) -> tuple[np.ndarray, int, int]:
        """(codes int64, hash, first) of a write_params call; malformed calls raise (they
        cannot be sent: the wire has u32 hash, u16 first and count, i64 codes)."""
        if isinstance(codes, Params):
            if build_hash32 is None:
                build_hash32 = identity.build_hash32(codes)
            codes = [c.code for c in codes.coefs.values()]
        a = np.asarray(codes)
        if a.ndim != 1 or (a.size and a.dtype.kind not in "iu"):
            raise TypeError(f"codes: a sequence of integer codes expected, got {a.dtype} {a.shape}")
        if a.dtype.kind == "u" and a.size and int(a.max()) > np.iinfo(np.int64).max:
            raise ValueError("codes: outside int64")
        h = identity.build_hash32(self.params) if build_hash32 is None else int(build_hash32)
        if not (0 <= h < 1 << 32 and 0 <= int(first) < 1 << 16 and a.size < 1 << 16):
            raise ValueError(f"build_hash32 {h:#x} / first {first} / count {a.size}: outside u32 / u16 / u16")
        return np.ascontiguousarray(a.astype(np.int64)), h, int(first)

    def _table_default(self) -> np.ndarray:
        return np.array([c.code for c in self.params.coefs.values()], dtype=np.int64)

    def loop_words(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def loop_state(self) -> dict[str, np.ndarray]:
        """{name: int64 codes (batch,)} in mc_fw_loop_state order (copies)."""
        w = self.loop_words()
        return {name: w[:, j].copy() for j, name in enumerate(self.names)}


class DspFirmwareModel(_DspFirmware):
    """Bit-true Python twin of mc_fw's outer loops (see the module doc), ``batch`` drives."""

    # the SCALARS: int64 codes (batch,), set in __init__
    theta_ref: np.ndarray
    omega_ref: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    iq_ref: np.ndarray
    sat: np.ndarray
    pos_div: np.ndarray

    def __init__(self, params: Params | None = None, batch: int = 1, engine: str = "numpy"):
        super().__init__(params, batch)
        self.engine = engine  # "compiled": the blocks as firmware_model.compiled kernels
        p = self.params
        self.table = np.tile(self._table_default(), (batch, 1))  # mc_fw_t.param of each element
        # the block models of each distinct coefficient set in use; element i runs set_of[i]
        self._sets: list[dict] = []
        self._set_keys: list[tuple[int, ...]] = []
        self.set_of = np.full(batch, self._set_index(self.table[0]), dtype=np.int64)
        self.pos_per_vel = p.derived.position_per_velocity_ratio  # MC_POSITION_PER_VELOCITY
        self.motion = zeros(batch)  # 0 off, 1 position, 2 velocity (mc_fw_t.motion)
        self.controller = zeros(batch)  # CONTROLLERS code
        for name in SCALARS:
            setattr(self, name, zeros(batch))
        self.st = {prefix: blk.reset(batch) for prefix, blk in self.blocks.items()}

    @classmethod
    def of_axes(cls, axes: Sequence[Params], engine: str = "numpy") -> DspFirmwareModel:
        """The firmware of several axes at power-on, element k running axis k's runtime DSP
        codes (``axes``: each axis's Params, of one build: build.axes.system_build), as the C
        firmware of N axes starts from the generated per-axis tables."""
        if not axes:
            raise ValueError("no axes")
        h = identity.build_hash32(axes[0])
        for k, p in enumerate(axes):
            if identity.build_hash32(p) != h:
                raise ValueError(f"axis {k}: of build hash32 {identity.build_hash32(p):#010x}, axis 0 of {h:#010x}")
        fw = cls(axes[0], len(axes), engine)
        for k, p in enumerate(axes):
            fw.table[k] = [c.code for c in p.coefs.values()]
            fw.set_of[k] = fw._set_index(fw.table[k])
        return fw

    @property
    def blocks(self) -> dict:
        """The block models of the power-on set (state layouts are the same for every set)."""
        return self._sets[0]

    def _set_index(self, row: np.ndarray) -> int:
        """Index of the block models running the dsp codes of table ``row`` (built once)."""
        key = tuple(int(row[j]) for j in self._coef_cols)
        if key not in self._set_keys:
            blocks = dict(block_set(self.params, key))
            if self.engine == "compiled":
                from firmware_model.compiled import compile_block

                blocks = {prefix: compile_block(b) for prefix, b in blocks.items()}
            self._sets.append(blocks)
            self._set_keys.append(key)
        return self._set_keys.index(key)

    def write_params(self, codes, build_hash32=None, first: int = 0) -> np.ndarray:
        """mc_fw_param_write on every element (see the module doc)."""
        codes, h, first = self._write_args(codes, build_hash32, first)
        n = self.table.shape[1]
        fmts = [c.fmt for c in self.params.coefs.values()][first : first + len(codes)]
        if h != identity.build_hash32(self.params):
            err = ERR_HASH_MISMATCH
        elif first > n or len(codes) > n - first:
            err = ERR_BAD_ARGUMENT
        elif any(not f.min_code <= int(c) <= f.max_code for c, f in zip(codes, fmts)):
            err = ERR_RANGE
        else:
            err = ERR_OK
        # busy ranks after the hash and table checks, before the code ranges
        busy = (self.motion != 0) & (err in (ERR_OK, ERR_RANGE))
        errs = np.where(busy, ERR_BUSY, err).astype(np.int64)
        for i in np.flatnonzero(errs == ERR_OK):
            self.table[i, first : first + len(codes)] = codes
            self.set_of[i] = self._set_index(self.table[i])  # applied at once: no motion runs
        return errs

    def param_table(self) -> np.ndarray:
        return self.table.copy()

    def coefs(self) -> np.ndarray:
        """(batch, mc_dsp_coefs_t words): the codes of the block models each element runs."""
        return np.array([self._set_keys[g] for g in self.set_of], dtype=np.int64)

    def _loops_reset(self, mask: np.ndarray) -> None:
        """mc_fw_loops_reset on the elements of ``mask``."""
        for prefix, blk in self.blocks.items():
            w = state_to_words(self.st[prefix])
            w[mask] = state_to_words(blk.reset(self.batch))[mask]
            self.st[prefix] = words_to_state(self.st[prefix], w)
        for name in ("pos_div", "iq_ref", "sat"):
            getattr(self, name)[mask] = 0

    def _step(self, prefix: str, mask: np.ndarray, *inputs) -> tuple[np.ndarray, ...]:
        """Step block ``prefix`` on the elements of ``mask`` only (the others keep their state);
        outputs are 0 outside ``mask``."""
        st = self.st[prefix]
        if mask.all() and (self.set_of == self.set_of[0]).all():
            return self._sets[self.set_of[0]][prefix].step(st, *inputs)
        out = tuple(zeros(self.batch) for _ in self.blocks[prefix].OUTPUTS)
        for g, blocks in enumerate(self._sets):  # each coefficient set on its own elements
            m = mask & (self.set_of == g)
            if m.any():
                blk, st = blocks[prefix], self.st[prefix]
                w = state_to_words(st)
                sub = words_to_state(st, w[m])
                res = blk.step(sub, *(np.asarray(x)[m] for x in inputs))
                w[m] = state_to_words(sub)
                self.st[prefix] = words_to_state(st, w)
                for o, r in zip(out, res):
                    o[m] = r
        return out

    def motion_start(self, mode: str, controller: str, target, hold=0) -> np.ndarray:
        m, c = self._mode(mode, controller)
        target, hold = self._codes(target, "target"), self._codes(hold, "hold")
        ok = self._position_ok(target) if m == MODES["position"] else self._omega_ok(target)
        ok &= (hold >= self.iq_fmt.min_code) & (hold <= self.iq_fmt.max_code)
        self._loops_reset(ok)
        self.controller[ok] = c
        if m == MODES["position"]:
            self.theta_ref[ok], self.omega_ref[ok] = target[ok], 0
        else:
            self.theta_ref[ok], self.omega_ref[ok] = self.theta[ok], target[ok]
        self.motion[ok] = m + 1
        self._hold(ok & (hold != 0), hold)
        return np.where(ok, ERR_OK, ERR_BAD_ARGUMENT).astype(np.int64)

    def motion_stop(self) -> None:
        self.motion[:] = 0
        self._loops_reset(np.ones(self.batch, dtype=bool))

    def set_reference(self, theta_ref, omega_ref) -> np.ndarray:
        theta_ref, omega_ref = self._codes(theta_ref, "theta_ref"), self._codes(omega_ref, "omega_ref")
        return self._reference(theta_ref, omega_ref)

    def _hold(self, ok: np.ndarray, iq: np.ndarray) -> None:
        """motion_start's hold on the elements ``ok`` (see the module doc)."""
        rc = ok & (self.controller == CONTROLLERS["rcsmc"])
        for g, blocks in enumerate(self._sets):
            eso = blocks["eso"]
            z2 = mc_fix_mult(eso.g, eso.g_fmt, iq, eso.iq_fmt, eso.z2_fmt, Rnd.HALF_UP, Ovf.SAT)
            z2 = mc_fix_neg(z2, eso.z2_fmt, eso.z2_fmt, Rnd.FLOOR, Ovf.SAT)
            self.st["eso"].z2 = np.where(rc & (self.set_of == g), z2, self.st["eso"].z2)
        s1 = mc_fix_resize(iq, self.iq_fmt, self.params.signals["integrator"].fmt, Rnd.FLOOR, Ovf.SAT)
        for c, prefix in ((CONTROLLERS["csmc"], "csmc"), (CONTROLLERS["pi"], "vel_pi")):
            m = ok & (self.controller == c)
            self.st[prefix].s1 = np.where(m, s1, self.st[prefix].s1)
        self.iq_ref = np.where(ok, iq, self.iq_ref)

    def _reference(self, theta_ref, omega_ref):
        """mc_fw_set_reference on checked codes.  It and :meth:`_control` are written for
        arrays and for the traced values of firmware_model.sim.compiled_loop alike (np.where, no
        Python branch on a code), so the compiled closed loop runs this code."""
        err = np.where(
            self.motion == 0,
            ERR_NOT_READY,
            np.where(self._position_ok(theta_ref) & self._omega_ok(omega_ref), ERR_OK, ERR_RANGE),
        )
        ok = err == ERR_OK
        self.theta_ref = np.where(ok & (self.motion == 1), theta_ref, self.theta_ref)
        self.omega_ref = np.where(ok & (self.motion == 2), omega_ref, self.omega_ref)
        return err.astype(np.int64)

    def control_step(self, theta, omega, i_q=0) -> np.ndarray:
        """mc_fw_control_step (without the capture)."""
        theta, omega, i_q = self._measured(theta, omega, i_q)
        return self._control(theta.copy(), omega.copy(), i_q.copy()).copy()

    def _control(self, theta, omega, i_q):
        """mc_fw_control_step's loops on checked codes (see :meth:`_reference`)."""
        self.theta, self.omega = theta, omega
        run = self.motion != 0
        position = self.motion == 1
        pos_now = position & (self.pos_div == 0)  # the position loop's own period
        w_ref, _ = self._step("pos", pos_now, self.theta_ref, theta)
        self.omega_ref = np.where(pos_now, w_ref, self.omega_ref)
        self.pos_div = np.where(position, (self.pos_div + 1) % self.pos_per_vel, self.pos_div)
        iq = sat = 0
        z2 = self.st["eso"].z2.copy()  # RCSMC reads z2[k], before this period's ESO step
        for c, prefix in enumerate(CONTROLLER_BLOCK):
            m = run & (self.controller == c)
            extra = (z2,) if prefix == "rcsmc" else ()
            iq_c, sat_c = self._step(prefix, m, self.omega_ref, omega, *extra)
            iq, sat = np.where(m, iq_c, iq), np.where(m, sat_c, sat)
        self._step("eso", run, omega, iq, i_q)  # every controller: the ESO sees the realised iq_ref
        self.iq_ref, self.sat = iq, sat
        return iq

    def loop_words(self) -> np.ndarray:
        cols = [getattr(self, name)[:, None] for name in SCALARS]
        cols += [state_to_words(self.st[prefix]) for prefix, _ in BLOCK_STATES]
        return np.ascontiguousarray(np.concatenate(cols, axis=1), dtype=np.int64)


class DspFirmwareC(_DspFirmware):
    """The gcc-built firmware's outer loops (mc_fw.c), ``batch`` independent mc_fw_t."""

    def __init__(self, params: Params | None = None, batch: int = 1, lib: ctypes.CDLL | None = None, node: int = 1):
        super().__init__(params, batch)
        self.lib = lib or firmware_lib(params=self.params)
        p = self.params
        c_hash = self.lib.mc_fw_emu_build_hash32()
        if c_hash != identity.build_hash32(p):
            raise SpecMismatchError(
                f"the C firmware was compiled with an mc_params.h of build hash32 0x{c_hash:08x} "
                f"(spec hash32 0x{self.lib.mc_fw_emu_spec_hash32():08x}), but the Params are of spec "
                f"{p.spec.path!s} (build hash32 0x{identity.build_hash32(p):08x}, spec hash32 0x{p.spec_hash32:08x}): "
                f"another build (formats, tables, rates, sizes or FPGA codes): give the library of that "
                f"spec (firmware_lib(params=...)) or none"
            )
        self.sample_hz = int(p.spec["rates"]["velocity_loop_hz"])
        self.size = int(self.lib.mc_fw_emu_sizeof())
        # int64 words: 8-byte aligned for the board structs (sizeof keeps array elements aligned)
        self._mem = np.zeros(-(-self.size * batch // 8), dtype=np.int64)
        self.h = self._mem.ctypes.data
        for i in range(batch):
            self.lib.mc_fw_emu_init(self._board(i), node, self.sample_hz)
        self.k = 0  # velocity-loop periods stepped (simulated time for the log/capture)
        self._words = np.zeros((batch, len(self.names)), dtype=np.int64)
        self._iq = zeros(batch)
        self._err = np.zeros(batch, dtype=np.int32)
        n = self.lib.mc_fw_emu_loop_state_n(self.h, batch, self._words.ctypes.data, len(self.names))
        if n != len(self.names):
            raise RuntimeError(
                f"mc_fw_loop_state has {n} words, the models' layout {len(self.names)}: "
                "the C structs and the models disagree"
            )
        self._table = np.zeros((batch, int(self.lib.mc_fw_emu_n_params())), dtype=np.int64)
        if not np.array_equal(self.param_table()[0], self._table_default()):  # retuned Params: write them
            err = self.write_params(p)
            if err.any():
                raise ValueError(f"the Params' codes were refused by the firmware (error {int(err[0])})")

    def _board(self, i: int) -> int:
        return self.h + i * self.size

    def write_params(self, codes, build_hash32=None, first: int = 0) -> np.ndarray:
        codes, h, first = self._write_args(codes, build_hash32, first)
        return np.array(
            [
                self.lib.mc_fw_emu_param_write(self._board(i), h, first, len(codes), codes.ctypes.data)
                for i in range(self.batch)
            ],
            dtype=np.int64,
        )

    def param_table(self) -> np.ndarray:
        for i in range(self.batch):
            self.lib.mc_fw_emu_read_params(self._board(i), self._table[i].ctypes.data)
        return self._table.copy()

    def coefs(self) -> np.ndarray:
        """The firmware's own running set (axis 0's mc_fw_axis_t.coefs), not derived from the table."""
        out = np.zeros((self.batch, len(self.coef_names)), dtype=np.int64)
        for i in range(self.batch):
            if self.lib.mc_fw_emu_coefs(self._board(i), out[i].ctypes.data) != len(self.coef_names):
                raise RuntimeError("mc_dsp_coefs_t and the models' dsp coefficients disagree")
        return out

    def motion_start(self, mode: str, controller: str, target) -> np.ndarray:
        m, c = self._mode(mode, controller)
        target = self._codes(target, "target")
        return np.array(
            [self.lib.mc_fw_emu_motion_start(self._board(i), m, c, int(target[i])) for i in range(self.batch)],
            dtype=np.int64,
        )

    def motion_stop(self) -> None:
        for i in range(self.batch):
            self.lib.mc_fw_emu_motion_stop(self._board(i))

    def set_reference(self, theta_ref, omega_ref) -> np.ndarray:
        theta_ref, omega_ref = self._codes(theta_ref, "theta_ref"), self._codes(omega_ref, "omega_ref")
        self.lib.mc_fw_emu_set_reference_n(
            self.h, self.batch, theta_ref.ctypes.data, omega_ref.ctypes.data, self._err.ctypes.data
        )
        return self._err.astype(np.int64)

    def control_step(self, theta, omega, i_q=0) -> np.ndarray:
        theta, omega, i_q = self._measured(theta, omega, i_q)
        self.lib.mc_fw_emu_step_n(
            self.h,
            self.batch,
            self.k * 1_000_000 // self.sample_hz,
            theta.ctypes.data,
            omega.ctypes.data,
            i_q.ctypes.data,
            self._iq.ctypes.data,
        )
        self.k += 1
        return self._iq.copy()

    def loop_words(self) -> np.ndarray:
        self.lib.mc_fw_emu_loop_state_n(self.h, self.batch, self._words.ctypes.data, len(self.names))
        return self._words.copy()


def emu_lib_path(sb: SystemBuild, extra_flags: tuple[str, ...] = ()) -> Path:
    """The emulated board's shared library for the axes of ``sb``, compiled against
    :func:`firmware_include` (the committed headers, or ``sb``'s own from the build cache).
    ``extra_flags``: test variants (``-DMC_FW_SHARED_STATE_BUG``)."""
    name = "mc_fw_emu" if sb.system.axes == 1 else f"mc_fw_emu_axes{sb.system.axes}"
    return gcc.build_shared(EMU_SOURCES, name, include_root=firmware_include(sb), extra_flags=extra_flags)


def axes_lib(sb: SystemBuild, extra_flags: tuple[str, ...] = ()) -> ctypes.CDLL:
    """The emulated board built for the axes of ``sb`` (:func:`emu_lib_path`)."""
    return firmware_lib(emu_lib_path(sb, extra_flags))


class DspFirmwareAxesC(_DspFirmware):
    """One gcc-built firmware (mc_fw.c) running every axis of a system: ONE ``mc_fw_t`` of
    ``MC_AXES`` axes, the batch index being the axis.  The interface of :class:`DspFirmwareModel`
    (module doc) over axes -- ``control_step(theta[N], omega[N], i_q[N]) -> iq_ref[N]`` is one
    ``mc_fw_control_step`` of all axes, axis 0 first; ``motion_start``, ``motion_stop``,
    ``set_reference``, ``write_params``, ``loop_state``, ``param_table``, ``coefs`` act on every
    axis -- and per axis: :meth:`motion_start_axis`, :meth:`motion_stop_axis`,
    :meth:`set_reference_axis`, :meth:`write_params_axis` (the firmware's own checks, an axis
    outside the build included: ``ERR_BAD_ARGUMENT``).

    At power-on each axis runs its joint's parameter table (the generated header's), so axis k
    equals a model of ``sb.axes[k]``."""

    def __init__(self, sb: SystemBuild, lib: ctypes.CDLL | None = None, node: int = 1):
        super().__init__(sb.drive, sb.system.axes)
        self.sb = sb
        self.lib = lib or axes_lib(sb)
        c_hash, n = self.lib.mc_fw_emu_build_hash32(), int(self.lib.mc_fw_emu_axes())
        if c_hash != sb.build_hash32 or n != self.batch:
            raise SpecMismatchError(
                f"the C firmware has {n} axes of build hash32 0x{c_hash:08x}, the system {sb.system.path} "
                f"{self.batch} of 0x{sb.build_hash32:08x}: build it with axes_lib(system build)"
            )
        self.axes = self.batch
        self.sample_hz = int(self.params.spec["rates"]["velocity_loop_hz"])
        self._mem = np.zeros(-(-int(self.lib.mc_fw_emu_sizeof()) // 8), dtype=np.int64)  # 8-byte aligned
        self.h = self._mem.ctypes.data
        self.lib.mc_fw_emu_init(self.h, node, self.sample_hz)
        self.k = 0  # velocity-loop periods stepped (simulated time for the log/capture)
        self._words = np.zeros((self.axes, len(self.names)), dtype=np.int64)
        self._iq = zeros(self.axes)
        self._err = np.zeros(self.axes, dtype=np.int32)
        if self.lib.mc_fw_emu_loop_state_axes(self.h, self._words.ctypes.data, len(self.names)) != len(self.names):
            raise RuntimeError("mc_fw_loop_state and the models' layout disagree: the C structs and the models differ")
        self._table = np.zeros((self.axes, int(self.lib.mc_fw_emu_n_params())), dtype=np.int64)
        want = np.array([[c.code for c in p.coefs.values()] for p in sb.axes], dtype=np.int64)
        if not np.array_equal(self.param_table(), want):
            raise RuntimeError("the firmware's power-on tables are not its joints' codes: mc_axes.h is stale")

    def _axis(self, axis: int) -> int:
        """An axis index as the firmware's uint32 (any int: the firmware checks the range)."""
        return int(axis) & 0xFFFFFFFF

    def motion_start_axis(self, axis: int, mode: str, controller: str, target: int, hold: int = 0) -> int:
        """mc_fw_motion_start_hold of one axis (``hold`` 0: mc_fw_motion_start)."""
        m, c = self._mode(mode, controller)
        return int(self.lib.mc_fw_emu_axis_motion_start(self.h, self._axis(axis), m, c, int(target), int(hold)))

    def motion_start(self, mode: str, controller: str, target, hold=0) -> np.ndarray:
        target, hold = self._codes(target, "target"), self._codes(hold, "hold")
        return np.array(
            [self.motion_start_axis(a, mode, controller, int(target[a]), int(hold[a])) for a in range(self.axes)],
            dtype=np.int64,
        )

    def motion_stop_axis(self, axis: int) -> int:
        return int(self.lib.mc_fw_emu_axis_motion_stop(self.h, self._axis(axis)))

    def motion_stop(self) -> None:
        for a in range(self.axes):
            self.motion_stop_axis(a)

    def set_reference_axis(self, axis: int, theta_ref: int, omega_ref: int) -> int:
        return int(self.lib.mc_fw_emu_axis_set_reference(self.h, self._axis(axis), int(theta_ref), int(omega_ref)))

    def set_reference(self, theta_ref, omega_ref) -> np.ndarray:
        theta_ref, omega_ref = self._codes(theta_ref, "theta_ref"), self._codes(omega_ref, "omega_ref")
        self.lib.mc_fw_emu_set_reference_axes(
            self.h, theta_ref.ctypes.data, omega_ref.ctypes.data, self._err.ctypes.data
        )
        return self._err.astype(np.int64)

    def write_params_axis(self, axis: int, codes, build_hash32=None, first: int = 0) -> int:
        codes, h, first = self._write_args(codes, build_hash32, first)
        return int(
            self.lib.mc_fw_emu_axis_param_write(self.h, self._axis(axis), h, first, len(codes), codes.ctypes.data)
        )

    def write_params(self, codes, build_hash32=None, first: int = 0) -> np.ndarray:
        return np.array(
            [self.write_params_axis(a, codes, build_hash32, first) for a in range(self.axes)], dtype=np.int64
        )

    def param_table(self) -> np.ndarray:
        self.lib.mc_fw_emu_read_params_axes(self.h, self._table.ctypes.data)
        return self._table.copy()

    def coefs(self) -> np.ndarray:
        """Each axis's running set (mc_fw_axis_t.coefs), not derived from its table."""
        out = np.zeros((self.axes, len(self.coef_names)), dtype=np.int64)
        for a in range(self.axes):
            if self.lib.mc_fw_emu_axis_coefs(self.h, a, out[a].ctypes.data) != len(self.coef_names):
                raise RuntimeError("mc_dsp_coefs_t and the models' dsp coefficients disagree")
        return out

    def control_step(self, theta, omega, i_q=0) -> np.ndarray:
        theta, omega, i_q = self._measured(theta, omega, i_q)
        t_us = self.k * 1_000_000 // self.sample_hz
        self.lib.mc_fw_emu_step_axes(
            self.h, t_us, theta.ctypes.data, omega.ctypes.data, i_q.ctypes.data, self._iq.ctypes.data
        )
        self.k += 1
        return self._iq.copy()

    def loop_words(self) -> np.ndarray:
        self.lib.mc_fw_emu_loop_state_axes(self.h, self._words.ctypes.data, len(self.names))
        return self._words.copy()

    def loop_words_axis(self, axis: int) -> np.ndarray | None:
        """Axis ``axis``'s loop-state words, or None when the firmware refuses the index."""
        w = np.zeros(len(self.names), dtype=np.int64)
        n = self.lib.mc_fw_emu_axis_loop_state(self.h, self._axis(axis), w.ctypes.data, len(self.names))
        return w if n == len(self.names) else None
