"""The plan-following feedback law (rtplan.tracker): its model twin, its gains, and closed-loop
stability of a straight reverse with two trailers, integrated by scipy (not the tracker's RK4)."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rtplan import kernels as K
from rtplan.plot import axle_points as plot_axle_points
from rtplan.tracker import Reference, Tracker, axle_points, rhs_batch, segments
from conftest import EXAMPLES


@pytest.fixture(scope="module")
def bay_vehicle():
    from rtplan.scenario import load_scenario
    return load_scenario(EXAMPLES / "paper_reverse_bay.toml").vehicle     # truck + two drawbar trailers


def straight_reverse(v, length=30.0, speed=1.0, y=10.0):
    """Node times, states, speed and steering of reversing straight along y at `speed`."""
    T = length / speed
    t = np.linspace(0.0, T, 61)
    X = np.zeros((len(t), v.n_states))
    X[:, 0] = 40.0 - speed * t
    X[:, 1] = y
    return t, X, -speed * np.ones_like(t), np.zeros_like(t)


def test_rhs_batch_is_the_kernel_model(bay_vehicle):
    v = bay_vehicle
    rng = np.random.default_rng(1)
    S = rng.uniform(-0.8, 0.8, (20, v.n_states))
    u1, u2 = rng.uniform(-2, 2, 20), rng.uniform(-0.8, 0.8, 20)
    ref = np.array([K.rhs(S[i], u1[i], u2[i], v.d0, v.tau, v.a, v.d) for i in range(20)])
    assert np.allclose(rhs_batch(S, u1, u2, v.d0, v.tau, v.a, v.d), ref, atol=1e-12)


def test_axle_points_match_the_plot_geometry(bay_vehicle):
    v = bay_vehicle
    S = np.random.default_rng(2).uniform(-0.7, 0.7, (5, v.n_states))
    assert np.allclose(axle_points(S, v.a, v.d), np.stack([plot_axle_points(s, v) for s in S]))


def test_segments_split_at_cusps_only():
    u = np.array([0.0, 1.0, 2.0, 0.0, 0.0, -1.0, -1.0, 0.0, 1.0, 0.0])
    assert segments(u).tolist() == [0, 0, 0, 0, 0, 1, 1, 1, 2, 2]
    assert segments(np.array([0.0, 1.0, 0.0, 1.0])).tolist() == [0, 0, 0, 0]


def test_gains_make_the_reversing_linearisation_stable(bay_vehicle):
    """On a straight reverse the one-period map is open-loop unstable (spectral radius > 1: the
    trailers jackknife); A - B K, with the Riccati gains from the middle of the plan, is stable."""
    from rtplan.tracker import linearise
    v = bay_vehicle
    ref = Reference.from_plan(v, *straight_reverse(v))
    A, B = linearise(ref.X, ref.u1, ref.u2, np.diff(ref.t), v.d0, v.tau, v.a, v.d)
    k = len(ref.t) // 2
    # the articulation block of the open-loop map
    assert max(abs(np.linalg.eigvals(A[k][4:, 4:]))) > 1.0 + 1e-4
    # the closed-loop map, without the along-track state (x, which no steering can move)
    cl = (A[k] - np.outer(B[k], ref.gains[k]))[1:, 1:]
    assert max(abs(np.linalg.eigvals(cl))) < 1.0 - 1e-3


def simulate(v, ref, x0, closed: bool, seconds: float, dt=0.05):
    """The model (scipy RK45) under the tracker (or the plan's controls) at 1 / dt Hz."""
    tr = Tracker.for_vehicle(ref, v)
    x = np.array(x0, float)
    out = [x.copy()]
    for k in range(int(round(seconds / dt))):
        if closed:
            u1, u2 = tr.control(x)
        else:
            u1, u2 = float(np.interp(k * dt, ref.t, ref.u1)), 0.0
        sol = solve_ivp(lambda _t, s: K.rhs(s, u1, u2, v.d0, v.tau, v.a, v.d), (0.0, dt), x, rtol=1e-8, atol=1e-10)
        x = sol.y[:, -1]
        out.append(x.copy())
    return np.array(out)


def test_closed_loop_articulation_decays_reversing_with_two_trailers(bay_vehicle):
    """An articulation offset on a straight reverse: the law brings it back (and the vehicle onto
    its line); holding the plan's zero steering, the offset grows (the trailers jackknife)."""
    v = bay_vehicle
    ref = Reference.from_plan(v, *straight_reverse(v))
    x0 = ref.X[0].copy()
    x0[4], x0[5] = 0.08, -0.05
    closed = simulate(v, ref, x0, True, 20.0)
    opened = simulate(v, ref, x0, False, 20.0)
    a0 = np.max(np.abs(x0[4:]))
    assert np.max(np.abs(closed[-1, 4:])) < 0.1 * a0            # decays
    assert np.max(np.abs(closed[-1, 3])) < 0.01                  # straight again
    assert abs(closed[-1, 1] - 10.0) < 0.05                      # back on its line
    assert np.max(np.abs(opened[-1, 4:])) > 3.0 * a0             # grows without the law
    assert np.all(np.isfinite(closed))
