"""NLP solver adapters: one `Problem`, one `Solution`, one `solve` (after qpsolvers' shape).

    minimise f(x)  s.t.  eq(x) = 0,  ineq_lb <= ineq(x) <= ineq_ub,  lb <= x <= ub

A `Problem` carries one callback that evaluates objective, equalities and inequalities at a point
together (the planner computes them from the same simulation); backends call it once per point.
A problem may also describe its structure: `elements(x)` returns the objective as a vector of
elements that sum to f, with the equalities and inequalities, and `pattern` says which variables
each of those rows depends on.  rtplan's SOLNP then differences whole groups of variables at once
(`fd`); pysolnp ignores the structure.  `probes(base, XP)`, where given, returns those rows (as
one vector each) at every finite-difference probe XP[i] of a point `base` it was evaluated at, in
one call, and may linearise costly parts of the rows about base to first order (an error below
the difference's own truncation error); `rows(x)`, where given, returns `elements`' three parts
as one vector (saving their split and concatenation at every point).  `basic`, where given,
names n_eq variables in which the equalities' Jacobian is a nonsingular square block (a
transcription's states: each defect has its own next state); rtplan's SOLNP then finds the null
space of the linearised constraints from a sparse LU of that block instead of a dense QR.

Backends, one module each:  "solnp" (`solnp.py`, ours)  and  "pysolnp" (`pysolnp_backend.py`, the
reference).
"""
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

    def residuals(self, x: np.ndarray) -> dict[str, float]:
        """Objective and the worst violation of each constraint kind at x."""
        f, eq, ineq = self.evaluate(np.asarray(x, float))
        return {
            "fun": float(f),
            "eq": float(np.max(np.abs(eq))) if eq.size else 0.0,
            "ineq": float(max(0.0, np.max(self.ineq_lb - ineq), np.max(ineq - self.ineq_ub))) if ineq.size else 0.0,
            "bounds": float(max(0.0, np.max(self.lb - x), np.max(x - self.ub))) if x.size else 0.0,
        }


@dataclass
class Solution:
    """Like scipy.optimize.OptimizeResult: x, fun, success, status, message, nit, nfev."""

    x: np.ndarray
    fun: float
    success: bool
    status: int              # 0 converged, 1 iteration limit, 2 non-finite, 3 stopped (budget/cancel), 4 diverged: start kept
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
    if sol.status not in (0, 1):
        return sol
    r0 = problem.residuals(x0)
    v0, v1 = max(r0["eq"], r0["ineq"]), max(sol.eq_residual, sol.ineq_violation)
    if v1 <= max(1e-2, 10.0 * v0):
        return sol
    return Solution(x=x0, fun=r0["fun"], success=False, status=4,
                    message=f"solve diverged (violation {v1:.1e}, start {v0:.1e}); the warm start is kept",
                    nit=sol.nit, nfev=sol.nfev, seconds=sol.seconds, eq_residual=r0["eq"],
                    ineq_violation=max(r0["ineq"], r0["bounds"]), extra=sol.extra)


BACKENDS = ("solnp", "pysolnp")


def solve(problem: Problem, solver: str = "solnp", **options) -> Solution:
    """Solve `problem` with the named backend: "solnp" (rtplan's own) or "pysolnp" (the reference)."""
    if solver == "solnp":
        from .solnp import solve_solnp
        return solve_solnp(problem, **options)
    if solver == "pysolnp":
        from .pysolnp_backend import solve_pysolnp
        options.pop("warm", None)
        return solve_pysolnp(problem, **options)
    raise ValueError(f"unknown solver {solver!r}")
