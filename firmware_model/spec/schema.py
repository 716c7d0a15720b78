"""The drive spec: one TOML file that Python, C and VHDL all read (through
generated files).  This module loads and validates it; ``params`` derives
and quantises the coefficients.

Every refusal is one :class:`SpecError` naming the file, the key and the
reason; nothing is written before the whole spec has been accepted.  :func:`load` reads
the file and checks the schema (:func:`validate`); whether its codes fit their formats
(``params.derive``) and the firmware's blocks can compute with them is checked by
:func:`firmware_model.build.accept`, through which every command loads its spec.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from firmware_model.inputs import InputError, Int, OneOf, Real, Str
from firmware_model.mc_fix import BUDGET_BITS, FixFmt, to_real

#: rad/s per rpm: speeds in the spec, the scenarios and the traces are in rpm
RPM = 2 * math.pi / 60

#: the default drive: the paper's, its velocity controllers tuned alike (docs/paper_gains.md §8)
DEFAULT_SPEC = "paper_drive.toml"
#: the same drive with the uniform reading of the printed gains (§3-7): another firmware build
UNIFORM_SPEC = "paper_drive_uniform.toml"


class SpecError(InputError):
    """A spec that cannot be used: ``file: key: reason``."""


# --- schema (the domains are the one validation rule of every input: inputs.py) -----------


POS = Real(gt=0)
NONNEG = Real(ge=0)
GAIN = Real(gt=0)
#: motor constants (SI): at most 1e9, beyond any machine, so the plant model's products
#: (L i, L i omega, ...) stay finite; the lower side is bounded by the PWM (check_motor_vs_pwm)
MOTOR = Real(gt=0, le=1e9)
MOTOR0 = Real(ge=0, le=1e9)

#: The ESO's input choices (dsp.eso_input), by their code in the firmware (MC_ESO_INPUT).
ESO_INPUTS = ("iq_ref", "aligned", "measured")

#: section -> key -> (type, unit, meaning).  Units are also in the key names.
SCHEMA: dict[str, dict[str, tuple[Any, str, str]]] = {
    "drive": {
        "name": (Str(), "", "short name of the drive"),
        "description": (Str(), "", "one line"),
    },
    "motor": {
        "pole_pairs": (Int(ge=1, le=64), "", "pole pairs p_m"),
        "rs_ohm": (MOTOR, "ohm", "phase resistance r_s"),
        "ld_h": (MOTOR, "H", "d-axis inductance L_d"),
        "lq_h": (MOTOR, "H", "q-axis inductance L_q"),
        "psi_f_wb": (MOTOR, "Wb", "rotor flux linkage psi_f"),
        "j_kgm2": (MOTOR, "kg*m^2", "total inertia J_L"),
        "b_nms_per_rad": (MOTOR0, "N*m*s/rad", "viscous friction B"),
        "rated_speed_rpm": (MOTOR, "rpm", "rated mechanical speed"),
    },
    "inverter": {
        "vdc_v": (POS, "V", "DC-link voltage"),
        "current_limit_a": (POS, "A", "current (iq reference) limit"),
        "dead_time_s": (NONNEG, "s", "inverter dead time"),
        "modulation_limit": (Real(gt=0, le=1), "", "voltage-circle limit / (vdc/sqrt(3))"),
    },
    "sensors": {
        "adc_bits": (Int(ge=4, le=24), "bit", "phase-current ADC resolution"),
        "adc_full_scale_a": (POS, "A", "ADC span is +-this current"),
        "encoder_bits": (Int(ge=8, le=32), "bit", "absolute encoder counts per turn = 2**bits"),
    },
    "rates": {
        "fpga_clock_hz": (Int(ge=1), "Hz", "FPGA clock"),
        "pwm_hz": (Int(ge=1), "Hz", "centre-aligned PWM frequency"),
        "current_loop_hz": (Int(ge=1), "Hz", "current loop rate"),
        "velocity_loop_hz": (Int(ge=1), "Hz", "velocity loop rate"),
        "position_loop_hz": (Int(ge=1), "Hz", "position loop rate"),
    },
    "base": {
        "current_a": (POS, "A", "per-unit current base"),
        "speed_rpm": (POS, "rpm", "per-unit mechanical speed base"),
    },
    "gains": {
        "c0": (GAIN, "", "RCSMC terminal gain"),
        "c1": (GAIN, "", "RCSMC switching-integral gain"),
        "c2": (GAIN, "", "CSMC proportional gain"),
        "c3": (GAIN, "", "CSMC switching-integral gain"),
        "c4": (GAIN, "", "PI velocity proportional gain"),
        "c5": (GAIN, "", "PI velocity integral gain"),
        "lambda1": (GAIN, "", "ESO gain on z2"),
        "lambda2": (GAIN, "", "ESO gain on z1"),
        "current_kp": (GAIN, "V/A", "current PI proportional gain"),
        "current_ki": (GAIN, "V/(A*s)", "current PI integral gain"),
        "alpha": (Real(gt=0, lt=1), "", "terminal exponent alpha in (0, 1)"),
        "position_kp": (GAIN, "1/s", "position PI proportional gain"),
        "position_ki": (NONNEG, "1/s^2", "position PI integral gain"),
    },
    "dsp": {
        "moving_average_len": (Int(ge=1, le=256), "samples", "Note 4 moving-average derivative length"),
        "eso_input": (
            OneOf(choices=ESO_INPUTS),
            "",
            "the current the ESO's model is driven with: iq_ref (this period's output), aligned "
            "(iq_ref one period late through the closed current loop's first-order model), measured "
            "(the FPGA's i_q, Park of the currents sampled with the encoder count behind omega)",
        ),
    },
    "tables": {
        "sin_bits": (Int(ge=4, le=16), "bit", "sine table has 2**bits entries per turn"),
        "power_bits": (Int(ge=4, le=16), "bit", "x**alpha table has 2**bits+1 entries on [0, 1]"),
    },
}

#: Optional record of a source's printed gains beside the gains a spec runs with
#: (``[gains.paper]``: any subset of the ``gains`` keys, same types).  Nothing is
#: generated from it; ``hilkit check`` compares both, ``hilkit sim --gains paper``
#: runs it.  Resolved as the pseudo-section ``gains_paper`` (part of the hash).
GAINS_RECORD = "paper"

#: Signal formats every spec must define (blocks in all three languages use them).
REQUIRED_SIGNALS = (
    "adc_code",
    "i_phase",
    "i_alpha_beta",
    "i_dq",
    "v_dq",
    "v_alpha_beta",
    "theta_mech",
    "theta_elec",
    "sin_cos",
    "pwm_compare",
    "position",
    "omega",
    "iq_ref",
    "eso_z1",
    "eso_z2",
    "eso_u",
    "integrator",
    # DSP outer-loop internals (firmware_model/dsp, dsp_c/src/mc_*.c)
    "omega_err",
    "omega_delta",
    "power_term",
    "omega_ff",
    "iq_sum",
    "omega_integrator",
)


@dataclass(frozen=True)
class SignalFmt:
    fmt: FixFmt
    one: str  # what 1.0 means


@dataclass(frozen=True)
class Spec:
    """A validated spec: plain values by section, and the formats."""

    path: str
    values: dict[str, dict[str, Any]]
    signals: dict[str, SignalFmt]
    coef_fmts: dict[str, FixFmt]

    def __getitem__(self, section: str) -> dict[str, Any]:
        return self.values[section]


# --- loading ---------------------------------------------------------------------


def default_spec_path() -> Path:
    return Path(str(resources.files("firmware_model") / "data" / DEFAULT_SPEC))


def uniform_spec_path() -> Path:
    return default_spec_path().with_name(UNIFORM_SPEC)


def load(path: str | Path | None = None) -> Spec:
    """Read and validate a spec file (the paper's drive when ``path`` is None)."""
    p = Path(path) if path is not None else default_spec_path()
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise SpecError(p, "", f"cannot read spec file ({e.strerror})") from None
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise SpecError(p, "", f"not UTF-8 text ({e.reason} at byte {e.start})") from None
    except tomllib.TOMLDecodeError as e:
        raise SpecError(p, "", f"not valid TOML: {e}") from None
    return validate(doc, p)


def validate(doc: dict[str, Any], file: str | Path) -> Spec:
    values: dict[str, dict[str, Any]] = {}
    for section, keys in SCHEMA.items():
        table = doc.get(section)
        if table is None:
            raise SpecError(file, section, "missing section")
        if not isinstance(table, dict):
            raise SpecError(file, section, "must be a table")
        for key, (typ, _unit, _meaning) in keys.items():
            if key not in table:
                raise SpecError(file, f"{section}.{key}", "missing key")
            err = typ.check(table[key])
            if err:
                raise SpecError(file, f"{section}.{key}", err)
        for key in table:
            if key not in keys and not (section == "gains" and key == GAINS_RECORD):
                raise SpecError(file, f"{section}.{key}", f"unknown key (known: {', '.join(keys)})")
        values[section] = {k: table[k] for k in keys}
    values["gains_paper"] = _gains_record(doc["gains"].get(GAINS_RECORD, {}), file)
    for section in doc:
        if section not in SCHEMA and section != "formats":
            raise SpecError(file, section, f"unknown section (known: {', '.join([*SCHEMA, 'formats'])})")
    _check_rates(values["rates"], file)
    _check_consistency(values, file)
    signals, coefs = _formats(doc.get("formats"), file)
    _check_edge_formats(values, signals, file)
    return Spec(str(file), values, signals, coefs)


def _check_edge_formats(v: dict[str, dict[str, Any]], signals: dict[str, SignalFmt], file) -> None:
    """Formats whose codes are a sensor's or a counter's own integers, not per-unit values: the
    model hands the ADC's raw codes to the FPGA and the compares to the PWM as they are, so
    another scaling would silently misread them; the current PI's circle limit puts
    v_limit itself into v_dq; and the ESO takes eso_u in place of iq_ref."""
    adc = signals["adc_code"].fmt
    bits = v["sensors"]["adc_bits"]
    if adc.s or adc.f or adc.i < bits:
        raise SpecError(
            file,
            "formats.signals.adc_code.sif",
            f"{adc} must be (0, I, 0) with I >= sensors.adc_bits = {bits}: its codes are the ADC's raw codes",
        )
    cmp = signals["pwm_compare"].fmt
    if cmp.s or cmp.f:
        raise SpecError(
            file,
            "formats.signals.pwm_compare.sif",
            f"{cmp} must be unsigned with F = 0: its codes are FPGA clock counts",
        )
    if signals["eso_u"].fmt != signals["iq_ref"].fmt:
        raise SpecError(
            file,
            "formats.signals.eso_u.sif",
            f"{signals['eso_u'].fmt} must be iq_ref's format {signals['iq_ref'].fmt}: the ESO reads "
            "either as its input (dsp.eso_input)",
        )
    vdq, limit = signals["v_dq"].fmt, v["inverter"]["modulation_limit"]
    if to_real(vdq.max_code, vdq) < limit:
        raise SpecError(
            file,
            "formats.signals.v_dq.sif",
            f"{vdq} (up to {to_real(vdq.max_code, vdq):.6g}) cannot hold inverter.modulation_limit "
            f"= {limit:g}, the voltage the current PI's circle limit outputs",
        )


def _gains_record(rec: Any, file) -> dict[str, Any]:
    where = f"gains.{GAINS_RECORD}"
    if not isinstance(rec, dict):
        raise SpecError(file, where, "must be a table")
    keys = SCHEMA["gains"]
    for key, v in rec.items():
        if key not in keys:
            raise SpecError(file, f"{where}.{key}", f"unknown key (known: {', '.join(keys)})")
        err = keys[key][0].check(v)
        if err:
            raise SpecError(file, f"{where}.{key}", err)
    return dict(rec)


def _check_rates(r: dict[str, int], file) -> None:
    clk, pwm = r["fpga_clock_hz"], r["pwm_hz"]
    if clk % (2 * pwm):
        raise SpecError(
            file,
            "rates.pwm_hz",
            f"{pwm} Hz: the centre-aligned PWM counter needs fpga_clock_hz / (2 * pwm_hz) "
            f"to be an integer, but {clk} / {2 * pwm} = {clk / (2 * pwm):g}",
        )
    chain = [
        ("pwm_hz", pwm),
        ("current_loop_hz", r["current_loop_hz"]),
        ("velocity_loop_hz", r["velocity_loop_hz"]),
        ("position_loop_hz", r["position_loop_hz"]),
    ]
    for (fast_key, fast), (slow_key, slow) in zip(chain, chain[1:]):
        if fast % slow:
            raise SpecError(
                file,
                f"rates.{slow_key}",
                f"{slow} Hz is not an integer divisor of rates.{fast_key} = {fast} Hz (ratio {fast / slow:g})",
            )


def _check_consistency(v: dict[str, dict[str, Any]], file) -> None:
    if v["inverter"]["current_limit_a"] > v["sensors"]["adc_full_scale_a"]:
        raise SpecError(
            file,
            "inverter.current_limit_a",
            f"{v['inverter']['current_limit_a']} A exceeds the ADC span "
            f"sensors.adc_full_scale_a = {v['sensors']['adc_full_scale_a']} A",
        )
    check_motor_vs_pwm(v["motor"], v["rates"]["pwm_hz"], file)


def check_motor_vs_pwm(m: dict[str, Any], pwm_hz: int, file) -> None:
    """The motor's modes at standstill must be slower than the PWM: a current that settles (or a
    rotor that stops, or the two that exchange energy) within one PWM period is no drive a
    current loop at this rate controls -- and the plant model, one RK4 step per PWM period,
    diverges to NaN (each rate below pwm_hz keeps every |lambda h| < 2, inside RK4's region)."""
    l_min = min(m["ld_h"], m["lq_h"])
    l_key = "motor.ld_h" if m["ld_h"] <= m["lq_h"] else "motor.lq_h"
    rates = [
        (m["rs_ohm"] / l_min, l_key, f"the electrical rate rs_ohm / {l_key[6:]}"),
        (m["b_nms_per_rad"] / m["j_kgm2"], "motor.b_nms_per_rad", "the mechanical rate b_nms_per_rad / j_kgm2"),
        (
            m["pole_pairs"] * m["psi_f_wb"] / (math.sqrt(m["lq_h"]) * math.sqrt(m["j_kgm2"])),
            "motor.j_kgm2",
            "the electromechanical rate pole_pairs psi_f_wb / sqrt(lq_h j_kgm2)",
        ),
    ]
    rate, key, what = max(rates)
    if not rate <= pwm_hz:
        raise SpecError(
            file,
            key,
            f"{what} = {rate:.4g} 1/s is faster than the PWM (rates.pwm_hz = {pwm_hz} Hz): "
            "no current loop at this rate controls it, and the plant model (one step per "
            "PWM period) diverges",
        )


def _fmt(entry: Any, key: str, file) -> FixFmt:
    if not isinstance(entry, dict) or "sif" not in entry:
        raise SpecError(file, key, "must be a table { sif = [S, I, F], ... }")
    sif = entry["sif"]
    if not (
        isinstance(sif, list) and len(sif) == 3 and all(isinstance(x, int) and not isinstance(x, bool) for x in sif)
    ):
        raise SpecError(file, f"{key}.sif", f"must be three integers [S, I, F], got {sif!r}")
    s, i, f = sif
    if s not in (0, 1):
        raise SpecError(file, f"{key}.sif", f"sign bits S must be 0 or 1, got {s}")
    width = s + i + f
    if width < 1:
        raise SpecError(file, f"{key}.sif", f"width S+I+F = {width} must be at least 1")
    if width > BUDGET_BITS:
        raise SpecError(file, f"{key}.sif", f"width S+I+F = {width} exceeds the {BUDGET_BITS}-bit budget")
    return FixFmt(s, i, f)


def _formats(formats: Any, file) -> tuple[dict[str, SignalFmt], dict[str, FixFmt]]:
    if formats is None:
        raise SpecError(file, "formats", "missing section")
    if not isinstance(formats, dict):
        raise SpecError(file, "formats", "must be a table")
    for sub in formats:
        if sub not in ("signals", "coefficients"):
            raise SpecError(file, f"formats.{sub}", "unknown table (known: signals, coefficients)")
    sig_t = formats.get("signals")
    coef_t = formats.get("coefficients")
    if not isinstance(sig_t, dict):
        raise SpecError(file, "formats.signals", "missing table")
    if not isinstance(coef_t, dict):
        raise SpecError(file, "formats.coefficients", "missing table")
    signals = {}
    for name in REQUIRED_SIGNALS:
        if name not in sig_t:
            raise SpecError(file, f"formats.signals.{name}", "missing signal format")
    for name, entry in sig_t.items():
        key = f"formats.signals.{name}"
        fmt = _fmt(entry, key, file)
        one = entry.get("one")
        if not isinstance(one, str) or not one.strip():
            raise SpecError(file, f"{key}.one", "must say what 1.0 means (a non-empty string)")
        extra = set(entry) - {"sif", "one"}
        if extra:
            raise SpecError(file, f"{key}.{sorted(extra)[0]}", "unknown key (known: sif, one)")
        signals[name] = SignalFmt(fmt, one)
    coefs = {}
    for name, entry in coef_t.items():
        key = f"formats.coefficients.{name}"
        coefs[name] = _fmt(entry, key, file)
        extra = set(entry) - {"sif"}
        if extra:
            raise SpecError(file, f"{key}.{sorted(extra)[0]}", "unknown key (known: sif)")
    return signals, coefs
