"""pytest options of the GHDL benches.

``--vectors N`` sets ``HILKIT_VECTORS`` (vectors per block of the FPGA block
bulk checks, and per primitive and mode of the mc_fix bench) for this run;
``N`` and the environment variable may be written ``1e6``.
"""

from __future__ import annotations

import os


def pytest_addoption(parser):
    parser.addoption(
        "--vectors",
        action="store",
        default=None,
        help="vectors of the bulk GHDL checks (sets HILKIT_VECTORS; e.g. 1e6)",
    )


def pytest_configure(config):
    v = config.getoption("--vectors", default=None) or os.environ.get("HILKIT_VECTORS")
    if v:
        os.environ["HILKIT_VECTORS"] = str(int(float(v)))  # benches read it with int()
