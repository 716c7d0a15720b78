"""The import contracts of pyproject.toml's ``[tool.importlinter]`` hold, and they can fail.

lint-imports sees import statements only (also those inside functions); the
last test covers what it cannot see: a module of the library naming a test
folder in a string -- a module the simulator is told to load, a path it reads.
"""

from __future__ import annotations

import ast
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ("firmware_model", "hil")
LINT_IMPORTS = shutil.which("lint-imports", path=str(Path(sys.executable).parent)) or shutil.which("lint-imports")


def _lint(cwd: Path, pythonpath: Path) -> subprocess.CompletedProcess:
    assert LINT_IMPORTS, "lint-imports not found: install the test extra (pip install -e '.[test]')"
    env = {**os.environ, "PYTHONPATH": str(pythonpath)}
    # --no-cache: nothing written into the checkout
    return subprocess.run([LINT_IMPORTS, "--no-cache"], cwd=cwd, env=env, capture_output=True, text=True)


def test_lint_imports_keeps_every_contract():
    proc = _lint(ROOT, ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert re.search(r"Contracts: [1-9]\d* kept, 0 broken", proc.stdout), proc.stdout


#: a stand-in tree with the modules the contracts name, and one wrong import each
VIOLATIONS = {
    "library imports cocotb_tests in a function": ("firmware_model/fpga/__init__.py",
                                                    "def runner():\n    from cocotb_tests import ghdl\n"),
    "hil imports tests": ("hil/__init__.py", "import tests.test_repo\n"),
    "a block imports verify": ("firmware_model/fpga/__init__.py", "from ..verify import gcc\n"),
    "mc_fix imports the CLI": ("firmware_model/mc_fix.py", "from . import cli\n"),
}


@pytest.mark.parametrize("case", VIOLATIONS)
def test_contracts_catch_a_wrong_import(tmp_path, case):
    for mod in ("firmware_model/__init__.py", "firmware_model/cli/hilkit.py", "firmware_model/mc_fix.py",
                "firmware_model/fpga/__init__.py", "firmware_model/verify/__init__.py",
                "firmware_model/verify/gcc.py", "hil/__init__.py"):
        (tmp_path / mod).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / mod).write_text("")
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    assert _lint(tmp_path, tmp_path).returncode == 0, "the stand-in tree must keep the contracts"
    path, code = VIOLATIONS[case]
    (tmp_path / path).write_text(code)
    proc = _lint(tmp_path, tmp_path)
    assert proc.returncode == 1 and "BROKEN" in proc.stdout, proc.stdout + proc.stderr


_TEST_FOLDER = re.compile(r"(^|[\s/.\\\"'])(cocotb_tests|tests)([/.\\]|$)")


def _code_strings(tree: ast.AST):
    """String constants of ``tree`` other than docstrings (line, text)."""
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                docstrings.add(id(first.value))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
            yield node.lineno, node.value


def test_library_names_no_test_folder_in_code():
    hits = [f"{path.relative_to(ROOT)}:{line}: ...{text[max(m.start() - 30, 0):m.end() + 30]!r}..."
            for pkg in LIBRARY for path in sorted((ROOT / pkg).rglob("*.py"))
            for line, text in _code_strings(ast.parse(path.read_text()))
            for m in [_TEST_FOLDER.search(text)] if m]
    assert not hits, "the library refers to a test folder:\n" + "\n".join(hits)
