"""Tests of the bit-true DSP blocks, one file per block stem (test_mc_<block>.py)."""
