"""An installed (non-editable) hilkit verifies the C and the VHDL from any directory.

The wheel is built from a copy of the checkout (so the checkout's build/ and
egg-info stay untouched) and installed into a fresh venv whose only view of
the project is that wheel: the dependencies come from this interpreter's
site-packages through a ``.pth`` line, which adds the folder without running
its ``.pth`` files (so the editable install's finder is not loaded).  The
commands run from a temporary folder outside the checkout.
"""

from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: what a wheel build reads from the checkout
BUILD_INPUTS = ("pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "firmware_model", "hil", "fpga_vhdl", "dsp_c")


def _run(cmd, **kw) -> subprocess.CompletedProcess:
    proc = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    assert proc.returncode == 0, f"{' '.join(map(str, cmd))} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
    return proc


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python, hilkit, env, cwd) of a fresh venv holding only the built wheel."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.so", "*.o", "*.egg-info")
    for name in BUILD_INPUTS:
        p = ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=ignore)
        else:
            shutil.copy2(p, src / name)
    wheels = tmp / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", src, "--no-deps", "--no-build-isolation", "-q", "-w", wheels])
    (wheel,) = wheels.glob("hilkit-*.whl")
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv])
    py = venv / "bin" / "python"
    purelib = Path(_run([py, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"]).stdout.strip())
    (purelib / "hilkit_test_deps.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    _run([sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "--no-index", "-q", wheel])
    cwd = tmp / "elsewhere"
    cwd.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH" and not k.startswith("HILKIT_")}
    return py, venv / "bin" / "hilkit", env, cwd


def test_installed_package_uses_its_own_sources(installed):
    """firmware_model, fpga_vhdl/ and dsp_c/ come from the venv, and the build
    caches stay out of site-packages."""
    py, _, env, cwd = installed
    probe = _run(
        [
            py,
            "-c",
            """if True:
        import json, firmware_model
        from firmware_model.verify import gcc, ghdl, sources
        print(json.dumps({"pkg": firmware_model.__file__, "checkout": str(sources.CHECKOUT),
                          "vhdl": str(sources.FPGA_VHDL), "c": str(sources.DSP_C),
                          "order": [p.name for p in ghdl.compile_order()],
                          "c_build": str(gcc.build_dir()), "sim_build": str(ghdl.build_root())}))""",
        ],
        env=env,
        cwd=cwd,
    )
    got = json.loads(probe.stdout)
    pkg = Path(got["pkg"]).parent
    assert pkg.is_relative_to(py.parents[1]) and not pkg.is_relative_to(ROOT), got
    assert got["checkout"] == "None", got
    assert Path(got["vhdl"]) == pkg / "fpga_vhdl" and Path(got["c"]) == pkg / "dsp_c", got
    assert "mc_clarke.vhd" in got["order"] and (pkg / "dsp_c" / "include" / "mc_fix.h").is_file()
    assert (pkg / "dsp_c" / "host" / "mc_dsp_runner.c").is_file()  # the host-only C the checks build
    assert (pkg / "verify" / "tb_mc_stream.vhd").is_file() and (pkg / "verify" / "tb_mc_stream_pkg.vhd").is_file()
    assert (pkg / "data" / "paper_manipulator.toml").is_file()  # the system spec and the cuboid ship too
    assert (pkg / "data" / "manipulator" / "manipulator.toml").is_file()
    for cache in (got["c_build"], got["sim_build"]):
        assert not Path(cache).is_relative_to(pkg.parent), got


@pytest.mark.parametrize(
    "target, block, header",
    [
        pytest.param("c", "mc_eso", ["block", "vectors", "steps", "mismatches"], marks=pytest.mark.gcc),
        pytest.param("vhdl", "mc_clarke", ["block", "vectors", "mismatches"], marks=pytest.mark.ghdl),
    ],
)
def test_installed_hilkit_verifies(installed, target, block, header):
    py, hilkit, env, cwd = installed
    # own caches: another checkout's test run may share the default per-user ones
    env = {**env, "HILKIT_BUILD_DIR": str(cwd / "build-c"), "HILKIT_SIM_BUILD": str(cwd / "build-sim")}
    proc = _run([hilkit, "verify", target, "--block", block, "--vectors", "1000"], env=env, cwd=cwd)
    out = proc.stdout.splitlines()
    assert out[0].split()[: len(header)] == header, proc.stdout
    row = dict(zip(out[0].split(), out[1].split()))
    assert row["block"] == block and int(row["vectors"]) >= 1000 and row["mismatches"] == "0", proc.stdout
