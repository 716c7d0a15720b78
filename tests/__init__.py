"""pytest tests of hilkit (a package so that tests/dsp and tests/fpga may share module basenames)."""
