"""Design checks of a spec's gains at its loop rates (``hilkit check``).

Each loop is linearised and discretised as it runs (docs/algorithms.md):

- the current PI against the q-axis R-L plant held by the PWM (exact ZOH)
  with one period of computation delay;
- the velocity controllers in the sampled cascade as the simulator runs
  them: the closed current loop above (two current periods per velocity
  period, with the back-EMF coupling), the speed measured as the encoder
  difference over one velocity period, one velocity period of computation
  delay.  PI (eq. 49) as it is; CSMC (eq. 48) by its linear part c2*e (the
  switching integral is a relay on top); RCSMC (eq. 33) with its terminal
  term replaced by the equivalent gain c0*|e0|^(alpha-1) at |e0| = 1 rad/s
  (= c0) and the ESO feed-forward in the loop.  When the current loop is
  itself unstable the velocity loops are analysed against an ideal current
  loop (iq = iq_ref held), so their own numbers still show;
- the position PI against an ideal velocity loop.

Reported: the closed-loop poles (max |z|), the gain margin (the factor on
the controller gain that reaches |z| = 1) and the phase margin with its
crossover; the ESO poles continuous and discretised (forward Euler); the
sampled limit cycle of the terminal term; the finite-time bound of
eq. (40).  When the spec carries the source's printed gains
(``[gains.paper]``) the same numbers are printed for them beside the
spec's.  Warnings say, with numbers, what is unstable or suspicious in the
spec's gains.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware_model.control.reference import Gains
from firmware_model.spec.schema import ESO_INPUTS, Spec


@dataclass
class LoopReport:
    name: str
    rate_hz: float
    poles: np.ndarray
    gain_margin: float  # factor on the loop gain; < 1 means unstable as designed
    phase_margin_deg: float
    notes: list[str] = field(default_factory=list)
    crossover_rad_s: float = float("nan")
    j_min: float = float("nan")  # gain tolerance: the smallest J factor still stable (j_tolerance)
    j2_stable: bool = True  # still stable with twice the spec's J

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
    if len(idx) == 0:
        return gm, float("nan"), float("nan")
    pm = float((180.0 + np.degrees(np.angle(L[idx[0]])) + 180.0) % 360.0 - 180.0)
    return gm, pm, float(w[idx[0]])


def current_loop(spec: Spec, gn: Gains) -> LoopReport:
    m = spec["motor"]
    ts = 1.0 / spec["rates"]["current_loop_hz"]
    L, R = m["lq_h"], m["rs_ohm"]
    a = np.exp(-R * ts / L)
    b = (1 - a) / R
    # C(z) = kp + ki Ts z/(z-1) = ((kp + ki Ts) z - kp) / (z - 1); plant b/(z - a); delay 1/z
    num = np.polymul([gn.current_kp + gn.current_ki * ts, -gn.current_kp], [b])
    den = np.polymul(np.polymul([1.0, -1.0], [1.0, -a]), [1.0, 0.0])
    gm, pm, wc = _margins(num, den, ts)
    rep = LoopReport("current PI (q axis)", 1 / ts, _closed_loop(num, den), gm, pm, crossover_rad_s=wc)
    rep.notes.append(
        f"kp*Ts/L = {gn.current_kp * ts / L:.4g} (a deadbeat current loop has ~1); "
        f"bandwidth kp/L = {gn.current_kp / L:.4g} rad/s vs Nyquist {np.pi / ts:.4g} rad/s"
    )
    return rep


# --- the sampled cascade (state space) ----------------------------------------------


def _expm(m: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of the Taylor series (small, well-scaled
    matrices: the plant over one PWM period)."""
    nrm = float(np.linalg.norm(m, 1))
    sq = max(0, int(np.ceil(np.log2(nrm))) + 1) if nrm > 0.5 else 0
    a = m / 2.0**sq
    out, term = np.eye(len(m)), np.eye(len(m))
    for k in range(1, 30):
        term = term @ a / k
        out = out + term
    for _ in range(sq):
        out = out @ out
    return out


def _zoh(a: np.ndarray, b: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = a.shape[0], b.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = a, b
    e = _expm(aug * h)
    return e[:n, :n], e[:n, n:]


def _mech(spec: Spec, j_scale: float = 1.0):
    """(Rs, Lq, Kt, J, B) of the plant, its inertia ``j_scale`` times the spec's (the
    controllers keep the spec's: a plant that is not the one they were tuned for)."""
    m = spec["motor"]
    kt = m["pole_pairs"] * m["psi_f_wb"]
    return m["rs_ohm"], m["lq_h"], kt, j_scale * m["j_kgm2"], m["b_nms_per_rad"]


def current_closed(spec: Spec, gn: Gains, j_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, int]:
    """The current loop over one current period: states [iq, w, theta, s, v_pending]
    (v_pending: the voltage computed last period, applied in this one), input iq_ref.
    Returns (A, B, index of theta)."""
    rs, lq, kt, j, b = _mech(spec, j_scale)
    ts = 1.0 / spec["rates"]["current_loop_hz"]
    ap = np.array([[-rs / lq, -kt / lq, 0.0], [kt / j, -b / j, 0.0], [0.0, 1.0, 0.0]])
    ad, bd = _zoh(ap, np.array([[1.0 / lq], [0.0], [0.0]]), ts)
    kp, kits = gn.current_kp, gn.current_ki * ts
    a, bv = np.zeros((5, 5)), np.zeros((5, 1))
    a[:3, :3], a[:3, 4:5] = ad, bd
    a[3, 0], a[3, 3], bv[3] = -kits, 1.0, kits  # s += ki Ts (iq_ref - iq)
    a[4, 0], a[4, 3], bv[4] = -(kp + kits), 1.0, kp + kits  # v = kp e + s (after the increment)
    return a, bv, 2


def _ideal_current(spec: Spec, j_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, int]:
    """iq = iq_ref, held over one current period: states [w, theta]."""
    _rs, _lq, kt, j, b = _mech(spec, j_scale)
    ts = 1.0 / spec["rates"]["current_loop_hz"]
    a, bb = _zoh(np.array([[-b / j, 0.0], [1.0, 0.0]]), np.array([[kt / j], [0.0]]), ts)
    return a, bb, 1


def _lift(a, b, th, n):
    """``n`` periods with the input held; theta replaced by its increment d over them (it
    feeds nothing back).  Returns (A, B, Cd, Dd) on the other states."""
    al, bl = np.eye(len(a)), np.zeros_like(b)
    for _ in range(n):
        al, bl = a @ al, a @ bl + b
    keep = [i for i in range(len(a)) if i != th]
    cd = (al - np.eye(len(a)))[th : th + 1, :]
    return al[np.ix_(keep, keep)], bl[keep], cd[:, keep], bl[th : th + 1]


def _velocity_open(lifted, g, ts, kp, ki, eso=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Open loop at the velocity rate from the applied iq_ref v to the controller output u
    (before the one-period delay).  States [plant..., w_meas, (s1), (z1, z2, y)]; w_meas is
    the encoder difference over the last period; u = (kp e + s1 + ki Ts e - z2) / g with
    e = -w_meas (reference 0).  ``eso`` = (lambda1, lambda2, eso_input, a): the ESO driven
    with u (eso_input 0), with y, u one period late through the first-order lag a (1), or
    with the measured current (2): the plant's iq at the velocity instant -- the lifted
    current loop's first state, sampled with the encoder angle that closes w_meas's period --
    or, against an ideal current loop (states [w] only), the v applied over the last period
    (one more state, v_prev)."""
    a4, b4, cd, dd = lifted
    nz = a4.shape[0]
    prev = bool(eso) and eso[2] == 2 and nz == 1  # the ideal loop's measured current: v_prev
    n = nz + 1 + (1 if ki else 0) + (3 if eso else 0) + (1 if prev else 0)
    a, bm, c = np.zeros((n, n)), np.zeros((n, 1)), np.zeros((1, n))
    a[:nz, :nz], bm[:nz] = a4, b4
    iw = nz
    a[iw, :nz], bm[iw] = cd[0] / ts, dd[0] / ts
    e = np.zeros(n)
    e[iw] = -1.0
    c[0, :] = (kp + ki * ts) * e / g
    k = nz + 1
    if ki:
        a[k, :] += ki * ts * e
        a[k, k] += 1.0
        c[0, k] += 1.0 / g
        k += 1
    if eso:
        l1, l2, which, lag = eso
        iz1, iz2, iy = k, k + 1, k + 2
        c[0, iz2] -= 1.0 / g
        u = c[0, :].copy()
        # the aligned input: y[k+1] = y[k] + a (u[k] - y[k])
        a[iy, :] += lag * u
        a[iy, iy] += 1.0 - lag
        if which == 2 and prev:
            bm[k + 3] = 1.0  # v_prev[k+1] = v[k]
            x = np.eye(n)[k + 3]
        elif which == 2:
            x = np.eye(n)[0]  # iq, the current loop's first state
        else:
            x = np.eye(n)[iy] if which == 1 else u
        # eq. (15), forward Euler, with this step's output u or with y (docs/algorithms.md)
        a[iz1, :] += ts * (-l2 * e + g * x)
        a[iz1, iz1] += 1.0 - ts * l2
        a[iz1, iz2] += ts
        a[iz2, :] += -ts * l1 * e
        a[iz2, iz1] += -ts * l1
        a[iz2, iz2] += 1.0
    return a, bm, c


def _close(a, b, c, k=1.0):
    """Close v = z^-1 (k u): the pending output is one more state."""
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n], m[:n, n:], m[n, :n] = a, b, k * c
    return m


def _ss_margins(a, b, c, ts):
    """(closed-loop poles, gain margin, phase margin [deg], crossover [rad/s])."""

    def rho(k):
        return float(np.max(np.abs(np.linalg.eigvals(_close(a, b, c, k)))))

    if rho(1.0) >= 1.0:
        lo, hi = 0.0, 1.0
    else:
        lo, hi = 1.0, 2.0
        while rho(hi) < 1.0 and hi < 1e9:
            lo, hi = hi, hi * 2
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if rho(mid) < 1.0 else (lo, mid)
    w = np.geomspace(1.0, np.pi / ts, 6000)
    eye = np.eye(a.shape[0])
    z = np.exp(1j * w * ts)
    loop = np.array([-(c @ np.linalg.solve(zk * eye - a, b))[0, 0] / zk for zk in z])
    idx = np.flatnonzero(np.diff(np.sign(np.abs(loop) - 1.0)) != 0)
    if len(idx) == 0:
        pm, wc = float("nan"), float("nan")
    else:
        pm = float((180.0 + np.degrees(np.angle(loop[idx[0]])) + 180.0) % 360.0 - 180.0)
        wc = float(w[idx[0]])
    return np.linalg.eigvals(_close(a, b, c)), lo, pm, wc


def _lifted(spec: Spec, gn: Gains, ideal: bool, j_scale: float = 1.0):
    per = spec["rates"]["current_loop_hz"] // spec["rates"]["velocity_loop_hz"]
    return _lift(*(_ideal_current(spec, j_scale) if ideal else current_closed(spec, gn, j_scale)), per)


def _stable_at(spec: Spec, gn: Gains, ideal: bool, term, j_scale: float) -> bool:
    ts = 1.0 / spec["rates"]["velocity_loop_hz"]
    _name, kp, ki, eso, _note = term
    a, b, c = _velocity_open(_lifted(spec, gn, ideal, j_scale), gn.g, ts, kp, ki, eso)
    return float(np.max(np.abs(np.linalg.eigvals(_close(a, b, c))))) < 1.0


def j_tolerance(spec: Spec, gn: Gains, ideal: bool, term) -> float:
    """The smallest plant inertia, as a factor on the spec's J, at which the sampled loop of
    ``term`` (:func:`velocity_terms`) is still stable with the controller unchanged (below it:
    a sustained oscillation).  The loop gain grows as 1/J; NaN if it is unstable at the spec's
    J, 0.01 if stable down to it."""
    if not _stable_at(spec, gn, ideal, term, 1.0):
        return float("nan")
    lo, hi = 0.01, 1.0
    if _stable_at(spec, gn, ideal, term, lo):
        return lo
    for _ in range(30):
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if _stable_at(spec, gn, ideal, term, mid) else (mid, hi)
    return hi


def eso_loop(gn: Gains, ts: float, eso_input: int | None = None) -> tuple:
    """The ESO as :func:`_velocity_open` takes it: (lambda1, lambda2, eso_input, lag a)."""
    k = gn.eso_input if eso_input is None else eso_input
    return (gn.lambda1, gn.lambda2, k, 1.0 - math.exp(-gn.current_bw_rad_s * ts))


#: the velocity controllers' loops, in :func:`velocity_terms`' order
VELOCITY_LOOPS = ("pi", "csmc", "rcsmc")


def velocity_terms(gn: Gains, ts: float) -> list[tuple]:
    """(name, kp, ki, eso, note) of the PI, the CSMC's linear part and the linearised RCSMC."""
    return [
        (
            "velocity PI (eq. 49)",
            gn.c4,
            gn.c5,
            None,
            (
                f"c4*Ts = {gn.c4 * ts:.4g}: with one period of delay the proportional loop needs c4*Ts < 1 "
                f"(and ~0.2 for a well-damped response); integral corner c5/c4 = {gn.c5 / gn.c4:.4g} rad/s"
            ),
        ),
        (
            "CSMC linear part c2*e (eq. 48)",
            gn.c2,
            0.0,
            None,
            (
                f"c2*Ts = {gn.c2 * ts:.4g}; the switching integral c3*sgn is a relay on top: "
                f"{gn.c3 * ts / gn.g:.3g} A per period, {gn.c3 / gn.g:.4g} A/s"
            ),
        ),
        (
            "RCSMC linearised (eq. 33, ESO in the loop)",
            gn.c0,
            0.0,
            eso_loop(gn, ts),
            (
                f"terminal term at its equivalent gain c0*|e0|^(alpha-1) = c0 = {gn.c0:.4g} 1/s at |e0| = 1 rad/s; "
                f"switching integral c1: {gn.c1 * ts / gn.g:.3g} A per period"
            ),
        ),
    ]


def velocity_loops(spec: Spec, gn: Gains, only: str | None = None) -> list[LoopReport]:
    """PI, CSMC (linear part) and RCSMC (linearised, with the ESO) in the sampled cascade
    (``only``: the loop of that controller alone), each with its gain tolerance
    (:func:`j_tolerance`) and whether it holds at twice the spec's J (``j2_stable``); the RCSMC
    also with each ESO input the spec does not choose, for comparison."""
    r = spec["rates"]
    ts = 1.0 / r["velocity_loop_hz"]
    cur = current_loop(spec, gn)
    ideal = not cur.stable
    lifted = _lifted(spec, gn, ideal)
    against = (
        "against an IDEAL current loop (the spec's is unstable)"
        if ideal
        else "with the current loop, the encoder-difference speed and one period of delay"
    )
    out = []
    for which, term in zip(VELOCITY_LOOPS, velocity_terms(gn, ts)):
        if only is not None and which != only:
            continue
        name, kp, ki, eso, note = term
        poles, gm, pm, wc = _ss_margins(*_velocity_open(lifted, gn.g, ts, kp, ki, eso), ts)
        rep = LoopReport(name, 1 / ts, poles, gm, pm, [note, against], crossover_rad_s=wc)
        rep.j_min = j_tolerance(spec, gn, ideal, term)
        rep.j2_stable = _stable_at(spec, gn, ideal, term, 2.0)
        rep.notes.append(_tolerance_note(rep.j_min))
        if eso:
            rep.notes.insert(0, f"ESO input: {ESO_INPUTS[eso[2]]} (dsp.eso_input)")
            for k in range(len(ESO_INPUTS)) if only is None else ():
                if k == eso[2]:
                    continue
                alt_term = (name, kp, ki, eso_loop(gn, ts, k), note)
                p2, gm2, pm2, wc2 = _ss_margins(*_velocity_open(lifted, gn.g, ts, kp, ki, alt_term[3]), ts)
                alt_rep = LoopReport(name, 1 / ts, p2, gm2, pm2, crossover_rad_s=wc2)
                rep.notes.append(
                    f"with eso_input = {ESO_INPUTS[k]} instead: {_verdict(alt_rep)}; "
                    + _tolerance_note(j_tolerance(spec, gn, ideal, alt_term))
                )
            if gm > 0:
                amp = _power(gm, 1.0 / (gn.alpha - 1.0))
                rep.notes.append(
                    f"the equivalent gain grows as |e| -> 0: the linearised loop loses stability for "
                    f"|e| < GM^(1/(alpha-1)) = {amp:.3g} rad/s = {amp * 60 / (2 * np.pi):.3g} rpm "
                    "(describing-function estimate of the chatter)"
                )
        out.append(rep)
    return out


def _tolerance_note(j_min: float) -> str:
    if math.isnan(j_min):
        return "gain tolerance: none (unstable at the spec's J)"
    if j_min <= 0.01:
        return "gain tolerance: stable for a plant inertia down to J x0.01 and below"
    return (
        f"gain tolerance: stable for a plant inertia down to J x{j_min:.3g} with the controller unchanged "
        "(the loop gain grows as 1/J); below, a sustained oscillation"
    )


def position_loop(spec: Spec, gn: Gains) -> LoopReport:
    ts = 1.0 / spec["rates"]["position_loop_hz"]
    num = np.array([gn.position_kp + gn.position_ki * ts, -gn.position_kp]) * ts
    den = np.polymul(np.polymul([1.0, -1.0], [1.0, -1.0]), [1.0, 0.0])
    gm, pm, wc = _margins(num, den, ts)
    return LoopReport("position PI", 1 / ts, _closed_loop(num, den), gm, pm, crossover_rad_s=wc)


def eso(spec: Spec, gn: Gains) -> dict:
    ts = 1.0 / spec["rates"]["velocity_loop_hz"]
    cont = np.roots([1.0, gn.lambda2, gn.lambda1])
    A = np.array([[1 - gn.lambda2 * ts, ts], [-gn.lambda1 * ts, 1.0]])
    disc = np.linalg.eigvals(A)
    w0 = np.sqrt(gn.lambda1)
    return {
        "continuous": cont,
        "discrete": disc,
        "omega0_from_lambda1": w0,
        "bandwidth_form_lambda2": 2 * w0,
        "slowest_rad_s": float(np.min(np.abs(cont.real))),
        "ts": ts,
    }


def terminal_limit_cycle(spec: Spec, gn: Gains) -> float:
    """|e| of the sampled limit cycle of e <- e - Ts c0 sgn(e)|e|^alpha (rad/s)."""
    ts = 1.0 / spec["rates"]["velocity_loop_hz"]
    return _power(ts * gn.c0 / 2, 1 / (1 - gn.alpha))


def _power(base: float, exponent: float) -> float:
    """``base ** exponent`` for base > 0, inf where it overflows (alpha near 1 makes the
    exponents huge: the estimate is then 'unbounded', not an error)."""
    log = exponent * math.log(base)
    return math.inf if log > 709.0 else math.exp(log)


def finite_time_bound(gn: Gains, e0_rad_s: float, sigma0: float, k_eh: float = 0.0) -> dict:
    """Eq. (40): t_s = t_r + |e(t_r)|^(1-alpha) / (c0 (1-alpha)), with the
    reaching time of eq. (39) bounded by t_r <= |sigma(0)| / (c1 - k_eh)."""
    t_r = abs(sigma0) / (gn.c1 - k_eh) if gn.c1 > k_eh else float("inf")
    t_slide = abs(e0_rad_s) ** (1 - gn.alpha) / (gn.c0 * (1 - gn.alpha))
    return {"t_r": t_r, "t_slide": t_slide, "t_s": t_r + t_slide}


def _verdict(rep: LoopReport) -> str:
    if not rep.stable:
        return f"max |z| = {rep.max_abs_pole:.4g} UNSTABLE (loop gain x{1 / max(rep.gain_margin, 1e-300):.4g} too high)"
    return (
        f"max |z| = {rep.max_abs_pole:.4g} stable, gain margin x{rep.gain_margin:.3g}, "
        f"phase margin {rep.phase_margin_deg:.1f} deg at {rep.crossover_rad_s:.4g} rad/s"
    )


def _loops(spec: Spec, gn: Gains) -> list[LoopReport]:
    return [current_loop(spec, gn), *velocity_loops(spec, gn), position_loop(spec, gn)]


def comparison(spec: Spec, gn: Gains, printed: Gains) -> list[str]:
    """Lines comparing the source's printed gains with ``gn``, loop by loop."""
    out = ["The paper's printed gains ([gains.paper]) beside the spec's, at the same rates:"]
    ts_i, ts_v = 1.0 / spec["rates"]["current_loop_hz"], 1.0 / spec["rates"]["velocity_loop_hz"]
    lq = spec["motor"]["lq_h"]
    for a, b in zip(_loops(spec, printed), _loops(spec, gn)):
        ideal = " [against an ideal current loop]" if any("IDEAL" in n for n in a.notes) else ""
        out += [f"  {a.name}:", f"      printed: {_verdict(a)}{ideal}", f"      spec:    {_verdict(b)}"]
    out.append(
        f"  per-period gains: current kp*Ts/L {printed.current_kp * ts_i / lq:.4g} -> "
        f"{gn.current_kp * ts_i / lq:.4g}; c4*Ts {printed.c4 * ts_v:.4g} -> {gn.c4 * ts_v:.4g}; "
        f"c2*Ts {printed.c2 * ts_v:.4g} -> {gn.c2 * ts_v:.4g}; c0*Ts {printed.c0 * ts_v:.4g} -> {gn.c0 * ts_v:.4g}"
    )
    ep, es = eso(spec, printed), eso(spec, gn)
    out.append(
        "  ESO poles: printed "
        + ", ".join(f"{p.real:.4g}" for p in ep["continuous"])
        + " rad/s -> spec "
        + ", ".join(f"{p.real:.4g}" for p in es["continuous"])
        + " rad/s"
    )
    lp, ls = terminal_limit_cycle(spec, printed), terminal_limit_cycle(spec, gn)
    out.append(
        f"  terminal-term limit cycle: printed {lp * 60 / (2 * np.pi):.4g} rpm -> spec {ls * 60 / (2 * np.pi):.3g} rpm"
    )
    return out


def report(spec: Spec, gains: Gains | None = None, step_rpm: float = 1000.0) -> tuple[str, list[str]]:
    """The check as text, and the list of warnings (about ``gains``, by default the spec's)."""
    gn = gains or Gains.of(spec)
    out, warn = [f"hilkit check: {spec.path}", ""], []

    def loop(rep: LoopReport):
        out.append(f"{rep.name} at {rep.rate_hz:g} Hz: {_verdict(rep)}")
        for n in rep.notes:
            out.append(f"    {n}")
        if not rep.stable:
            warn.append(
                f"{rep.name} is unstable at {rep.rate_hz:g} Hz: max |z| = {rep.max_abs_pole:.4g}; "
                f"its loop gain would have to shrink by x{1 / max(rep.gain_margin, 1e-300):.4g}"
            )
        elif rep.gain_margin < 2.0:
            warn.append(f"{rep.name}: gain margin only x{rep.gain_margin:.3g}")
        elif rep.phase_margin_deg < 30.0:
            warn.append(f"{rep.name}: phase margin only {rep.phase_margin_deg:.1f} deg")

    reps = _loops(spec, gn)
    for rep in reps:
        loop(rep)

    e = eso(spec, gn)
    out += [
        "",
        f"ESO (eq. 15) lambda1 = {gn.lambda1:g}, lambda2 = {gn.lambda2:g}:",
        "    continuous poles: " + ", ".join(f"{p.real:.4g}{p.imag:+.4g}j" for p in e["continuous"]) + " rad/s",
        f"    forward Euler at Ts = {e['ts']:g} s: |z| = " + ", ".join(f"{abs(z):.6g}" for z in e["discrete"]),
        f"    z2 tracks a load step in ~3/{e['slowest_rad_s']:.4g} = {3 / e['slowest_rad_s'] * 1e3:.3g} ms",
    ]
    if np.max(np.abs(e["discrete"])) >= 1:
        warn.append("ESO discretised by forward Euler is unstable at the velocity-loop rate")
    vel_bw = min(gn.c4, gn.c2)
    if e["slowest_rad_s"] < 0.1 * vel_bw:
        warn.append(
            f"ESO: slowest pole {e['slowest_rad_s']:.4g} rad/s is far slower than the velocity loop it "
            f"serves (~{vel_bw:.4g} rad/s): z2 takes ~{3 / e['slowest_rad_s']:.3g} s to track a load step. "
            f"In bandwidth form lambda1 = w0^2 gives w0 = {e['omega0_from_lambda1']:.4g} rad/s and "
            f"lambda2 = 2 w0 = {e['bandwidth_form_lambda2']:.4g}: lambda2 = {gn.lambda2:g} may be a typo"
        )
    else:
        # the ESO's feed-forward only helps where it is faster than the feedback it adds to
        wc = next((r.crossover_rad_s for r in reps if r.name.startswith("RCSMC")), float("nan"))
        if e["slowest_rad_s"] < wc:
            warn.append(
                f"ESO: slowest pole {e['slowest_rad_s']:.4g} rad/s is slower than the crossover of the "
                f"RCSMC loop it serves ({wc:.4g} rad/s): z2 lags the feedback (~{3 / e['slowest_rad_s'] * 1e3:.3g}"
                " ms to track a load step), so the disturbance feed-forward cannot cut the load drop "
                "below the feedback's own"
            )

    lc = terminal_limit_cycle(spec, gn)
    out += [
        "",
        f"TCSMC terminal term c0 sgn(e)|e|^alpha sampled at {1 / e['ts']:g} Hz: limit cycle "
        f"|e| ~ (Ts c0 / 2)^(1/(1-alpha)) = {lc:.4g} rad/s = {lc * 60 / (2 * np.pi):.4g} rpm",
    ]
    if lc * 60 / (2 * np.pi) > 1.0:
        warn.append(
            f"TCSMC: the sampled terminal term chatters with |e| ~ {lc * 60 / (2 * np.pi):.3g} rpm "
            "(a faster loop, a linear zone near e = 0, or a smaller c0 is needed)"
        )
    e0 = step_rpm * 2 * np.pi / 60
    ft = finite_time_bound(gn, e0, gn.c0 * e0**gn.alpha)
    out += [
        f"Finite-time bound eq. (40) for a {step_rpm:g} rpm error (sigma(0) = c0 |e0|^alpha, ideal ESO): "
        f"t_r <= {ft['t_r']:.4g} s, sliding {ft['t_slide']:.4g} s, t_s <= {ft['t_s']:.4g} s"
    ]
    if gains is None and spec["gains_paper"]:
        out += [""] + comparison(spec, gn, Gains.of(spec, printed=True))
    out += ["", f"{len(warn)} warning(s)"] + [f"WARNING: {w}" for w in warn]
    return "\n".join(out), warn
