"""numba's on-disk cache, kept true to the sources a module's kernels call into.

numba keys the cached machine code of a ``cache=True`` function on its own source file only
(its modification time and size).  A kernel that calls jitted functions of *other* files
(the closed loops of :mod:`firmware_model.sim.float_loop` call the controllers of
:mod:`firmware_model.control.reference` and the plant of :mod:`firmware_model.plant.drive`)
keeps running their old code after they change: a changed controller that silently does
nothing in a cached loop.  :func:`drop_stale` removes a module's cached kernels whenever the
files it depends on have changed (their sha256 is stamped beside the cache).
"""

from __future__ import annotations

import hashlib
import inspect
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from numba.core.caching import CacheImpl


def cache_dir(py_func) -> Path | None:
    """Where numba caches ``py_func``'s machine code: the first of its locators that applies
    (the order numba itself tries them in)."""
    source = inspect.getfile(py_func)
    locators: list[Any] = list(CacheImpl._locator_classes)
    for cls in locators:
        loc = cls.from_function(py_func, source)
        if loc is not None:
            return Path(loc.get_cache_path())
    return None


def drop_stale(py_func, deps: Iterable[Path | str]) -> bool:
    """Remove the cached kernels of ``py_func``'s module when any of ``deps`` changed since
    they were cached; call at import, before a kernel of the module runs.  True: removed."""
    d = cache_dir(py_func)
    if d is None or not d.is_dir():
        return False
    digest = hashlib.sha256()
    for p in sorted(str(x) for x in deps):
        digest.update(Path(p).name.encode() + b"\0" + Path(p).read_bytes())
    stem = Path(inspect.getfile(py_func)).stem
    stamp = d / f"{stem}.deps-sha256"
    want = digest.hexdigest()
    try:
        if stamp.read_text() == want:
            return False
    except OSError:
        pass
    stale = [*d.glob(f"{stem}.*.nbi"), *d.glob(f"{stem}.*.nbc")]
    try:
        for f in stale:
            f.unlink(missing_ok=True)
        stamp.write_text(want)
    except OSError:  # a read-only install: numba cannot have written there either
        return False
    return bool(stale)
