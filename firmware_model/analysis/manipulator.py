"""The paper's section V experiment: the manipulator along the cuboid, its metrics and figures.

:func:`run` loads and checks everything (system spec, scenario, the arm's reach of every
vertex) before it writes anything, then simulates each controller
(:func:`firmware_model.sim.manipulator.run_manipulator`) and writes into the output folder:

- ``manipulator_{controller}.npz``: the trace (the trace format's npz; no CSV: 130 signals) (per axis the float loop's signals
  ``{signal}_j{k}``, the joint and motor references and errors, the tool's reference, actual
  position and error);
- ``manipulator_{controller}_joints.png``: per joint (the paper's Figs. 12-17, one panel
  row each) the reference and actual motor position, its error, the reference and actual
  motor speed and its error;
- ``manipulator_end_effector.png``: the tool's path in 3-D against the cuboid and its
  error over time for every controller (the paper's Fig. 18);
- ``manifest.json``: the command, the system spec's and the scenario's sha256, the versions,
  the wall time and the files written;
- ``metrics.json``: ``{controller: {"end_effector": {max_error_mm, std_error_mm,
  rms_error_mm}, "joints": [six {max_position_error_deg, std_position_error_deg,
  max_velocity_error_rpm, std_velocity_error_rpm, peak_current_a}]}}`` and ``metrics.md``,
  beside the paper's 0.11 / 0.04 mm.

The joints' position and velocity are the motors' (the encoders the paper reads sit on the
motors: its Figs. 12-17 are "PMSM1..6"), in degrees and rpm; the tool's error is the distance
between the forward kinematics of the true joint angles and the path's reference, in mm.
"The standard error" is read as the standard deviation of that distance.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

from firmware_model.sim import trajectory
from firmware_model.sim.manipulator import plant_of, reference_path, run_manipulator
from firmware_model.sim.scenario import CONTROLLERS, ScenarioError
from firmware_model.sim.trace import Trace
from firmware_model.spec.system import System, load_system

#: the paper's section V results (mm): end-effector max and standard position error, and the
#: ABB IRB 1600 figures it quotes
PAPER = {"max_error_mm": 0.11, "std_error_mm": 0.04}
IRB1600 = {"max_error_mm": 0.19, "std_error_mm": 0.06}
#: per joint, the paper's max position (deg) and velocity (rpm) errors, J1..J6
PAPER_JOINTS: dict[str, list[float]] = {
    "max_position_error_deg": [0.49, 0.11, 0.16, 0.012, 0.007, 0.49],
    "max_velocity_error_rpm": [21, 11, 9, 5, 9, 19],
}


def metrics(tr: Trace, axes: int, t_from: float = 0.0) -> dict:
    """The metrics of one run from ``t_from`` (s) on."""
    m = tr.t >= t_from
    ee = tr["ee_error"][m]
    joints = []
    for k in range(1, axes + 1):
        pe, ve = tr[f"theta_err_j{k}"][m], tr[f"omega_err_j{k}"][m]
        joints.append(
            {
                "max_position_error_deg": float(np.max(np.abs(pe))),
                "std_position_error_deg": float(np.std(pe)),
                "max_velocity_error_rpm": float(np.max(np.abs(ve))),
                "std_velocity_error_rpm": float(np.std(ve)),
                "peak_current_a": float(np.max(np.abs(tr[f"i_q_j{k}"][m]))),
            }
        )
    return {
        "end_effector": {
            "max_error_mm": float(np.max(ee)),
            "std_error_mm": float(np.std(ee)),
            "rms_error_mm": float(np.sqrt(np.mean(ee**2))),
        },
        "joints": joints,
    }


def markdown(
    results: dict, system: System, sc: trajectory.CuboidScenario, duration_s: float, mode: str = "float"
) -> str:
    names = [j.name for j in system.joints]
    what = {"float": "float reference", "fixed": "bit-true firmware model", "sil": "firmware C in the loop",
            "cosim": "both FPGAs as the VHDL in GHDL"}  # fmt: skip
    lines = [
        f"# The manipulator along the cuboid ({what.get(mode, mode)})",
        "",
        f"System {system.path} ({system.axes} axes: {', '.join(names)}), scenario {sc.path}: "
        f"{'-'.join(sc.order)}, {sc.cycles} cycle(s) of {sc.cycle_s:.3f} s after a {sc.hold_s:g} s hold, "
        f"{duration_s:.3f} s simulated; payload {sc.payload_kg:g} kg; limits {sc.speed_m_s:g} m/s, "
        f"{sc.acceleration_m_s2:g} m/s^2, {sc.jerk_m_s3:g} m/s^3.",
        "",
        "## End effector (mm)",
        "",
        "| | max error | standard error (std) | rms |",
        "|---|---|---|---|",
        f"| paper (RCSMC, measured) | {PAPER['max_error_mm']} | {PAPER['std_error_mm']} | |",
        f"| ABB IRB 1600 (as the paper quotes) | {IRB1600['max_error_mm']} | {IRB1600['std_error_mm']} | |",
    ]
    for c, r in results.items():
        e = r["end_effector"]
        lines.append(f"| {c} | {e['max_error_mm']:.4f} | {e['std_error_mm']:.4f} | {e['rms_error_mm']:.4f} |")
    lines += [
        "",
        "## Joints (motor side: position deg, speed rpm; the paper's Figs. 12-17 are the PMSMs')",
        "",
        "| joint | paper max pos | paper max vel | "
        + " | ".join(f"{c} max pos / std / max vel / std / peak A" for c in results)
        + " |",
        "|---|---|---|" + "---|" * len(results),
    ]
    for k, name in enumerate(names):
        cells = []
        for r in results.values():
            j = r["joints"][k]
            cells.append(
                f"{j['max_position_error_deg']:.4g} / {j['std_position_error_deg']:.3g} / "
                f"{j['max_velocity_error_rpm']:.4g} / {j['std_velocity_error_rpm']:.3g} / {j['peak_current_a']:.3g}"
            )
        pp, pv = PAPER_JOINTS["max_position_error_deg"], PAPER_JOINTS["max_velocity_error_rpm"]
        lines.append(
            f"| J{k + 1} {name} | {pp[k] if k < 6 else ''} | {pv[k] if k < 6 else ''} | " + " | ".join(cells) + " |"
        )
    lines += [
        "",
        "The paper's arm, motors, gears, speeds and gains are not in its text (its Tables 2 and 3 are "
        "missing): the system spec names what was chosen instead, so the numbers compare orders of "
        "magnitude, not one arm with another.",
        "",
    ]
    return "\n".join(lines)


def joints_figure(tr: Trace, names: list[str], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(names)
    fig, ax = plt.subplots(n, 4, figsize=(16, 2.0 * n), sharex=True, squeeze=False)
    t = tr.t
    for k in range(n):
        j = f"j{k + 1}"
        ax[k, 0].plot(t, tr[f"theta_ref_{j}"], label="RP")
        ax[k, 0].plot(t, tr[f"theta_{j}"], "--", label="AP")
        ax[k, 0].set_ylabel(f"J{k + 1} {names[k]}\nposition (deg)")
        ax[k, 1].plot(t, tr[f"theta_err_{j}"], color="C3")
        ax[k, 1].set_ylabel("position error (deg)")
        ax[k, 2].plot(t, tr[f"omega_ref_{j}"], label="RV")
        ax[k, 2].plot(t, tr[f"omega_{j}"], "--", label="AV")
        ax[k, 2].set_ylabel("speed (rpm)")
        ax[k, 3].plot(t, tr[f"omega_err_{j}"], color="C3")
        ax[k, 3].set_ylabel("speed error (rpm)")
    ax[0, 0].legend(loc="best", fontsize=8)
    ax[0, 2].legend(loc="best", fontsize=8)
    for a in ax[-1]:
        a.set_xlabel("t (s)")
    fig.suptitle(f"{tr.meta.get('controller')}: each joint's motor, reference and actual (Figs. 12-17)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def end_effector_figure(traces: dict[str, Trace], sc: trajectory.CuboidScenario, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(12, 5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    edges = {tuple(sorted((a, b))) for a in sc.vertices for b in sc.vertices if a != b}
    for a, b in edges:  # the cuboid: vertices one coordinate apart
        pa, pb = sc.vertices[a] * 1e3, sc.vertices[b] * 1e3
        if int(np.sum(np.abs(pa - pb) > 1e-6)) == 1:
            ax3.plot(*zip(pa, pb), color="0.7", lw=1)
    for name, p in sc.vertices.items():
        ax3.text(*(p * 1e3), name)
    first = next(iter(traces.values()))
    ax3.plot(first["ee_ref_x"], first["ee_ref_y"], first["ee_ref_z"], color="k", lw=1, label="reference")
    for c, tr in traces.items():
        ax3.plot(tr["ee_x"], tr["ee_y"], tr["ee_z"], "--", lw=1, label=c)
    ax3.set_xlabel("x (mm)")
    ax3.set_ylabel("y (mm)")
    ax3.set_zlabel("z (mm)")
    ax3.legend(loc="upper left", fontsize=8)
    ax3.set_title("end effector along the cuboid")
    ax = fig.add_subplot(1, 2, 2)
    for c, tr in traces.items():
        ax.plot(tr.t, tr["ee_error"], lw=1, label=c)
    ax.axhline(PAPER["max_error_mm"], color="k", ls=":", lw=1, label="paper max 0.11 mm")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("tracking error (mm)")
    ax.set_title("end-effector error (Fig. 18)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def prepare(spec: str | Path | None, scenario: str, cycles: int | None = None):
    """The system, scenario (``cycles`` overriding its own), its plant and a check of every
    vertex -- all that can refuse the inputs, before anything is written."""
    import dataclasses

    system = load_system(spec)
    sc = trajectory.load(scenario)
    if cycles is not None:
        sc = dataclasses.replace(sc, cycles=cycles)
    plant = plant_of(system, sc)
    return system, sc, plant


def run(
    spec: str | Path | None,
    scenario: str,
    controllers: list[str] | tuple[str, ...] | None,
    out: Path,
    cycles: int | None = None,
    duration_s: float | None = None,
    progress: bool = False,
    log=print,
    argv: list[str] | None = None,
    modes: list[str] | tuple[str, ...] = ("float",),
    engine: str = "compiled",
    dsp: str = "model",
) -> dict:
    """The experiment for ``controllers`` (None: the scenario's) in ``modes`` (float, and the
    bit-true modes of sim.arm_loop, run by ``engine``; cosim's DSP ``dsp``): traces, figures, metrics.json, metrics.md
    and manifest.json in ``out`` -- with several modes one folder per mode and ``modes.md`` /
    ``modes.json`` side by side (see the module doc).  Returns the metrics ({mode: {controller:
    ...}} with several modes, {controller: ...} with one)."""
    from firmware_model.build.axes import system_build
    from firmware_model.sim.arm_loop import ARM_MODES, run_arm

    t_start = time.perf_counter()
    system, sc, plant = prepare(spec, scenario, cycles)
    for m in modes:
        if m != "float" and m not in ARM_MODES:
            raise ValueError(f"mode {m!r}: the manipulator runs float, {', '.join(ARM_MODES)}")
    if set(modes) - {"float"}:
        system_build(system)  # refused before anything is written
    controllers = list(controllers) if controllers is not None else [sc.controller]
    for c in controllers:
        if c not in CONTROLLERS:
            raise ValueError(f"unknown controller {c!r}")
    dur = sc.duration_s if duration_s is None else min(duration_s, sc.duration_s)
    r = system.drive["rates"]
    if int(round(dur * r["position_loop_hz"])) < 1:
        raise ScenarioError(sc.path, "--duration", f"{dur:g} s is shorter than one position-loop period")
    path = reference_path(system, sc, plant, dur)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    outputs: list[str] = []
    by_mode: dict[str, dict] = {}
    traces_by_mode: dict[str, dict[str, Trace]] = {}

    def wrote(path: Path) -> None:
        outputs.append(str(path))
        log(f"wrote {path}")

    for m in modes:
        d = out if len(modes) == 1 else out / m
        d.mkdir(parents=True, exist_ok=True)
        traces, results = {}, {}
        for c in controllers:
            if m == "float":
                tr = run_manipulator(system, sc, c, dur, plant, path, progress=progress)
            else:
                tr = run_arm(system, sc, c, m, dur, plant, path, engine=engine, dsp=dsp)
            traces[c] = tr
            results[c] = metrics(tr, system.axes)
            e = results[c]["end_effector"]
            log(
                f"{m} {c}: end effector max {e['max_error_mm']:.4f} mm, std {e['std_error_mm']:.4f} mm "
                f"(paper 0.11 / 0.04); {tr.meta['duration_s']:.3f} s simulated in {tr.meta['wall_s']:.2f} s"
            )
            wrote(tr.save(d / f"{sc.name}_{c}.npz"))
            wrote(joints_figure(tr, [j.name for j in system.joints], d / f"{sc.name}_{c}_joints.png"))
        wrote(end_effector_figure(traces, sc, d / f"{sc.name}_end_effector.png"))
        (d / "metrics.json").write_text(json.dumps(results, indent=2) + "\n")
        wrote(d / "metrics.json")
        (d / "metrics.md").write_text(markdown(results, system, sc, dur, m))
        wrote(d / "metrics.md")
        by_mode[m], traces_by_mode[m] = results, traces
    if len(modes) > 1:
        table = modes_table(by_mode, traces_by_mode, system)
        if {"fixed", "sil"} <= set(modes) and engine == "compiled":
            # the traces agree at the record rate; this compares every PWM period, chunk by chunk
            steps = {c: lockstep_difference(system, sc, c, ("fixed", "sil"), dur, plant=plant, path=path)
                     for c in controllers}  # fmt: skip
            table["fixed_equals_sil_every_period"] = {c: st["first_difference"] is None for c, st in steps.items()}
            table["lockstep_sil"] = {
                c: {k: st[k] for k in ("periods", "of", "first_difference", "wall_s")} for c, st in steps.items()
            }
            for c, st in steps.items():
                log(f"fixed == sil {c}, every period: {'equal' if st['first_difference'] is None else 'DIFFER'} "
                    f"over {st['periods']} of {st['of']} periods ({st['wall_s']:.1f} s)")  # fmt: skip
        (out / "modes.json").write_text(json.dumps(table, indent=2) + "\n")
        wrote(out / "modes.json")
        (out / "modes.md").write_text(modes_markdown(table, system, sc, dur))
        wrote(out / "modes.md")
    manifest = {
        "command": argv if argv is not None else sys.argv,
        "system": {"path": system.path, "sha256": hashlib.sha256(Path(system.path).read_bytes()).hexdigest()},
        "scenario": {"path": sc.path, "sha256": hashlib.sha256(Path(sc.path).read_bytes()).hexdigest()},
        "study": {
            "kind": "manipulator",
            "modes": list(modes),
            "engine": engine,
            "dsp": dsp,
            "controllers": list(controllers),
            "cycles": sc.cycles,
            "duration_s": dur,
        },
        "versions": _versions(),
        "wall_s": round(time.perf_counter() - t_start, 3),
        "outputs": outputs,
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return by_mode if len(modes) > 1 else by_mode[modes[0]]


#: the codes two bit-true modes must agree on, every recorded period: every integer per axis
def _code_names(tr: Trace) -> list[str]:
    return [k for k, u in tr.units.items() if u == "code"]


def first_difference(a: Trace, b: Trace) -> dict | None:
    """The first recorded period at which two bit-true traces differ in a code, as
    {period, t_s, axis, signal, values}; None when every code of every axis is equal."""
    names = _code_names(a)
    if names != _code_names(b) or len(a.t) != len(b.t):
        return {"period": None, "signal": "the traces record different signals or lengths"}
    div = a.meta.get("record_div", 1)
    best = None
    for name in names:
        x, y = a[name], b[name]
        bad = np.flatnonzero(x != y)
        if bad.size and (best is None or bad[0] < best[0]):
            best = (int(bad[0]), name)
    if best is None:
        return None
    i, name = best
    base, _, axis = name.rpartition("_j")
    return {"period": i * div, "t_s": float(a.t[i]), "axis": int(axis), "signal": base,
            "values": [int(a[name][i]), int(b[name][i])]}  # fmt: skip


#: the signals whose span per axis tells a lock-step compare how far each axis moved: the
#: DSP's position reference and the FPGA's measured position (codes of 2^-17 turn: counts)
MOTION = ("dsp.theta_ref", "fpga.position")
#: PWM periods per chunk of a lock-step compare (both modes' buffers ~22 MB for six axes)
LOCKSTEP_CHUNK = 4000


def _chunk_difference(n0: int, a: dict, b: dict, records: list, t_pwm: float) -> dict | None:
    """The first difference of two chunks of compiled_chunks' records: the earliest period,
    then (as :func:`first_difference`) the earliest signal, then the lowest axis; codes first."""
    from firmware_model.sim.arm_loop import PLANT_RECORDS

    groups = [("REC", [n for n, _ in records]), *PLANT_RECORDS.items()]
    best = None
    for key, names in groups:
        x, y = a[key], b[key]
        x, y = (x, y) if x.ndim == 3 else (x[:, :, None], y[:, :, None])
        ne = x != y  # (m, axes, signals)
        per = np.flatnonzero(ne.any(axis=(1, 2)))
        if per.size and (best is None or per[0] < best[0]):
            p = int(per[0])
            col = int(np.flatnonzero(ne[p].any(axis=0))[0])
            ax = int(np.flatnonzero(ne[p, :, col])[0])
            cast = int if x.dtype.kind in "iub" else float
            best = (p, {"period": n0 + p, "t_s": (n0 + p) * t_pwm, "axis": ax + 1, "signal": names[col],
                        "values": [cast(x[p, ax, col]), cast(y[p, ax, col])]})  # fmt: skip
    return None if best is None else best[1]


def lockstep_difference(
    system: System,
    sc: trajectory.CuboidScenario,
    controller: str,
    modes: tuple[str, str] = ("fixed", "sil"),
    duration_s: float | None = None,
    chunk: int = LOCKSTEP_CHUNK,
    plant=None,
    path=None,
) -> dict:
    """Two bit-true modes (sim.arm_loop's compiled engine: fixed, sil) run side by side chunk by
    chunk and compared every PWM period: every code of every axis, the plant's state, the
    FPGA's active iq_ref and the inverter's voltages, with ``==``; only the first difference
    and each axis's span of :data:`MOTION` are kept, so a whole cycle fits in memory.  Stops at
    the chunk of the first difference.  Returns {periods (compared), of (the run's),
    first_difference (as first_difference's, None when equal), moved {signal: per axis span,
    counts}, wall_s, chunk, buffer_bytes}."""
    from firmware_model.sim.arm_loop import arm_chunks

    plant = plant or plant_of(system, sc)
    path = path or reference_path(system, sc, plant, sc.duration_s if duration_s is None else duration_s)
    t0 = time.perf_counter()
    (run, rec_a, ch_a), (_, rec_b, ch_b) = (
        arm_chunks(system, sc, controller, m, duration_s, chunk, plant, path) for m in modes
    )
    out: dict = {"modes": list(modes), "controller": controller, "periods": 0, "of": run.n_steps,
                 "first_difference": None, "moved": {}, "chunk": chunk, "buffer_bytes": 0}  # fmt: skip
    if rec_a != rec_b:
        out["first_difference"] = {"period": None, "signal": "the modes record different signals"}
        return out
    cols = [k for k, (n, _) in enumerate(rec_a) if n in MOTION]
    lo = hi = None
    t_pwm = 1.0 / run.rates["pwm_hz"]
    for (n0, a), (m0, b) in zip(ch_a, ch_b):
        assert n0 == m0, (n0, m0)
        m = len(a["REC"])
        w = a["REC"][:, :, cols]
        lo = w.min(axis=0) if lo is None else np.minimum(lo, w.min(axis=0))
        hi = w.max(axis=0) if hi is None else np.maximum(hi, w.max(axis=0))
        out["buffer_bytes"] = max(out["buffer_bytes"], 2 * sum(x.nbytes for x in a.values()))
        d = _chunk_difference(n0, a, b, rec_a, t_pwm)
        out["periods"] = n0 + m if d is None else d["period"]
        if d is not None:
            out["first_difference"] = d
            break
    if lo is not None and hi is not None:
        out["moved"] = {rec_a[c][0]: (hi[:, j] - lo[:, j]).tolist() for j, c in enumerate(cols)}
    out["wall_s"] = time.perf_counter() - t0
    return out


def modes_table(by_mode: dict[str, dict], traces: dict[str, dict[str, Trace]], system: System) -> dict:
    """modes.json: per mode and controller the metrics; per bit-true mode how far it is from
    float (the end-effector error's and each joint's motor angle's largest difference, over the
    recorded samples); with fixed and sil (cosim) both, whether they agree in every code."""
    table: dict = {"metrics": by_mode, "vs_float": {}, "fixed_equals_sil": None, "fixed_equals_cosim": None}
    if "float" in traces:
        for m, trs in traces.items():
            if m == "float":
                continue
            table["vs_float"][m] = {}
            for c, tr in trs.items():
                fl = traces["float"][c]
                table["vs_float"][m][c] = {
                    "ee_error_max_diff_mm": float(np.max(np.abs(tr["ee_error"] - fl["ee_error"]))),
                    "theta_max_diff_deg": [
                        float(np.max(np.abs(tr[f"theta_j{k}"] - fl[f"theta_j{k}"]))) for k in range(1, system.axes + 1)
                    ],
                }
    for m in ("sil", "cosim"):  # every bit-true mode against the model, code for code
        if "fixed" in traces and m in traces:
            diff = {c: first_difference(traces["fixed"][c], traces[m][c]) for c in traces["fixed"]}
            table[f"fixed_equals_{m}"] = {c: d is None for c, d in diff.items()}
            table["first_difference" if m == "sil" else f"first_difference_{m}"] = diff
    return table


def modes_markdown(table: dict, system: System, sc: trajectory.CuboidScenario, duration_s: float) -> str:
    ms = table["metrics"]
    ctrls = list(next(iter(ms.values())))
    lines = [
        "# The manipulator along the cuboid in every mode",
        "",
        f"System {system.path} ({system.axes} axes), scenario {sc.path}, {duration_s:.3f} s simulated. "
        "fixed: the six-axis firmware model and one current-loop model per FPGA "
        f"({', '.join('/'.join(system.joints[a].name for a in f) for f in system.fpgas)}); "
        "sil: the firmware C for six axes and the same FPGA models; cosim: the FPGAs as the VHDL in GHDL.",
        "",
        "## End effector (mm): max / std / rms",
        "",
        "| controller | " + " | ".join(ms) + " |",
        "|---|" + "---|" * len(ms),
    ]
    for c in ctrls:
        cells = [f"{r[c]['end_effector']['max_error_mm']:.4f} / {r[c]['end_effector']['std_error_mm']:.4f} / "
                 f"{r[c]['end_effector']['rms_error_mm']:.4f}" for r in ms.values()]  # fmt: skip
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    lines += ["", "## Joints: max position error (deg, motor side)", "",
              "| controller | joint | " + " | ".join(ms) + " |", "|---|---|" + "---|" * len(ms)]  # fmt: skip
    for c in ctrls:
        for k, j in enumerate(system.joints):
            cells = [f"{r[c]['joints'][k]['max_position_error_deg']:.4g}" for r in ms.values()]
            lines.append(f"| {c} | J{k + 1} {j.name} | " + " | ".join(cells) + " |")
    if table["vs_float"]:
        lines += ["", "## Against the float reference (largest difference over the recorded samples)", "",
                  "| mode | controller | end-effector error (mm) | motor angles J1..J6 (deg) |", "|---|---|---|---|"]  # fmt: skip
        for m, rs in table["vs_float"].items():
            for c, d in rs.items():
                lines.append(f"| {m} | {c} | {d['ee_error_max_diff_mm']:.4g} | "
                             + ", ".join(f"{x:.3g}" for x in d["theta_max_diff_deg"]) + " |")  # fmt: skip
    if "fixed_equals_sil_every_period" in table:
        lines += ["", "## fixed == sil, every PWM period (run again side by side, compared chunk by chunk)", ""]
        for c, st in table["lockstep_sil"].items():
            d = st["first_difference"]
            lines.append(f"- {c}: " + (f"equal over all {st['periods']} periods" if d is None else
                                         f"DIFFER first at period {d['period']}, axis {d.get('axis')}, "
                                         f"{d['signal']}: {d.get('values')}"))  # fmt: skip
    for m in ("sil", "cosim"):
        if table[f"fixed_equals_{m}"] is None:
            continue
        firsts = table["first_difference" if m == "sil" else f"first_difference_{m}"]
        lines += ["", f"## fixed == {m} (every code of every axis, every recorded period)", ""]
        for c, same in table[f"fixed_equals_{m}"].items():
            d = firsts[c]
            lines.append(f"- {c}: " + ("equal" if same else f"DIFFER first at period {d['period']}, axis {d['axis']}, "
                                         f"{d['signal']}: {d['values'][0]} (fixed) vs {d['values'][1]} ({m})"))  # fmt: skip
    lines.append("")
    return "\n".join(lines)


def _versions() -> dict:
    import platform
    from importlib import metadata

    from firmware_model import __version__

    out = {"hilkit": __version__, "python": platform.python_version()}
    for dist in ("numpy", "numba", "pin", "matplotlib"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return out
