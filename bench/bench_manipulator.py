"""The manipulator: six drives coupled through the arm, on one core, in float and bit-true.

Prints, in one run:

- the compile cost of the coupled loop: with a fresh numba cache (a subprocess: the float
  kernel for six axes, paid once, then cached on disk) and with the kernel cached (a second
  subprocess: the coupling around it, compiled in every process -- numba's disk cache would
  not see a change of the kernel it calls);
- the inverse kinematics of one cuboid cycle at the position-loop rate (done once per
  ``hilkit sim manipulator``, shared by the controllers);
- one cuboid cycle per controller: simulated seconds per wall second (target >= 5), float and,
  side by side, the bit-true modes of the firmware (fixed: the six-axis model; sil: the
  six-axis firmware C; compiled engine, its kernel built beforehand; target >= 1);
- the arm's dynamics per plant step: pinocchio's M^-1 and C v + g (refreshed every
  position period) in microseconds per PWM period, and their share of the loop; ABA and
  RNEA per call for reference.

    python bench/bench_manipulator.py [--cycles N] [--repeats N]

The machine is shared: read the ratios within one run.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from firmware_model.sim import arm_loop
from firmware_model.sim import manipulator as mp
from firmware_model.sim import trajectory as tj
from firmware_model.spec.system import load_system

COLD = """
import time
t0 = time.perf_counter()
from firmware_model.spec.system import load_system
from firmware_model.sim import manipulator as mp, trajectory as tj
s = load_system(); sc = tj.load("manipulator"); pl = mp.plant_of(s, sc)
path = mp.reference_path(s, sc, pl, 0.002)
t1 = time.perf_counter()
mp.run_manipulator(s, sc, "rcsmc", 0.002, pl, path)
print(time.perf_counter() - t1)
"""


def per_call_us(fn, n=20000) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cycles", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        cold = float(
            subprocess.run([sys.executable, "-c", COLD], env=env, capture_output=True, text=True, check=True).stdout
        )
        warm = float(
            subprocess.run([sys.executable, "-c", COLD], env=env, capture_output=True, text=True, check=True).stdout
        )
    print(f"compile: {cold:.1f} s with a fresh numba cache (once), {warm:.1f} s with the kernel cached (every process)")

    system = load_system()
    sc = tj.load("manipulator")
    if args.cycles != 1:
        import dataclasses

        sc = dataclasses.replace(sc, cycles=args.cycles)
    plant = mp.plant_of(system, sc)
    mp.run_manipulator(system, sc, "rcsmc", 0.002, plant, mp.reference_path(system, sc, plant, 0.002))  # compile

    dur = sc.duration_s
    t0 = time.perf_counter()
    path = mp.reference_path(system, sc, plant, dur)
    t_ik = time.perf_counter() - t0
    print(
        f"IK of {sc.cycles} cycle(s): {len(path.t)} samples in {t_ik:.2f} s ({t_ik / len(path.t) * 1e6:.0f} us per sample)"
    )

    r = system.drive["rates"]
    pos_div = r["pwm_hz"] // r["position_loop_hz"]
    walls = {}
    for c in ("rcsmc", "csmc", "pi"):
        best = np.inf
        for _ in range(args.repeats):
            tr = mp.run_manipulator(system, sc, c, dur, plant, path)
            best = min(best, tr.meta["wall_s"])
        walls[c] = best
        print(
            f"{c}: {dur:.3f} s simulated (a {sc.cycle_s:.2f} s cycle + {sc.hold_s:g} s hold) in {best:.2f} s wall: "
            f"{dur / best:.1f}x real time (target 5x); {best / tr.meta['periods'] * 1e6:.2f} us per PWM period "
            "of six drives"
        )

    for mode in arm_loop.ARM_MODES:
        arm_loop.run_arm(system, sc, "rcsmc", mode, 0.002, plant, path)  # its kernel and C built
        for c in ("rcsmc", "csmc", "pi"):
            best = min(
                arm_loop.run_arm(system, sc, c, mode, dur, plant, path).meta["wall_s"] for _ in range(args.repeats)
            )
            print(
                f"{mode} {c}: {dur:.3f} s simulated in {best:.2f} s wall: {dur / best:.1f}x real time "
                f"(float {dur / walls[c]:.1f}x; target 1x)"
            )

    dyn = mp.arm_dynamics(plant.coupled)
    q = np.deg2rad(np.array([tr[f"q_j{k}"][-1] for k in range(1, 7)])) + plant.arm.offset
    v = np.full(6, 0.3)
    minv, h = np.zeros((6, 6)), np.zeros(6)
    us_dyn = per_call_us(lambda: dyn(q, v, minv, h))
    import pinocchio as pin

    m, d = plant.coupled.model, plant.coupled.data
    us_aba = per_call_us(lambda: pin.aba(m, d, q, v, h))
    us_rnea = per_call_us(lambda: pin.rnea(m, d, q, v, h))
    per_period = us_dyn / pos_div
    loop_us = min(walls.values()) / tr.meta["periods"] * 1e6
    print(
        f"arm dynamics: M^-1 + C v + g {us_dyn:.2f} us per position period = {per_period:.2f} us per PWM period, "
        f"{100 * per_period / loop_us:.0f} % of the loop ({loop_us:.2f} us per period); "
        f"for reference ABA {us_aba:.2f} us, RNEA {us_rnea:.2f} us per call"
    )


if __name__ == "__main__":
    main()
