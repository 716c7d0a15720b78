"""``hilkit tune``: the three velocity controllers tuned alike -- one optimiser, one objective,
one evaluation budget and one set of constraints -- over a seeded set of perturbed drives, and
scored on drives the optimiser never saw.

Optimiser: optuna's TPE sampler (seeded).  Chosen over scipy.optimize because a trial budget
is exact for any number of gains (differential evolution's is a multiple of its population,
which depends on the dimension), it takes mixed continuous and categorical gains (the RCSMC's
ESO input), and a seeded study is reproducible.  The first trial is the spec's own gains, so
a tuned set is never worse than the spec's on the training drives.

Objective (lower is better): the mean over the training drives of the mean of the paper's
seven metrics, each divided by the paper's PI figure (:data:`NORM`): step overshoot and
settling time, load drop, the time from the load step until re-stabilised, fluctuation, noise
max and std error.  A metric that never settles (re-stabilisation, fluctuation) counts
:data:`NEVER` (ten times the PI figure).

Constraints (from :mod:`firmware_model.analysis.check`'s sampled linear cascade): gain margin
>= 2 and phase margin >= 40 deg; no sustained oscillation with the plant's J x 0.5 and x 2
(the loop stable at both, the controller unchanged); every coefficient inside its fixed-point
format (the tuned spec builds the firmware).  A candidate that violates one is never
simulated and never reported as best.

Drives: ``drives`` plants per set, each drive's Rs, J, B drawn with ``spreads`` (as ``hilkit
sim --spread``), every experiment run with ``loads`` load-torque factors (log-uniform in
[1/load, load]) and the noise drawn per drive; the held-out set is drawn with another seed
(its plants are checked disjoint from the training ones).

The gains searched: RCSMC c0, alpha, c1, the observer bandwidth w0 (lambda1 = w0^2, lambda2 =
2 w0) and its input (dsp.eso_input); CSMC c2, c3; PI c4, c5.  The moving-average length is
not searched: one [dsp] key serves the RCSMC and the CSMC, so tuning it for one would retune
the other.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.analysis import check
from firmware_model.analysis.experiments import PAPER, PAPER_LOAD_T_S, wilson
from firmware_model.build import accept
from firmware_model.control.reference import Gains
from firmware_model.inputs import InputError
from firmware_model.sim import scenario as scen
from firmware_model.sim.scenario import CONTROLLERS
from firmware_model.spec.schema import ESO_INPUTS, Spec, SpecError

from .study import DRIVE_METRIC_SIGNALS, Study, drive_metrics, simulate

#: the paper's seven metrics by experiment (the ranked ones)
METRICS = {s: tuple(PAPER[s]["pi"]) for s in ("step", "load", "noise")}
#: when load.toml's load step hits (s)
T_LOAD = float(scen.load("load").load.t[0])
#: each metric's scale in the objective: the paper's PI figure (restabilized_at_s: its time
#: after the paper's load step)
NORM = {
    **{m: float(v) for s in METRICS for m, v in PAPER[s]["pi"].items()},
    "restabilized_at_s": PAPER["load"]["pi"]["restabilized_at_s"] - PAPER_LOAD_T_S,
}
#: a metric that never settles counts this many times its scale
NEVER = 10.0
GAIN_MARGIN_MIN, PHASE_MARGIN_MIN_DEG, J_LOW, J_HIGH = 2.0, 40.0, 0.5, 2.0
#: an infeasible candidate's objective (the sampler learns to avoid the region)
INFEASIBLE = 1e3

#: the searched gains per controller: (name, low, high, "log" | "lin") or (name, choices)
SPACES: dict[str, tuple[tuple, ...]] = {
    "rcsmc": (
        ("c0", 1e2, 1e4, "log"),
        ("alpha", 0.3, 0.9, "lin"),
        ("c1", 1e4, 2e6, "log"),
        ("w0", 2e2, 1e4, "log"),
        ("eso_input", ESO_INPUTS),
    ),
    "csmc": (("c2", 2e2, 1e4, "log"), ("c3", 1e4, 2e6, "log")),
    "pi": (("c4", 2e2, 1e4, "log"), ("c5", 1e4, 5e6, "log")),
}


@dataclasses.dataclass(frozen=True)
class PlantSet:
    """``drives`` perturbed plants (``spreads`` on rs, j, b; ``seed``) and ``loads`` load
    factors drawn log-uniform in [1/load_factor, load_factor]."""

    drives: int
    spreads: dict[str, float]
    loads: int
    load_factor: float
    seed: int

    def load_scales(self) -> np.ndarray:
        u = np.random.default_rng([self.seed, 0x10AD]).uniform(-1.0, 1.0, self.loads)
        return np.exp(u * math.log(self.load_factor))

    def scenarios(self) -> list[tuple[str, scen.Scenario]]:
        """(experiment, scenario) of every run: step and noise once, load once per factor."""
        kw: dict[str, Any] = {f"{k}_spread": float(v) for k, v in self.spreads.items()}
        out = []
        for s in ("step", "load", "noise"):
            sc = dataclasses.replace(scen.load(s), spread_seed=self.seed, noise_seed=self.seed * 7919 + 17, **kw)
            if s != "load":
                out.append((s, sc))
                continue
            for f in self.load_scales():
                load = dataclasses.replace(sc.load, v=sc.load.v * f)
                out.append((s, dataclasses.replace(sc, name=f"load@{f:.4g}", load=load)))
        return out

    def plants(self) -> np.ndarray:
        """(drives, 3) of the drives' rs, j, b scales."""
        kw: dict[str, Any] = {f"{k}_spread": float(v) for k, v in self.spreads.items()}
        p = dataclasses.replace(scen.load("step"), spread_seed=self.seed, **kw).plant_scales(self.drives)
        return np.stack([p["rs"], p["j"], p["b"]], axis=1)

    def describe(self) -> dict:
        return {
            "drives": self.drives,
            "spreads": self.spreads,
            "load_scales": self.load_scales().tolist(),
            "seed": self.seed,
            "plants_rs_j_b": self.plants().tolist(),
        }


def disjoint(a: PlantSet, b: PlantSet) -> bool:
    """No drive (rs, j, b) and no load factor of ``a`` is one of ``b``'s."""
    pa, pb = a.plants(), b.plants()
    same = (pa[:, None, :] == pb[None, :, :]).all(axis=2).any()
    return not same and not np.isin(a.load_scales(), b.load_scales()).any()


# --- candidates --------------------------------------------------------------------------


def with_gains(spec: Spec, point: dict[str, Any]) -> Spec:
    """``spec`` with the gains of ``point`` (SPACES names; w0 -> lambda1, lambda2)."""
    gains, dsp = dict(spec["gains"]), dict(spec["dsp"])
    for k, v in point.items():
        if k == "w0":
            gains["lambda1"], gains["lambda2"] = float(v) ** 2, 2.0 * float(v)
        elif k == "eso_input":
            dsp["eso_input"] = v
        else:
            gains[k] = float(v)
    return dataclasses.replace(spec, values={**spec.values, "gains": gains, "dsp": dsp})


def spec_point(spec: Spec, controller: str) -> dict[str, Any]:
    """The spec's own values of ``controller``'s searched gains (clipped into their ranges)."""
    g, out = spec["gains"], {}
    for d in SPACES[controller]:
        if len(d) == 2:
            out[d[0]] = spec["dsp"]["eso_input"]
            continue
        name, lo, hi, _ = d
        v = math.sqrt(g["lambda1"]) if name == "w0" else g[name]
        out[name] = min(max(float(v), lo), hi)
    return out


def constraints(spec: Spec, controller: str) -> dict[str, Any]:
    """The constraint figures of ``spec``'s ``controller`` and whether each holds."""
    try:
        accept(spec)
    except SpecError as e:
        return {"feasible": False, "violated": [f"format: {e}"]}
    rep = check.velocity_loops(spec, Gains.of(spec), only=controller)[0]
    out: dict[str, Any] = {
        "gain_margin": rep.gain_margin,
        "phase_margin_deg": rep.phase_margin_deg,
        "j_min": rep.j_min,
        "j2_stable": rep.j2_stable,
    }
    bad = []
    if not rep.stable or not rep.gain_margin >= GAIN_MARGIN_MIN:
        bad.append(f"gain margin x{rep.gain_margin:.3g} < {GAIN_MARGIN_MIN:g}")
    if not rep.phase_margin_deg >= PHASE_MARGIN_MIN_DEG:
        bad.append(f"phase margin {rep.phase_margin_deg:.3g} deg < {PHASE_MARGIN_MIN_DEG:g}")
    if not rep.j_min <= J_LOW:
        bad.append(f"oscillates at J x{J_LOW:g} (stable down to x{rep.j_min:.3g})")
    if not rep.j2_stable:
        bad.append(f"oscillates at J x{J_HIGH:g}")
    out["feasible"], out["violated"] = not bad, bad
    return out


# --- evaluation ----------------------------------------------------------------------------


def evaluate(spec: Spec, controller: str, plants: PlantSet, executor) -> dict[str, np.ndarray]:
    """metric -> values over the set's drives (load metrics: drives x load factors, flat),
    from one float study through the run layer's ``executor``."""
    runs = plants.scenarios()
    study = Study(spec=spec, runs=tuple((sc, controller) for _, sc in runs), batch=plants.drives)
    families = {sc.name: family for family, sc in runs}
    per = simulate(study, executor, reduce=partial(drive_metrics, families), signals=DRIVE_METRIC_SIGNALS)
    vals: dict[str, list[float]] = {m: [] for ms in METRICS.values() for m in ms}
    for family, sc in runs:
        for ms in per[(sc.name, controller, "float")]:
            for m in METRICS[family]:
                vals[m].append(ms[m])
    return {m: np.array(v, dtype=np.float64) for m, v in vals.items()}


def normalised(m: str, v: np.ndarray) -> np.ndarray:
    x = v - T_LOAD if m == "restabilized_at_s" else v
    return np.where(np.isfinite(x), np.abs(x) / NORM[m], NEVER)


def objective(vals: dict[str, np.ndarray]) -> float:
    """The mean of the seven normalised metrics, each averaged over the drives."""
    return float(np.mean([np.mean(normalised(m, v)) for m, v in vals.items()]))


def summary(vals: dict[str, np.ndarray]) -> dict[str, dict]:
    out = {}
    for m, v in vals.items():
        fin = v[np.isfinite(v)]
        out[m] = {
            "mean": float(np.mean(fin)) if fin.size else None,
            "std": float(np.std(fin)) if fin.size else None,
            "min": float(np.min(fin)) if fin.size else None,
            "max": float(np.max(fin)) if fin.size else None,
            "never": int(v.size - fin.size),
        }
    return out


# --- the study ------------------------------------------------------------------------------


def tune_controller(
    spec: Spec, controller: str, budget: int, train: PlantSet, seed: int, executor, log=print
) -> dict[str, Any]:
    """``budget`` trials of one controller; its best feasible gains and the trial history."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="minimize", sampler=optuna.samplers.TPESampler(seed=seed))
    study.enqueue_trial(spec_point(spec, controller))
    history: list[dict] = []

    def run(trial) -> float:
        point: dict[str, Any] = {}
        for d in SPACES[controller]:
            if len(d) == 2:
                point[d[0]] = trial.suggest_categorical(d[0], list(d[1]))
            else:
                name, lo, hi, scale = d
                # four significant digits: the gains reported are the ones evaluated
                point[name] = float(f"{trial.suggest_float(name, lo, hi, log=scale == 'log'):.4g}")
        cand = with_gains(spec, point)
        cons = constraints(cand, controller)
        value = INFEASIBLE
        if cons["feasible"]:
            value = objective(evaluate(cand, controller, train, executor))
        history.append({"trial": trial.number, "point": point, "objective": value, **_jsonable(cons)})
        return value

    study.optimize(run, n_trials=budget)
    feasible = [h for h in history if h["feasible"]]
    best = min(feasible, key=lambda h: (h["objective"], h["trial"])) if feasible else None
    log(
        f"{controller}: {budget} trials, {len(feasible)} feasible"
        + (f", best objective {best['objective']:.4g} (trial {best['trial']})" if best else ", none feasible")
    )
    return {"best": best, "trials": history}


def ranking(held: dict[str, dict[str, np.ndarray]]) -> dict[str, dict]:
    """Per metric: the fraction of held-out drives in which RCSMC < CSMC < PI holds, with its
    95 % Wilson interval (a metric that never settles ranks last)."""
    out = {}
    for m in held["rcsmc"]:
        v = {c: np.where(np.isfinite(held[c][m]), held[c][m], np.inf) for c in CONTROLLERS}
        holds = (v["rcsmc"] < v["csmc"]) & (v["csmc"] < v["pi"])
        out[m] = {"fraction": float(np.mean(holds)), "ci95": wilson(int(holds.sum()), holds.size), "n": int(holds.size)}
    return out


def tune(
    spec: Spec,
    controllers: list[str],
    budget: int,
    train: PlantSet,
    held_out: PlantSet,
    seed: int,
    executor,
    out_dir: Path,
    log=print,
) -> dict[str, Any]:
    """Tune each of ``controllers`` alike; write DIR/tuned.toml (the spec with the best gains),
    DIR/tune.json and DIR/tune.md.  Returns tune.json's content."""
    if not disjoint(train, held_out):
        raise InputError("--seed", "", "the held-out drives must differ from the training drives")
    out_dir.mkdir(parents=True, exist_ok=True)
    tuned, doc = spec, {}
    nominal = PlantSet(1, {}, 1, 1.0, train.seed)
    held_vals: dict[str, dict[str, np.ndarray]] = {}
    for c in controllers:
        res = tune_controller(spec, c, budget, train, seed, executor, log)
        best = res["best"]
        first = res["trials"][0]  # the spec's own gains: what tuning is measured against
        entry: dict[str, Any] = {
            "trials": res["trials"],
            "feasible_trials": sum(h["feasible"] for h in res["trials"]),
            "objective_spec": first["objective"] if first["feasible"] else None,
        }
        if best is None:
            entry["best"] = None
            doc[c] = entry
            continue
        cand = with_gains(spec, best["point"])
        tuned = with_gains(tuned, best["point"])
        held_vals[c] = evaluate(cand, c, held_out, executor)
        nom = evaluate(cand, c, nominal, executor)
        entry["best"] = {
            **best,
            "objective_train": best["objective"],
            "objective_held_out": objective(held_vals[c]),
            "nominal": {m: (float(v[0]) if np.isfinite(v[0]) else None) for m, v in nom.items()},
            "held_out": summary(held_vals[c]),
        }
        doc[c] = entry
    report = {
        "optimiser": "optuna TPESampler",
        "budget": budget,
        "seed": seed,
        "objective": {"norm": NORM, "never": NEVER},
        "constraints": {
            "gain_margin_min": GAIN_MARGIN_MIN,
            "phase_margin_min_deg": PHASE_MARGIN_MIN_DEG,
            "j_scales_without_oscillation": [J_LOW, J_HIGH],
        },
        "train": train.describe(),
        "held_out": held_out.describe(),
        "controllers": doc,
    }
    if all(c in held_vals for c in CONTROLLERS):
        report["ranking_held_out"] = ranking(held_vals)
    text = tuned_spec_text(Path(spec.path).read_text(), tuned)
    (out_dir / "tuned.toml").write_text(text)
    (out_dir / "tune.json").write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    (out_dir / "tune.md").write_text(markdown(report))
    log(f"wrote {out_dir / 'tuned.toml'}, {out_dir / 'tune.json'}, {out_dir / 'tune.md'}")
    return report


def _jsonable(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


def tuned_spec_text(text: str, tuned: Spec) -> str:
    """The spec file ``text`` with its [gains] and [dsp] values replaced by ``tuned``'s (the
    rest, comments and formats, as written)."""
    out, section = [], ""
    for line in text.splitlines(keepends=True):
        head = re.match(r"\s*\[([^\]]+)\]", line)
        if head:
            section = head.group(1).strip()
        kv = re.match(r"(\s*)([A-Za-z_0-9]+)(\s*=\s*)([^#\n]*?)(\s*(#.*)?)$", line.rstrip("\n"))
        if kv and section in ("gains", "dsp") and kv.group(2) in tuned[section]:
            v = tuned[section][kv.group(2)]
            val = json.dumps(v) if isinstance(v, str) else repr(v)
            if val != kv.group(4).strip():
                was = (kv.group(6) or "#")[1:].strip()
                note = f"  # hilkit tune (was {kv.group(4).strip()})" + (f"; {was}" if was else "")
                line = f"{kv.group(1)}{kv.group(2)}{kv.group(3)}{val}{note}\n"
        out.append(line)
    return "".join(out)


def markdown(r: dict) -> str:
    ms = [m for s in METRICS for m in METRICS[s]]
    lines = [
        "# Velocity controllers tuned alike",
        "",
        f"Optimiser {r['optimiser']} (seed {r['seed']}), {r['budget']} trials per controller, the first the "
        "spec's own gains.  Objective: the mean over the training drives of the paper's seven metrics, "
        "each divided by the paper's PI figure (re-stabilisation: its time after the load step); a "
        f"metric that never settles counts {NEVER:g}.  Constraints: gain margin >= {GAIN_MARGIN_MIN:g}, "
        f"phase margin >= {PHASE_MARGIN_MIN_DEG:g} deg, stable at J x{J_LOW:g} and x{J_HIGH:g}, every "
        "coefficient inside its format.",
        "",
        f"Training: {r['train']['drives']} drives (spreads {r['train']['spreads']}, seed {r['train']['seed']}), "
        f"load factors {', '.join(f'{x:.3g}' for x in r['train']['load_scales'])}; held out: "
        f"{r['held_out']['drives']} other drives (seed {r['held_out']['seed']}), load factors "
        f"{', '.join(f'{x:.3g}' for x in r['held_out']['load_scales'])}.",
        "",
        "| controller | gains | feasible trials | objective train: spec's gains -> tuned | objective held out |",
        "|---|---|---|---|---|",
    ]
    for c, e in r["controllers"].items():
        b = e["best"]
        if b is None:
            lines.append(f"| {c} | none feasible | 0 | | |")
            continue
        spec_obj = "infeasible" if e["objective_spec"] is None else f"{e['objective_spec']:.4g}"
        g = ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in b["point"].items())
        lines.append(
            f"| {c} | {g} | {e['feasible_trials']} | {spec_obj} -> {b['objective_train']:.4g} "
            f"| {b['objective_held_out']:.4g} |"
        )
    lines += ["", "| metric | controller | nominal | held out: mean ± std [min, max] |", "|---|---|---|---|"]
    for m in ms:
        for c, e in r["controllers"].items():
            b = e["best"]
            if b is None:
                continue
            h = b["held_out"][m]
            nom = b["nominal"][m]
            cell = (
                "never" if h["mean"] is None else f"{h['mean']:.4g} ± {h['std']:.3g} [{h['min']:.4g}, {h['max']:.4g}]"
            )
            never = f", never in {h['never']}" if h["never"] else ""
            lines.append(f"| {m} | {c} | {'never' if nom is None else f'{nom:.4g}'} | {cell}{never} |")
    if "ranking_held_out" in r:
        lines += ["", "RCSMC < CSMC < PI over the held-out drives (95 % Wilson interval):", ""]
        for m, x in r["ranking_held_out"].items():
            lines.append(
                f"- {m}: {x['fraction'] * 100:.0f} % [{x['ci95'][0] * 100:.0f}, {x['ci95'][1] * 100:.0f}] of {x['n']}"
            )
    return "\n".join(lines) + "\n"
