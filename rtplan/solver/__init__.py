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

Both backends check the problem first (`Problem.check`: a ValueError naming the index and the
rule) and eliminate its fixed variables (lb == ub, `Problem.without_fixed`).  `Solution.status`
has one meaning per code in both (the constants below).

Backends, one module each:  "solnp" (`solnp.py`, ours)  and  "pysolnp" (`pysolnp_backend.py`, the
reference).
"""
from __future__ import annotations

from .problem import (BudgetExceeded, Problem, CONVERGED, ITERATION_LIMIT, NON_FINITE, STOPPED, DIVERGED, STALLED, STATUS_NAMES, Solution, keep_start_if_diverged, all_fixed_solution)  # noqa: F401

BACKENDS = ("solnp", "pysolnp")      # the one home of the backends' names (settings validates against it)


def solve(problem: Problem, solver: str = "solnp", **options) -> Solution:
    """Solve `problem` with the named backend: "solnp" (rtplan's own) or "pysolnp" (the reference)."""
    if solver == "solnp":
        from .solnp import solve_solnp
        return solve_solnp(problem, **options)
    if solver == "pysolnp":
        from .pysolnp_backend import solve_pysolnp
        warm = options.pop("warm", None)        # pysolnp's binding takes no multipliers or Hessian
        options.pop("kkt_tolerance", None)      # and computes no KKT residual
        sol = solve_pysolnp(problem, **options)
        if warm is not None:
            sol.extra["warm_ignored"] = "pysolnp starts every solve from y = 0, H = I"
        return sol
    raise ValueError(f"unknown solver {solver!r}")
