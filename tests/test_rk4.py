"""RK4 defects (Eqs. 9-11) against a NumPy twin and an accurate integrator."""
import numpy as np
from hypothesis import given, settings, strategies as st
from scipy.integrate import solve_ivp

import reference as ref
from rtplan import kernels as K
from rtplan.transcription import substeps

A, D = np.array([0.3, 0.0, 0.0]), np.array([2.6, 2.6])


def _random_controls(rng, n):
    return np.column_stack([rng.uniform(0, 2, n), rng.uniform(-0.8, 0.8, n)])


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), nsub=st.integers(1, 5))
def test_defects_match_numpy_twin(seed, nsub):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(6, 6)) * [5, 5, 0.5, 1, 0.5, 0.5]
    U = _random_controls(rng, 6)
    Dk = np.empty((5, 6))
    S = np.empty((5, nsub, 6))
    K.defects(X, U, 0.7, nsub, 2.0, 0.5, A, D, Dk, S)
    np.testing.assert_allclose(Dk, ref.rk4_defects(X, U, 0.7, nsub, 2.0, 0.5, A, D), rtol=1e-12, atol=1e-12)


def test_single_substep_is_eq11_midpoint_average():
    """nsub = 1: k2, k3 take the input average (u_k + u_{k+1}) / 2 and k4 takes u_{k+1}."""
    x, ua, ub, h = np.array([1, 2, 0.1, 0.3, 0.2, -0.1]), np.array([1.0, 0.2]), np.array([2.0, -0.4]), 0.9
    f = lambda s, u: K.rhs(s, u[0], u[1], 2.0, 0.5, A, D)
    k1 = f(x, ua)
    k2 = f(x + h / 2 * k1, (ua + ub) / 2)
    k3 = f(x + h / 2 * k2, (ua + ub) / 2)
    k4 = f(x + h * k3, ub)
    X = np.stack([x, np.zeros(6)])
    Dk, S = np.empty((1, 6)), np.empty((1, 1, 6))
    K.defects(X, np.stack([ua, ub]), h, 1, 2.0, 0.5, A, D, Dk, S)
    np.testing.assert_allclose(-Dk[0], x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), rtol=1e-14)


def _exact(x0, U, T, tau):
    n = len(U)
    t = np.linspace(0, T, n)
    f = lambda tt, s: K.rhs(s, np.interp(tt, t, U[:, 0]), np.interp(tt, t, U[:, 1]), 2.0, tau, A, D)
    return solve_ivp(f, (0, T), x0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=t, max_step=T / (n - 1) / 8).y.T


def test_fourth_order_convergence():
    rng = np.random.default_rng(1)
    x0 = np.array([0, 0, 0, 0.2, 0, 0.0])
    U = _random_controls(rng, 9)
    exact = _exact(x0, U, 8.0, 0.5)
    err = []
    for nsub in (8, 16):
        X = K.simulate(x0, U, 1.0, nsub, 2.0, 0.5, A, D)
        err.append(np.abs(X - exact).max())
    assert 14 < err[0] / err[1] < 18   # halving the step cuts the error ~16x


def test_stiff_servo_tau_02_is_accurate_with_default_substeps():
    """tau = 0.2 s against h = 1.5 s: plain RK4 (h / tau = 7.5) is unstable; the default
    sub-steps keep the node positions within millimetres of the exact motion."""
    rng = np.random.default_rng(2)
    x0 = np.array([0, 0, 0, 0, 0, 0.0])
    U = _random_controls(rng, 21)
    h, tau = 1.5, 0.2
    exact = _exact(x0, U, h * 20, tau)
    plain = K.simulate(x0, U, h, 1, 2.0, tau, A, D)
    good = K.simulate(x0, U, h, substeps(h, tau), 2.0, tau, A, D)
    assert np.abs(plain - exact).max() > 1.0
    assert np.hypot(*(good[:, :2] - exact[:, :2]).T).max() < 5e-3


def test_simulated_nodes_have_zero_defects():
    rng = np.random.default_rng(3)
    U = _random_controls(rng, 12)
    X = K.simulate(np.array([3, 4, 0.1, 1.0, 0.1, 0.0]), U, 0.8, 3, 2.0, 0.5, A, D)
    Dk, S = np.empty((11, 6)), np.empty((11, 3, 6))
    K.defects(X, U, 0.8, 3, 2.0, 0.5, A, D, Dk, S)
    np.testing.assert_allclose(Dk, 0.0, atol=1e-13)
    np.testing.assert_allclose(S[:, -1], X[1:], atol=1e-13)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), n_tr=st.integers(0, 3), tau=st.floats(0.2, 0.8))
def test_dense_resimulation_matches_dop853(seed, n_tr, tau):
    """The dense check's fixed-step RK4 (kernels.simulate_at) against scipy's DOP853 on random
    first-order-hold controls, at sample times that fall between the nodes."""
    rng = np.random.default_rng(seed)
    A, D = np.array([0.3, 0.0, 0.5, 0.0])[:n_tr + 1], np.array([2.6, 3.0, 2.2])[:n_tr]
    t = np.cumsum(np.r_[0.0, rng.uniform(0.5, 3.0, 12)])
    U = np.column_stack([rng.uniform(-2, 2, 13), rng.uniform(-0.6, 0.6, 13)])
    x0 = np.r_[rng.uniform(-5, 5, 2), 0.1, rng.uniform(-3, 3), rng.uniform(-0.3, 0.3, n_tr)]
    te = np.sort(np.r_[rng.uniform(0, t[-1], 40), t[-1]])

    def f(tt, s):
        return ref.rhs(s, float(np.interp(tt, t, U[:, 0])), float(np.interp(tt, t, U[:, 1])), 2.0, tau, A, D)
    knots = np.unique(np.r_[t, te])                 # piecewise, so DOP853 never steps across a kink
    at = {knots[0]: x0}
    x = x0.copy()
    for a, b in zip(knots[:-1], knots[1:]):
        x = solve_ivp(f, (a, b), x, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
        at[b] = x
    expect = np.array([at[tt] for tt in te])
    got = K.simulate_at(x0, t, U, te, 0.005, 2.0, tau, A, D)
    np.testing.assert_allclose(got, expect, atol=1e-7)
