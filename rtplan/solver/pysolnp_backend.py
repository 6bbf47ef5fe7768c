"""SOLNP backend (the `pysolnp` package), with the quirks of ../shared/notes-pysolnp.md handled here.

* pysolnp calls obj, eq and ineq in that order at every point, each with a fresh list: we
  evaluate the problem once in obj and serve eq and ineq from that result.
* The start must be a Python list strictly inside the bounds; we nudge it inwards.
* Every option is passed explicitly (the documented defaults are not the binding's).
* pysolnp reports no iteration count; we count gradient sweeps from the evaluation pattern
  (each forward-difference sweep probes coordinates 0, 1, 2, ... in turn; a point that differs
  from the previous one in exactly coordinates 0 and 1 marks one sweep, one per major and per
  minor iteration).
* An exception raised in a callback propagates out of `pysolnp.solve`: that is how a deadline
  or a non-finite kernel result stops a solve; the last iterate seen is returned then.  So
  here any NaN or inf is status 2 (pysolnp's line search cannot take it as an infinite merit,
  as rtplan's SOLNP does), and there is no stall status: pysolnp computes no KKT residual.
* pysolnp keeps no Hessian between solves and can walk away from a good warm start: a result
  far less feasible than its start is replaced by the start (`keep_start_if_diverged`, status 4).
"""
from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np
import pysolnp

from .problem import BudgetExceeded, Problem, Solution, all_fixed_solution, keep_start_if_diverged


class _NonFinite(Exception):
    pass


def solve_pysolnp(problem: Problem, *, max_major_iter: int = 10, max_minor_iter: int = 10,
                delta: float = 1e-5, tolerance: float = 1e-4, rho: float = 1.0,
                deadline: float | None = None, should_stop: Callable[[], str | None] | None = None) -> Solution:
    """Run pysolnp on `problem`.

    `deadline` is a time.monotonic() value after which the solve stops; `should_stop` is asked
    at every evaluation and stops the solve when it returns a reason (e.g. a cancelled request).
    The problem is checked first (`Problem.check`); fixed variables (lb == ub) are eliminated
    (`Problem.without_fixed`), as pysolnp needs a start strictly inside every bound.
    """
    problem.check()
    reduced = problem.without_fixed()
    if reduced is not None:
        small, free = reduced
        if not free.any():
            return all_fixed_solution(problem, tolerance)
        sol = solve_pysolnp(small, max_major_iter=max_major_iter, max_minor_iter=max_minor_iter, delta=delta,
                            tolerance=tolerance, rho=rho, deadline=deadline, should_stop=should_stop)
        x = np.asarray(problem.lb, float).copy()
        x[free] = sol.x
        sol.x = x
        sol.extra["fixed_variables"] = int(np.count_nonzero(~free))
        return sol
    lb = np.asarray(problem.lb, float)
    ub = np.asarray(problem.ub, float)
    span = ub - lb
    x0 = np.clip(np.asarray(problem.x0, float), lb + 1e-6 * span, ub - 1e-6 * span)

    state = {"x": None, "eq": None, "ineq": None, "nfev": 0, "nit": 0, "iterate": x0.copy()}

    def obj(p):
        if deadline is not None and time.monotonic() > deadline:
            raise BudgetExceeded("time budget exhausted inside the solve")
        if should_stop is not None:
            why = should_stop()
            if why:
                raise BudgetExceeded(why)
        x = np.fromiter(p, float, len(p))
        prev = state["x"]
        if prev is not None:
            diff = np.flatnonzero(x != prev)
            if diff.size == 2 and diff[0] == 0 and diff[1] == 1:
                state["nit"] += 1          # the probe of coordinate 1 follows that of coordinate 0
            elif diff.size > 2:
                state["iterate"] = x       # not a finite-difference probe: a trial or new iterate
        f, eq, ineq = problem.evaluate(x)
        state["nfev"] += 1
        if not (math.isfinite(f) and np.all(np.isfinite(eq)) and np.all(np.isfinite(ineq))):
            raise _NonFinite()
        state["x"], state["eq"], state["ineq"] = x, eq, ineq
        return float(f)

    def eq_func(p):
        return state["eq"].tolist()

    def ineq_func(p):
        return state["ineq"].tolist()

    t0 = time.perf_counter()
    kwargs = dict(par_start_value=x0.tolist(), par_lower_limit=lb.tolist(), par_upper_limit=ub.tolist(),
                  rho=rho, max_major_iter=max_major_iter, max_minor_iter=max_minor_iter, delta=delta,
                  tolerance=tolerance, debug=False)
    if problem.n_eq:
        kwargs.update(eq_func=eq_func, eq_values=[0.0] * problem.n_eq)
    if len(problem.ineq_lb):
        kwargs.update(ineq_func=ineq_func, ineq_lower_bounds=list(map(float, problem.ineq_lb)),
                      ineq_upper_bounds=list(map(float, problem.ineq_ub)))
    status, message = 0, "converged"
    try:
        res = pysolnp.solve(obj, **kwargs)
        x = np.asarray(res.optimum, float)
        if not np.all(np.isfinite(x)):
            x, status, message = state["iterate"], 2, "solver returned a non-finite optimum"
        elif not res.converged:
            status, message = 1, "iteration limit reached before the tolerance was met"
    except BudgetExceeded as e:
        x, status, message = state["iterate"], 3, str(e)
    except _NonFinite:
        x, status, message = state["iterate"], 2, "a kernel returned NaN or inf"
    seconds = time.perf_counter() - t0
    nfev, nit = state["nfev"], state["nit"]
    r = problem.residuals(x)
    sol = Solution(x=x, fun=r["fun"], success=status == 0, status=status, message=message, nit=nit,
                   nfev=nfev, seconds=seconds, eq_residual=r["eq"], ineq_violation=max(r["ineq"], r["bounds"]))
    return keep_start_if_diverged(problem, sol, x0)
