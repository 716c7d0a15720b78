"""Build the C twins with gcc and call them from the model's checks.

:func:`build_shared` compiles a list of C sources into a shared library (for
ctypes), :func:`build_exe` into an executable (for sanitizer runs, which must
not load ASan into Python).  Both compile with strict warnings as errors and
cache the output under a key hashed from the sources, every header in the
include directories, the flags and the compiler's version, so a build only
runs when something changed; the file appears atomically, so concurrent test
processes never see a half-written library.

Sources: ``dsp_c/`` of the installed package or of the checkout
(:mod:`firmware_model.verify.sources`).  Cache directory:
``$HILKIT_BUILD_DIR`` if set, else ``build/c/`` under the checkout root, else
a per-user temporary directory.  Compiler: ``$HILKIT_CC`` if set, else ``gcc``.

For the ``mc_fix`` cross-checks: :func:`mc_fix_vec_lib` and :func:`run_mc_fix`
(ctypes, one call per array), and :func:`write_vector_file` /
:func:`read_result_file` / :func:`run_mc_fix_exe` for the vector runner.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from .sources import CHECKOUT, DSP_C

#: The headers every build includes (``DSP_C``: the C sources and their headers).
INCLUDE = DSP_C / "include"
#: Host-only C: check entry points, runners, the emulator HAL, fuzzer, bench (``src/`` is the firmware).
HOST = DSP_C / "host"

#: Always on: the flags every C file of the project must pass.
BASE_FLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Wconversion", "-Wsign-conversion", "-Wpedantic", "-Werror")
#: Added with ``sanitize=True``.
SANITIZE_FLAGS = ("-fsanitize=undefined,address", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g")


class CBuildError(RuntimeError):
    """gcc is missing or a compilation failed (the message names the command)."""


def compiler() -> str:
    """The C compiler command (``$HILKIT_CC`` or ``gcc``)."""
    return os.environ.get("HILKIT_CC", "gcc")


def build_dir() -> Path:
    """Where built objects are cached (created on first use)."""
    env = os.environ.get("HILKIT_BUILD_DIR")
    if env:
        d = Path(env)
    elif CHECKOUT is not None and os.access(CHECKOUT, os.W_OK):
        d = CHECKOUT / "build" / "c"
    else:
        d = Path(tempfile.gettempdir()) / f"hilkit-c-{os.getuid() if hasattr(os, 'getuid') else 'user'}"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _gcc_path(cc: str) -> str:
    path = shutil.which(cc)
    if path is None:
        raise CBuildError(
            f"C compiler {cc!r} not found on PATH: the C cross-checks need gcc "
            f"(install gcc, or point $HILKIT_CC at a gcc-compatible compiler)"
        )
    return path


def _compiler_id(cc: str) -> bytes:
    """``cc --version``, asked once per compiler binary and process (a build lookup in a
    simulation's setup would otherwise pay a subprocess every run)."""
    path = shutil.which(cc) or cc
    try:
        stamp = os.stat(path).st_mtime_ns
    except OSError:
        stamp = None
    return _compiler_version(cc, path, stamp)


@functools.cache
def _compiler_version(cc: str, path: str, stamp: int | None) -> bytes:
    try:
        return subprocess.run([cc, "--version"], capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        raise CBuildError(f"cannot run the C compiler {cc!r} --version: {e}") from e


def _key(
    cc: str, sources: Sequence[Path], include_dirs: Sequence[Path], flags: Sequence[str], deps: Sequence[Path] = ()
) -> str:
    h = hashlib.sha256()
    h.update(_compiler_id(cc))
    h.update("\0".join(flags).encode())
    for src in [*sources, *deps]:
        h.update(b"\0src\0" + str(src).encode() + b"\0" + src.read_bytes())
    for inc in include_dirs:
        # every header of every include directory: over-approximates the
        # dependencies, so a change to any header rebuilds
        for hdr in sorted(inc.rglob("*.h")):
            h.update(b"\0hdr\0" + str(hdr).encode() + b"\0" + hdr.read_bytes())
    return h.hexdigest()[:16]


def _build(
    kind: str,
    sources: Iterable[str | os.PathLike],
    name: str,
    include_dirs,
    extra_flags,
    sanitize: bool,
    cc: str | None,
    deps: Sequence = (),
    include_root: Path | None = None,
) -> Path:
    cc = cc or compiler()
    _gcc_path(cc)
    srcs = [Path(s).resolve() for s in sources]
    if not srcs:
        raise CBuildError(f"{kind} {name!r}: no sources given")
    for s in srcs:
        if not s.is_file():
            raise CBuildError(f"{kind} {name!r}: source {s} does not exist")
    incs = [Path(include_root or INCLUDE).resolve(), *(Path(d).resolve() for d in include_dirs)]
    flags = [*BASE_FLAGS, *(SANITIZE_FLAGS if sanitize else ()), *extra_flags]
    if kind == "shared":
        flags += ["-fPIC", "-shared"]
    flags += [f"-I{d}" for d in incs]
    key = _key(cc, srcs, incs, flags, [Path(d).resolve() for d in deps])
    suffix = ".so" if kind == "shared" else ""
    out = build_dir() / f"{name}{'-san' if sanitize else ''}-{key}{suffix}"
    if out.exists():
        return out
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    cmd = [cc, *flags, *map(str, srcs), "-o", str(tmp)]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as e:
        raise CBuildError(f"cannot run {Path(cc).name}: {shlex.join(cmd)}: {e}") from e
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise CBuildError(
            f"{Path(cc).name} failed (exit {proc.returncode}) building {name!r}:\n  {shlex.join(cmd)}\n"
            f"{proc.stderr.strip()}"
        )
    os.replace(tmp, out)  # atomic: concurrent builders all end with a complete file
    return out


def build_shared(
    sources: Iterable[str | os.PathLike],
    name: str,
    *,
    include_dirs: Sequence = (),
    extra_flags: Sequence[str] = (),
    sanitize: bool = False,
    cc: str | None = None,
    include_root: Path | None = None,
) -> Path:
    """Compile ``sources`` into a shared library ``name`` and return its path.

    Always with ``-std=c99 -O2`` and strict warnings as errors, ``-fPIC
    -shared`` and ``-I dsp_c/include`` (or ``include_root``: a :func:`generated_include`), plus
    ``include_dirs``.  Rebuilds
    only when a source, a header of an include directory, a flag or the
    compiler changed.  ``sanitize=True`` adds UBSan/ASan; such a library can
    only be loaded by a process started with the ASan runtime preloaded, so
    prefer :func:`build_exe` for sanitizer runs.

    Raises :class:`CBuildError` (naming gcc and the command) when gcc is
    missing or the compilation fails.
    """
    return _build("shared", sources, name, include_dirs, extra_flags, sanitize, cc, include_root=include_root)


def build_exe(
    sources: Iterable[str | os.PathLike],
    name: str,
    *,
    include_dirs: Sequence = (),
    extra_flags: Sequence[str] = (),
    sanitize: bool = False,
    cc: str | None = None,
    deps: Sequence = (),
    include_root: Path | None = None,
) -> Path:
    """Compile ``sources`` into an executable ``name`` and return its path.

    Flags as :func:`build_shared` (without ``-fPIC -shared``);
    ``sanitize=True`` adds ``-fsanitize=undefined,address
    -fno-sanitize-recover=all`` so any undefined behaviour or memory error
    aborts the run with a report on stderr.  ``deps``: files the flags name
    (a linker script), hashed into the cache key like the sources.  ``cc``: a
    cross compiler builds a target executable the same way (an ELF).
    """
    return _build("exe", sources, name, include_dirs, extra_flags, sanitize, cc, deps, include_root)


def header_dir(files: dict[str, str], prefix: str) -> Path:
    """A directory of the build cache holding ``files`` (name -> text), named ``prefix`` and the
    content's sha256 and written once (a ``.complete`` marker last, so a reader never sees part
    of it): generated headers that a build puts on its include path."""
    digest = hashlib.sha256("\0".join(f"{k}\0{v}" for k, v in sorted(files.items())).encode()).hexdigest()[:16]
    d = build_dir() / f"{prefix}-{digest}"
    if not (d / ".complete").exists():
        d.mkdir(parents=True, exist_ok=True)
        for name, text in files.items():
            tmp = d / f".{name}.{os.getpid()}.tmp"
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, d / name)
        (d / ".complete").touch()
    return d


def generated_include(headers: dict[str, str]) -> Path:
    """A copy of dsp_c/include with the generated ``headers`` (name -> text: another system's
    mc_params.h and mc_axes.h) in place of the committed ones (:func:`header_dir`): a build
    given it as ``include_root`` compiles that system's firmware and leaves the committed
    headers alone (the headers include their neighbours by ``"..."``, so the whole directory is
    the unit)."""
    files = {h.name: h.read_text(encoding="utf-8") for h in sorted(INCLUDE.glob("*.h"))}
    unknown = set(headers) - set(files)
    if unknown:
        raise ValueError(f"generated headers {sorted(unknown)} are not headers of {INCLUDE}")
    files.update(headers)
    return header_dir(files, "include")


# --- mc_fix: arrays in, arrays out --------------------------------------------

MC_FIX_VEC_SOURCES = (HOST / "mc_fix_vec.c",)
MC_FIX_RUNNER_SOURCES = (HOST / "mc_fix_runner.c", *MC_FIX_VEC_SOURCES)

_I64P = np.ctypeslib.ndpointer(dtype=np.int64, flags="C_CONTIGUOUS")
_libs: dict[Path, ctypes.CDLL] = {}


def mc_fix_vec_lib(path: Path | None = None) -> ctypes.CDLL:
    """The ctypes handle of the ``mc_fix_vec_run`` library (built on demand)."""
    path = path or build_shared(MC_FIX_VEC_SOURCES, "mc_fix_vec")
    lib = _libs.get(path)
    if lib is None:
        lib = ctypes.CDLL(str(path))
        fn = lib.mc_fix_vec_run
        fn.restype = ctypes.c_int32
        fn.argtypes = [
            ctypes.c_int32,
            ctypes.c_uint8,
            ctypes.c_uint8,
            ctypes.c_int64,
            _I64P,
            _I64P,
            _I64P,
            _I64P,
            _I64P,
            _I64P,
            _I64P,
        ]
        _libs[path] = lib
    return lib


def _explain(status: int, vs) -> str:
    if status == -1:
        return f"unknown op {vs.op!r}"
    if status == -2:
        return f"unknown mode rnd={int(vs.rnd)} ovf={int(vs.ovf)}"
    if status == -3:
        return "bad array arguments"
    k = status - 1
    fmt = lambda row: "(" + ",".join(str(int(x)) for x in row) + ")"  # noqa: E731
    return (
        f"vector {k} refused (format out of range, over the 63-bit budget or code not valid): "
        f"a={int(vs.a[k])} a_fmt={fmt(vs.a_fmt[k])} b={int(vs.b[k])} b_fmt={fmt(vs.b_fmt[k])} "
        f"n={int(vs.n[k])} r_fmt={fmt(vs.r_fmt[k])}"
    )


def _c_arrays(vs):
    def col(x, shape):
        x = np.ascontiguousarray(x, dtype=np.int64)
        if x.shape != shape:
            raise ValueError(f"array of shape {x.shape}, expected {shape}")
        return x

    m = len(vs)
    return (
        col(vs.a, (m,)),
        col(vs.b, (m,)),
        col(vs.n, (m,)),
        col(vs.a_fmt, (m, 3)),
        col(vs.b_fmt, (m, 3)),
        col(vs.r_fmt, (m, 3)),
    )


def run_mc_fix(vs, lib: ctypes.CDLL | None = None) -> np.ndarray:
    """Results of the C primitives over the :class:`~firmware_model.verify.mc_fix_vectors.VectorSet`
    ``vs`` (one ``mc_fix_vec_run`` call), as an int64 array."""
    from firmware_model.verify.mc_fix_vectors import OPS

    lib = lib or mc_fix_vec_lib()
    arrays = _c_arrays(vs)
    out = np.empty(len(vs), dtype=np.int64)
    status = lib.mc_fix_vec_run(OPS[vs.op], int(vs.rnd), int(vs.ovf), len(vs), *arrays, out)
    if status != 0:
        raise ValueError(f"mc_fix_vec_run({vs.op}): {_explain(status, vs)}")
    return out


# --- mc_fix: vector files for the standalone runner ------------------------------

_MAGIC_IN = b"MCFXVEC1"
_MAGIC_OUT = b"MCFXRES1"
_MARKER = 0x0102030405060708


def write_vector_file(path: str | os.PathLike, sets: Sequence) -> None:
    """Write vector sets in the runner's input format (see ``mc_fix_runner.c``):
    formats stored once per run of equal formats, codes as int64 arrays."""
    from firmware_model.verify.mc_fix_vectors import OPS

    with open(path, "wb") as fp:
        fp.write(_MAGIC_IN)
        np.array([_MARKER, len(sets)], dtype=np.int64).tofile(fp)
        for vs in sets:
            a, b, n, af, bf, rf = _c_arrays(vs)
            groups = []
            for sl, *_ in vs.groups():
                s = sl.start
                groups.append([sl.stop - s, *af[s], *bf[s], *rf[s], n[s]])
            np.array([OPS[vs.op], int(vs.rnd), int(vs.ovf), len(vs), len(groups)], dtype=np.int64).tofile(fp)
            np.array(groups, dtype=np.int64).reshape(-1, 11).tofile(fp)
            a.tofile(fp)
            b.tofile(fp)


def read_result_file(path: str | os.PathLike) -> list[tuple[int, np.ndarray]]:
    """(status, results) per record of a runner output file."""
    data = Path(path).read_bytes()
    if data[:8] != _MAGIC_OUT:
        raise ValueError(f"{path}: not an mc_fix_runner result file")
    words = np.frombuffer(data, dtype=np.int64, offset=8)
    if words[0] != _MARKER:
        raise ValueError(f"{path}: byte order marker mismatch")
    n_rec, pos, out = int(words[1]), 2, []
    for _ in range(n_rec):
        status, m = int(words[pos]), int(words[pos + 1])
        out.append((status, words[pos + 2 : pos + 2 + m].copy()))
        pos += 2 + m
    if pos != len(words):
        raise ValueError(f"{path}: {len(words) - pos} trailing words")
    return out


def run_mc_fix_exe(
    exe: str | os.PathLike, sets: Sequence, workdir: str | os.PathLike, env: dict | None = None, timeout: float = 600
) -> tuple[subprocess.CompletedProcess, list]:
    """Run the vector runner ``exe`` over ``sets``; returns the finished process
    (stdout/stderr captured as text) and :func:`read_result_file`'s records
    (empty when the runner wrote no complete file)."""
    workdir = Path(workdir)
    vin, vout = workdir / "mc_fix_vectors.bin", workdir / "mc_fix_results.bin"
    write_vector_file(vin, sets)
    proc = subprocess.run([str(exe), str(vin), str(vout)], capture_output=True, text=True, env=env, timeout=timeout)
    try:
        records = read_result_file(vout)
    except (OSError, ValueError, IndexError):
        records = []
    return proc, records
