"""``firmware_model.fpga.mc_current_pi`` against float math (docs/algorithms.md, current
loop): the model alone; the VHDL against the model in GHDL: cocotb_tests/test_mc_current_pi.py."""

from __future__ import annotations

import math

import numpy as np

from firmware_model.fpga.mc_current_pi import isqrt_floor, isqrt_restoring, mc_current_pi


def _gains_params(tmp_path, kp: float, ki: float):
    """The shipped spec with other current-PI gains (V/A, V/(A s))."""
    from firmware_model.build import load_params
    from firmware_model.spec.schema import load

    src = load().path
    text = open(src).read()
    lines = [
        f"current_kp = {kp}"
        if ln.startswith("current_kp ")
        else f"current_ki = {ki}"
        if ln.startswith("current_ki ")
        else ln
        for ln in text.splitlines()
    ]
    p = tmp_path / "spec.toml"
    p.write_text("\n".join(lines) + "\n")
    return load_params(p)


def test_isqrt_is_exact():
    rng = np.random.default_rng(1)
    x = np.concatenate(
        [
            np.arange(0, 5000),
            rng.integers(0, 1 << 59, 20000),
            [(1 << 59) - 1],
            np.array([k * k for k in rng.integers(0, 1 << 29, 2000)]) + np.array([-1, 0, 1] * 667 + [0])[:2000],
        ]
    )
    x = np.clip(x, 0, None)
    want = [math.isqrt(int(v)) for v in x]
    for fn in (isqrt_floor, isqrt_restoring):  # the model's and the VHDL's algorithm
        got = fn(x, 59)
        assert all(int(g) == w for g, w in zip(got, want)), fn.__name__
    top = np.array([(1 << 62) - 1, (1 << 61) + 12345, ((1 << 31) - 1) ** 2, ((1 << 31) - 1) ** 2 - 1])
    assert [int(g) for g in isqrt_floor(top, 62)] == [math.isqrt(int(v)) for v in top]


def _float_step(m, s_d, s_q, e_d, e_q):
    """The float reference (control_float.current_step) on the realised
    coefficients, from the same state: (v_d, v_q, s_d', s_q', |t|)."""
    kp, ki = m.params.coefs["cur_kp"].value, m.params.coefs["cur_ki_ts"].value
    vl = m.params.coefs["v_limit"].value
    inc_d, inc_q = ki * e_d, ki * e_q
    t_d, t_q = kp * e_d + s_d + inc_d, kp * e_q + s_q + inc_q
    mt = np.hypot(t_d, t_q)
    over = mt > vl
    s_d = np.where(over & (np.sign(inc_d) == np.sign(t_d)), s_d, s_d + inc_d)
    s_q = np.where(over & (np.sign(inc_q) == np.sign(t_q)), s_q, s_q + inc_q)
    u_d, u_q = kp * e_d + s_d, kp * e_q + s_q
    mu = np.hypot(u_d, u_q)
    k = np.where(mu > vl, vl / np.maximum(mu, 1e-300), 1.0)
    return u_d * k, u_q * k, s_d, s_q, mt, mu


def _one_step_against_float(m: mc_current_pi, n: int, seed: int):
    rng = np.random.default_rng(seed)
    vl = m.params.coefs["v_limit"].value
    smax = int(vl * 2**40)
    st = {"s_d": rng.integers(-smax, smax, n), "s_q": rng.integers(-smax, smax, n)}
    s0 = {k: v.copy() for k, v in st.items()}
    lin = m.e_linear() * 2**16
    scale = lin * rng.choice([0.01, 0.1, 0.5, 1.0, 3.0, 1e2, 1e6], n)
    f = m.i_fmt
    ref = rng.integers(f.min_code // 2, f.max_code // 2, (2, n))
    err = np.round(rng.uniform(-1, 1, (2, n)) * scale).astype(np.int64)
    cur = np.clip(ref - err, f.min_code, f.max_code)
    v_d, v_q = m.step(st, ref[0], ref[1], cur[0], cur[1])
    e = (ref - cur) * 2.0**-16
    fd, fq, fsd, fsq, mt, mu = _float_step(m, s0["s_d"] * 2.0**-40, s0["s_q"] * 2.0**-40, e[0], e[1])
    # decisions within the working format's rounding of the threshold may differ
    fw = 2.0**-m.w_fmt.f
    sure = (np.abs(mt - vl) > 2 * fw) & (np.abs(mu - vl) > 2 * fw)
    return v_d, v_q, st, fd, fq, fsd, fsq, mu > vl, sure


def test_model_within_bound_of_float_one_step():
    """From random states |s| <= v_limit and errors from a hundredth of the
    linear zone to full scale: the integrator update is the float one
    exactly (inc is exact), the output within half an lsb (unlimited) or
    2**-16 + 3 * 2**-28 (on the circle), and never outside the circle."""
    m = mc_current_pi()
    v_d, v_q, st, fd, fq, fsd, fsq, lim, sure = _one_step_against_float(m, 200_000, 3)
    assert sure.mean() > 0.99 and lim[sure].any() and (~lim[sure]).any()
    lsb = 2.0**-16
    assert np.array_equal(st["s_d"][sure] * 2.0**-40, fsd[sure])
    assert np.array_equal(st["s_q"][sure] * 2.0**-40, fsq[sure])
    bound = np.where(lim, lsb + 3 * 2.0**-m.w_fmt.f, lsb / 2)
    for got, ideal in ((v_d, fd), (v_q, fq)):
        assert np.all(np.abs(got * lsb - ideal)[sure] <= bound[sure])
    assert np.all((v_d * v_d + v_q * v_q)[lim] <= m.vl * m.vl)  # limited: never outside


def test_integrator_bounded_and_released_paper_gains():
    """The shipped gains over the bench's sequences: |s| <= v_limit + 2**-40
    at every step (the integrator SAT never acts)."""
    m = mc_current_pi()
    seq = m.sequences(50_000, seed=2)
    st = m.reset(len(seq["i_d"]))
    bound = (m.vl << (40 - 16)) + 1
    for t in range(seq["i_d"].shape[1]):
        m.step(st, *(seq[k][:, t] for k, _ in m.INPUTS))
        assert np.abs(st["s_d"]).max() <= bound and np.abs(st["s_q"]).max() <= bound


def test_no_windup_with_slow_gains(tmp_path):
    """Gains where the integrator matters (kp = 5 V/A, ki = 5000 V/(A s)):
    a long saturation (error that would need 5x the voltage, 4000 steps)
    keeps |s| <= v_limit, and when the error reverses into the linear zone
    the output leaves the circle at once -- no windup to unwind -- and the
    model still matches float math from the same state."""
    m = mc_current_pi(_gains_params(tmp_path, 5.0, 5000.0))
    n = 1
    st = m.reset(n)
    kp = m.params.coefs["cur_kp"].value
    big = np.full(n, int(5 * 0.95 / kp * 2**16))
    z = np.zeros(n, np.int64)
    vl = m.vl
    for _ in range(4000):
        v_d, v_q = m.step(st, z, big, z, z)
        assert v_d * v_d + v_q * v_q <= vl * vl
    assert abs(int(st["s_q"][0])) <= (vl << 24) + 1 and int(v_q[0]) >= vl - 2
    small = np.full(n, -int(0.2 / kp * 2**16))
    v_d, v_q = m.step(st, z, small, z, z)
    assert not st["limited"][0] and v_q[0] < vl - 100
    v_d, v_q, st2, fd, fq, fsd, fsq, lim, sure = _one_step_against_float(m, 100_000, 4)
    lsb = 2.0**-16
    bound = np.where(lim, lsb + 3 * 2.0**-m.w_fmt.f, lsb / 2)
    assert np.all(np.abs(v_q * lsb - fq)[sure] <= bound[sure])
    assert np.array_equal(st2["s_q"][sure] * 2.0**-40, fsq[sure])


def test_limit_keeps_direction_and_symmetry():
    """v(-u) = -v(u) and a huge vector is scaled onto the circle in its direction."""
    m = mc_current_pi()
    rng = np.random.default_rng(7)
    u = rng.integers(-(1 << 59), 1 << 59, (2, 50_000)) >> rng.integers(0, 40, (2, 50_000))
    a = m._realise(u[0], u[1], m.ps_fmt)
    b = m._realise(-u[0], -u[1], m.ps_fmt)
    assert np.array_equal(a[0], -b[0]) and np.array_equal(a[1], -b[1])
    ang = np.arctan2(u[1].astype(float), u[0].astype(float))
    lim = a[2]
    got = np.arctan2(a[1][lim].astype(float), a[0][lim].astype(float))
    assert np.max(np.abs(np.angle(np.exp(1j * (got - ang[lim]))))) <= 3 * 2.0**-16 / 0.95
