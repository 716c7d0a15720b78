"""The compiled engine: every block model's own step traced once into straight-line scalar
code and compiled with numba (:mod:`.trace`, :mod:`.kernel`); the numpy models stay the
reference.  Names load on first use."""

from __future__ import annotations

from firmware_model._lazy import exports

#: exported name -> submodule defining it
_API = {
    "TraceError": "trace",
    "CompiledBlock": "kernel",
    "compile_block": "kernel",
    "trace_block": "kernel",
    "jit_dir": "kernel",
}

__all__ = sorted(_API)
__getattr__, __dir__ = exports(__name__, _API)
