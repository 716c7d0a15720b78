"""The ESO's input in the float reference on the paper's load and noise experiments
(docs/paper_gains.md section 8): the uniform reading's gains, the observer at w0 (lambda1 =
w0^2, lambda2 = 2 w0) fed iq_ref, aligned or measured, beside the PI; with `hilkit check`'s
margins and gain tolerance of each linearised loop.

    python bench/bench_eso_input.py [--w0 5000 [2000 ...]]
"""

from __future__ import annotations

import argparse
import dataclasses

from firmware_model.analysis import check, experiments
from firmware_model.control import reference as cf
from firmware_model.sim import float_loop, scenario
from firmware_model.spec import schema
from firmware_model.spec.schema import ESO_INPUTS


def row(spec, gn, controller: str) -> dict:
    out = {}
    for name in ("load", "noise"):
        sc = scenario.load(name)
        m = experiments.metrics(name, float_loop.run_float(spec, sc, controller, gains=gn), sc)
        if name == "load":
            out["drop_rpm"] = m["max_drop_rpm"]
            out["restab_ms"] = (m["restabilized_at_s"] - float(sc.load.t[0])) * 1e3
        else:
            out["noise_rms_rpm"] = m["rms_error_rpm"]
    rep = check.velocity_loops(spec, gn, only=controller if controller != "pi" else "pi")[0]
    out.update(gm=rep.gain_margin, pm=rep.phase_margin_deg, j_min=rep.j_min)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--w0", type=float, nargs="+", default=[5000.0])
    a = ap.parse_args()
    spec = schema.load(schema.uniform_spec_path())  # the uniform reading (section 8 varies its ESO)
    base = cf.Gains.of(spec)
    print(
        "| ESO | linearised loop (hilkit check) | J tolerance | load drop rpm | re-stab. after load ms | noise RMS rpm |"
    )
    print("|---|---|---|---|---|---|")
    rows = [(f"w0 = {w0:g}, {name}", "rcsmc", dataclasses.replace(base, lambda1=w0**2, lambda2=2 * w0, eso_input=k))
            for w0 in a.w0 for k, name in enumerate(ESO_INPUTS)]  # fmt: skip
    rows.append(("PI (uniform), for reference", "pi", base))
    for label, ctl, gn in rows:
        r = row(spec, gn, ctl)
        print(f"| {label} | GM x{r['gm']:.3g}, PM {r['pm']:.0f} deg | x{r['j_min']:.2f} | {r['drop_rpm']:.1f} | "
              f"{r['restab_ms']:.1f} | {r['noise_rms_rpm']:.1f} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
