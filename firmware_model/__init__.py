"""hilkit's library: the drive spec and its codes, the bit-true DSP and FPGA blocks, the float
plant and controllers, the build, the toolchain drivers, the simulation loops and the analyses,
in layers (README.md, "Architecture")."""

__version__ = "0.1.0"
