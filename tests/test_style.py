"""The habits of pyproject.toml hold: ruff's rules and its format over the whole tree."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUFF = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
TREE = ["firmware_model", "hil", "tests", "cocotb_tests", "bench", "scripts", "conftest.py", "setup.py"]


def _ruff(*args: str) -> subprocess.CompletedProcess:
    assert RUFF, "ruff not found: install the test extra (pip install -e '.[test]')"
    return subprocess.run([RUFF, *args, "--no-cache", *TREE], cwd=ROOT, capture_output=True, text=True)


def test_ruff_check():
    proc = _ruff("check")
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_ruff_format():
    proc = _ruff("format", "--check")
    assert proc.returncode == 0, proc.stdout + proc.stderr
