"""A study's results folder: its traces, metrics and figures, and ``manifest.json``.

:func:`run_study` simulates a study on an executor (:mod:`.study`, :mod:`.executors`) and
writes what its kind asks for:

- ``paper`` (the paper's three experiments, one drive): per mode ``metrics.json``,
  ``metrics.md``, figures and traces (:func:`~firmware_model.analysis.experiments.run_paper`),
  with several modes one folder per mode and ``modes.md`` / ``modes.json`` side by side;
- ``paper`` over a batch of drawn plants: per mode ``montecarlo.json`` / ``montecarlo.md``;
- a scenario: per mode and controller the trace (``{scenario}_{controller}[_{mode}].npz`` and
  ``.csv``), the figure of one drive, a position scenario's tracking metrics, a batch's
  per-drive metrics of the paper's scenarios.

``manifest.json`` records what made the folder: the command line, the spec (path, spec and
build sha256), the versions, the executor, every job and the wall time.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from functools import partial
from pathlib import Path
from typing import Any

from firmware_model import __version__
from firmware_model.analysis import experiments
from firmware_model.build import accept, build_hash
from firmware_model.run.study import DRIVE_METRIC_SIGNALS, Study, drive_metrics, simulate

__all__ = ["MANIFEST", "run_study"]

MANIFEST = "manifest.json"


def run_study(
    study: Study,
    out: Path,
    executor,
    paper: bool = False,
    spreads: dict | None = None,
    seed: int = 1,
    argv: list[str] | None = None,
    progress: bool = False,
    log=print,
) -> dict:
    """Simulate ``study`` on ``executor`` and write its results under ``out`` (see the module
    doc); ``paper``: the study is the paper's experiments (``spreads``/``seed``: the plant
    draw of a Monte Carlo batch).  Returns the manifest."""
    out = Path(out)
    t0 = time.perf_counter()
    montecarlo = paper and study.batch > 1
    # a Monte Carlo keeps its drives' metrics, computed where each part ran
    if montecarlo:  # (recording only the signals the metrics read)
        traces = simulate(study, executor, progress, reduce=partial(drive_metrics, {}), signals=DRIVE_METRIC_SIGNALS)
    else:
        traces = simulate(study, executor, progress)
    outputs = []

    def wrote(line: str) -> None:
        outputs.append(line.removeprefix("wrote "))
        log(line)

    modes, results = study.modes, {}
    for mode in modes:
        d = out if len(modes) == 1 else out / mode
        run = (lambda m: lambda sc, c: traces[(sc.name, c, m)])(mode)
        if montecarlo:
            experiments.monte_carlo(run, d, study.batch, spreads or {}, seed, log=log)
            wrote(f"wrote {d}/montecarlo.json, {d}/montecarlo.md")
        elif paper:
            about = experiments.describe(study.spec, study.gains, study.continuous, mode)
            results[mode] = experiments.run_paper(run, d, about=about, log=log)
            wrote(f"wrote {d}/metrics.json, {d}/metrics.md, figures and traces")
        else:
            _write_scenarios(study, traces, mode, out, wrote, log)
    if len(results) > 1:
        wrote(f"wrote {experiments.write_modes_table(results, out)}")
    manifest = _manifest(study, executor, paper, spreads, seed, argv, time.perf_counter() - t0, outputs)
    out.mkdir(parents=True, exist_ok=True)
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def _write_scenarios(study: Study, traces: dict, mode: str, out: Path, wrote, log) -> None:
    out.mkdir(parents=True, exist_ok=True)
    float_only = study.modes == ("float",)
    scenarios = list({id(sc): sc for sc, _c in study.runs}.values())
    for sc in scenarios:
        ctrls = [c for s, c in study.runs if s is sc]
        runs = {c: traces[(sc.name, c, mode)] for c in ctrls}
        suffix = "" if float_only else f"_{mode}"
        name = sc.name + suffix
        experiments.write_scenario(out, sc, runs, suffix, log=wrote)
        if study.batch > 1 and sc.name in experiments.PAPER:
            per = {c: experiments.batch_metrics(sc.name, tr, sc) for c, tr in runs.items()}
            path = out / f"{name}_batch_metrics.json"
            path.write_text(
                json.dumps(
                    {
                        "plant_scales": runs[ctrls[0]].meta.get("plant_scales"),
                        "metrics": {c: [experiments.strict_metrics(d) for d in ds] for c, ds in per.items()},
                    },
                    indent=2,
                )
                + "\n"
            )
            wrote(f"wrote {path}")
        if study.batch == 1 and sc.kind == "position":
            tm = {c: experiments.tracking_metrics(tr, sc) for c, tr in runs.items()}
            for c, m in tm.items():
                log(f"{c}: " + ", ".join(f"{k}={v:.4g}" for k, v in m.items()))
            path = out / f"{name}_tracking.json"
            path.write_text(json.dumps(tm, indent=2) + "\n")
            wrote(f"wrote {path}")


def _manifest(study: Study, executor, paper, spreads, seed, argv, wall_s: float, outputs: list[str]) -> dict:
    import numpy

    params = accept(study.spec)
    doc: dict[str, Any] = {
        "command": argv if argv is not None else sys.argv,
        "spec": {"path": str(study.spec.path), "spec_sha256": params.spec_hash, "build_sha256": build_hash(params)},
        "study": {
            "kind": ("montecarlo" if study.batch > 1 else "paper") if paper else "scenario",
            "modes": list(study.modes),
            "runs": [[sc.name, c] for sc, c in study.runs],
            "batch": study.batch,
            "dsp": study.dsp,
            "engine": study.engine,
            "gains": study.gains,
            "continuous": study.continuous,
        },
        "executor": {"name": executor.name, "workers": executor.workers},
        "jobs": [j.describe() for j in study.jobs(study.parts_for(executor.workers))],
        "versions": {
            "hilkit": __version__,
            "python": platform.python_version(),
            "numpy": numpy.__version__,
            **_optional_versions(),
        },
        "wall_s": round(wall_s, 3),
        "outputs": outputs,
    }
    if paper and study.batch > 1:
        doc["study"].update(spreads=spreads or {}, seed=seed)
    return doc


def _optional_versions() -> dict:
    from importlib import metadata

    out = {}
    for dist in ("numba", "matplotlib", "cocotb", "dask", "distributed"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return out
