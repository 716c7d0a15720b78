"""What a firmware build of a spec fixes, and its hash.

``build_hash`` (sha256 of :func:`canonical_build`) covers only what a firmware build fixes:
formats, table codes, rates, the sizes of the generated headers (the FPGA current loop's
latency among them, from its model) and the non-runtime coefficient codes.  A parameter write
is checked against it, so a set from a spec that differs only in runtime DSP gains is
accepted by a board built from the other.  (``Params.spec_hash`` names the whole spec.)
"""

from __future__ import annotations

import hashlib
import json

from firmware_model.fpga.mc_current_loop import mc_current_loop
from firmware_model.spec.params import Params

__all__ = ["BUILD_PARTS", "build_diff", "build_hash", "build_hash32", "build_parts", "build_sizes",
           "canonical_build"]


def build_sizes(params: Params, strict: bool = True) -> list[tuple[str, int | None, str]]:
    """(name, value, doc) of every size and loop-rate ratio the generated headers define
    (``MC_<NAME>`` / ``mc_<name>_c``): part of the build (:func:`build_parts`).  The current
    loop's latency comes from the FPGA model, which refuses a spec it cannot build
    (ValueError); ``strict=False`` gives None for it instead (such a spec is no board's build)."""
    s, d = params.spec, params.derived
    try:
        latency = mc_current_loop(params).LATENCY
    except ValueError:
        if strict:
            raise
        latency = None
    return [
        ("adc_bits", s["sensors"]["adc_bits"], "phase-current ADC resolution"),
        ("encoder_bits", s["sensors"]["encoder_bits"], "absolute encoder counts per turn = 2**bits"),
        ("sin_bits", s["tables"]["sin_bits"], "sin_table has 2**sin_bits entries"),
        ("power_bits", s["tables"]["power_bits"], "power_table has 2**power_bits + 1 entries"),
        ("moving_average_len", s["dsp"]["moving_average_len"], "Note 4 moving-average derivative length"),
        ("current_per_pwm", s["rates"]["pwm_hz"] // s["rates"]["current_loop_hz"], "PWM periods per current-loop period"),
        ("velocity_per_current", d.velocity_per_current_ratio, "current-loop periods per velocity-loop period"),
        ("position_per_velocity", d.position_per_velocity_ratio, "velocity-loop periods per position-loop period"),
        ("current_loop_latency", latency,
         "FPGA clocks from in_valid to out_valid of mc_current_loop (the bench checks it)"),
    ]


#: The parts of a build, in the order :func:`build_diff` names them.
BUILD_PARTS = ("formats", "tables", "rates", "sizes", "build_codes")


def build_parts(params: Params) -> dict:
    """What a firmware build fixes, by part (the content of :func:`build_hash`):

    - ``formats``: every signal's format (S,I,F) and what 1.0 means, every coefficient's and
      table's format (the datapath contract, ``MC_FMT_*`` / ``MC_<NAME>_FMT``);
    - ``tables``: every table's codes (``sin_table``, ``power_table`` -- so ``alpha`` too);
    - ``rates``: the spec's ``[rates]`` (FPGA clock, PWM and loop rates);
    - ``sizes``: every size and ratio of the generated headers (:func:`build_sizes`);
    - ``build_codes``: the code of every coefficient that is not runtime (the FPGA ones and
      any DSP one fixed at build time): name -> code.

    Not in it: the runtime codes (every :attr:`Coef.runtime` coefficient's code, written by a
    parameter write) and the spec values that only feed them (gains, limits, motor data)."""
    return {
        "formats": {
            "signals": {k: {"sif": [v.fmt.s, v.fmt.i, v.fmt.f], "one": v.one}
                        for k, v in sorted(params.spec.signals.items())},
            "coefficients": {k: [v.s, v.i, v.f] for k, v in sorted(params.spec.coef_fmts.items())},
        },
        "tables": {k: [int(x) for x in t.codes] for k, t in sorted(params.tables.items())},
        "rates": {k: params.spec["rates"][k] for k in sorted(params.spec["rates"])},
        "sizes": {name: None if value is None else int(value)
                  for name, value, _doc in build_sizes(params, strict=False)},
        "build_codes": {k: c.code for k, c in sorted(params.coefs.items()) if not c.runtime},
    }


def canonical_build(params: Params) -> str:
    """:func:`build_parts` as canonical JSON (sorted keys, no spaces): what ``build_hash`` hashes."""
    return json.dumps(build_parts(params), sort_keys=True, separators=(",", ":"))


def build_diff(a: Params, b: Params) -> list[str]:
    """What differs between the builds of ``a`` and ``b``: one line per differing part
    (:data:`BUILD_PARTS`), naming the keys (formats, tables, FPGA codes, ...); empty when the
    builds are the same."""
    pa, pb = build_parts(a), build_parts(b)
    out = []
    for part in BUILD_PARTS:
        x, y = pa[part], pb[part]
        if x == y:
            continue
        if part == "formats":
            keys = [f"formats.{grp}.{k}" for grp in ("signals", "coefficients")
                    for k in sorted(set(x[grp]) | set(y[grp])) if x[grp].get(k) != y[grp].get(k)]
        else:
            keys = [k for k in sorted(set(x) | set(y)) if x.get(k) != y.get(k)]
        label = {"build_codes": "FPGA (build-time) codes"}.get(part, part)
        out.append(f"{label}: {', '.join(keys)}")
    return out


def build_hash(params: Params) -> str:
    """sha256 (hex) of :func:`canonical_build`: what a firmware build fixes -- every format,
    every table's codes, the rates and sizes of the generated headers, and the codes of the
    coefficients that are not runtime (``Coef.runtime``).  Two specs that differ only in
    runtime (DSP) gains have the same build hash: a parameter set of one can be written to
    a board built from the other (the firmware checks it, ``MC_PARAMS_BUILD_HASH32``)."""
    return hashlib.sha256(canonical_build(params).encode()).hexdigest()


def build_hash32(params: Params) -> int:
    """First 32 bits of :func:`build_hash`: what a parameter write carries and the board checks."""
    return int(build_hash(params)[:8], 16)
