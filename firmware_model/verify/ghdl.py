"""GHDL + cocotb runner of ``hilkit verify vhdl``, the cosim mode and the VHDL benches.

Every VHDL check does the same three things, so they live here:

* :func:`build` analyses ``fpga_vhdl/compile_order.txt`` plus the bench's own
  sources with ``cocotb_tools.runner`` into one build directory per bench and
  GHDL backend (``build/sim/<toplevel>-<backend>``, ignored by git), once: a
  build whose sources (by content), options and GHDL binary are those of the
  directory's last build is skipped (a rebuild is 2-8 s of CPU, and a test
  session builds the same bench for several tests);
* :func:`run` runs one cocotb simulation of a built bench in its own test
  directory, with optional waveforms;
* :func:`run_many` runs several simulations at once (one per core), which is
  how bulk checks are sharded: GHDL is single-threaded and the arithmetic of
  the bench, not cocotb, is the bottleneck.

Environment variables:

``HILKIT_GHDL_BACKEND``
    ``llvm``, ``mcode`` or ``gcc``; default: the fastest installed (llvm,
    measured ~2x faster than mcode on the mc_fix bench, then mcode, then gcc).
``HILKIT_WAVES``
    ``ghw``, ``vcd`` or ``fst``: each simulation writes ``<toplevel>.<ext>``
    in its test directory (GHDL's ``--wave=``/``--vcd=``/``--fst=``).
``HILKIT_SIM_JOBS``
    number of simulations run at once by :func:`run_many` (default: CPUs).
``HILKIT_SIM_BUILD``
    root of the build directories (default ``<checkout>/build/sim``; an
    installed hilkit: ``hilkit-sim-<uid>`` in the temporary directory).

GHDL is required: a missing ``ghdl`` fails the check (a test never skips it)
with the install hint.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from cocotb_tools.runner import Ghdl, get_results

from .sources import CHECKOUT, FPGA_VHDL, require

FPGA_DIR = FPGA_VHDL
COMPILE_ORDER = FPGA_DIR / "compile_order.txt"

#: Backends in order of preference (measured speed on the mc_fix bench).
BACKEND_PREFERENCE = ("llvm", "mcode", "gcc")

GHDL_INSTALL_HINT = (
    "GHDL is required for the VHDL checks and was not found: "
    "install it with `apt-get install ghdl` (GHDL 2.0; the `ghdl-llvm` backend "
    "package is the faster one), or select an installed backend with "
    "HILKIT_GHDL_BACKEND=llvm|mcode|gcc."
)

WAVE_OPTIONS = {"ghw": "--wave", "vcd": "--vcd", "fst": "--fst"}


class GhdlError(AssertionError):
    """GHDL is missing, or a build or simulation failed (a test failure)."""


def build_root() -> Path:
    env = os.environ.get("HILKIT_SIM_BUILD")
    if env:
        return Path(env)
    if CHECKOUT is not None and os.access(CHECKOUT, os.W_OK):
        return CHECKOUT / "build" / "sim"
    return Path(tempfile.gettempdir()) / f"hilkit-sim-{os.getuid() if hasattr(os, 'getuid') else 'user'}"


# --- backend ---------------------------------------------------------------------


def installed_backends() -> list[str]:
    """GHDL backends whose ``ghdl-<backend>`` binary is on PATH, preferred first."""
    return [b for b in BACKEND_PREFERENCE if shutil.which(f"ghdl-{b}")]


def _backend_of(binary: str) -> str:
    out = subprocess.run(
        [binary, "--version"], check=True, text=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    ).stdout
    for b in BACKEND_PREFERENCE:
        if f"{b} code generator" in out:
            return b
    return "unknown"


def choose_backend(backend: str | None = None) -> tuple[str, str]:
    """(backend, binary) to use; raises :class:`GhdlError` when GHDL is missing.

    ``backend`` (or ``HILKIT_GHDL_BACKEND``) forces one; otherwise the
    fastest installed.  A plain ``ghdl`` with no ``ghdl-<backend>`` beside it
    (a source build) is used as it is.
    """
    wanted = backend or os.environ.get("HILKIT_GHDL_BACKEND") or None
    have = installed_backends()
    if wanted:
        if wanted not in BACKEND_PREFERENCE:
            raise GhdlError(f"HILKIT_GHDL_BACKEND={wanted!r}: expected one of {', '.join(BACKEND_PREFERENCE)}")
        if wanted not in have:
            raise GhdlError(
                f"GHDL backend {wanted!r} requested but `ghdl-{wanted}` is not on PATH "
                f"(installed: {', '.join(have) or 'none'}). {GHDL_INSTALL_HINT}"
            )
        return wanted, f"ghdl-{wanted}"
    if have:
        return have[0], f"ghdl-{have[0]}"
    if shutil.which("ghdl"):
        return _backend_of("ghdl"), "ghdl"
    raise GhdlError(GHDL_INSTALL_HINT)


class HilkitGhdl(Ghdl):
    """cocotb's GHDL runner calling one GHDL backend binary explicitly.

    The stock runner calls ``ghdl``, a Debian wrapper script that picks the
    backend from ``GHDL_BACKEND``; cocotb copies the environment at several
    points (and tests the backend with its own call), so naming the binary is
    the robust way to choose.
    """

    def __init__(self, binary: str) -> None:
        self.binary = binary
        super().__init__()

    def _simulator_in_path(self) -> None:
        if shutil.which(self.binary) is None:
            raise GhdlError(GHDL_INSTALL_HINT)

    def _is_mcode_backend(self) -> bool:
        return _backend_of(self.binary) == "mcode"

    def _swap(self, cmds):
        out = []
        for cmd in cmds:
            cmd = list(cmd)
            i = cmd.index("ghdl")
            cmd[i] = self.binary
            out.append(cmd)
        return out

    def _build_command(self):
        return self._swap(super()._build_command())

    def _test_command(self):
        return self._swap(super()._test_command())


# --- sources -----------------------------------------------------------------------


def compile_order(path: Path = COMPILE_ORDER, generated: dict[str, Path] | None = None) -> list[Path]:
    """Synthesisable sources in compile order (``#`` starts a comment); ``generated``: a
    listed name -> the file analysed in its place (another spec's ``mc_params_pkg.vhd``)."""
    generated = dict(generated or {})
    if not path.is_file():
        require(path.parent, "the VHDL checks")  # an installed hilkit without its sources
    files = []
    for n, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        p = generated.pop(line, path.parent / line)
        if not p.is_file():
            raise GhdlError(f"{path}:{n}: listed source {line!r} does not exist")
        files.append(p)
    if generated:
        raise GhdlError(f"generated sources {sorted(generated)} are not listed in {path}")
    return files


# --- build and run -------------------------------------------------------------------


@dataclass
class Build:
    """A bench analysed and elaborated by one backend."""

    toplevel: str
    backend: str
    binary: str
    build_dir: Path
    seconds: float


@dataclass
class RunResult:
    name: str
    test_dir: Path
    log: Path
    results_xml: Path
    seconds: float
    num_tests: int = 0
    num_failed: int = 0
    error: str | None = None
    waves: Path | None = None
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.error is None and self.num_tests > 0 and self.num_failed == 0

    def log_tail(self, lines: int = 40) -> str:
        try:
            text = self.log.read_text(errors="replace").splitlines()
        except OSError:
            return "(no log)"
        return "\n".join(text[-lines:])


#: what a build directory was last built from (:func:`build` skips a build that matches)
STAMP = "build.stamp"
#: analysis/elaboration options of every build
BUILD_ARGS = ["--std=08"]


def _build_key(toplevel: str, binary: str, sources: list[Path]) -> str:
    """The build's inputs: the toplevel, the options, the GHDL binary (path, size, mtime)
    and every source's path and content hash."""
    exe = Path(shutil.which(binary) or binary)
    st = exe.stat() if exe.exists() else None
    lines = [toplevel, " ".join(BUILD_ARGS), f"{exe} {st.st_size if st else '?'} {st.st_mtime_ns if st else '?'}"]
    lines += [f"{Path(s).resolve()} {hashlib.sha1(Path(s).read_bytes()).hexdigest()}" for s in sources]
    return "\n".join(lines) + "\n"


def _built(build_dir: Path, toplevel: str, backend: str) -> bool:
    """The elaborated bench is there: the executable (llvm, gcc) or the library (mcode)."""
    if backend in ("llvm", "gcc"):
        return (build_dir / toplevel).is_file()
    return any(build_dir.glob("*.cf"))


def build(
    toplevel: str,
    bench_sources: list[Path],
    backend: str | None = None,
    with_compile_order: bool = True,
    generated: dict[str, Path] | None = None,
) -> Build:
    """Analyse and elaborate ``toplevel`` (VHDL-2008) into its build directory (``generated``:
    sources of the compile order replaced, :func:`compile_order`); nothing to do when the
    directory's :data:`STAMP` says it was built from the same sources, options and GHDL."""
    backend, binary = choose_backend(backend)
    build_dir = build_root() / f"{toplevel}-{backend}"
    sources = (compile_order(generated=generated) if with_compile_order else []) + [Path(s) for s in bench_sources]
    t0 = time.perf_counter()
    stamp = build_dir / STAMP
    key = _build_key(toplevel, binary, sources)
    if _built(build_dir, toplevel, backend) and stamp.is_file() and stamp.read_text() == key:
        # the same sources, flags and GHDL: GHDL's -m would still re-elaborate and relink
        return Build(toplevel, backend, binary, build_dir, time.perf_counter() - t0)
    stamp.unlink(missing_ok=True)
    runner = HilkitGhdl(binary)
    log = build_dir / "build.log"
    build_dir.mkdir(parents=True, exist_ok=True)
    try:
        runner.build(
            sources=sources,
            hdl_toplevel=toplevel,
            build_args=BUILD_ARGS,
            build_dir=build_dir,
            always=True,
            log_file=log,
        )
    except (RuntimeError, SystemExit) as e:
        raise GhdlError(
            f"GHDL ({binary}) build of {toplevel} failed: {e}\n"
            f"{log.read_text(errors='replace')[-4000:] if log.exists() else ''}"
        ) from None
    stamp.write_text(key)
    return Build(toplevel, backend, binary, build_dir, time.perf_counter() - t0)


def waves_plusargs(toplevel: str) -> tuple[list[str], str | None]:
    """GHDL runtime options for ``HILKIT_WAVES`` and the wave file name."""
    kind = os.environ.get("HILKIT_WAVES", "").strip().lower()
    if not kind:
        return [], None
    if kind not in WAVE_OPTIONS:
        raise GhdlError(f"HILKIT_WAVES={kind!r}: expected one of {', '.join(WAVE_OPTIONS)}")
    name = f"{toplevel}.{kind}"
    return [f"{WAVE_OPTIONS[kind]}={name}"], name


def run(
    b: Build,
    test_module: str,
    name: str,
    parameters: dict | None = None,
    extra_env: dict | None = None,
    testcase: str | None = None,
) -> RunResult:
    """One cocotb simulation of a built bench in ``<build_dir>/<name>``.

    Never raises for a failing simulation: the result says what happened
    (see :func:`check`), so that concurrent runs all finish.
    """
    test_dir = b.build_dir / name
    test_dir.mkdir(parents=True, exist_ok=True)
    if b.backend in ("llvm", "gcc"):
        # these backends run the executable elaborated into the build dir from
        # the current directory: give each test directory a link to it
        exe = test_dir / b.toplevel
        exe.unlink(missing_ok=True)
        exe.symlink_to(b.build_dir / b.toplevel)
    plus, wave_name = waves_plusargs(b.toplevel)
    log = test_dir / "sim.log"
    results_xml = test_dir / "results.xml"
    for stale in [log, results_xml] + [test_dir / f"{b.toplevel}.{ext}" for ext in WAVE_OPTIONS]:
        stale.unlink(missing_ok=True)
    runner = HilkitGhdl(b.binary)
    t0 = time.perf_counter()
    res = RunResult(name, test_dir, log, results_xml, 0.0, waves=test_dir / wave_name if wave_name else None)
    try:
        runner.test(
            test_module=test_module,
            hdl_toplevel=b.toplevel,
            hdl_toplevel_lang="vhdl",
            testcase=testcase,
            build_dir=b.build_dir,
            test_dir=test_dir,
            test_args=["--std=08", f"--workdir={b.build_dir}"],
            plusargs=plus,
            parameters=parameters or {},
            extra_env=extra_env or {},
            results_xml=str(results_xml),
            log_file=log,
        )
    except (RuntimeError, SystemExit) as e:
        res.error = f"simulation exited with {e!r}"
    res.seconds = time.perf_counter() - t0
    try:
        res.num_tests, res.num_failed = get_results(results_xml)
    except (RuntimeError, OSError) as e:
        res.error = res.error or f"no cocotb results: {e}"
    return res


def jobs() -> int:
    return max(1, int(os.environ.get("HILKIT_SIM_JOBS", os.cpu_count() or 1)))


def run_many(b: Build, test_module: str, runs: list[dict]) -> list[RunResult]:
    """Several :func:`run` calls (keyword dicts) at once, ``jobs()`` at a time."""
    with ThreadPoolExecutor(max_workers=min(jobs(), len(runs))) as pool:
        futures = [pool.submit(run, b, test_module, **kw) for kw in runs]
        return [f.result() for f in futures]


def check(results: list[RunResult]) -> None:
    """Fail (AssertionError) with the log tails of every run that did not pass."""
    bad = [r for r in results if not r.ok]
    if bad:
        msg = []
        for r in bad:
            msg.append(
                f"--- {r.name}: {r.error or ''} tests={r.num_tests} failed={r.num_failed} (log {r.log})\n{r.log_tail()}"
            )
        raise GhdlError("GHDL simulation failed:\n" + "\n".join(msg))
