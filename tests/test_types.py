"""The library type-checks: mypy with pyproject.toml's ``[tool.mypy]`` (firmware_model and hil)
reports no error."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_mypy_clean():
    # --cache-dir=/dev/null: nothing written into the checkout
    r = subprocess.run(
        [sys.executable, "-m", "mypy", "--cache-dir=/dev/null"], cwd=ROOT, capture_output=True, text=True
    )
    out = r.stdout + r.stderr  # "No module named mypy": install the test extra (pip install -e '.[test]')
    assert r.returncode == 0 and "Success" in out, out
