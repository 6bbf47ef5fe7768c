"""NLP solver adapters: one `Problem`, one `Solution`, one `solve` (after qpsolvers' shape).

    minimise f(x)  s.t.  eq(x) = 0,  ineq_lb <= ineq(x) <= ineq_ub,  lb <= x <= ub

A `Problem` carries one callback that evaluates objective, equalities and inequalities at a point
together (the planner computes them from the same simulation); backends call it once per point.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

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


def solve(problem: Problem, solver: str = "solnp", **options) -> Solution:
    """Solve `problem` with the named backend (only "solnp" so far)."""
    if solver == "solnp":
        from .solnp import solve_solnp
        return solve_solnp(problem, **options)
    raise ValueError(f"unknown solver {solver!r}")
