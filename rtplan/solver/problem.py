"""The solver's data: `Problem` (what a backend solves), `Solution` (what it returns, with its
own residuals), the status codes and the helpers both backends share.  The one home of these;
`rtplan.solver` re-exports them, and the backends import them from here (not from the package
that imports the backends, which made an import circle)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.sparse as sp

Evaluate = Callable[[np.ndarray], tuple[float, np.ndarray, np.ndarray]]


class BudgetExceeded(Exception):
    """Raised from inside a solve when its wall-clock deadline has passed."""


@dataclass
class Problem:
    evaluate: Evaluate
    x0: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    ineq_lb: np.ndarray
    ineq_ub: np.ndarray
    n_eq: int
    elements: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
    pattern: sp.spmatrix | None = None   # rows [objective elements; eq; ineq] x variables
    hessian0: np.ndarray | None = None   # positive definite start of the BFGS matrix (default I)
    probes: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None   # (base, XP) -> rows per probe
    rows: Callable[[np.ndarray], np.ndarray] | None = None   # elements' three parts as one vector
    basic: np.ndarray | None = None      # n_eq variables in which the equalities' Jacobian is nonsingular

    def check(self) -> None:
        """Raise ValueError, naming the first offending index and the rule, unless the problem's
        sizes agree, every bound is finite (SOLNP's interior step scales by the distance to its
        bounds), lb <= ub and ineq_lb < ineq_ub (an inequality with equal limits is an equality:
        state it as one), and x0 is finite.  A fixed variable, lb == ub, is allowed (the
        backends hold it there, `without_fixed`); x0 outside its bounds is projected inside."""
        n = len(self.x0)
        for name in ("lb", "ub"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"Problem.{name} has shape {np.shape(getattr(self, name))}, x0 has {n} variables")
        if np.shape(self.ineq_lb) != np.shape(self.ineq_ub) or np.ndim(self.ineq_lb) != 1:
            raise ValueError(f"Problem.ineq_lb has shape {np.shape(self.ineq_lb)} and ineq_ub {np.shape(self.ineq_ub)}"
                             " (one limit each per inequality)")
        if not 0 <= int(self.n_eq):
            raise ValueError(f"Problem.n_eq is {self.n_eq} (a count of equalities)")
        x0, lb, ub = (np.asarray(v, float) for v in (self.x0, self.lb, self.ub))
        ilo, ihi = np.asarray(self.ineq_lb, float), np.asarray(self.ineq_ub, float)
        _first("variable", ~np.isfinite(x0), "x0 is {a} (a finite start is required)", x0)
        _first("variable", ~np.isfinite(lb), "lb is {a} (bounds must be finite)", lb)
        _first("variable", ~np.isfinite(ub), "ub is {a} (bounds must be finite)", ub)
        _first("variable", lb > ub, "lb {a:g} > ub {b:g} (lb <= ub is required)", lb, ub)
        _first("inequality", ~np.isfinite(ilo), "ineq_lb is {a} (inequality limits must be finite)", ilo)
        _first("inequality", ~np.isfinite(ihi), "ineq_ub is {a} (inequality limits must be finite)", ihi)
        _first("inequality", ilo >= ihi, "ineq_lb {a:g} >= ineq_ub {b:g} (ineq_lb < ineq_ub is required;"
               " an inequality with equal limits is an equality)", ilo, ihi)

    def without_fixed(self) -> tuple["Problem", np.ndarray] | None:
        """None when no variable is fixed (lb == ub), else (the problem in the free variables
        alone, with the fixed ones held at their bound in every callback, and the free mask).

        A fixed variable can never lie strictly inside its bounds, as SOLNP's interior steps and
        pysolnp require: it is eliminated.  Only a problem with fixed variables pays the
        expansion of each point (and of each probe batch) to the full vector."""
        lb, ub = np.asarray(self.lb, float), np.asarray(self.ub, float)
        fixed = lb == ub
        if not fixed.any():
            return None
        free = ~fixed
        full = lb.copy()
        idx = np.flatnonzero(free)

        def expand(z):
            x = full.copy()
            x[idx] = z
            return x

        def expand_many(Z):
            X = np.repeat(full[None], Z.shape[0], axis=0)
            X[:, idx] = Z
            return X
        wrap = lambda fn: None if fn is None else (lambda z: fn(expand(z)))
        probes = None if self.probes is None else (lambda base, XP: self.probes(expand(base), expand_many(XP)))
        basic = None
        if self.basic is not None and not fixed[np.asarray(self.basic, np.int64)].any():
            basic = (np.cumsum(free) - 1)[np.asarray(self.basic, np.int64)]
        return Problem(lambda z: self.evaluate(expand(z)), np.asarray(self.x0, float)[free], lb[free], ub[free],
                       self.ineq_lb, self.ineq_ub, self.n_eq, elements=wrap(self.elements),
                       pattern=None if self.pattern is None else sp.csc_matrix(self.pattern)[:, idx],
                       hessian0=None if self.hessian0 is None else np.asarray(self.hessian0)[np.ix_(idx, idx)],
                       probes=probes, rows=wrap(self.rows), basic=basic), free

    def residuals(self, x: np.ndarray) -> dict[str, float]:
        """Objective and the worst violation of each constraint kind at x."""
        f, eq, ineq = self.evaluate(np.asarray(x, float))
        return {
            "fun": float(f),
            "eq": float(np.max(np.abs(eq))) if eq.size else 0.0,
            "ineq": float(max(0.0, np.max(self.ineq_lb - ineq), np.max(ineq - self.ineq_ub))) if ineq.size else 0.0,
            "bounds": float(max(0.0, np.max(self.lb - x), np.max(x - self.ub))) if x.size else 0.0,
        }


def _first(kind: str, bad: np.ndarray, rule: str, a: np.ndarray, b: np.ndarray | None = None) -> None:
    """ValueError naming the first index where `bad` holds (a `check` rule)."""
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"Problem: {kind} {i}: " + rule.format(a=a[i], b=b[i] if b is not None else None))


# Solution.status values (one meaning each, for both backends):
CONVERGED = 0     # the tolerance met, feasible, and (solnp) stationary: KKT residual <= kkt_tolerance
ITERATION_LIMIT = 1   # the major-iteration cap reached before the tolerance was met, or a numerical breakdown
                  # of the subproblem ("stopped: no interior step found"); x the last accepted iterate
NON_FINITE = 2    # solnp: the START point's rows are NaN or inf; pysolnp: any NaN or inf (it cannot back off)
STOPPED = 3       # the deadline passed or should_stop asked to stop (budget / cancel); x the last accepted iterate
DIVERGED = 4      # the result was far less feasible than the start, which is returned instead
STALLED = 5       # solnp: the steps became tiny (SOLNP's own stopping test met) at a point that is not a
                  # KKT point: its KKT residual (extra["stationarity"]) above kkt_tolerance, or its
                  # constraints violated by more than 10 tolerance; never `success`
STATUS_NAMES = {CONVERGED: "converged", ITERATION_LIMIT: "iteration limit", NON_FINITE: "non-finite",
                STOPPED: "stopped", DIVERGED: "diverged", STALLED: "stalled"}


@dataclass
class Solution:
    """Like scipy.optimize.OptimizeResult: x, fun, success, status, message, nit, nfev.

    `status` (the constants above): 0 converged, 1 iteration limit (or the subproblem broke down),
    2 non-finite (solnp: at the start point only; a NaN or inf at a line-search trial or a
    finite-difference probe counts as an infinite merit and the search backs off), 3 stopped by
    the budget or a cancel, 4 diverged (the start kept), 5 stalled (tiny steps without
    stationarity or feasibility).  `success` is status == 0.

    rtplan's SOLNP also reports in `extra`: "stationarity" (the KKT residual at x: max |grad f -
    J'y| over the variables off their bounds, relative to max(1, max |grad f|), with the last
    subproblem's multipliers), "kkt_tolerance" (what converged needs it at or below),
    "nonfinite" (evaluations, trial points and probes, whose rows were NaN or inf),
    "fixed_variables" (variables with lb == ub, held there and eliminated), "warm" (a
    `solnp.WarmStart` for a solve of the same shape, with statuses 0, 1 and 5, else None),
    "major_iterations", "jacobians", "groups", "hessian_resets", "retreats".
    """

    x: np.ndarray
    fun: float
    success: bool
    status: int              # see the status constants above
    message: str
    nit: int                 # gradient sweeps (one per major and per minor iteration)
    nfev: int                # point evaluations
    seconds: float
    eq_residual: float = float("nan")
    ineq_violation: float = float("nan")
    extra: dict = field(default_factory=dict)


def keep_start_if_diverged(problem: Problem, sol: Solution, x0: np.ndarray) -> Solution:
    """Return the start instead of a result far less feasible than it (status 4).

    SOLNP can walk away from a good warm start (seen with pysolnp: a converged Phase-4 point,
    violation 2e-5, became violation 17 in Phase 5).  A result whose violation exceeds both 1e-2
    and ten times the start's is rejected, so the next phase starts from the better point.
    """
    if sol.status not in (CONVERGED, ITERATION_LIMIT, STALLED):
        return sol
    r0 = problem.residuals(x0)
    v0, v1 = max(r0["eq"], r0["ineq"]), max(sol.eq_residual, sol.ineq_violation)
    if v1 <= max(1e-2, 10.0 * v0):
        return sol
    return Solution(x=x0, fun=r0["fun"], success=False, status=DIVERGED,
                    message=f"solve diverged (violation {v1:.1e}, start {v0:.1e}); the warm start is kept",
                    nit=sol.nit, nfev=sol.nfev, seconds=sol.seconds, eq_residual=r0["eq"],
                    ineq_violation=max(r0["ineq"], r0["bounds"]), extra=sol.extra)


def all_fixed_solution(problem: Problem, tolerance: float) -> Solution:
    """The solution of a problem whose every variable is fixed (lb == ub): its one point,
    converged when it meets the constraints to 10 tolerance (as a solve must), else stalled."""
    x = np.asarray(problem.lb, float).copy()
    r = problem.residuals(x)
    viol = max(r["eq"], r["ineq"])
    ok = viol <= 10 * tolerance
    return Solution(x=x, fun=r["fun"], success=ok, status=CONVERGED if ok else STALLED,
                    message="converged" if ok else f"stalled: every variable is fixed and the constraints are "
                    f"violated by {viol:.1e}", nit=0, nfev=1, seconds=0.0, eq_residual=r["eq"],
                    ineq_violation=r["ineq"], extra={"fixed_variables": len(x), "stationarity": 0.0, "warm": None})


