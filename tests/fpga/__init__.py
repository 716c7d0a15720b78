"""Model-only tests of the bit-true FPGA blocks, one file per block stem (test_mc_<block>.py);
the GHDL side of each block is cocotb_tests/test_mc_<block>.py."""
