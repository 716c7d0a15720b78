"""Parameters derived from a spec: per-unit bases, sample times, and every
coefficient and table quantised once to its integer code.

These codes are the single source: the Python model computes with them, and
``codegen`` writes the same codes into the C header and the VHDL package.
A coefficient whose code does not fit its format is refused (never wrapped
or saturated), naming the spec key to widen.

Two hashes name a parameter set: ``spec_hash`` (sha256 of :func:`canonical`, the whole
resolved spec) and ``build_hash`` (sha256 of :func:`canonical_build`, only what a firmware
build fixes: formats, table codes, rates, sizes and the non-runtime coefficient codes).  A
parameter write is checked against the build hash, so a set from a spec that differs only
in runtime DSP gains is accepted by a board built from the other.
"""

from __future__ import annotations

import functools
import hashlib
import json
import keyword
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from firmware_model.mc_fix import FixFmt, Rnd, quantise_exact, to_real
from firmware_model.spec.schema import ESO_INPUTS, Spec, SpecError

#: Coefficients are rounded to nearest, ties toward +inf, at generation time.
COEF_RND = Rnd.HALF_UP

#: Targets whose coefficient codes are runtime values of the firmware (retuned by a parameter
#: write) rather than fixed by the build: see :attr:`Coef.runtime` and :func:`build_parts`.
RUNTIME_TARGETS = frozenset({"dsp"})

C_RESERVED = frozenset(
    """
auto break case char const continue default do double else enum extern float for goto if inline
int long register restrict return short signed sizeof static struct switch typedef union unsigned
void volatile while _Bool _Complex _Imaginary bool true false NULL main errno assert
""".split()
)

VHDL_RESERVED = frozenset(
    """
abs access after alias all and architecture array assert assume assume_guarantee attribute begin
block body buffer bus case component configuration constant context cover default disconnect
downto else elsif end entity exit fairness file for force function generate generic group guarded
if impure in inertial inout is label library linkage literal loop map mod nand new next nor not
null of on open or others out package parameter port postponed procedure process property
protected pure range record register reject release rem report restrict restrict_guarantee return
rol ror select sequence severity shared signal sla sll sra srl strong subtype then to transport
type unaffected units until use variable vmode vprop vunit wait when while with xnor xor
""".split()
)

_IDENT = re.compile(r"^[a-z][a-z0-9]*(_[a-z0-9]+)*$")


def check_name(name: str, file: str, key: str) -> None:
    """A name usable unchanged in Python, C and VHDL (VHDL ignores case and
    forbids ``__`` and a trailing ``_``, so names are lower_snake_case)."""
    if not _IDENT.match(name):
        raise SpecError(
            file,
            key,
            f"name {name!r} must be lower_snake_case: a-z, 0-9 and single "
            "underscores, starting with a letter (valid in Python, C and VHDL)",
        )
    for lang, words in (
        ("Python", set(keyword.kwlist) | set(keyword.softkwlist)),
        ("C", C_RESERVED),
        ("VHDL", VHDL_RESERVED),
    ):
        if name in words:
            raise SpecError(file, key, f"name {name!r} is a reserved word in {lang}")


# --- derived quantities --------------------------------------------------------


@dataclass(frozen=True)
class Derived:
    """Quantities computed from the spec (SI units, floats: edges only)."""

    ts_current_s: float
    ts_velocity_s: float
    ts_position_s: float
    i_base_a: float
    v_base_v: float
    w_base_rad_s: float
    g: float  # eq. (12): g = p_m * psi_f / J  [rad/s^2 per A]
    pwm_half_period_counts: int
    velocity_per_current_ratio: int  # current-loop periods per velocity-loop period
    position_per_velocity_ratio: int

    @staticmethod
    def of(spec: Spec) -> Derived:
        r, m = spec["rates"], spec["motor"]
        return Derived(
            ts_current_s=1.0 / r["current_loop_hz"],
            ts_velocity_s=1.0 / r["velocity_loop_hz"],
            ts_position_s=1.0 / r["position_loop_hz"],
            i_base_a=float(spec["base"]["current_a"]),
            v_base_v=spec["inverter"]["vdc_v"] / math.sqrt(3.0),
            w_base_rad_s=spec["base"]["speed_rpm"] * 2.0 * math.pi / 60.0,
            g=m["pole_pairs"] * m["psi_f_wb"] / m["j_kgm2"],
            pwm_half_period_counts=r["fpga_clock_hz"] // (2 * r["pwm_hz"]),
            velocity_per_current_ratio=r["current_loop_hz"] // r["velocity_loop_hz"],
            position_per_velocity_ratio=r["velocity_loop_hz"] // r["position_loop_hz"],
        )


# --- coefficient definitions ---------------------------------------------------


@dataclass(frozen=True)
class CoefDef:
    name: str
    target: str  # "fpga" | "dsp"
    unit: str
    doc: str
    ideal: Callable[[Spec, Derived], float]


COEFFICIENTS: tuple[CoefDef, ...] = (
    CoefDef(
        "pwm_period",
        "fpga",
        "counts",
        "PWM up/down counter half period = fpga_clock / (2 pwm)",
        lambda s, d: d.pwm_half_period_counts,
    ),
    CoefDef(
        "dead_time",
        "fpga",
        "counts",
        "inverter dead time in FPGA clocks",
        lambda s, d: s["inverter"]["dead_time_s"] * s["rates"]["fpga_clock_hz"],
    ),
    CoefDef(
        "adc_offset",
        "fpga",
        "ADC code",
        "ADC code of zero current (mid-scale)",
        lambda s, d: 2 ** (s["sensors"]["adc_bits"] - 1),
    ),
    CoefDef(
        "adc_scale",
        "fpga",
        "pu/LSB",
        "current per ADC LSB: 2 full_scale / 2**bits / I_BASE",
        lambda s, d: 2 * s["sensors"]["adc_full_scale_a"] / 2 ** s["sensors"]["adc_bits"] / d.i_base_a,
    ),
    CoefDef(
        "cur_kp",
        "fpga",
        "pu V/pu A",
        "current PI proportional gain: kp I_BASE / V_BASE",
        lambda s, d: s["gains"]["current_kp"] * d.i_base_a / d.v_base_v,
    ),
    CoefDef(
        "cur_ki_ts",
        "fpga",
        "pu V/pu A per period",
        "current PI integral gain per period: ki Ts_i I_BASE / V_BASE",
        lambda s, d: s["gains"]["current_ki"] * d.ts_current_s * d.i_base_a / d.v_base_v,
    ),
    CoefDef(
        "clarke_inv_sqrt3",
        "fpga",
        "",
        "1/sqrt(3) of the amplitude-invariant Clarke transform i_beta = (i_a + 2 i_b) / sqrt(3)",
        lambda s, d: 1.0 / math.sqrt(3.0),
    ),
    CoefDef(
        "svpwm_gain",
        "fpga",
        "counts/pu V",
        "SVPWM compare counts per pu phase voltage: pwm_period / sqrt(3) "
        "(compare = pwm_period (1/2 + (v_x + offset) / sqrt(3)), 1.0 = vdc/sqrt(3))",
        lambda s, d: d.pwm_half_period_counts / math.sqrt(3.0),
    ),
    CoefDef(
        "cur_limit",
        "dsp",
        "pu A",
        "iq reference limit: current_limit / I_BASE",
        lambda s, d: s["inverter"]["current_limit_a"] / d.i_base_a,
    ),
    CoefDef(
        "v_limit",
        "fpga",
        "pu V",
        "voltage-circle limit (1.0 = vdc/sqrt(3), the SVPWM linear limit)",
        lambda s, d: s["inverter"]["modulation_limit"],
    ),
    CoefDef("pole_pairs", "fpga", "", "electrical turns per mechanical turn", lambda s, d: s["motor"]["pole_pairs"]),
    CoefDef(
        "enc_speed_gain",
        "fpga",
        "pu speed/turn",
        "encoder speed: turns per velocity period to omega: velocity_loop_hz * 60 / speed_rpm",
        lambda s, d: s["rates"]["velocity_loop_hz"] * 60.0 / s["base"]["speed_rpm"],
    ),
    CoefDef(
        "pos_kp",
        "dsp",
        "pu speed/turn",
        "position PI proportional gain: kp 2 pi / W_BASE",
        lambda s, d: s["gains"]["position_kp"] * 2 * math.pi / d.w_base_rad_s,
    ),
    CoefDef(
        "pos_ki_ts",
        "dsp",
        "pu speed/turn per period",
        "position PI integral gain per period: ki Ts_p 2 pi / W_BASE",
        lambda s, d: s["gains"]["position_ki"] * d.ts_position_s * 2 * math.pi / d.w_base_rad_s,
    ),
    CoefDef(
        "eso_l1_ts2",
        "dsp",
        "",
        "ESO eq. (15) z2 gain, forward Euler, z2 held as h Ts / W_BASE: lambda1 Ts_v^2",
        lambda s, d: s["gains"]["lambda1"] * d.ts_velocity_s**2,
    ),
    CoefDef(
        "eso_l2_ts",
        "dsp",
        "",
        "ESO eq. (15) z1 gain per period: lambda2 Ts_v",
        lambda s, d: s["gains"]["lambda2"] * d.ts_velocity_s,
    ),
    CoefDef(
        "eso_g_ts",
        "dsp",
        "pu speed/pu A per period",
        "ESO input gain: g Ts_v I_BASE / W_BASE",
        lambda s, d: d.g * d.ts_velocity_s * d.i_base_a / d.w_base_rad_s,
    ),
    CoefDef(
        "eso_align",
        "dsp",
        "",
        "ESO input alignment (dsp.eso_input = aligned): the closed current loop as a first-order "
        "lag of bandwidth kp/Lq over one velocity period, 1 - exp(-kp/Lq Ts_v)",
        lambda s, d: 1.0 - math.exp(-s["gains"]["current_kp"] / s["motor"]["lq_h"] * d.ts_velocity_s),
    ),
    CoefDef(
        "eso_input",
        "dsp",
        "",
        "the current the ESO is driven with (dsp.eso_input): "
        + ", ".join(f"{k} {name}" for k, name in enumerate(ESO_INPUTS)),
        lambda s, d: ESO_INPUTS.index(s["dsp"]["eso_input"]),
    ),
    CoefDef(
        "inv_g_ts",
        "dsp",
        "pu A/(pu speed per period)",
        "1/g scaling of per-period speed changes: W_BASE / (Ts_v g I_BASE)",
        lambda s, d: d.w_base_rad_s / (d.ts_velocity_s * d.g * d.i_base_a),
    ),
    CoefDef(
        "rcsmc_c0",
        "dsp",
        "pu A",
        "TCSMC terminal term c0 |e|^alpha / g: c0 W_BASE^alpha / (g I_BASE) per table unit",
        lambda s, d: s["gains"]["c0"] * d.w_base_rad_s ** s["gains"]["alpha"] / (d.g * d.i_base_a),
    ),
    CoefDef(
        "rcsmc_c0_ts",
        "dsp",
        "pu speed per period",
        "sliding variable eq. (34) c0 term: c0 Ts_v W_BASE^(alpha-1)",
        lambda s, d: s["gains"]["c0"] * d.ts_velocity_s * d.w_base_rad_s ** (s["gains"]["alpha"] - 1),
    ),
    CoefDef(
        "rcsmc_c1_ts",
        "dsp",
        "pu A per period",
        "RCSMC switching integral: c1 Ts_v / (g I_BASE)",
        lambda s, d: s["gains"]["c1"] * d.ts_velocity_s / (d.g * d.i_base_a),
    ),
    CoefDef(
        "csmc_c2",
        "dsp",
        "pu A/pu speed",
        "CSMC eq. (48) proportional: c2 W_BASE / (g I_BASE)",
        lambda s, d: s["gains"]["c2"] * d.w_base_rad_s / (d.g * d.i_base_a),
    ),
    CoefDef(
        "csmc_c2_ts",
        "dsp",
        "",
        "CSMC sliding variable c2 e term per period: c2 Ts_v",
        lambda s, d: s["gains"]["c2"] * d.ts_velocity_s,
    ),
    CoefDef(
        "csmc_c3_ts",
        "dsp",
        "pu A per period",
        "CSMC switching integral: c3 Ts_v / (g I_BASE)",
        lambda s, d: s["gains"]["c3"] * d.ts_velocity_s / (d.g * d.i_base_a),
    ),
    CoefDef(
        "pi_c4",
        "dsp",
        "pu A/pu speed",
        "PI eq. (49) proportional: c4 W_BASE / (g I_BASE)",
        lambda s, d: s["gains"]["c4"] * d.w_base_rad_s / (d.g * d.i_base_a),
    ),
    CoefDef(
        "pi_c5_ts",
        "dsp",
        "pu A/pu speed per period",
        "PI eq. (49) integral: c5 Ts_v W_BASE / (g I_BASE)",
        lambda s, d: s["gains"]["c5"] * d.ts_velocity_s * d.w_base_rad_s / (d.g * d.i_base_a),
    ),
)


@dataclass(frozen=True)
class TableDef:
    name: str
    target: str
    doc: str
    size: Callable[[Spec], int]
    ideal: Callable[[Spec, np.ndarray], np.ndarray]  # index -> value


TABLES: tuple[TableDef, ...] = (
    TableDef(
        "sin_table",
        "fpga",
        "sin(2 pi k / N), k = 0..N-1, N = 2**sin_bits; cos(x) = sin(x + N/4); "
        "linear interpolation between neighbours, index wrapping mod N",
        lambda s: 2 ** s["tables"]["sin_bits"],
        lambda s, k: np.sin(2 * np.pi * k / 2 ** s["tables"]["sin_bits"]),
    ),
    TableDef(
        "power_table",
        "dsp",
        "x**alpha at x = k / N, k = 0..N, N = 2**power_bits (N+1 entries: the last "
        "is the right end of the final interval); linear interpolation",
        lambda s: 2 ** s["tables"]["power_bits"] + 1,
        lambda s, k: (k / 2 ** s["tables"]["power_bits"]) ** s["gains"]["alpha"],
    ),
)


# --- quantised results ------------------------------------------------------------


@dataclass(frozen=True)
class Coef:
    name: str
    target: str
    fmt: FixFmt
    ideal: float
    code: int
    unit: str
    doc: str

    @property
    def runtime(self) -> bool:
        """A runtime value of the firmware (a field of the generated ``mc_dsp_coefs_t``, set
        from the parameter table by a parameter write): every ``dsp`` coefficient.  The others
        (the FPGA's, from ``mc_params_pkg``) are fixed by the build: :func:`build_parts`."""
        return self.target in RUNTIME_TARGETS

    @property
    def value(self) -> float:
        """The value the code realises."""
        return float(Fraction(self.code) * self.fmt.lsb)

    @property
    def error(self) -> float:
        return self.value - self.ideal


@dataclass(frozen=True)
class Table:
    name: str
    target: str
    fmt: FixFmt
    codes: np.ndarray
    max_error: float  # max |realised - ideal| over the entries
    doc: str


@dataclass(frozen=True)
class Params:
    spec: Spec
    derived: Derived
    coefs: dict[str, Coef]
    tables: dict[str, Table]
    spec_hash: str  # sha256 of the canonical resolved spec (hex)

    @property
    def spec_hash32(self) -> int:
        """First 32 bits of ``spec_hash``: what firmware reports to identify its coefficients."""
        return int(self.spec_hash[:8], 16)

    @property
    def signals(self):
        return self.spec.signals


def _quantise(value: float, fmt: FixFmt, file: str, key: str, what: str) -> int:
    if not math.isfinite(value):
        raise SpecError(file, key, f"{what} is not finite ({value!r})")
    code = quantise_exact(Fraction(value), fmt, COEF_RND)
    if not fmt.min_code <= code <= fmt.max_code:
        lo, hi = float(fmt.min_code * fmt.lsb), float(fmt.max_code * fmt.lsb)
        raise SpecError(
            file,
            key,
            f"{what} = {value:.9g} does not fit format {fmt} "
            f"(range {lo:.9g} .. {hi:.9g}, code {code} outside "
            f"{fmt.min_code} .. {fmt.max_code}); widen the format",
        )
    if code == 0 and value != 0:
        raise SpecError(file, key, f"{what} = {value:.9g} quantises to 0 in format {fmt}; add fractional bits")
    return code


def canonical(spec: Spec) -> str:
    """The spec as canonical JSON: what ``spec_hash`` and `spec show --json` use (the build
    hash has its own, :func:`canonical_build`)."""
    return json.dumps(
        {
            "values": spec.values,
            "signals": {k: {"sif": [v.fmt.s, v.fmt.i, v.fmt.f], "one": v.one} for k, v in sorted(spec.signals.items())},
            "coefficients": {k: [v.s, v.i, v.f] for k, v in sorted(spec.coef_fmts.items())},
        },
        sort_keys=True,
        separators=(",", ":"),
    )


def derive(spec: Spec) -> Params:
    """Quantise every coefficient and table of ``spec``, refusing a code that does not fit.  The
    result is kept on ``spec`` (a Spec is immutable), so a spec is derived once.  Whether the
    firmware's blocks can compute with the formats is the build's check, a layer above
    (:func:`firmware_model.build.accept`)."""
    cached = spec.__dict__.get("_params")
    if cached is not None:
        return cached
    params = _derive(spec)
    object.__setattr__(spec, "_params", params)
    return params


def _derive(spec: Spec) -> Params:
    """The coefficient and table codes of ``spec`` (refusing a code that does not fit)."""
    file = spec.path
    for name in spec.signals:
        check_name(name, file, f"formats.signals.{name}")
    known = {c.name for c in COEFFICIENTS} | {t.name for t in TABLES}
    for name in spec.coef_fmts:
        if name not in known:
            raise SpecError(
                file, f"formats.coefficients.{name}", f"unknown coefficient (known: {', '.join(sorted(known))})"
            )
    d = Derived.of(spec)
    coefs = {}
    for c in COEFFICIENTS:
        key = f"formats.coefficients.{c.name}"
        if c.name not in spec.coef_fmts:
            raise SpecError(file, key, "missing format for this coefficient")
        fmt = spec.coef_fmts[c.name]
        ideal = float(c.ideal(spec, d))
        coefs[c.name] = Coef(c.name, c.target, fmt, ideal, _quantise(ideal, fmt, file, key, c.name), c.unit, c.doc)
    tables = {}
    for t in TABLES:
        key = f"formats.coefficients.{t.name}"
        if t.name not in spec.coef_fmts:
            raise SpecError(file, key, "missing format for this table")
        fmt = spec.coef_fmts[t.name]
        values = t.ideal(spec, np.arange(t.size(spec), dtype=np.float64))
        codes = np.array([quantise_exact(Fraction(float(v)), fmt, COEF_RND) for v in values], dtype=object)
        bad = np.flatnonzero((codes < fmt.min_code) | (codes > fmt.max_code))
        if len(bad):
            k = int(bad[0])
            raise SpecError(
                file,
                key,
                f"{t.name}[{k}] = {values[k]:.9g} does not fit format {fmt} "
                f"(code {codes[k]} outside {fmt.min_code} .. {fmt.max_code}); "
                "widen the format",
            )
        codes = codes.astype(np.int64)
        err = float(np.max(np.abs(to_real(codes, fmt) - values)))
        tables[t.name] = Table(t.name, t.target, fmt, codes, err, t.doc)
    digest = hashlib.sha256(canonical(spec).encode()).hexdigest()
    return Params(spec, d, coefs, tables, digest)


@functools.cache
def default_params() -> Params:
    """The codes of the shipped spec, the one ``dsp_c/include/mc_params.h`` and
    ``fpga_vhdl/mc_params_pkg.vhd`` are generated from: what a block model computes with when
    it is given no Params."""
    from firmware_model.spec import schema

    return derive(schema.load())
