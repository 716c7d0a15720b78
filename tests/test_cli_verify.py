"""`hilkit verify c` runs the gcc cross-check from the command line."""

import pytest

from firmware_model.cli import hilkit as cli


@pytest.mark.gcc
def test_verify_c_one_block(capsys):
    assert cli.main(["verify", "c", "--block", "mc_eso", "--vectors", "5000"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:4] == ["block", "vectors", "steps", "mismatches"]
    row = out[1].split()
    assert row[0] == "mc_eso" and row[1] == "5000" and row[3] == "0"


def test_verify_unknown_block_is_refused(capsys):
    assert cli.main(["verify", "c", "--block", "mc_nope", "--vectors", "10"]) == 2
    assert "hilkit: verify c: unknown block 'mc_nope' (known: mc_power" in capsys.readouterr().err


@pytest.mark.ghdl
def test_verify_vhdl_one_block(capsys):
    """Real GHDL through the CLI: one block, a few vectors, 0 mismatches, the model's latency."""
    from firmware_model.fpga import mc_clarke

    assert cli.main(["verify", "vhdl", "--block", "mc_clarke", "--vectors", "500"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:4] == ["block", "vectors", "mismatches", "latency"]
    row = out[1].split()
    assert row[0] == "mc_clarke" and int(row[1]) >= 500 and row[2] == "0"
    assert int(row[3]) == mc_clarke().LATENCY == 6  # the pipelined product (mc_mult) and its rounding
