"""The bit-true DSP blocks (firmware_model/dsp) against the float reference
step functions (firmware_model/control_float), open loop, step by step, within
error bounds DERIVED from the formats (issue 5, part 3).

Both sides get the same input sequences: codes for the bit-true block, the
same codes converted to SI at the edge (code * 2**-F times the base) for the
float one.  The float side uses the spec's ideal gains (Gains.of(spec)), so
every bound is the sum of

- rounding: each HALF_UP rounding to F fractional bits errs by at most
  2**-(F+1) (half an LSB of the target); sums and the exact products are exact;
- coefficient quantisation: |c.value - c.ideal| (the realised error of the
  generated code, itself <= half an LSB of its format, asserted below) times
  the magnitude of the signal it multiplies at that step;
- the T(e) table error of mc_power, pointwise in |e| (:func:`t_err_bound`);
- float64 rounding of the reference: at most FLOAT_OPS roundings of 2**-53
  relative per quantity per step, on per-unit magnitudes below FLOAT_MAG --
  four orders below the fixed-point terms, kept so the bound is a bound;

accumulated over the steps for the integrators (s1, s, ESO z1/z2), where each
step's error adds to the state.  The comparisons are in per-unit (I_BASE,
W_BASE, W_BASE per period, one turn).

The bounds hold under preconditions the tests assert on the float run:
unsaturated outputs (|u| below the limit by more than the bound, so both sides
take the same conditional-integration branch) and, for the sliding-mode
controllers, |sigma| above its own error bound (so sgn(sigma) agrees: one
disagreeing sign would change s1 by 2 c1_ts, a discrete jump no LSB bound
covers).  Each test also checks the bound is tight-ish: somewhere the observed
error reaches at least TIGHT of its bound, so a wrong model (or a bound made
loose to pass) fails.
"""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.build import load_params
from firmware_model.control import reference as cf
from firmware_model.dsp import mc_csmc, mc_eso, mc_pos_pi, mc_power, mc_rcsmc, mc_vel_pi
from firmware_model.dsp._common import retuned
from firmware_model.spec.schema import ESO_INPUTS, uniform_spec_path

#: the uniform reading of the printed gains (alpha 0.5), by name: the stimuli below are sized
#: for its gains (the tuned RCSMC's larger c0 saturates on them)
P = load_params(uniform_spec_path())
SPEC = P.spec
D = P.derived
W, IB, TS, G = D.w_base_rad_s, D.i_base_a, D.ts_velocity_s, D.g
TS_P = D.ts_position_s
GAINS = cf.Gains.of(SPEC)
N_MA = GAINS.ma_len
S = {k: v.fmt for k, v in P.signals.items()}

#: float64 roundings per quantity per step (each step is < 16 flops on the chain
#: that reaches one output) and the largest per-unit magnitude involved
FLOAT_OPS, FLOAT_MAG = 16, 4.0
FLOAT_STEP = FLOAT_OPS * 2.0**-53 * FLOAT_MAG
#: the observed error must reach this fraction of its bound somewhere (tight-ish)
TIGHT = 0.1
B, K = 48, 64  # sequences, steps per sequence


def half(fmt_or_f) -> float:
    """Half an LSB of a format (or of F fractional bits): the HALF_UP error."""
    f = fmt_or_f if isinstance(fmt_or_f, int) else fmt_or_f.f
    return 2.0 ** -(f + 1)


def dc(name: str) -> float:
    """|realised - ideal| of a generated coefficient."""
    return abs(P.coefs[name].error)


def cv(name: str) -> float:
    return P.coefs[name].value


def real(c, fmt) -> np.ndarray:
    return np.asarray(c, dtype=np.float64) * 2.0**-fmt.f


def code(x, fmt) -> np.ndarray:
    return np.floor(np.asarray(x, dtype=np.float64) * 2.0**fmt.f + 0.5).astype(np.int64)


def check(err: np.ndarray, bound: np.ndarray, what: str) -> float:
    """All errors within the bound, and the bound tight-ish; returns max(err/bound)."""
    assert np.all(np.isfinite(err)) and np.all(bound > 0)
    ratio = err / bound
    worst = np.unravel_index(np.argmax(ratio), ratio.shape)
    assert ratio.max() <= 1.0, f"{what}: error {err[worst]:.3e} > bound {bound[worst]:.3e} at {worst}"
    assert ratio.max() >= TIGHT, f"{what}: bound {bound.max():.3e} loose, observed max {err.max():.3e}"
    print(f"{what}: max err {err.max():.3e}, max bound {bound.max():.3e}, max err/bound {ratio.max():.3f}")
    return float(ratio.max())


def test_coefficient_errors_are_within_half_an_lsb():
    """The coefficient terms of every bound below use the realised error, which
    the generator guarantees is at most half an LSB of the coefficient's format."""
    for c in P.coefs.values():
        assert abs(c.error) <= half(c.fmt) * (1 + 1e-12), c.name


# --- T(e): the x**alpha table, pointwise --------------------------------------


def t_err_bound(a: np.ndarray) -> np.ndarray:
    """Bound on |mc_power(e) - |e|**alpha| at a = |e| < 1 (per-unit), pointwise.

    With h = 2**-power_bits and k = floor(a/h), linear interpolation between
    the exact values on [kh, (k+1)h] errs (chord error of a concave f) by
      k = 0:  max_t (t h)**alpha - t h**alpha = h**alpha (t**alpha - t),
              t = alpha**(1/(1-alpha))   (the whole first interval: for alpha
              = 0.5, 2**-7 = 0.0078 -- the table is coarse near e = 0, where
              f' is unbounded);
      k >= 1: h**2/8 max|f''| = h**2/8 alpha (1-alpha) (k h)**(alpha-2).
    Plus the table entries' quantisation (an interpolation is a convex
    combination of two entries: at most the table's max_error) and the one
    HALF_UP rounding of the interpolation to power_term.
    """
    alpha = float(SPEC["gains"]["alpha"])
    h = 2.0 ** -int(SPEC["tables"]["power_bits"])
    k = np.floor(np.asarray(a) / h)
    t = alpha ** (1.0 / (1.0 - alpha))
    first = h**alpha * (t**alpha - t)
    inner = h * h / 8 * alpha * (1 - alpha) * (np.maximum(k, 1) * h) ** (alpha - 2)
    chord = np.where(k == 0, first, inner)
    return chord + P.tables["power_table"].max_error + half(S["power_term"])


def test_power_table_pointwise_bound_near_zero_and_away():
    m = mc_power(P)
    alpha = float(SPEC["gains"]["alpha"])
    rng = np.random.default_rng(11)
    # dense near 0 (the first intervals, where the chord error dominates), then the rest
    a = np.concatenate([np.arange(1, 1 << 22, 97), rng.integers(1 << 20, 1 << 30, 200000)])
    e = np.concatenate([a, -a]).astype(np.int64)
    x = np.abs(real(e, S["omega_err"]))
    err = np.abs(np.abs(real(m(e)[0], S["power_term"])) - x**alpha)
    bound = t_err_bound(x)
    check(err, bound, "T(e)")
    first = x < 2.0 ** -int(SPEC["tables"]["power_bits"])
    # near 0 the chord error is all: the bound is reached within 1 %
    assert err[first].max() >= 0.99 * bound[first].max()
    assert bound[first].max() > 0.0077 and bound[~first].max() < 1.1e-3


# --- helpers: sequences and the float run ---------------------------------------


def speed_sequences(rng, e_of_k):
    """w_ref codes (a random walk around random offsets, steps <= 5e-4 pu, i.e.
    |dwr| small enough that the feed-forward stays unsaturated) and w = w_ref - e."""
    w0 = rng.uniform(-0.3, 0.3, B)
    wr = w0[:, None] + np.cumsum(rng.uniform(-5e-4, 5e-4, (B, K)), axis=1)
    wr_c = code(wr, S["omega"])
    e_c = code(e_of_k, S["omega"])
    return wr_c, wr_c - e_c


def run_float_velocity(kind: int, wr_c, w_c, z2_c=None):
    """The float step function over the same sequences: iq (pu), s1 (pu A),
    sigma (pu speed per period), u_try magnitude is the returned iq (unsaturated)."""
    prm = GAINS.velocity_params(TS)
    iq, s1, sig = (np.zeros((B, K)) for _ in range(3))
    for b in range(B):
        st = np.zeros(cf.V_HIST + N_MA)
        for k in range(K):
            if z2_c is not None:  # the ESO estimate as the bit-true block gets it (rad/s^2)
                st[cf.V_Z2] = real(z2_c[b, k], S["eso_z2"]) * W / TS
            iq[b, k] = (
                cf.velocity_step(kind, prm, st, real(wr_c[b, k], S["omega"]) * W, real(w_c[b, k], S["omega"]) * W, 0.0)
                / IB
            )
            s1[b, k] = st[cf.V_S1] / G / IB
            sig[b, k] = st[cf.V_SIGMA] * TS / W
    return iq, s1, sig


def run_fixed_velocity(model, wr_c, w_c, z2_c=None):
    st = model.reset(B)
    iq, s1 = np.zeros((B, K)), np.zeros((B, K))
    for k in range(K):
        extra = (z2_c[:, k],) if z2_c is not None else ()
        iq_c, sat = model.step(st, wr_c[:, k], w_c[:, k], *extra)
        iq[:, k] = real(iq_c, S["iq_ref"])
        s1[:, k] = real(st.s1, S["integrator"])
        assert not sat.any()
    return iq, s1


def dwr_of(wr_c):
    """|delta omega_ref| per step (pu per period), 0 at the first step."""
    d = np.zeros(wr_c.shape)
    d[:, 1:] = np.abs(real(np.diff(wr_c, axis=1), S["omega"]))
    return d


def steps(k_shape):
    """1, 2, ..., K: the number of integrator updates up to each step."""
    return np.broadcast_to(np.arange(1, K + 1, dtype=np.float64), k_shape)


def assert_unsaturated(iq_float, iq_bound):
    lim = cv("cur_limit")
    assert np.all(np.abs(iq_float) + iq_bound < lim), "precondition: the sequences must not reach the limit"


# --- velocity controllers ----------------------------------------------------------


def test_vel_pi_fixed_vs_float():
    """PI: s1[k] = sum_j round(pi_c5_ts e_j)  ->  per step 2**-41 + |d c5| |e_j|;
    iq = round(round(inv_g dwr) + round(c4 e) + s1)  ->  s1's bound + 2 * 2**-41
    + |d c4| |e| + |d inv_g| |dwr| + 2**-31 (iq_ref)."""
    rng = np.random.default_rng(1)
    e = rng.uniform(-5e-3, 5e-3, (B, K))
    wr_c, w_c = speed_sequences(rng, e)
    e_r = np.abs(real(wr_c - w_c, S["omega"]))
    iq_x, s1_x = run_fixed_velocity(mc_vel_pi(P), wr_c, w_c)
    iq_f, s1_f, _ = run_float_velocity(cf.KIND["pi"], wr_c, w_c)

    h40 = half(S["integrator"])  # inc rounded to integrator; the u terms to iq_sum (same F = 40)
    assert S["iq_sum"].f == S["integrator"].f
    s1_bound = np.cumsum(h40 + dc("pi_c5_ts") * e_r, axis=1) + steps(e_r.shape) * FLOAT_STEP
    iq_bound = (
        s1_bound
        + 2 * half(S["iq_sum"])
        + dc("pi_c4") * e_r
        + dc("inv_g_ts") * dwr_of(wr_c)
        + half(S["iq_ref"])
        + FLOAT_STEP
    )
    assert_unsaturated(iq_f, iq_bound)
    check(np.abs(s1_x - s1_f), s1_bound, "PI s1")
    check(np.abs(iq_x - iq_f), iq_bound, "PI iq_ref")


def test_csmc_fixed_vs_float():
    """CSMC: the increment csmc_c3_ts sgn(sigma) is exact in integrator (40 bits
    each), so s1 errs only by the coefficient: k |d c3_ts| after k steps (sgn
    agreeing, asserted).  iq as PI with c2 for c4.  sigma = c2_ts e + de: de is
    exact in omega_delta (30 + 3 < 40 bits), so sigma errs by |d c2_ts| |e|."""
    rng = np.random.default_rng(2)
    sign = np.where(np.arange(B) % 2, 1.0, -1.0)[:, None]
    mag = rng.uniform(1e-3, 4e-3, (B, 1))
    # slowly varying errors of one sign per sequence: sigma = 0.2 e + de keeps its sign
    e = sign * mag * (1 + 0.2 * np.sin(2 * np.pi * np.arange(K) / rng.uniform(20, 60, (B, 1))))
    e += rng.uniform(-1e-5, 1e-5, (B, K))
    wr_c, w_c = speed_sequences(rng, e)
    e_r = np.abs(real(wr_c - w_c, S["omega"]))
    iq_x, s1_x = run_fixed_velocity(mc_csmc(P), wr_c, w_c)
    iq_f, s1_f, sig_f = run_float_velocity(cf.KIND["csmc"], wr_c, w_c)

    sig_bound = dc("csmc_c2_ts") * e_r + FLOAT_STEP
    assert np.all(np.abs(sig_f) > sig_bound), "precondition: sgn(sigma) must agree"
    s1_bound = np.cumsum(np.full(e_r.shape, dc("csmc_c3_ts")), axis=1) + steps(e_r.shape) * FLOAT_STEP
    iq_bound = (
        s1_bound
        + 2 * half(S["iq_sum"])
        + dc("csmc_c2") * e_r
        + dc("inv_g_ts") * dwr_of(wr_c)
        + half(S["iq_ref"])
        + FLOAT_STEP
    )
    assert_unsaturated(iq_f, iq_bound)
    check(np.abs(s1_x - s1_f), s1_bound, "CSMC s1")
    check(np.abs(iq_x - iq_f), iq_bound, "CSMC iq_ref")


def test_rcsmc_fixed_vs_float():
    """RCSMC with a given z2 sequence (the ESO alone is tested below):
    T errs by t_err_bound(|e|) (pointwise); the terminal term round(c0 T) by
    c0 t_err + |d c0| |e|**alpha + 2**-41; the feed-forward
    round(inv_g round(dwr - z2)) by inv_g 2**-37 (omega_ff) + |d inv_g| |dwr - z2|
    + 2**-41; s1 by k |d c1_ts| (exact increments, sgn agreeing: asserted with
    sigma's bound c0_ts t_err + |d c0_ts| |e|**alpha).

    |e| is kept in [0.01, 0.4] pu: below ~2**-7 the table's first-interval error
    (c0_ts 2**-7 = 3e-5 pu per period on sigma) is of the order of sigma
    itself, so sgn(sigma) is not resolvable there -- T near 0 is covered by
    test_power_table_pointwise_bound_near_zero_and_away."""
    rng = np.random.default_rng(3)
    alpha = float(SPEC["gains"]["alpha"])
    sign = np.where(np.arange(B) % 2, 1.0, -1.0)[:, None]
    mag = np.exp(rng.uniform(np.log(0.01), np.log(0.4), (B, 1)))
    e = sign * mag * (1 + 0.02 * np.sin(2 * np.pi * np.arange(K) / rng.uniform(20, 60, (B, 1))))
    e += rng.uniform(-2e-6, 2e-6, (B, K))
    wr_c, w_c = speed_sequences(rng, e)
    z2_c = code(rng.uniform(-1e-4, 1e-4, (B, K)), S["eso_z2"])
    e_r = np.abs(real(wr_c - w_c, S["omega"]))
    iq_x, s1_x = run_fixed_velocity(mc_rcsmc(P), wr_c, w_c, z2_c)
    iq_f, s1_f, sig_f = run_float_velocity(cf.KIND["rcsmc"], wr_c, w_c, z2_c)

    tb, ta = t_err_bound(e_r), e_r**alpha
    sig_bound = cv("rcsmc_c0_ts") * tb + dc("rcsmc_c0_ts") * ta + FLOAT_STEP
    assert np.all(np.abs(sig_f) > sig_bound), "precondition: sgn(sigma) must agree"
    s1_bound = np.cumsum(np.full(e_r.shape, dc("rcsmc_c1_ts")), axis=1) + steps(e_r.shape) * FLOAT_STEP
    ffd = dwr_of(wr_c) + np.abs(real(z2_c, S["eso_z2"]))
    iq_bound = (
        s1_bound
        + cv("rcsmc_c0") * tb
        + dc("rcsmc_c0") * ta
        + half(S["iq_sum"])
        + cv("inv_g_ts") * half(S["omega_ff"])
        + dc("inv_g_ts") * ffd
        + half(S["iq_sum"])
        + half(S["iq_ref"])
        + FLOAT_STEP
    )
    assert_unsaturated(iq_f, iq_bound)
    check(np.abs(s1_x - s1_f), s1_bound, "RCSMC s1")
    check(np.abs(iq_x - iq_f), iq_bound, "RCSMC iq_ref")


# --- ESO -------------------------------------------------------------------------------


@pytest.mark.parametrize("eso_input", ["iq_ref", "measured"])
def test_eso_fixed_vs_float(eso_input):
    """The ESO driven by iq_ref, or by the measured i_q (the FPGA's i_dq word, exact in
    iq_ref's format): the error d = (z1_fix - z1_flt, z2_fix - z2_flt) obeys, exactly,
        d[k+1] = A d[k] + eta[k],   A = [[1 - l2, 1], [-l1, 1]]  (the realised l1, l2),
    with the local error |eta1| <= 2 * 2**-41 (the two products rounded to eso_z1)
    + |d l2| |eps| + |d g| |iq|, |eta2| <= 2**-41 + |d l1| |eps| (eps = z1 - omega of
    the float run).  So |d[k]| <= sum_m |A**m| |eta[k-1-m]| (elementwise absolute
    values: the triangle inequality through the linear recurrence)."""
    rng = np.random.default_rng(4)
    kk = 200
    w = 0.2 * np.sin(2 * np.pi * np.arange(kk) / rng.uniform(50, 300, (B, 1))) + rng.uniform(-0.3, 0.3, (B, 1))
    w_c = code(w + rng.uniform(-1e-4, 1e-4, (B, kk)), S["omega"])
    iq_c = code(rng.uniform(-0.4, 0.4, (B, kk)), S["iq_ref"])
    i_q_c = code(rng.uniform(-0.4, 0.4, (B, kk)), S["i_dq"])
    k_in = ESO_INPUTS.index(eso_input)
    m = mc_eso(retuned(P, {"eso_input": k_in}))
    x = real(i_q_c, S["i_dq"]) if eso_input == "measured" else real(iq_c, S["iq_ref"])  # the input, pu
    st = m.reset(B)
    z_x = np.zeros((B, kk, 2))
    for k in range(kk):
        m.step(st, w_c[:, k], iq_c[:, k], i_q_c[:, k])
        z_x[:, k] = np.stack([real(st.z1, S["eso_z1"]), real(st.z2, S["eso_z2"])], axis=1)
    prm = GAINS.velocity_params(TS)
    prm[13] = float(k_in)
    z_f, eps = np.zeros((B, kk, 2)), np.zeros((B, kk))
    for b in range(B):
        st_f = np.zeros(cf.V_HIST + N_MA)
        for k in range(kk):
            w_si = real(w_c[b, k], S["omega"]) * W
            eps[b, k] = (st_f[cf.V_Z1] - w_si) / W
            cf.eso_update(prm, st_f, w_si, real(iq_c[b, k], S["iq_ref"]) * IB, real(i_q_c[b, k], S["i_dq"]) * IB)
            z_f[b, k] = st_f[cf.V_Z1] / W, st_f[cf.V_Z2] * TS / W

    eta = (
        np.stack(
            [
                2 * half(S["eso_z1"]) + dc("eso_l2_ts") * np.abs(eps) + dc("eso_g_ts") * np.abs(x),
                half(S["eso_z2"]) + dc("eso_l1_ts2") * np.abs(eps),
            ],
            axis=2,
        )
        + FLOAT_STEP
    )
    a = np.array([[1 - cv("eso_l2_ts"), 1.0], [-cv("eso_l1_ts2"), 1.0]])
    pw = [np.eye(2)]
    for _ in range(kk):
        pw.append(pw[-1] @ a)
    absp = np.abs(np.array(pw))  # |A**m|, m = 0..kk
    bound = np.zeros((B, kk, 2))
    for k in range(kk):  # after step k the error holds eta[0..k]
        bound[:, k] = np.einsum("mij,bmj->bi", absp[k::-1][: k + 1], eta[:, : k + 1])
    check(np.abs(z_x[..., 0] - z_f[..., 0]), bound[..., 0], "ESO z1")
    check(np.abs(z_x[..., 1] - z_f[..., 1]), bound[..., 1], "ESO z2")


def test_eso_alignment_fixed_vs_float():
    """The ESO's aligned input u (iq_ref one period late through the current loop's first-order
    model): the error d = u_fix - u_flt obeys d[k+1] = (1 - a) d[k] + eta[k] with
    |eta| <= 2**-31 (the product rounded to eso_u) + |d a| |iq_ref - u_fix|; so
    |d[k]| <= sum_m (1 - a)**m |eta[k-m]|.  And the float ESO, told eso_input = aligned,
    drives z1 with u, not with iq_ref."""
    rng = np.random.default_rng(5)
    kk = 200
    iq_c = code(rng.uniform(-0.4, 0.4, (B, kk)), S["iq_ref"])
    iq_c[:, ::7] = code(rng.uniform(-1.0, 1.0, (B, (kk + 6) // 7)), S["iq_ref"])  # steps
    m = mc_eso(P)
    st = m.reset(B)
    u_x = np.zeros((B, kk))
    for k in range(kk):
        m.step(st, np.zeros(B, np.int64), iq_c[:, k], np.zeros(B, np.int64))
        u_x[:, k] = real(st.u, S["eso_u"])
    prm = GAINS.velocity_params(TS)
    a = prm[14]
    u_f = np.zeros((B, kk))
    for b in range(B):
        st_f = np.zeros(cf.V_HIST + N_MA)
        for k in range(kk):
            cf.eso_update(prm, st_f, 0.0, real(iq_c[b, k], S["iq_ref"]) * IB, 0.0)
            u_f[b, k] = st_f[cf.V_EU] / IB
    u_prev = np.concatenate([np.zeros((B, 1)), u_x[:, :-1]], axis=1)
    eta = half(S["eso_u"]) + dc("eso_align") * np.abs(real(iq_c, S["iq_ref"]) - u_prev) + FLOAT_STEP
    bound = np.zeros((B, kk))
    acc = np.zeros(B)
    for k in range(kk):
        acc = (1 - a) * acc + eta[:, k]
        bound[:, k] = acc
    check(np.abs(u_x - u_f), bound, "ESO aligned input u")
    assert abs(a - cv("eso_align")) <= dc("eso_align") + 1e-15
    for mode, want in ((0.0, 3.0), (1.0, 1.0), (2.0, -2.0)):  # z1 from zero, omega 0: ts g x
        p2 = prm.copy()
        p2[13] = mode
        st_f = np.zeros(cf.V_HIST + N_MA)
        st_f[cf.V_EU] = 1.0
        cf.eso_update(p2, st_f, 0.0, 3.0, -2.0)
        assert st_f[cf.V_Z1] == TS * (prm[9] * want)


# --- position PI ------------------------------------------------------------------------


def test_pos_pi_fixed_vs_float():
    """s[k] = sum_j round(pos_ki_ts e_j) -> per step 2**-41 + |d ki| |e_j|;
    w_ref = round(round(pos_kp e) + s) -> s's bound + 2**-41 + |d kp| |e| +
    2**-31 (omega).  In turns and W_BASE; the float runs in rad and rad/s."""
    rng = np.random.default_rng(5)
    th = S["position"]
    ref = rng.uniform(-100, 100, (B, 1)) + np.cumsum(rng.uniform(-1e-3, 1e-3, (B, K)), axis=1)
    e = rng.uniform(-0.2, 0.2, (B, K))
    ref_c = code(ref, th)
    th_c = ref_c - code(e, th)
    m = mc_pos_pi(P)
    st = m.reset(B)
    w_x, s_x = np.zeros((B, K)), np.zeros((B, K))
    for k in range(K):
        w_ref, sat = m.step(st, ref_c[:, k], th_c[:, k])
        assert not sat.any()
        w_x[:, k], s_x[:, k] = real(w_ref, S["omega"]), real(st.s, S["omega_integrator"])
    prm = GAINS.position_params(TS_P)
    w_f, s_f = np.zeros((B, K)), np.zeros((B, K))
    for b in range(B):
        st_f = np.zeros(2)
        for k in range(K):
            w_f[b, k] = (
                cf.position_step(prm, st_f, real(ref_c[b, k], th) * 2 * np.pi, real(th_c[b, k], th) * 2 * np.pi) / W
            )
            s_f[b, k] = st_f[0] / W
    e_r = np.abs(real(ref_c - th_c, th))
    s_bound = np.cumsum(half(S["omega_integrator"]) + dc("pos_ki_ts") * e_r, axis=1) + steps(e_r.shape) * FLOAT_STEP
    w_bound = s_bound + half(S["omega_integrator"]) + dc("pos_kp") * e_r + half(S["omega"]) + FLOAT_STEP
    assert np.all(np.abs(w_f) + w_bound < 1.0), "precondition: unsaturated"
    check(np.abs(s_x - s_f), s_bound, "position s")
    check(np.abs(w_x - w_f), w_bound, "position w_ref")
