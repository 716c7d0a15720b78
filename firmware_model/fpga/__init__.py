"""Bit-true models of the FPGA current-loop blocks, one class per VHDL entity.

Each module ``firmware_model/fpga/mc_<block>.py`` holds the class
``mc_<block>`` that models ``fpga_vhdl/mc_<block>.vhd`` on integer codes
(vectorised numpy int64), with the entity's port names as argument names;
``cocotb_tests/test_mc_<block>.py`` proves the two equal in GHDL.
:func:`firmware_model.verify.vhdl.verify_vhdl` runs the bulk checks.
"""

from __future__ import annotations

from ._block import FpgaBlock
from .mc_adc_scale import mc_adc_scale
from .mc_clarke import mc_clarke
from .mc_current_loop import mc_current_loop
from .mc_current_pi import mc_current_pi
from .mc_encoder import mc_encoder
from .mc_ipark import mc_ipark
from .mc_park import mc_park
from .mc_sincos import mc_sincos
from .mc_svpwm import mc_svpwm

#: block name (= VHDL entity) -> model class, in pipeline order
BLOCKS: dict[str, type[FpgaBlock]] = {
    "mc_encoder": mc_encoder,
    "mc_sincos": mc_sincos,
    "mc_adc_scale": mc_adc_scale,
    "mc_clarke": mc_clarke,
    "mc_park": mc_park,
    "mc_current_pi": mc_current_pi,
    "mc_ipark": mc_ipark,
    "mc_svpwm": mc_svpwm,
    "mc_current_loop": mc_current_loop,
}

__all__ = [
    "BLOCKS",
    "FpgaBlock",
    "mc_adc_scale",
    "mc_clarke",
    "mc_current_loop",
    "mc_current_pi",
    "mc_encoder",
    "mc_ipark",
    "mc_park",
    "mc_sincos",
    "mc_svpwm",
]
