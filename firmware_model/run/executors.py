"""Where a study's jobs run: in this process, on a process pool, or on Dask.

Every executor has the one method the run layer calls, ``map(fn, args, labels)``: ``fn(*a)``
for each ``a`` of ``args``, results in order.  The jobs are pure functions of their arguments,
so the results are the same whatever the executor and however a batch is split (the test of
the run layer compares them ``==``).

- ``serial``: in this process, one after the other.
- ``process`` (the default): a ``concurrent.futures`` process pool of ``workers`` processes
  (forked from a ``forkserver`` that has imported the simulator: the float kernel's threads
  do not survive a plain ``fork``).  A worker
  that dies (killed, out of memory) breaks the pool; the jobs it left unfinished are run
  once more on a fresh pool, and if a worker dies again :class:`WorkerLostError` names them.
  A result's arrays come back through a file in a folder of the pool's (on ``/dev/shm`` where
  it exists), not through the pool's pipe (:class:`_ViaFile`).
- ``dask``: an embedded ``distributed.LocalCluster`` of ``workers`` single-threaded worker
  processes; ``dask://HOST:PORT`` (or ``tcp://HOST:PORT``): an existing scheduler.  Jobs go
  through Dask's own ``Client.get_executor()`` with one retry each; a job whose workers keep
  dying raises :class:`WorkerLostError`.
"""

from __future__ import annotations

import mmap
import multiprocessing
import os
import pickle
import shutil
import tempfile
from concurrent.futures import Executor, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager

from firmware_model.inputs import Domain

__all__ = ["EXECUTOR", "ExecutorError", "WorkerLostError", "open_executor"]

#: how often a job is run again after its worker died
RETRIES = 1
#: how long to wait for an existing Dask scheduler to answer (s)
CONNECT_TIMEOUT_S = 10


class WorkerLostError(RuntimeError):
    """A job's worker died (every retry too): which jobs, and how."""


class ExecutorError(RuntimeError):
    """The executor could not be started or reached: nothing was run."""


class ExecutorName(Domain):
    """``serial``, ``process``, ``dask``, or a scheduler address ``dask://HOST:PORT``."""

    def check(self, v) -> str | None:
        if not isinstance(v, str):
            return f"must be a string, got {type(v).__name__}"
        if v in ("serial", "process", "dask"):
            return None
        for scheme in ("dask://", "tcp://"):
            if v.startswith(scheme):
                host, _, port = v[len(scheme) :].rpartition(":")
                if host and port.isdigit() and 0 < int(port) < 65536:
                    return None
                return f"{v!r}: expected {scheme}HOST:PORT with a port 1..65535"
        return f"{v!r}: choose serial, process, dask or dask://HOST:PORT"


EXECUTOR = ExecutorName()


class _Serial:
    name, workers = "serial", 1

    def map(self, fn, args, labels):
        return [fn(*a) for a in args]


#: the in-process executor (also what a study of one job runs on)
SERIAL = _Serial()


class _ViaFile:
    """``fn`` run in a pool worker, its result's array buffers written to a file in ``folder``
    and only the rest pickled back.  The pool's result pipe moves ~200 MB/s here (a 128-drive
    0.5 s fixed trace, 0.74 GB, took 3.5 s, four times its simulation); a file on tmpfs is a
    memory copy, and the parent maps it (:func:`_unpack`).  Pickle protocol 5 gives the buffers
    out of band, so this holds for any result, not only a :class:`Trace`.  A folder that cannot
    take the file (a small ``/dev/shm``) sends the result through the pipe as before."""

    def __init__(self, fn, folder: str):
        self.fn, self.folder = fn, folder

    def __call__(self, *args):
        result = self.fn(*args)
        buffers: list[pickle.PickleBuffer] = []
        head = pickle.dumps(result, protocol=5, buffer_callback=buffers.append)
        sizes = [b.raw().nbytes for b in buffers]
        if not sum(sizes):
            return pickle.dumps(result, protocol=5), None, ()
        path = None
        try:
            fd, path = tempfile.mkstemp(dir=self.folder, suffix=".buffers")
            with os.fdopen(fd, "wb") as f:
                for b in buffers:
                    f.write(b.raw())
        except OSError:
            if path is not None:
                os.unlink(path)
            return pickle.dumps(result, protocol=5), None, ()
        return head, path, sizes


def _unpack(packed):
    """The result :class:`_ViaFile` sent: its arrays on private (copy-on-write) pages of the
    file's mapping, the file itself unlinked at once (the mapping keeps it while arrays use it)."""
    head, path, sizes = packed
    if path is None:
        return pickle.loads(head)
    with open(path, "rb") as f:
        mapped = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_COPY)
    os.unlink(path)
    views, at = [], 0
    for n in sizes:
        views.append(memoryview(mapped)[at : at + n])
        at += n
    return pickle.loads(head, buffers=views)


class _Futures:
    """``map`` over a concurrent.futures Executor, re-running what a dead worker left;
    with a ``folder``, results come back through it (:class:`_ViaFile`)."""

    def __init__(self, name: str, make, workers: int, lost, folder: str | None = None):
        self.name, self.make, self.workers, self.lost, self.folder = name, make, workers, lost, folder
        self.pool: Executor = make()

    def map(self, fn, args, labels):
        args, results = list(args), {}
        todo = list(range(len(args)))
        if self.folder is not None:
            fn = _ViaFile(fn, self.folder)
        for attempt in range(RETRIES + 1):
            futures = {i: self.pool.submit(fn, *args[i]) for i in todo}
            failed = []
            for i, f in futures.items():
                try:
                    results[i] = f.result() if self.folder is None else _unpack(f.result())
                except self.lost:
                    failed.append(i)
            if not failed:
                break
            todo = failed
            if attempt == RETRIES:
                raise WorkerLostError(
                    f"a worker died running {len(failed)} job(s), also on retry: "
                    + "; ".join(_label(labels[i]) for i in failed)
                )
            self.restart()
        return [results[i] for i in range(len(args))]

    def restart(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)
        self.pool = self.make()


class _Dask(_Futures):
    def restart(self) -> None:  # the scheduler replaces dead workers itself
        pass


def _label(d: dict) -> str:
    return " ".join(f"{k}={v}" for k, v in d.items())


@contextmanager
def open_executor(name: str = "process", workers: int | None = None):
    """The executor ``name`` (:data:`EXECUTOR`) with ``workers`` workers (default: the cores),
    shut down on exit."""
    why = EXECUTOR.check(name)
    if why:
        raise ValueError(why)
    workers = max(1, workers or os.cpu_count() or 1)
    if name == "serial":
        yield SERIAL
        return
    if name == "process":
        # forkserver: each worker forks from a server that has imported the simulator once
        # (spawn would import it per worker; fork would copy the float kernel's threads)
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["firmware_model.run.study"])
        shm = "/dev/shm" if os.access("/dev/shm", os.W_OK) else None
        folder = tempfile.mkdtemp(prefix="hilkit-results-", dir=shm)
        ex = _Futures(
            name,
            lambda: ProcessPoolExecutor(max_workers=workers, mp_context=ctx),
            workers,
            BrokenProcessPool,
            folder,
        )
        try:
            yield ex
        finally:
            ex.pool.shutdown(wait=True, cancel_futures=True)
            shutil.rmtree(folder, ignore_errors=True)  # what a killed worker left half-written
        return
    try:
        from distributed import Client, LocalCluster
        from distributed.scheduler import KilledWorker
    except ImportError:
        raise ExecutorError(f"--executor {name} needs dask's distributed: pip install 'hilkit[dask]'") from None
    cluster = None
    if name == "dask":
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40
        )
        client = Client(cluster)
    else:
        address = name.replace("dask://", "tcp://", 1)
        try:
            client = Client(address, timeout=CONNECT_TIMEOUT_S)
        except OSError as e:
            raise ExecutorError(f"--executor {name}: cannot reach the Dask scheduler ({e})") from None
        workers = max(1, len(client.scheduler_info().get("workers", {})))
    try:
        yield _Dask(name, lambda: client.get_executor(retries=RETRIES, pure=False), workers, KilledWorker)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
