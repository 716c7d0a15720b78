"""Toolchains and verification: gcc and GHDL drivers that check the C and VHDL against the bit-true model.

Modules: :mod:`.c` (``hilkit verify c``: the DSP blocks' C twins against the
model), :mod:`.vhdl` (``hilkit verify vhdl``: the FPGA blocks in GHDL) and
its parts: :mod:`.stimulus` (the vector streams), :mod:`.stream` (the vector
files), :mod:`.bench` (the generated benches), :mod:`.jobs` (the job queue
over GHDL); :mod:`.gcc` (cached gcc builds), :mod:`.ghdl` (the GHDL + cocotb
runner), :mod:`.harness` (the cocotb tests run inside GHDL),
:mod:`.mc_current_loop_io` (driving the VHDL top one PWM period at a time),
:mod:`.sources` (where ``fpga_vhdl/`` and ``dsp_c/`` are);
``tb_mc_stream.vhd`` and ``tb_mc_stream_pkg.vhd`` are the streaming bench's
VHDL, ``tb_block.vhd.in`` and ``tb_mc_pwm.vhd.in`` the templates of the
generated benches (package data).

The names below are loaded on first use: the simulator imports
:mod:`.harness` at the start of every simulation, which should not pay for
numpy, the block models and cocotb's runner.
"""

from __future__ import annotations

from firmware_model._lazy import exports

#: exported name -> submodule defining it
_API = {
    "verify_c": "c",
    "verify_vhdl": "vhdl",
    "verify_plan": "vhdl",
    "run_blocks": "jobs",
    "run_stream": "jobs",
    "known_blocks": "vhdl",
    "check_package_current": "vhdl",
    "build_shared": "gcc",
    "build_exe": "gcc",
    "CBuildError": "gcc",
    "GhdlError": "ghdl",
    "FPGA_VHDL": "sources",
    "DSP_C": "sources",
}

__all__ = sorted(_API)
__getattr__, __dir__ = exports(__name__, _API)
