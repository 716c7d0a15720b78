"""Closed-loop simulation: scenarios, the float loop, the firmware loop in every mode (the
bit-true model, the firmware C, the VHDL in GHDL) and the traces they write.

Modules: :mod:`.scenario` (scenario files), :mod:`.trace` (the trace format),
:mod:`.float_loop` (the float reference in closed loop), :mod:`.fixed_loop` (the bit-true
outer loops), :mod:`.firmware` (the DSP firmware as model and as C), :mod:`.modes` (the
firmware loop and the mode dispatch), :mod:`.cosim_ghdl` / :mod:`.cosim_loop` (the FPGA as
VHDL in GHDL).  Names load on first use.
"""

from __future__ import annotations

from firmware_model._lazy import exports

#: exported name -> submodule defining it
_API = {
    "Scenario": "scenario",
    "ScenarioError": "scenario",
    "Profile": "scenario",
    "Trace": "trace",
    "first_divergence": "trace",
    "run_float": "float_loop",
    "run_fixed": "fixed_loop",
    "DspFirmwareModel": "firmware",
    "DspFirmwareC": "firmware",
    "SpecMismatchError": "firmware",
    "MODES": "modes",
    "DrivePlant": "modes",
    "firmware_loop": "modes",
    "run": "modes",
    "run_cosim": "cosim_ghdl",
}

__all__ = sorted(_API)
__getattr__, __dir__ = exports(__name__, _API)
