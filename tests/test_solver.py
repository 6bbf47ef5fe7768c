"""The SOLNP adapter on NLPs with known solutions."""
import time

import numpy as np
import pytest

from rtplan.solver import Problem, solve


def _problem(ineq_hi=5.0, evaluate=None):
    def ev(x):
        return (x[0] - 1) ** 2 + (x[1] - 2) ** 2, np.array([x[0] + x[1] - 1]), np.array([x[1]])
    return Problem(evaluate or ev, np.array([0.5, 0.4]), np.array([-5.0, -5.0]), np.array([5.0, 5.0]),
                   np.array([-5.0]), np.array([ineq_hi]), n_eq=1)


def test_equality_constrained_minimum():
    sol = solve(_problem(), max_major_iter=50, max_minor_iter=50, delta=1e-7, tolerance=1e-9)
    assert sol.success and sol.status == 0
    np.testing.assert_allclose(sol.x, [0.0, 1.0], atol=1e-4)      # analytic: (0, 1)
    assert sol.eq_residual < 1e-6 and sol.nfev > 0 and sol.nit > 0


def test_active_inequality():
    sol = solve(_problem(ineq_hi=0.8), max_major_iter=50, max_minor_iter=50, delta=1e-7, tolerance=1e-9)
    np.testing.assert_allclose(sol.x, [0.2, 0.8], atol=1e-4)      # analytic: y capped at 0.8 on x + y = 1
    assert sol.ineq_violation < 1e-6


def test_residuals_report_violations():
    p = _problem(ineq_hi=0.8)
    r = p.residuals(np.array([1.0, 1.0]))
    assert r["eq"] == pytest.approx(1.0) and r["ineq"] == pytest.approx(0.2) and r["fun"] == pytest.approx(1.0)


def test_deadline_stops_inside_the_solve():
    def slow(x):
        time.sleep(0.002)
        return (x[0] - 1) ** 2 + (x[1] - 2) ** 2, np.array([x[0] + x[1] - 1]), np.array([x[1]])
    sol = solve(_problem(evaluate=slow), max_major_iter=400, max_minor_iter=800, delta=1e-7, tolerance=1e-12,
                deadline=time.monotonic() + 0.05)
    assert sol.status == 3 and not sol.success and "budget" in sol.message
    assert np.all(np.isfinite(sol.x))


def test_non_finite_evaluation_is_reported():
    def bad(x):
        f = np.nan if x[0] > 0.6 else (x[0] - 1) ** 2
        return f, np.array([x[0] + x[1] - 1]), np.array([x[1]])
    sol = solve(_problem(evaluate=bad), max_major_iter=20, max_minor_iter=20, delta=1e-5, tolerance=1e-8)
    assert sol.status == 2 and "NaN" in sol.message


def test_a_diverged_solve_returns_the_warm_start(monkeypatch):
    """SOLNP can leave a good start; the adapter keeps the start when the result is far less feasible."""
    import pysolnp

    class Bad:
        optimum, converged = [4.0, 4.0], False      # violates x + y = 1 by 7
    real = pysolnp.solve

    def fake(obj, **kw):
        obj(kw["par_start_value"])
        return Bad()
    monkeypatch.setattr(pysolnp, "solve", fake)
    p = _problem()
    p.x0 = np.array([0.1, 0.9])                     # feasible start
    sol = solve(p)
    assert sol.status == 4 and "warm start is kept" in sol.message
    np.testing.assert_allclose(sol.x, [0.1, 0.9], atol=1e-5)
    assert sol.eq_residual < 1e-5
    monkeypatch.setattr(pysolnp, "solve", real)
