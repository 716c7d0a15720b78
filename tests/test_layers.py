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


def _layer_modules() -> list[str]:
    """Every module the layers contract names, top layer first."""
    import tomllib

    contracts = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
    layers = next(c for c in contracts if c["type"] == "layers")["layers"]
    return [m.strip() for layer in layers for m in layer.split("|")]


#: one wrong import each: (file of the stand-in tree, its text)
VIOLATIONS = {
    "library imports cocotb_tests in a function": (
        "firmware_model/fpga/__init__.py",
        "def runner():\n    from cocotb_tests import ghdl\n",
    ),
    "hil imports tests": ("hil/__init__.py", "import tests.test_repo\n"),
    "a block imports verify": ("firmware_model/fpga/__init__.py", "from ..verify import gcc\n"),
    "mc_fix imports the CLI": ("firmware_model/mc_fix.py", "from . import cli\n"),
    # the edges the layering removed: the spec derived with the FPGA model, the blocks'
    # defaults through the build, the firmware C built from the block layer, hil's CLI
    "the spec imports an FPGA block": (
        "firmware_model/spec/__init__.py",
        "def latency():\n    from firmware_model.fpga import mc_current_loop\n",
    ),
    "a DSP block imports the build": (
        "firmware_model/dsp/__init__.py",
        "from firmware_model.build import load_params\n",
    ),
    "a DSP block imports the gcc driver": ("firmware_model/dsp/__init__.py", "from firmware_model.verify import gcc\n"),
    "hil imports the CLI": ("hil/__init__.py", "from firmware_model.cli import board\n"),
    "a DSP block imports an FPGA block": ("firmware_model/dsp/__init__.py", "import firmware_model.fpga\n"),
    "the float reference imports the plant": ("firmware_model/control/__init__.py", "from ..plant import drive\n"),
}


@pytest.mark.parametrize("case", VIOLATIONS)
def test_contracts_catch_a_wrong_import(tmp_path, case):
    for mod in ("firmware_model", *_layer_modules(), "firmware_model.verify.gcc", "firmware_model.cli.board"):
        path = tmp_path / Path(*mod.split(".")) / "__init__.py"
        if mod in ("firmware_model.mc_fix", "firmware_model.inputs"):
            path = path.parent.with_suffix(".py")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("")
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    assert _lint(tmp_path, tmp_path).returncode == 0, "the stand-in tree must keep the contracts"
    path, code = VIOLATIONS[case]
    (tmp_path / path).write_text(code)
    proc = _lint(tmp_path, tmp_path)
    assert proc.returncode == 1 and "BROKEN" in proc.stdout, proc.stdout + proc.stderr


def test_layers_contract_names_every_subpackage():
    """A new subpackage of firmware_model joins a layer (or the contract says nothing of it)."""
    named = set(_layer_modules())
    subpackages = {
        f"firmware_model.{d.name}" for d in (ROOT / "firmware_model").iterdir() if (d / "__init__.py").is_file()
    }
    assert subpackages <= named, sorted(subpackages - named)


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
    hits = [
        f"{path.relative_to(ROOT)}:{line}: ...{text[max(m.start() - 30, 0) : m.end() + 30]!r}..."
        for pkg in LIBRARY
        for path in sorted((ROOT / pkg).rglob("*.py"))
        for line, text in _code_strings(ast.parse(path.read_text()))
        for m in [_TEST_FOLDER.search(text)]
        if m
    ]
    assert not hits, "the library refers to a test folder:\n" + "\n".join(hits)
