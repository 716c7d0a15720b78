"""Design checks of a spec's gains at its loop rates (``hilkit check``).

Each loop is linearised and discretised as it runs (docs/algorithms.md):
the current PI against the R-L plant held by the PWM (exact ZOH) with one
period of computation delay; the velocity controllers against an ideal
current loop (w[k+1] = w[k] + Ts g iq[k]) with one velocity period of
delay; the position PI against an ideal velocity loop.  Reported: the
closed-loop poles (max |z|), the gain margin (the factor on the loop gain
that reaches |z| = 1) and the phase margin; the ESO poles continuous and
discretised (forward Euler); the sampled limit cycle of the terminal term;
the finite-time bound of eq. (40).  Warnings say, with numbers, what is
unstable or suspicious.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .control_float import Gains
from .spec import Spec


@dataclass
class LoopReport:
    name: str
    rate_hz: float
    poles: np.ndarray
    gain_margin: float  # factor on the loop gain; < 1 means unstable as designed
    phase_margin_deg: float
    notes: list[str] = field(default_factory=list)

    @property
    def max_abs_pole(self) -> float:
        return float(np.max(np.abs(self.poles)))

    @property
    def stable(self) -> bool:
        return self.max_abs_pole < 1.0


def _closed_loop(num_l, den_l, k=1.0):
    """Poles of 1 + k L(z) = 0 with L = num/den (coefficients, highest first)."""
    n = np.polymul([1.0], num_l) * k
    d = np.asarray(den_l, dtype=np.float64)
    size = max(len(n), len(d))
    char = np.pad(d, (size - len(d), 0)) + np.pad(n, (size - len(n), 0))
    return np.roots(char)


def _margins(num_l, den_l, ts):
    """Gain margin (bisection on k) and phase margin of L(z) at its crossover."""
    def unstable(k):
        return np.max(np.abs(_closed_loop(num_l, den_l, k))) >= 1.0

    if unstable(1.0):
        lo, hi = 0.0, 1.0
    else:
        lo, hi = 1.0, 2.0
        while not unstable(hi) and hi < 1e9:
            lo, hi = hi, hi * 2
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if not unstable(mid) else (lo, mid)
    gm = lo
    w = np.linspace(1e-3, np.pi / ts, 200_000)
    z = np.exp(1j * w * ts)
    L = np.polyval(num_l, z) / np.polyval(den_l, z)
    idx = np.flatnonzero(np.diff(np.sign(np.abs(L) - 1.0)) != 0)
    pm = float("nan") if len(idx) == 0 else float(180.0 + np.degrees(np.angle(L[idx[0]])))
    return gm, pm


def current_loop(spec: Spec, gn: Gains) -> LoopReport:
    m = spec["motor"]
    ts = 1.0 / spec["rates"]["current_loop_hz"]
    L, R = m["lq_h"], m["rs_ohm"]
    a = np.exp(-R * ts / L)
    b = (1 - a) / R
    # C(z) = kp + ki Ts z/(z-1) = ((kp + ki Ts) z - kp) / (z - 1); plant b/(z - a); delay 1/z
    num = np.polymul([gn.current_kp + gn.current_ki * ts, -gn.current_kp], [b])
    den = np.polymul(np.polymul([1.0, -1.0], [1.0, -a]), [1.0, 0.0])
    gm, pm = _margins(num, den, ts)
    rep = LoopReport("current PI (q axis)", 1 / ts, _closed_loop(num, den), gm, pm)
    rep.notes.append(f"kp*Ts/L = {gn.current_kp * ts / L:.4g} (a deadbeat current loop has ~1); "
                     f"bandwidth kp/L = {gn.current_kp / L:.4g} rad/s vs Nyquist {np.pi / ts:.4g} rad/s")
    return rep


def _velocity_linear(name, kp_acc, ki_acc, ts, g):
    """Linear velocity loop: C(z) = (kp + ki Ts z/(z-1)) / g, plant g Ts/(z-1), delay 1/z."""
    if ki_acc:
        num = np.array([kp_acc + ki_acc * ts, -kp_acc]) * ts
        den = np.polymul(np.polymul([1.0, -1.0], [1.0, -1.0]), [1.0, 0.0])
    else:
        num = np.array([kp_acc * ts])
        den = np.polymul([1.0, -1.0], [1.0, 0.0])
    gm, pm = _margins(num, den, ts)
    return LoopReport(name, 1 / ts, _closed_loop(num, den), gm, pm)


def velocity_loops(spec: Spec, gn: Gains) -> list[LoopReport]:
    ts = 1.0 / spec["rates"]["velocity_loop_hz"]
    pi = _velocity_linear("velocity PI (eq. 49)", gn.c4, gn.c5, ts, gn.g)
    pi.notes.append(f"c4*Ts = {gn.c4 * ts:.4g}: with one period of delay the proportional loop needs "
                    "c4*Ts < 1 (and ~0.2 for a well-damped response)")
    cs = _velocity_linear("CSMC linear part c2*e (eq. 48)", gn.c2, 0.0, ts, gn.g)
    cs.notes.append(f"c2*Ts = {gn.c2 * ts:.4g}; the switching integral c3*sgn is a relay on top")
    return [pi, cs]


def position_loop(spec: Spec, gn: Gains) -> LoopReport:
    ts = 1.0 / spec["rates"]["position_loop_hz"]
    num = np.array([gn.position_kp + gn.position_ki * ts, -gn.position_kp]) * ts
    den = np.polymul(np.polymul([1.0, -1.0], [1.0, -1.0]), [1.0, 0.0])
    gm, pm = _margins(num, den, ts)
    return LoopReport("position PI", 1 / ts, _closed_loop(num, den), gm, pm)


def eso(spec: Spec, gn: Gains) -> dict:
    ts = 1.0 / spec["rates"]["velocity_loop_hz"]
    cont = np.roots([1.0, gn.lambda2, gn.lambda1])
    A = np.array([[1 - gn.lambda2 * ts, ts], [-gn.lambda1 * ts, 1.0]])
    disc = np.linalg.eigvals(A)
    w0 = np.sqrt(gn.lambda1)
    return {"continuous": cont, "discrete": disc, "omega0_from_lambda1": w0,
            "bandwidth_form_lambda2": 2 * w0, "slowest_rad_s": float(np.min(np.abs(cont.real))),
            "ts": ts}


def terminal_limit_cycle(spec: Spec, gn: Gains) -> float:
    """|e| of the sampled limit cycle of e <- e - Ts c0 sgn(e)|e|^alpha (rad/s)."""
    ts = 1.0 / spec["rates"]["velocity_loop_hz"]
    return (ts * gn.c0 / 2) ** (1 / (1 - gn.alpha))


def finite_time_bound(gn: Gains, e0_rad_s: float, sigma0: float, k_eh: float = 0.0) -> dict:
    """Eq. (40): t_s = t_r + |e(t_r)|^(1-alpha) / (c0 (1-alpha)), with the
    reaching time of eq. (39) bounded by t_r <= |sigma(0)| / (c1 - k_eh)."""
    t_r = abs(sigma0) / (gn.c1 - k_eh) if gn.c1 > k_eh else float("inf")
    t_slide = abs(e0_rad_s) ** (1 - gn.alpha) / (gn.c0 * (1 - gn.alpha))
    return {"t_r": t_r, "t_slide": t_slide, "t_s": t_r + t_slide}


def report(spec: Spec, gains: Gains | None = None, step_rpm: float = 1000.0) -> tuple[str, list[str]]:
    """The check as text, and the list of warnings."""
    gn = gains or Gains.of(spec)
    out, warn = [f"hilkit check: {spec.path}", ""], []

    def loop(rep: LoopReport):
        out.append(f"{rep.name} at {rep.rate_hz:g} Hz: max |z| = {rep.max_abs_pole:.4g} "
                   f"({'stable' if rep.stable else 'UNSTABLE'}), gain margin x{rep.gain_margin:.4g}, "
                   f"phase margin {rep.phase_margin_deg:.1f} deg")
        for n in rep.notes:
            out.append(f"    {n}")
        if not rep.stable:
            warn.append(f"{rep.name} is unstable at {rep.rate_hz:g} Hz: max |z| = {rep.max_abs_pole:.4g}; "
                        f"its loop gain would have to shrink by x{1 / max(rep.gain_margin, 1e-300):.4g}")
        elif rep.gain_margin < 2.0:
            warn.append(f"{rep.name}: gain margin only x{rep.gain_margin:.3g}")

    loop(current_loop(spec, gn))
    for rep in velocity_loops(spec, gn):
        loop(rep)
    loop(position_loop(spec, gn))

    e = eso(spec, gn)
    out += ["", f"ESO (eq. 15) lambda1 = {gn.lambda1:g}, lambda2 = {gn.lambda2:g}:",
            "    continuous poles: " + ", ".join(f"{p.real:.4g}{p.imag:+.4g}j" for p in e["continuous"]) + " rad/s",
            f"    forward Euler at Ts = {e['ts']:g} s: |z| = " + ", ".join(f"{abs(z):.6g}" for z in e["discrete"])]
    if np.max(np.abs(e["discrete"])) >= 1:
        warn.append("ESO discretised by forward Euler is unstable at the velocity-loop rate")
    vel_bw = min(gn.c4, gn.c2)
    if e["slowest_rad_s"] < 0.1 * vel_bw:
        warn.append(f"ESO: slowest pole {e['slowest_rad_s']:.4g} rad/s is far slower than the velocity loop it "
                    f"serves (~{vel_bw:.4g} rad/s): z2 takes ~{3 / e['slowest_rad_s']:.3g} s to track a load step. "
                    f"In bandwidth form lambda1 = w0^2 gives w0 = {e['omega0_from_lambda1']:.4g} rad/s and "
                    f"lambda2 = 2 w0 = {e['bandwidth_form_lambda2']:.4g}: lambda2 = {gn.lambda2:g} may be a typo")

    lc = terminal_limit_cycle(spec, gn)
    out += ["", f"TCSMC terminal term c0 sgn(e)|e|^alpha sampled at {1 / e['ts']:g} Hz: limit cycle "
            f"|e| ~ (Ts c0 / 2)^(1/(1-alpha)) = {lc:.4g} rad/s = {lc * 60 / (2 * np.pi):.4g} rpm"]
    if lc * 60 / (2 * np.pi) > 1.0:
        warn.append(f"TCSMC: the sampled terminal term chatters with |e| ~ {lc * 60 / (2 * np.pi):.3g} rpm "
                    "(a faster loop, a linear zone near e = 0, or a smaller c0 is needed)")
    e0 = step_rpm * 2 * np.pi / 60
    ft = finite_time_bound(gn, e0, gn.c0 * e0 ** gn.alpha)
    out += [f"Finite-time bound eq. (40) for a {step_rpm:g} rpm error (sigma(0) = c0 |e0|^alpha, ideal ESO): "
            f"t_r <= {ft['t_r']:.4g} s, sliding {ft['t_slide']:.4g} s, t_s <= {ft['t_s']:.4g} s"]
    out += ["", f"{len(warn)} warning(s)"] + [f"WARNING: {w}" for w in warn]
    return "\n".join(out), warn
