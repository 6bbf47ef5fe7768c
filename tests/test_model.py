"""Kinematics kernel against its NumPy twin, the paper's Eq. (2) and analytic steady states."""
import math

import numpy as np
from hypothesis import given, settings, strategies as st
from scipy.integrate import solve_ivp

import reference as ref
from rtplan import kernels as K

angle = st.floats(-1.0, 1.0)


@settings(max_examples=200, deadline=None)
@given(n=st.integers(0, 3), phis=st.lists(angle, min_size=7, max_size=7), u1=st.floats(-3, 3), u2=angle,
       a=st.lists(st.floats(-0.5, 1.0), min_size=4, max_size=4), d=st.lists(st.floats(0.5, 6.0), min_size=3, max_size=3))
def test_rhs_matches_numpy_twin(n, phis, u1, u2, a, d):
    s = np.array([phis[0] * 10, phis[1] * 10, phis[2], phis[3] * 3] + phis[4:4 + n])
    a, d = np.array(a[:n + 1]), np.array(d[:n])
    got = K.rhs(s, u1, u2, 2.0, 0.5, a, d)
    np.testing.assert_allclose(got, ref.rhs(s, u1, u2, 2.0, 0.5, a, d), rtol=1e-12, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(s=st.lists(angle, min_size=6, max_size=6), u1=st.floats(-3, 3), u2=angle)
def test_two_trailers_on_axle_is_paper_eq2(s, u1, u2):
    s = np.array(s)
    got = K.rhs(s, u1, u2, 2.0, 0.5, np.array([0.3, 0.0, 0.0]), np.array([2.6, 2.4]))
    np.testing.assert_allclose(got, ref.paper_eq2(s, u1, u2, 2.0, 0.5, 0.3, 2.6, 2.4), rtol=1e-12, atol=1e-12)


def _drive(s0, u1, u2, T, a, d, d0=2.0, tau=0.5):
    f = lambda t, s: K.rhs(s, u1, u2, d0, tau, a, d)
    return solve_ivp(f, (0, T), s0, method="DOP853", rtol=1e-11, atol=1e-11).y[:, -1]


def test_straight_driving_keeps_articulation_zero():
    a, d = np.array([0.3, 0.2, 0.0, 0.0]), np.array([2.6, 2.6, 3.0])
    s = _drive(np.array([1.0, 2.0, 0.0, 0.4, 0, 0, 0]), 1.5, 0.0, 20.0, a, d)
    np.testing.assert_allclose(s[4:], 0.0, atol=1e-12)
    np.testing.assert_allclose(s[:2], [1 + 30 * math.cos(0.4), 2 + 30 * math.sin(0.4)], atol=1e-9)


def test_steady_turn_settles_at_analytic_articulation():
    """Constant steering phi0 -> R0 on a circle of radius d0 / tan(phi0); every trailer settles
    where its axle moves on the tangent: r_i^2 = r_{i-1}^2 + a_{i-1}^2 - d_i^2."""
    a, d, d0, phi0 = np.array([0.3, 0.0, 0.5]), np.array([2.6, 2.6]), 2.0, 0.35
    s = _drive(np.array([0, 0, phi0, 0, 0, 0.0]), 1.0, phi0, 150.0, a, d, d0)
    r0 = d0 / math.tan(phi0)
    r1 = math.sqrt(r0 ** 2 + a[0] ** 2 - d[0] ** 2)
    r2 = math.sqrt(r1 ** 2 + a[1] ** 2 - d[1] ** 2)
    expect = [math.atan2(a[0], r0) + math.atan2(d[0], r1), math.atan2(a[1], r1) + math.atan2(d[1], r2)]
    np.testing.assert_allclose(s[4:], expect, atol=1e-8)
    np.testing.assert_allclose(K.steady_articulation(r0, d0, a, d), expect, atol=1e-12)
    # and the turn radius of R0 itself
    np.testing.assert_allclose(math.hypot(s[0], s[1] - r0), r0, atol=1e-8)


def test_extreme_states_stay_finite():
    a, d = np.array([0.3, 0.0, 0.0, 0.0]), np.array([2.6, 2.6, 2.6])
    s = np.array([1e4, -1e4, 1.047, 2 * math.pi * 50 + 0.3, 1.047, -1.047, 1.047])
    out = K.rhs(s, 3.0, -1.047, 2.0, 0.5, a, d)
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out, ref.rhs(s, 3.0, -1.047, 2.0, 0.5, a, d), rtol=1e-9, atol=1e-9)
