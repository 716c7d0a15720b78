"""The run layer: a study described once (:mod:`.study`), run on an executor (:mod:`.executors`:
serial, a process pool, Dask), its results folder with a manifest (:mod:`.results`)."""

from .executors import EXECUTOR, ExecutorError, WorkerLostError, open_executor
from .results import MANIFEST, run_study
from .study import Job, Study, run_job, simulate

__all__ = [
    "EXECUTOR",
    "ExecutorError",
    "MANIFEST",
    "Job",
    "Study",
    "WorkerLostError",
    "open_executor",
    "run_job",
    "run_study",
    "simulate",
]
