"""A study described once: scenarios x controllers x modes x drives, cut into jobs, and the one
mode dispatch that runs them.

A :class:`Study` names what to simulate; :meth:`Study.jobs` cuts it into :class:`Job` s, each
one simulation of part of a batch (drives ``first .. first + batch - 1``), so a batch can be
spread over workers and put back together bit-identically (every drive's plant draw and
feedback noise depend on its index only: :meth:`~firmware_model.sim.scenario.Scenario.plant_scales`,
:func:`~firmware_model.sim.float_loop.feedback_noise`).  :func:`simulate` runs a study on an
executor (:mod:`.executors`): float, fixed and sil jobs on the workers, every cosim job of the
study in one GHDL build (:func:`~firmware_model.sim.cosim_ghdl.run_cosim`, which spreads its
simulations over the cores itself).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from firmware_model.analysis.experiments import METRIC_SIGNALS
from firmware_model.build import accept
from firmware_model.control.reference import Gains
from firmware_model.run.executors import SERIAL
from firmware_model.sim import modes, scenario
from firmware_model.sim.scenario import CONTROLLERS, Scenario
from firmware_model.sim.trace import Trace
from firmware_model.spec.schema import Spec

__all__ = ["DRIVE_METRIC_SIGNALS", "PAPER_SCENARIOS", "Job", "Study", "run_job", "runs_of", "scenarios_of", "simulate"]

#: the paper's three experiments (hilkit sim paper)
PAPER_SCENARIOS = ("step", "load", "noise")


def scenarios_of(name: str) -> list[Scenario]:
    """The scenarios a RUN argument names: a scenario file or built-in name, or 'paper' (its three)."""
    return [scenario.load(n) for n in (PAPER_SCENARIOS if name == "paper" else [name])]


def runs_of(scenarios: list[Scenario], controller: str | None) -> list[tuple[Scenario, str]]:
    """(scenario, controller) pairs: ``controller``, all three ("all"), or each scenario's own (None)."""
    return [
        (sc, c) for sc in scenarios for c in (CONTROLLERS if controller == "all" else [controller or sc.controller])
    ]


@dataclass(frozen=True)
class Job:
    """One simulation: ``scenario`` with ``controller`` in ``mode``, drives ``first ..
    first + batch - 1`` of the study's batch."""

    scenario: Scenario
    controller: str
    mode: str
    batch: int = 1
    first: int = 0

    @property
    def run(self) -> tuple[str, str, str]:
        """(scenario, controller, mode): the run this job is a part of."""
        return self.scenario.name, self.controller, self.mode

    def describe(self) -> dict:
        return {
            "scenario": self.scenario.name,
            "controller": self.controller,
            "mode": self.mode,
            "first": self.first,
            "batch": self.batch,
        }


@dataclass(frozen=True)
class Study:
    """``runs`` ((scenario, controller) pairs) in every one of ``modes``, each over ``batch``
    drives.  ``dsp``: the DSP of the cosim mode ("model" or "c"); ``gains`` ("spec" or
    "paper") and ``continuous`` are float-mode options; ``engine`` runs fixed and sil
    (sim.modes.ENGINES)."""

    spec: Spec
    runs: tuple[tuple[Scenario, str], ...]
    modes: tuple[str, ...] = ("float",)
    batch: int = 1
    dsp: str = "model"
    gains: str = "spec"
    continuous: bool = False
    engine: str = "compiled"

    def parts_for(self, workers: int) -> int:
        """How many parts to cut each batch into for ``workers`` workers: none while there are
        as many runs as workers (a batch steps its drives together in one vectorised loop, so
        cutting it only adds per-period work), else enough to keep every worker busy."""
        n_runs = len(self.runs) * len(self.modes)
        return 1 if self.batch == 1 or n_runs >= workers else -(-workers // n_runs)

    def jobs(self, parts: int = 1) -> list[Job]:
        """Every run in every mode, each batch cut into at most ``parts`` contiguous parts
        (sil and cosim run one drive)."""
        out = []
        for mode in self.modes:
            for sc, c in self.runs:
                n = max(1, min(parts, self.batch))
                edges = [self.batch * k // n for k in range(n + 1)]
                out += [Job(sc, c, mode, b - a, a) for a, b in zip(edges, edges[1:]) if b > a]
        return out

    def with_spread(self, spreads: dict[str, float], seed: int) -> Study:
        """The study with every scenario's plant spreads set (``{"rs"|"j"|"b": half-width}``)."""
        spread_kw: dict[str, Any] = {f"{k}_spread": float(v) for k, v in spreads.items()}
        runs = tuple((dataclasses.replace(sc, spread_seed=seed, **spread_kw), c) for sc, c in self.runs)
        return dataclasses.replace(self, runs=runs)


def run_job(study: Study, job: Job, progress: bool = False, reduce=None, signals=None) -> Any:
    """The trace of one float, fixed or sil job (what a worker runs), or ``reduce(job, trace)``
    (see :func:`simulate`)."""
    tr = _trace_of(study, job, progress, signals)
    return tr if reduce is None else reduce(job, tr)


def _trace_of(study: Study, job: Job, progress: bool, signals=None) -> Trace:
    if job.mode == "float":
        gains = Gains.of(study.spec, printed=study.gains == "paper")
        return modes.run(
            study.spec,
            job.scenario,
            job.controller,
            mode="float",
            batch=job.batch,
            first=job.first,
            gains=gains,
            continuous=study.continuous,
            progress=progress,
        )
    return modes.run(
        study.spec,
        job.scenario,
        job.controller,
        mode=job.mode,
        params=accept(study.spec),
        batch=job.batch,
        first=job.first,
        engine=study.engine,
        signals=signals,
    )


def simulate(
    study: Study,
    executor,
    progress: bool = False,
    parts: int | None = None,
    reduce=None,
    signals: tuple[str, ...] | None = None,
) -> dict[tuple[str, str, str], Any]:
    """Every run of ``study``: (scenario, controller, mode) -> its trace, the parts of a batch
    put back together (:meth:`Trace.concat`).  ``executor`` (:mod:`.executors`) runs the float,
    fixed and sil jobs; the cosim jobs run in one GHDL build here.  ``parts``: cut each batch
    into that many (default :meth:`Study.parts_for` the executor's workers).

    ``reduce(job, trace) -> list`` (picklable: a module function or a partial of one), when
    given, runs where the job ran and replaces its trace, one item per drive of the part
    (per-drive metrics): the parts' lists are joined in drive order.  A worker then sends back
    its drives' figures, not their full-rate traces, so a Monte Carlo scales with workers.

    ``signals``: the signals a fixed or sil trace keeps (what ``reduce`` reads:
    :data:`DRIVE_METRIC_SIGNALS` for :func:`drive_metrics`); the compiled loop then records
    only what they need.  None: every signal."""
    jobs = study.jobs(parts or study.parts_for(executor.workers))
    ghdl = [j for j in jobs if j.mode == "cosim"]
    rest = [j for j in jobs if j.mode != "cosim"]
    pieces: dict[tuple[str, str, str], list] = {}
    runner = executor if len(rest) > 1 else SERIAL  # one job: no worker to start for it
    args = [(study, j, progress and runner.workers == 1, reduce, signals) for j in rest]
    for job, tr in zip(rest, runner.map(run_job, args, [j.describe() for j in rest])):
        pieces.setdefault(job.run, []).append(tr)
    if ghdl:
        from firmware_model.sim.cosim_ghdl import run_cosim

        for job, tr in zip(
            ghdl, run_cosim(study.spec, [(j.scenario, j.controller) for j in ghdl], accept(study.spec), study.dsp)
        ):
            pieces.setdefault(job.run, []).append(tr if reduce is None else reduce(job, tr))
    if reduce is not None:
        return {run: [item for p in ps for item in p] for run, ps in pieces.items()}
    return {run: (ps[0] if len(ps) == 1 else Trace.concat(ps)) for run, ps in pieces.items()}


#: the signals :func:`drive_metrics` reads (simulate's ``signals`` beside it)
DRIVE_METRIC_SIGNALS = METRIC_SIGNALS


def drive_metrics(families: dict[str, str], job: Job, tr: Trace) -> list[dict[str, float]]:
    """A ``reduce`` for :func:`simulate`: the paper's metrics of every drive of the part, the
    metric family of each scenario name from ``families`` (a scenario of the paper's: its name);
    it reads :data:`DRIVE_METRIC_SIGNALS` only."""
    from firmware_model.analysis.experiments import batch_metrics

    name = job.scenario.name
    return batch_metrics(families.get(name, name), tr, job.scenario)
