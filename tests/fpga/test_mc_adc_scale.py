"""``firmware_model.fpga.mc_adc_scale`` against float math within its documented bound (the
model alone; the VHDL against the model in GHDL: cocotb_tests/test_mc_adc_scale.py)."""

from __future__ import annotations

import tomllib

import numpy as np

from firmware_model.fpga.mc_adc_scale import mc_adc_scale
from firmware_model.spec import schema as spec_mod
from firmware_model.spec.params import derive


def params_with(section: str, key: str, value):
    """The shipped spec with one value changed (for model-only checks)."""
    path = spec_mod.default_spec_path()
    doc = tomllib.loads(path.read_text())
    doc[section][key] = value
    return derive(spec_mod.validate(doc, path))


def _check_against_float(m: mc_adc_scale) -> int:
    """Every ADC code: |i - (adc - offset) * scale_ideal| (clamped to the
    format) within the bound; returns the number of saturated codes."""
    f = m.adc_fmt
    adc = np.arange(f.max_code + 1, dtype=np.int64)
    i_a, i_b = m(adc, adc[::-1])
    assert np.array_equal(i_b, i_a[::-1])
    off, sc = m.params.coefs["adc_offset"], m.params.coefs["adc_scale"]
    lsb = 2.0**-m.i_fmt.f
    ideal = (adc - off.ideal) * sc.ideal
    lo, hi = m.i_fmt.min_code * lsb, m.i_fmt.max_code * lsb
    err = np.abs(i_a * lsb - np.clip(ideal, lo, hi))
    assert err.max() <= m.error_bound(), (err.max(), m.error_bound())
    return int(np.sum((ideal < lo) | (ideal > hi)))


def test_model_within_bound_of_float_paper_spec():
    m = mc_adc_scale()
    assert _check_against_float(m) == 0
    # the paper's scale is 2**-11: exact, mid-code is 0, the ends are -1 and 1 - 2**-11
    assert m(np.array([2048, 0, 4095]), np.array([2047, 2049, 2048]))[0].tolist() == [0, -65536, 65504]


def test_model_rounds_and_saturates_for_other_scales():
    """A full scale that is not a power of two (rounding acts) and one beyond
    the format (saturation acts): still within the bound of the clamped ideal."""
    assert _check_against_float(mc_adc_scale(params_with("sensors", "adc_full_scale_a", 30.0))) == 0
    assert _check_against_float(mc_adc_scale(params_with("sensors", "adc_full_scale_a", 55.0))) > 0
