"""rtplan's SOLNP on what a solve meets off the happy path (issue 22): NaN or inf at line-search
trials and finite-difference probes, a stall that SOLNP's own stopping test calls converged,
bounds that are wrong or fixed, warm starts from a perturbed point, and the BFGS update's
independence of the array layout.  References: analytic optima and NumPy's formulas."""
import math

import numpy as np
import pytest
import scipy.sparse as sp

from rtplan.solver import CONVERGED, NON_FINITE, STALLED, Problem, solve
from rtplan.solver.fd import colour_columns, differences

from test_solver import BACKENDS, KNOWN, TIGHT, _problem, hs071, rosen_suzuki


# ---- 1. a non-finite point is an infinite merit, not the end of the solve -----------------------
def test_nan_beyond_a_wall_is_backed_off_from_and_reported_stalled():
    """f = (x0 - 1)^2 is NaN for x0 > 0.6 on x0 + x1 = 1: the full steps land in the NaN region.
    The line search takes those trials as infinite merits and backs off, so the solve ends on the
    finite side at the wall x0 = 0.6 (the best finite point; analytic), and, the wall not being
    a constraint the KKT residual sees (grad f = -0.8 there), as stalled, not converged."""
    def bad(x):
        f = np.nan if x[0] > 0.6 else (x[0] - 1) ** 2
        return f, np.array([x[0] + x[1] - 1]), np.array([x[1]])
    sol = solve(_problem(evaluate=bad), "solnp", max_major_iter=20, max_minor_iter=20, delta=1e-5, tolerance=1e-8)
    assert sol.status == STALLED and not sol.success and "stalled" in sol.message
    assert sol.extra["nonfinite"] > 0
    assert np.all(np.isfinite(sol.x)) and math.isfinite(sol.fun)
    assert 0.599 < sol.x[0] <= 0.6
    assert sol.eq_residual < 1e-8
    assert sol.fun == pytest.approx((sol.x[0] - 1) ** 2)


def test_a_nan_at_the_phase_1_point_is_backed_off_from():
    """From (0, 0), phase 1 steps onto x0 + x1 = 1.5 at (0.75, 0.75), where f is NaN (x0 >
    0.6): the step is halved back towards the start and the solve goes on to the analytic
    optimum of (x0 - 1)^2 + (x1 - 2)^2 on that line, (0.25, 1.25), inside the finite region."""
    seen = []

    def ev(x):
        seen.append(x.copy())
        f = np.nan if x[0] > 0.6 else (x[0] - 1) ** 2 + (x[1] - 2) ** 2
        return f, np.array([x[0] + x[1] - 1.5]), np.zeros(0)
    problem = Problem(ev, np.zeros(2), np.full(2, -5.0), np.full(2, 5.0), np.zeros(0), np.zeros(0), 1)
    sol = solve(problem, "solnp", **TIGHT)
    assert sol.status == CONVERGED
    np.testing.assert_allclose(sol.x, [0.25, 1.25], atol=1e-5)
    assert sol.extra["nonfinite"] >= 1 and any(q[0] > 0.6 for q in seen)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("row", [0, 1, 2])
def test_the_merit_of_a_non_finite_point_is_infinite(bad, row):
    """Whatever y and rho: with rho = 0 and y < 0 an inf constraint would otherwise give a merit
    of -inf, the best point of any line search."""
    from rtplan.solver.jit import merit_on_line
    F = np.array([1.0, 0.5, 0.2])                    # one objective element, one eq, one ineq
    F[row] = bad
    p, z = np.array([0.1, 0.3]), np.zeros(2)
    for y, rho in ((np.array([-1.0, -1.0]), 0.0), (np.array([1.0, 1.0]), 0.0), (z, 1.0)):
        assert merit_on_line(F, p, 1, 1, np.ones(2), z, z, 0.0, z, y, rho, 1.0) == np.inf


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_non_finite_start_is_status_2(backend):
    def bad(x):
        return np.nan, np.array([x[0] + x[1] - 1]), np.array([x[1]])
    sol = solve(_problem(evaluate=bad), backend, **TIGHT)
    assert sol.status == NON_FINITE and not sol.success and "NaN" in sol.message


def test_a_nan_probe_is_taken_again_on_the_other_side():
    """rows(x) = [x0^3, sin x1] is NaN for x0 > 0.5; at x0 = 0.5 - delta/2 the forward probe of
    column 0 is NaN: the quotient is taken backwards instead (within delta of 3 x0^2), the
    other column's forward one is untouched (cos x1)."""
    def rows(x):
        return np.array([x[0] ** 3 if x[0] <= 0.5 else np.nan, np.sin(x[1])])
    groups = colour_columns(sp.csr_matrix(np.eye(2, dtype=bool)))    # both columns in one probe
    assert groups.count == 1
    delta = 1e-6
    x = np.array([0.5 - delta / 2, 0.3])
    vals = differences(rows, x, rows(x), groups, delta, np.full(2, -1.0), np.full(2, 1.0))
    _, r, c = groups.entries
    d = dict(zip(zip(r.tolist(), c.tolist()), vals))
    assert d[(0, 0)] == pytest.approx(3 * x[0] ** 2, abs=3 * delta)
    assert d[(1, 1)] == pytest.approx(math.cos(0.3), abs=delta)


def _separable(poison_first_probe: bool = False, fixed: int | None = None, basic=(1,)):
    """min (x0 - 1)^2 + (x1 - 2)^2 + (x2 - 3)^2  s.t.  x0 + x1 + x2 = 6.5 (analytic optimum
    x_i = c_i + 1/6), with the structure rtplan's transcriptions give: elements, a pattern, a
    probes callback, rows and a basic variable."""
    state = {"calls": 0}

    def rows(x):
        return np.array([(x[0] - 1) ** 2, (x[1] - 2) ** 2, (x[2] - 3) ** 2, x.sum() - 6.5])

    def elements(x):
        F = rows(x)
        return F[:3], F[3:], np.zeros(0)

    def probes(base, XP):
        state["calls"] += 1
        FP = np.array([rows(xp) for xp in XP])
        if poison_first_probe and state["calls"] == 1:
            FP[0, 0] = np.nan                   # one probe's objective element is NaN
        return FP

    def evaluate(x):
        F = rows(x)
        return float(F[:3].sum()), F[3:], np.zeros(0)
    pattern = sp.csr_matrix(np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], bool))
    lb, ub = np.full(3, -10.0), np.full(3, 10.0)
    if fixed is not None:
        lb[fixed] = ub[fixed] = 3.0
    return Problem(evaluate, np.zeros(3), lb, ub, np.zeros(0), np.zeros(0), 1, elements=elements, pattern=pattern,
                   probes=probes, rows=rows, basic=np.array(basic)), state


def test_a_nan_probe_does_not_end_a_structured_solve():
    """A NaN in one of the grouped probes of the first Jacobian (through `Problem.probes`) is
    probed again; the solve still converges to the analytic optimum x_i = c_i + 1/6."""
    problem, state = _separable(poison_first_probe=True)
    sol = solve(problem, "solnp", **TIGHT)
    assert sol.status == CONVERGED
    np.testing.assert_allclose(sol.x, [1 + 1 / 6, 2 + 1 / 6, 3 + 1 / 6], atol=1e-5)
    assert state["calls"] >= 1 and sol.extra["nonfinite"] >= 1


# ---- 2. a stall is never converged --------------------------------------------------------------
def test_tiny_relative_progress_without_stationarity_is_stalled():
    """1e6 + sum (x - 3)^4 from x = 0 with one minor iteration per major: every major iteration
    changes f by less than 1e-4 of 1e6, so SOLNP's stopping test is met after two of them,
    far from the analytic minimum x = 3 where the gradient (4 (x - 3)^3) is still large: the
    solve is stalled, with its KKT residual above the tolerance, and never success."""
    def ev(x):
        return 1e6 + float(np.sum((x - 3.0) ** 4)), np.zeros(0), np.zeros(0)
    problem = Problem(ev, np.zeros(2), np.full(2, -5.0), np.full(2, 5.0), np.zeros(0), np.zeros(0), 0)
    sol = solve(problem, "solnp", max_major_iter=20, max_minor_iter=1, delta=1e-7, tolerance=1e-4)
    assert sol.status == STALLED and not sol.success and sol.message.startswith("stalled")
    assert sol.extra["stationarity"] > sol.extra["kkt_tolerance"] == pytest.approx(1e-2)
    assert np.max(np.abs(sol.x - 3.0)) > 0.1                   # really not at the minimum
    # the same problem given room converges, and then is stationary
    ok = solve(problem, "solnp", max_major_iter=50, max_minor_iter=50, delta=1e-7, tolerance=1e-12)
    assert ok.status == CONVERGED and ok.extra["stationarity"] <= ok.extra["kkt_tolerance"]


@pytest.mark.parametrize("name", ["powell", "wright4", "rosen_suzuki"])
def test_converged_means_stationary(name):
    """Ye's problems converge, and then at a KKT residual within the default tolerance sqrt(tol)."""
    problem, f_star, _ = KNOWN[name]()
    sol = solve(problem, "solnp", max_major_iter=100, max_minor_iter=100, delta=1e-7, tolerance=1e-8)
    assert sol.status == CONVERGED and sol.success
    assert sol.extra["stationarity"] <= sol.extra["kkt_tolerance"] == pytest.approx(1e-4)
    assert sol.fun == pytest.approx(f_star, abs=2e-4)


def test_the_kkt_residual_uses_the_multipliers_before_solnp_resets_them(monkeypatch):
    """SOLNP zeroes y when a major iteration raised f without lowering the violation; the KKT
    residual must use the subproblem's own multipliers, not the zeroed ones.  A subproblem forced
    to return x = (0.5, 0.5) (f up from 2 to 2.5, still feasible: a reset) with y = -2 on
    min (x0 - 1)^2 + (x1 - 2)^2, x0 + x1 = 1: grad f - y J' = (-1, -3) + 2 (1, 1) = (1, -1), a
    residual of 1/3 of max |grad f| = 3 (analytic); with the reset y = 0 it would read 1."""
    import rtplan.solver.solnp as SN

    def forced(self, p, F, y, H, mu, rho, max_minor):
        q = np.array([0.5, 0.5])
        self.x_last = q.copy()                 # as the real subproblem records its iterates
        return q, self.rows(q), np.array([-2.0]), H, mu
    monkeypatch.setattr(SN._SOLNP, "subproblem", forced)
    ev = lambda x: ((x[0] - 1) ** 2 + (x[1] - 2) ** 2, np.array([x[0] + x[1] - 1]), np.zeros(0))
    problem = Problem(ev, np.array([0.0, 1.0]), np.full(2, -5.0), np.full(2, 5.0), np.zeros(0), np.zeros(0), 1)
    sol = solve(problem, "solnp", max_major_iter=1, max_minor_iter=5, delta=1e-8, tolerance=1e-6)
    np.testing.assert_allclose(sol.x, [0.5, 0.5])
    assert sol.extra["stationarity"] == pytest.approx(1 / 3, abs=1e-6)
    np.testing.assert_allclose(sol.extra["warm"].y, [-2.0])


# ---- 3. bounds ----------------------------------------------------------------------------------
def _box(**over):
    p = _problem()
    for k, v in over.items():
        setattr(p, k, np.asarray(v, float))
    return p


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("over, match", [
    (dict(lb=[-5.0, 2.0], ub=[5.0, 1.0]), r"variable 1: lb 2 > ub 1"),
    (dict(lb=[-5.0, -np.inf]), r"variable 1: lb is -inf .*finite"),
    (dict(ub=[np.nan, 5.0]), r"variable 0: ub is nan"),
    (dict(x0=[0.5, np.nan]), r"variable 1: x0 is nan"),
    (dict(lb=[-5.0, -5.0, -5.0]), r"lb has shape \(3,\)"),
    (dict(ineq_lb=[1.0], ineq_ub=[1.0]), r"inequality 0: ineq_lb 1 >= ineq_ub 1"),
    (dict(ineq_ub=[np.inf]), r"inequality 0: ineq_ub is inf"),
])
def test_bad_bounds_are_a_clear_error(backend, over, match):
    with pytest.raises(ValueError, match=match):
        solve(_box(**over), backend, **TIGHT)


def test_a_start_outside_the_bounds_is_projected():
    sol = solve(_box(x0=[40.0, -40.0]), "solnp", **TIGHT)
    assert sol.status == CONVERGED
    np.testing.assert_allclose(sol.x, [0.0, 1.0], atol=1e-4)      # analytic, as from inside


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_fixed_variable_is_held_and_the_rest_solved(backend):
    """HS071 with x0 fixed at 1 (lb == ub): its optimum keeps x0 = 1, so f* is HS071's."""
    problem, f_star, x_star = hs071()
    problem.ub = problem.ub.copy()
    problem.ub[0] = 1.0
    sol = solve(problem, backend, max_major_iter=100, max_minor_iter=100, delta=1e-7, tolerance=1e-8)
    assert sol.fun == pytest.approx(f_star, abs=2e-4, rel=2e-5)
    np.testing.assert_allclose(sol.x, x_star, atol=2e-3)
    assert sol.x[0] == 1.0 and sol.extra["fixed_variables"] == 1
    if backend == "solnp":
        assert sol.status == CONVERGED


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("x1, status", [(1.0, CONVERGED), (2.0, STALLED)])
def test_every_variable_fixed(backend, x1, status):
    """Nothing to move: the one point, converged where it meets x0 + x1 = 1, else stalled."""
    ev = lambda x: ((x[0] - 1) ** 2, np.array([x[0] + x[1] - 1]), np.zeros(0))
    b = np.array([0.0, x1])
    sol = solve(Problem(ev, np.zeros(2), b, b.copy(), np.zeros(0), np.zeros(0), 1), backend, **TIGHT)
    assert sol.status == status and np.array_equal(sol.x, b)
    assert sol.fun == 1.0 and sol.eq_residual == pytest.approx(x1 - 1.0)


@pytest.mark.parametrize("basic", [(1,), (2,)])
def test_a_fixed_variable_in_a_structured_problem(basic):
    """The separable problem with x2 fixed at 3: min (x0 - 1)^2 + (x1 - 2)^2 on x0 + x1 = 3.5,
    x = (1.25, 2.25, 3) (analytic); its elements, pattern, probes, Hessian start and basic
    variable are restricted to the free ones (a fixed basic variable: the dense null space)."""
    problem, _ = _separable(fixed=2, basic=basic)
    problem.hessian0 = np.diag([2.0, 3.0, 4.0])
    sol = solve(problem, "solnp", **TIGHT)
    assert sol.status == CONVERGED
    np.testing.assert_allclose(sol.x, [1.25, 2.25, 3.0], atol=1e-6)
    assert sol.x[2] == 3.0
    assert sol.extra["warm"].H.shape == (3, 3)                    # over all the variables


# ---- 4. warm starts -----------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["hs071", "rosen_suzuki"])
def test_a_warm_start_from_a_perturbed_point_needs_fewer_evaluations(name):
    """From the optimum moved by 1e-3 (not from the optimum itself), the earlier solve's
    multipliers, Hessian and slacks reach the same optimum in fewer evaluations than a cold
    start of the same problem.  If the warm start were ignored the two would be one solve."""
    problem, f_star, x_star = {"hs071": hs071, "rosen_suzuki": rosen_suzuki}[name]()
    opts = dict(max_major_iter=100, max_minor_iter=100, delta=1e-7, tolerance=1e-8)
    first = solve(problem, "solnp", **opts)
    problem.x0 = first.x + 1e-3 * np.random.default_rng(1).standard_normal(first.x.size)
    cold = solve(problem, "solnp", **opts)
    warm = solve(problem, "solnp", **opts, warm=first.extra["warm"])
    for sol in (cold, warm):
        assert sol.status == CONVERGED
        assert sol.fun == pytest.approx(f_star, abs=2e-4, rel=2e-5)
        np.testing.assert_allclose(sol.x, x_star, atol=2e-3)
    assert warm.nfev < cold.nfev


def test_a_warm_start_of_another_shape_is_an_error():
    problem, _, _ = hs071()
    first = solve(problem, "solnp", max_major_iter=30, max_minor_iter=30, delta=1e-7, tolerance=1e-6)
    other = _problem()
    with pytest.raises(ValueError, match=r"warm start: H has shape \(5, 5\), this problem needs \(3, 3\)"):
        solve(other, "solnp", **TIGHT, warm=first.extra["warm"])


# ---- 5. the BFGS update whatever the layout -----------------------------------------------------
@pytest.mark.parametrize("layout", ["C", "F", "strided"])
def test_bfgs_update_is_applied_whatever_the_layout(layout):
    from rtplan.solver.solnp import bfgs_update
    rng = np.random.default_rng(7)
    n, k = 6, 4
    B = rng.normal(size=(n, n))
    H = B @ B.T + n * np.eye(n)
    Z = np.linalg.qr(rng.normal(size=(n, k)))[0]
    ds, dg = rng.normal(size=n), None
    dg = H @ ds + 0.1 * rng.normal(size=n)                      # positive curvature
    Hd = H @ ds
    H_ref = H - np.outer(Hd, Hd) / (ds @ Hd) + np.outer(dg, dg) / (ds @ dg)
    ZH_ref = Z.T @ H_ref @ Z

    def arrange(M):
        if layout == "C":
            return np.ascontiguousarray(M)
        if layout == "F":
            return np.asfortranarray(M)
        big = np.zeros((2 * M.shape[0], 2 * M.shape[1]))
        big[::2, ::2] = M
        return big[::2, ::2]                                     # a strided, non-contiguous view
    Hs, ZH = arrange(H), arrange(Z.T @ H @ Z)
    H_new, ZH_new = bfgs_update(Hs, ZH, Z, ds, dg)
    np.testing.assert_allclose(H_new, H_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ZH_new, ZH_ref, rtol=1e-10, atol=1e-12)
