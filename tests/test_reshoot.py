"""Re-shooting a reversing plan closed-loop (rtplan.reshoot): a reverse with two trailers whose
nodes come from a coarse integration jackknifes when its controls are re-simulated from the start;
re-shot, its controls re-simulated by scipy (DOP853 on tests/reference.py's model, not the
planner's RK4) give its own states, which stay on the plan's path, and it ends at rest."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from conftest import EXAMPLES
from reference import rhs
from rtplan import kernels as K
from rtplan.phases import Trajectory
from rtplan.reshoot import reshoot, reverses_with_trailers
from rtplan.scenario import load_scenario


def _foh(t, U):
    return lambda tt: (np.interp(tt, t, U[:, 0]), np.interp(tt, t, U[:, 1]))


def _replay(v, x0, t, U):
    """States at the node times t of the controls U (first-order hold) from x0, by scipy."""
    u = _foh(t, U)
    f = lambda tt, s: rhs(s, *u(tt), v.d0, v.tau, v.a, v.d)
    return solve_ivp(f, (0.0, t[-1]), x0, method="DOP853", rtol=1e-10, atol=1e-10, t_eval=t).y.T


@pytest.fixture(scope="module")
def case():
    """paper_reverse_bay's truck with two drawbar trailers: a forward S-curve from the straightened
    vehicle, integrated with one RK4 step per 1 s node (a transcription's error), played backwards
    in time: a 24 m reverse plan of 25 nodes ending straightened at rest."""
    sc = load_scenario(EXAMPLES / "paper_reverse_bay.toml")
    v = sc.vehicle
    t = np.linspace(0.0, 24.0, 25)
    u1 = np.minimum(1.0, np.minimum(t, t[-1] - t) / 2.0)
    u2 = 0.3 * np.sin(2 * math.pi * t / t[-1]) * (t < 20.0)
    X = np.empty((len(t), v.n_states))
    X[0] = np.array([10.0, 10.0, 0.0, 0.0] + [0.0] * v.n_trailers)
    out, subs = np.empty(v.n_states), np.empty((1, v.n_states))
    for k in range(len(t) - 1):
        K.rk4_interval(X[k], np.array([u1[k], u2[k]]), np.array([u1[k + 1], u2[k + 1]]), 1.0, 1, v.d0, v.tau,
                       v.a, v.d, out, subs)
        X[k + 1] = out
    Xr, Ur = X[::-1].copy(), np.column_stack([-u1[::-1], X[::-1, 2]])
    start = Xr[0].copy()
    from dataclasses import replace
    return replace(sc, start=start, obstacles=[], workspace=None), Trajectory(Xr, Ur, float(t[-1]))


def test_the_reverse_jackknifes_open_loop_and_the_re_shot_plan_replays(case):
    sc, plan = case
    v = sc.vehicle
    assert reverses_with_trailers(sc, plan)
    open_loop = _replay(v, plan.X[0], plan.t, plan.U)
    assert np.max(np.abs(open_loop[:, 4:] - plan.X[:, 4:])) > 0.2          # the instability
    shot = reshoot(sc, plan)
    assert shot.U[0, 0] == 0.0 and shot.U[-1, 0] == 0.0 and shot.T == pytest.approx(plan.T)
    np.testing.assert_allclose(shot.X[0], plan.X[0])
    again = _replay(v, shot.X[0], shot.t, shot.U)
    assert np.max(np.abs(again - shot.X)) < 1e-3       # its controls give its states (the open loop: > 0.2)
    # on the plan's R0 path: every driven R0 within 0.15 m of the plan's polyline (densely sampled)
    dense = np.vstack([np.linspace(p, q, 20) for p, q in zip(plan.X[:-1, :2], plan.X[1:, :2])])
    gap = np.min(np.hypot(*(shot.X[:, None, :2] - dense[None, :, :]).transpose(2, 0, 1)), axis=1)
    assert gap.max() < 0.15
    assert np.max(np.abs(shot.X[:, 4:])) < np.max(np.abs(plan.X[:, 4:])) + 0.1
    assert np.hypot(*(shot.X[-1, :2] - plan.X[-1, :2])) < 0.1
