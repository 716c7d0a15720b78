"""hilkit firmware model: spec, parameters and code generation, fixed-point
primitives, and (as the toolkit grows) the bit-true DSP and FPGA blocks."""

__version__ = "0.1.0"
