"""rtplan's own SOLNP: Ye's augmented-Lagrangian method (1989) for the structure of our NLPs.

    minimise f(x)  s.t.  eq(x) = 0,  ineq_lb <= ineq(x) <= ineq_ub,  lb <= x <= ub

The algorithm is that of Ye's SOLNP user's guide as the R package Rsolnp writes it (solnp.R,
subnp.R): inequalities get slacks s, p = [s; x], c(p) = [eq(x); ineq(x) - s].

Major iteration (`solve_solnp`): when there are equalities, scale f by |f| and all of them by
one max|eq|; solve the linearly constrained subproblem; adapt the penalty rho from the change of
||c|| (t3 < 10 tol: rho = 0; t3 < 5 t2: rho / 5; t3 > 10 t2: rho = 5 max(rho, sqrt tol)); reset
y and H to their diagonal when nothing improved; stop when ||(relative change of f, ||c||)|| <= tol
(SOLNP's test, which we then check for stationarity: converged or stalled, below).

Subproblem (`_subproblem`, Robinson's linearly constrained Lagrangian):
    min  f(p) - y'r(p) + rho ||r(p)||^2   s.t.  A p = b,  bounds,     r = c(p) - A p + b
  a. A = dc/dp and grad f by finite differences at the major iterate;
  b. phase 1: when the linearisation is infeasible, an affine-scaling step on an artificial
     variable moves p towards A p = b inside the bounds (at most 10 steps);
  c. minor iterations: grad of the augmented Lagrangian, BFGS update of H (skipped unless the
     curvature is positive), the interior step u = -M^-1 (g - A'y) with M = H + mu diag(1/gap^2)
     and A u = 0, mu / 10 then * 3 until p + u is strictly inside the bounds, and the
     three-point line search on the merit function.

What we changed against Rsolnp and pysolnp (the numbers are on the paper-like phases):
  * Derivatives come from grouped forward differences (`fd.differences`): the Jacobian of the
    objective's elements and of every constraint from 2q + 1 probes instead of n, and the
    gradient of the augmented Lagrangian follows from it analytically,
        grad L = [0; grad f - (J - A)'(y - 2 rho r)],
    where SOLNP differences L itself one variable at a time.  A problem with `probes` gets all
    of a Jacobian's probe points in one call (the planner evaluates them in one kernel call and
    may linearise costly terms about the base point: its collision cost).
  * Linear algebra for the structure, never an explicit inverse: the interior step is solved in
    the null space of A, one basis per subproblem - from a sparse LU of the block of A in the
    problem's basic variables (`Problem.basic`, a transcription's states) and a QR of the
    resulting N x (N - m) basis, or else from a Householder QR of the dense A' (pivoted only when
    A is near rank-deficient) - and then per Levenberg trial only a Cholesky of the (N - m)-square
    reduced matrix (its Z'D^2Z by syrk); the phase-1 system by Cholesky of A D^2 A' (formed over
    A's sparse columns; least squares as the fallback for a rank-deficient A); BFGS updates of H
    and Z'HZ in place (ger); a minor iteration's gradient from the Jacobian's entries; the merit,
    the interior test and the probe points in small Numba kernels (`jit`), where NumPy's call
    overhead exceeded the arithmetic.
  * The BFGS matrix may start from the problem's own curvature (`Problem.hessian0`, e.g. the exact
    Hessian of an objective's quadratic terms plus I) instead of I.
  * Warm starts: the `Solution` carries multipliers, Hessian, mu, rho and slacks
    (`extra["warm"]`, a `WarmStart`); a solve of the same shape starts from them (`warm=`),
    with its slacks moved 1e-6 of their range inside their limits (as x0 is) and a penalty of
    at least the cold start's (a converged solve ends with rho ~ 0).  A warm start of another
    shape is a ValueError, never dropped: interpolate it before the call.
  * Bounds are checked before a solve (`Problem.check`: finite, lb <= ub, ineq_lb < ineq_ub,
    a finite x0; a ValueError naming the index and the rule); x0 is projected inside them;
    fixed variables (lb == ub), which no interior step can move, are eliminated and returned on
    their bound (`Problem.without_fixed`).
  * Feasibility restoration: SOLNP stops once ||c|| and the change of f are below tol, which
    leaves equality residuals of 1e-6 to 1e-4.  A converged solve ends with one Gauss-Newton
    projection onto the equalities (the minimum-norm step J dx = -eq from one more grouped
    Jacobian, `_restore_feasibility`), kept only if it lowers the residual, keeps every bound
    and inequality and leaves f unchanged to within tol; residuals fall to ~1e-9.
  * Safeguards against SOLNP's known stalls, chosen on the examples' collision phases (five
    start perturbations of 1e-7 m per example gave final costs up to 2.4 times the median and
    one failed plan in six): convergence needs the tolerance met in `CALM_MAJORS` consecutive
    major iterations, not one; a major iteration that more than doubles the objective while
    the violation grows (the phase-1 step thrown deep into an obstacle) is undone, with y and
    H reset and rho raised to max(10 rho, 1); a reduced Hessian that rounding made indefinite
    restarts BFGS from its diagonal instead of ending the solve.
  * Honest status (the codes are `Solution`'s): "converged" (0) needs SOLNP's test met in
    `CALM_MAJORS` major iterations, the constraints within 10 tol and the KKT residual
    (`_stationarity`, with the last subproblem's multipliers taken before SOLNP may reset them)
    at most kkt_tolerance (default sqrt(tol)); the same test met without those is "stalled"
    (5), never converged.  A NaN or inf at a line-search trial, a phase-1 point or a probe is
    an infinite merit (`jit.merit_on_line`; Rsolnp's 1e24): the search backs off, a probe is
    taken again (`fd.differences`); only a non-finite start point is status 2.  A deadline or
    cancellation is status 3 with the last accepted iterate.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg import blas, lapack
from threadpoolctl import threadpool_limits

from .problem import (CONVERGED, ITERATION_LIMIT, NON_FINITE, STALLED, STOPPED, BudgetExceeded, Problem, Solution,
               all_fixed_solution, keep_start_if_diverged)
from .fd import Groups, colour_columns, dense_groups, differences, jacobian
from .jit import merit_on_line, normal_matrix, strictly_inside

_EPS = np.finfo(float).eps
# Convergence needs the tolerance met in this many consecutive major iterations: one calm major
# iteration after a poor subproblem is common on the collision phases (measured below).
CALM_MAJORS = 2
# A major iteration that more than doubles the objective while the constraint violation grows is
# undone, at most this many times per solve (see `_solve`).
MAX_RETREATS = 3
# Floor of the Levenberg parameter: SOLNP divides mu by ten at every minor iteration, and after a
# hundred calm ones (mu ~ 1e-55 was seen) sixty tripling trials can no longer grow it back to a
# step that stays inside the bounds ("no interior step found" on three_trailers' Phase 3).
_MU_MIN = 1e-14
# A phase-1 point whose rows are not finite is moved halfway back towards the subproblem's start,
# at most this many times (then the subproblem starts where it is).
_BACK_OFF = 8


class _NonFinite(Exception):
    pass


class _Singular(Exception):
    pass


class _NotPositiveDefinite(_Singular):
    def __init__(self):
        super().__init__("the reduced Hessian approximation is not positive definite")


@dataclass
class WarmStart:
    """What a solve of the same shape can start from (`Solution.extra["warm"]`): the last
    subproblem's multipliers y (one per constraint row, unscaled) and BFGS matrix H over p =
    [slacks; variables] (unscaled), the Levenberg mu, the final penalty rho and the slacks s.
    A warm solve starts with mu = max(10 mu, 1e-3), rho = max(its rho option, rho)."""

    y: np.ndarray
    H: np.ndarray
    mu: float
    rho: float
    s: np.ndarray


class _Rows:
    """The problem's functions as one row vector F = [objective elements; eq; ineq], counted,
    and checked for the deadline at every evaluation.  A point whose rows are not finite is
    counted (`nonfinite`) and returned as it is: the merit makes it infinite (`jit.merit_on_line`),
    a difference quotient is taken again (`fd.differences`), and only the start point's ends the
    solve."""

    def __init__(self, problem: Problem, deadline: float | None, should_stop: Callable[[], str | None] | None):
        self.problem = problem
        self.deadline, self.should_stop = deadline, should_stop
        self.nfev = 0
        self.nonfinite = 0
        if problem.elements is not None:
            self._rows = problem.rows or (lambda x: np.concatenate(problem.elements(x)))
            self.n_el = int(problem.pattern.shape[0] - problem.n_eq - len(problem.ineq_lb))
        else:
            self._rows = lambda x: _concat(problem.evaluate(x))
            self.n_el = 1

    def _check(self):
        if self.deadline is not None and time.monotonic() > self.deadline:
            raise BudgetExceeded("time budget exhausted inside the solve")
        if self.should_stop is not None:
            why = self.should_stop()
            if why:
                raise BudgetExceeded(why)

    def probes(self, base: np.ndarray):
        """A function of XP: F at every finite-difference probe XP[i] of base, by one call to
        `Problem.probes` where the problem has it (else one evaluation per probe)."""
        if self.problem.probes is None or self.problem.elements is None:
            return None

        def rows_many(XP):
            self._check()
            FP = self.problem.probes(base, XP)
            self.nfev += XP.shape[0]
            if not math.isfinite(FP.sum()):
                self.nonfinite += int(np.count_nonzero(~np.all(np.isfinite(FP), axis=1)))
            return FP
        return rows_many

    def __call__(self, x: np.ndarray) -> np.ndarray:
        self._check()
        F = self._rows(x)
        self.nfev += 1
        if not math.isfinite(F.sum()):          # NaN and inf propagate into the sum
            self.nonfinite += 1
        return F

    def groups(self) -> Groups:
        p = self.problem
        if p.pattern is not None:
            return colour_columns(p.pattern)
        return dense_groups(1 + p.n_eq + len(p.ineq_lb), len(p.x0))


def _concat(res) -> np.ndarray:
    f, eq, ineq = res
    return np.concatenate([[float(f)], np.asarray(eq, float), np.asarray(ineq, float)])


@dataclass
class _State:
    """The subproblem's fixed data: scales, linearisation A p = b, multipliers y, penalty rho."""

    sf: float
    sc: np.ndarray      # scale of each constraint row (the equalities' one factor, 1 for inequalities)
    A: np.ndarray       # (m, N) dc/dp at the major iterate, scaled
    b: np.ndarray
    y: np.ndarray       # entry multipliers, scaled
    rho: float


class _SOLNP:
    """One solve: the problem's dimensions and the helpers shared by major and minor iterations."""

    def __init__(self, problem: Problem, rows: _Rows, delta: float, tol: float):
        self.p, self.rows, self.delta, self.tol = problem, rows, delta, tol
        self.n = len(problem.x0)
        self.m_eq = problem.n_eq
        self.m_in = len(problem.ineq_lb)
        self.m = self.m_eq + self.m_in
        self.N = self.m_in + self.n
        self.lo = np.concatenate([problem.ineq_lb, problem.lb]).astype(float)
        self.hi = np.concatenate([problem.ineq_ub, problem.ub]).astype(float)
        self.groups = rows.groups()
        self.n_el = rows.n_el
        # where each differenced entry goes: the objective's elements sum into grad f; the
        # constraints' entries (rows _con_r, columns _con_c of the x part) fill A (dense, per
        # major iteration) or stay a list of entries (per minor iteration)
        _, r, c = self.groups.entries
        el = r < self.n_el
        self._el, self._el_cols = np.flatnonzero(el), c[el]
        self._con = np.flatnonzero(~el)
        self._con_r, self._con_c = r[self._con] - self.n_el, c[self._con]
        # and A over p = [s; x] as a sparse matrix too, for phase 1's normal equations
        ar = np.concatenate([self._con_r, self.m_eq + np.arange(self.m_in)])
        ac = np.concatenate([self.m_in + self._con_c, np.arange(self.m_in)])
        As = sp.csc_matrix((np.arange(1.0, ar.size + 1.0), (ar, ac)), shape=(self.m, self.N))
        self._As_order = As.data.astype(np.int64) - 1
        self._As = As
        self._basis = self._basis_template(problem.basic, ar, ac) if problem.basic is not None else None
        self.nit = 0                     # minor iterations (one Jacobian each)
        self.njac = 0
        self.hessian_resets = 0
        self._zero_eq = np.zeros(self.m_eq)
        self.x_last = np.asarray(problem.x0, float)   # the last accepted iterate

    # ---- functions of p = [s; x] ------------------------------------------------------------
    def split(self, F: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        e = self.n_el
        return float(np.sum(F[:e])), F[e:e + self.m_eq], F[e + self.m_eq:]

    def constraint(self, F: np.ndarray, p: np.ndarray, sc: np.ndarray) -> np.ndarray:
        """c(p) = [eq(x); ineq(x) - s], divided by the row scales."""
        c = F[self.n_el:] - np.concatenate([self._zero_eq, p[:self.m_in]])
        c /= sc
        return c

    def merit(self, F: np.ndarray, p: np.ndarray, st: _State, Ap0: np.ndarray | None = None,
              Au: np.ndarray | None = None, alpha: float = 0.0) -> float:
        """f - y'r + rho ||r||^2 with r the departure from linearity (scaled), in one kernel call
        (`jit.merit_on_line`); A p = Ap0 + alpha Au where the caller has them (the line search's
        points lie on one line), else A p is computed."""
        if Ap0 is None:
            Ap0 = st.A @ p
            Au, alpha = Ap0, 0.0
        return merit_on_line(F, p, self.n_el, self.m_eq, st.sc, Ap0, Au, alpha, st.b, st.y, st.rho, st.sf)

    def derivatives(self, p: np.ndarray, F: np.ndarray, sf: float, sc: np.ndarray,
                    full: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(grad f, dc/dp), both over p = [s; x] and scaled, from one grouped Jacobian at p (dc/dp
        dense, and in `self._As` sparse, overwritten by the next call); with `full` False
        the constraints' Jacobian in x only, as the values of its entries at (_con_r, _con_c)
        (the slack columns are -I in every linearisation, so a minor iteration's gradient does
        not need them)."""
        x = p[self.m_in:]
        vals = differences(self.rows, x, F, self.groups, self.delta, self.p.lb, self.p.ub, self.rows.probes(x))
        self.njac += 1
        mi = self.m_in
        g = np.zeros(self.N)
        g[mi:] = np.bincount(self._el_cols, weights=vals[self._el], minlength=self.n) / sf
        if not full:
            return g, vals[self._con] / sc[self._con_r]
        A = np.zeros((self.m, self.N))
        entries = vals[self._con] / sc[self._con_r]
        A[self._con_r, mi + self._con_c] = entries
        A[self.m_eq:, :mi] -= np.eye(mi)
        self._As.data[:] = np.concatenate([entries, np.full(mi, -1.0)])[self._As_order]
        return g, A

    def slacks(self, ineq: np.ndarray, s: np.ndarray) -> np.ndarray:
        """The inequalities' own values as their slacks when all lie strictly inside their
        limits (Rsolnp's rule), else s."""
        lo, hi = self.lo[:self.m_in], self.hi[:self.m_in]
        return ineq.copy() if self.m_in and np.all(np.minimum(ineq - lo, hi - ineq) > 0) else s

    @staticmethod
    def violation(eq: np.ndarray, ineq: np.ndarray, s: np.ndarray) -> float:
        """||[eq; ineq - s]||: the constraint norm that SOLNP's penalty rules and the retreat compare."""
        return float(np.linalg.norm(np.concatenate([eq, ineq - s])))

    def gap(self, p: np.ndarray) -> np.ndarray:
        return np.minimum(p - self.lo, self.hi - p)

    # ---- the subproblem -----------------------------------------------------------------------
    def phase1(self, p: np.ndarray, A: np.ndarray, As: sp.csc_matrix, c: np.ndarray) -> np.ndarray:
        """Affine-scaling steps towards A p = A p0 - c inside the bounds (Rsolnp's phase 1).

        The artificial variable t scales the remaining infeasibility: [A, -c] [p; t] = A p0 - c
        holds with t = 1 at p0; each step reduces t with the bounds' gaps D as the scaling and
        solves the normal equations [A, -c] D^2 [A, -c]' y = rhs, whose matrix is the sparse
        product A D^2 A' (`normal_matrix`, As is A in CSC form) plus the rank-one d_t^2 c c'
        (with its Cholesky 1.6x cheaper than a dense syrk of [A, -c] D at N = 337, m = 259;
        measured).
        """
        N = self.N
        pa = np.append(p, 1.0)
        e_t = np.eye(1, N + 1, N)[0]
        for _ in range(10):
            d = np.append(self.gap(pa[:N]), pa[N])
            G = normal_matrix(As.indptr, As.indices, As.data, d[:N] ** 2, self.m)
            G += d[N] ** 2 * np.outer(c, c)
            y = _solve_normal(G, -c * d[N] ** 2)
            v = d * (d * (e_t - np.append(A.T @ y, -c @ y)))
            if v[N] <= 0:
                break
            z0 = pa[N] / v[N]
            z = z0
            neg, pos = v[:N] < 0, v[:N] > 0
            if neg.any():
                z = min(z, float(np.min(-(self.hi[neg] - pa[:N][neg]) / v[:N][neg])))
            if pos.any():
                z = min(z, float(np.min((pa[:N][pos] - self.lo[pos]) / v[:N][pos])))
            pa = pa - (z if z >= z0 else 0.9 * z) * v
            if pa[N] < self.tol:
                break
        return pa[:N]

    def _basis_template(self, basic: np.ndarray, ar: np.ndarray, ac: np.ndarray):
        """Where A's entries (rows ar, columns ac over p = [s; x]) go in the basic block B (CSC;
        the slacks and the problem's `basic` variables) and in the dense non-basic block."""
        basic = np.concatenate([np.arange(self.m_in), self.m_in + np.asarray(basic, np.int64)])
        if basic.size != self.m or np.unique(basic).size != self.m:
            return None
        nonbasic = np.setdiff1d(np.arange(self.N), basic)
        pos = np.full(self.N, -1)
        pos[basic] = np.arange(self.m)
        posn = np.full(self.N, -1)
        posn[nonbasic] = np.arange(nonbasic.size)
        inb = pos[ac] >= 0
        B = sp.csc_matrix((np.arange(1.0, inb.sum() + 1.0), (ar[inb], pos[ac[inb]])), shape=(self.m, self.m))
        entry = np.empty(ar.size, np.int64)              # entry i of A's entries is As.data[entry[i]]
        entry[self._As_order] = np.arange(ar.size)
        return dict(basic=basic, nonbasic=nonbasic, B=B, B_from=entry[np.flatnonzero(inb)[B.data.astype(np.int64) - 1]],
                    N_rows=ar[~inb], N_cols=posn[ac[~inb]], N_from=entry[np.flatnonzero(~inb)])

    def _basic_null_space(self):
        """`null_space` from the basic block B of the sparse A (`self._As`): the basis
        [-B^-1 N; I] of {A u = 0} (one sparse LU of B, SuperLU), orthonormalised by a QR of that
        N x (N - m) matrix; lsq(v) solves B'y = w_B for the part w = v - ZZ'v of v in the range of
        A', which is the least-squares solution when A has full row rank.  Twice as fast as the
        QR of the dense A' at N = 337, m = 259 (measured).  None when B is singular or the
        basis fails its check |A Z| <= 1e-8 max |A|."""
        t = self._basis
        data = self._As.data
        B = t["B"]
        B.data[:] = data[t["B_from"]]
        k = t["nonbasic"].size
        Nd = np.zeros((self.m, k))
        Nd[t["N_rows"], t["N_cols"]] = data[t["N_from"]]
        try:
            lu = spla.splu(B, permc_spec="COLAMD")
        except RuntimeError:                                      # exactly singular
            return None
        Zb = np.zeros((self.N, k))
        Zb[t["basic"]] = -lu.solve(Nd)
        Zb[t["nonbasic"]] = np.eye(k)
        qr, tau, _, info = lapack.dgeqrf(Zb)
        if info != 0:
            return None
        Z, _, info = lapack.dorgqr(qr, tau)
        scale = float(np.max(np.abs(data))) if data.size else 1.0
        if info != 0 or not np.all(np.isfinite(Z)) or np.max(np.abs(self._As @ Z)) > 1e-8 * max(scale, 1.0):
            return None
        basic = t["basic"]

        def lsq(v):
            w = v - Z @ (Z.T @ v)
            return lu.solve(np.ascontiguousarray(w[basic]), trans="T")
        return Z, lsq

    def null_space(self, A: np.ndarray):
        """(Z, lsq): an orthonormal basis Z of {u : A u = 0} and lsq(v), the least-squares solution
        y of A'y = v.

        From the problem's basic variables where it names them (`Problem.basic`,
        `_basic_null_space`), else from one QR factorisation of A':

        Householder QR without pivoting (LAPACK geqrf; Z = Q [0; I] by ormqr, never the whole Q)
        when A has full row rank, as a transcription's constraints do (each defect has its own
        next state); a pivoted, rank-revealing QR when R's diagonal shows A near rank-deficient.
        The unpivoted path is 2.6 times faster at N = 337, m = 259 (measured)."""
        N, m = self.N, self.m
        if not m:
            return np.eye(N), lambda v: np.zeros(0)
        if self._basis is not None and m < N:
            basis = self._basic_null_space()
            if basis is not None:
                return basis
        if m < N:
            qr, tau, _, info = lapack.dgeqrf(A.T)
            d = np.abs(np.diag(qr))
            if info == 0 and d.min() > 1e-8 * max(d.max(), 1e-300):
                E = np.zeros((N, N - m), order="F")
                E[m:] = np.eye(N - m)
                Z, _, _ = lapack.dormqr("L", "N", qr, tau, E, lwork=max(1, 64 * (N - m)))

                def lsq(v):
                    qv, _, _ = lapack.dormqr("L", "T", qr, tau, v[:, None], lwork=64)
                    # R is qr's upper triangle (solve_triangular reads no other entry)
                    return la.solve_triangular(qr[:m], qv[:m, 0], lower=False, check_finite=False)
                return Z, lsq
        Q, R, piv = la.qr(A.T, pivoting=True, check_finite=False)
        d = np.abs(np.diag(R))
        r = int(np.sum(d > 1e-12 * max(d[0], 1e-300))) if d.size else 0
        Q1, R1, piv = Q[:, :r], R[:r, :r], piv[:r]

        def lsq(v):
            y = np.zeros(m)
            if r:
                y[piv] = la.solve_triangular(R1, Q1.T @ v, lower=False, check_finite=False)
            return y
        return Q[:, r:], lsq

    def step(self, p: np.ndarray, g: np.ndarray, ZH: np.ndarray, basis, mu: float):
        """The interior step: min g'u + u'(H + mu D^2)u/2 s.t. A u = 0, with D = diag(1/gap), and
        mu raised (after a tenfold cut) until p + u is strictly inside the bounds.

        Solved in the null space of A (u = Z w), with the reduced Hessian ZH = Z'HZ kept by the
        caller: each mu trial factors only the (N - m)-square ZH + mu Z'D^2Z; Rsolnp factors the
        full N-square matrix and solves with all m constraints in every trial.  When a variable
        sits within ~1e-9 of its bound, mu D^2 ~ 1e17 makes that sum singular in floating point;
        the trial is then solved with those variables' terms apart (`_pinned_solve`).
        Returns (p + u, u, mu, D^2) (the last three for `multipliers`).
        """
        Z = basis[0]
        gap = self.gap(p) + math.sqrt(_EPS)
        d2 = 1.0 / gap ** 2
        # Z'D^2Z = X'X with X = D Z: one triangle by syrk (the lower one, which potrf reads; Z and
        # so X are Fortran-ordered, as LAPACK made them), and every trial's matrix Fortran-ordered
        # (ZH is symmetric, so ZH.T is ZH), so that no LAPACK call copies its argument
        ZD = blas.dsyrk(1.0, Z / gap[:, None], trans=1, lower=1)
        ZHf = ZH.T
        gz = Z.T @ g
        mu = max(mu / 10.0, _MU_MIN)
        for _ in range(60):
            c, info = lapack.dpotrf(ZHf + mu * ZD, lower=1, clean=0, overwrite_a=1)
            if info == 0:
                w, _ = lapack.dpotrs(c, gz, lower=1)
                u = -Z @ w
            else:
                u = -Z @ _pinned_solve(ZH, Z, mu * d2, gz)
            pn = p + u
            if strictly_inside(pn, self.lo, self.hi):
                return pn, u, mu, d2
            mu *= 3.0
        raise _Singular("no interior step found")

    def multipliers(self, basis, g: np.ndarray, H: np.ndarray, u: np.ndarray, mu: float, d2: np.ndarray) -> np.ndarray:
        """The step's multipliers: the least-squares solution of A'y = g + (H + mu D^2) u (by the
        QR of A' in `basis`).  Only the last minor iteration's are kept, so they are computed
        once per subproblem."""
        return basis[1](g + H @ u + mu * d2 * u)

    def line_search(self, p, pn, j, st: _State, F_p):
        """Rsolnp's three-point search on the merit between p (alpha 0) and pn (alpha 1)."""
        tol = self.tol
        alp = [0.0, 0.0, 1.0]
        pts = [p, p, pn]
        Ap0, Au = st.A @ p, st.A @ (pn - p)
        Fs = [F_p, F_p, self.rows(pn[self.m_in:])]
        sob = [j, j, self.merit(Fs[2], pn, st, Ap0, Au, 1.0)]
        go = 1.0
        while go > tol:
            alp[1] = 0.5 * (alp[0] + alp[2])
            pts[1] = (1 - alp[1]) * p + alp[1] * pn
            Fs[1] = self.rows(pts[1][self.m_in:])
            sob[1] = self.merit(Fs[1], pts[1], st, Ap0, Au, alp[1])
            obm = max(sob)
            if obm < j:
                go = tol * (obm - min(sob)) / (j - obm)
            if sob[1] >= sob[0] or (sob[0] <= sob[2] and sob[1] < sob[0]):
                sob[2], Fs[2], alp[2], pts[2] = sob[1], Fs[1], alp[1], pts[1]
            elif sob[1] < sob[0] and sob[0] > sob[2]:
                sob[0], Fs[0], alp[0], pts[0] = sob[1], Fs[1], alp[1], pts[1]
            if go >= tol:
                go = alp[2] - alp[0]
        if sob[0] < sob[1]:
            k = 0
        elif sob[2] < sob[1] and sob[0] >= sob[1]:
            k = 2
        else:
            k = 1
        return pts[k], Fs[k], sob[k], min(sob)

    def subproblem(self, p, F, y, H, mu, rho, max_minor):
        """One major iteration's linearly constrained subproblem from p (F = rows at p).

        y and H come in unscaled and go out unscaled.  Returns (p, F, y, H, mu)."""
        f, eq, _ = self.split(F)
        tol = self.tol
        # Ye's scaling: f by |f| and the equalities by one max|eq|, only when there are equalities
        sf = float(min(max(abs(f), tol), 1 / tol)) if self.m_eq else 1.0
        s_eq = float(min(max(np.max(np.abs(eq)), tol), 1 / tol)) if self.m_eq else 1.0
        sc = np.concatenate([np.full(self.m_eq, s_eq), np.ones(self.m_in)])
        ys = sc * y / sf
        Hs = H / sf
        c = self.constraint(F, p, sc)
        g, A = self.derivatives(p, F, sf, sc)
        self.nit += 1
        b = A @ p - c
        need_grad = False
        if self.m and np.max(np.abs(c)) >= tol:
            p1 = self.phase1(p, A, self._As, c)
            for _ in range(_BACK_OFF):
                F1 = self.rows(p1[self.m_in:])
                if math.isfinite(F1.sum()):
                    p, F, b = p1, F1, A @ p1
                    need_grad = True
                    break
                p1 = 0.5 * (p + p1)           # a non-finite point: back towards p (still interior)
        st = _State(sf, sc, A, b, ys, rho)
        basis = self.null_space(A)
        j = self.merit(F, p, st)
        y_new = ys
        Z = basis[0]
        ZH = Z.T @ Hs @ Z
        sx = yg = last = None
        for _ in range(max_minor):
            if need_grad:
                g, Jx = self.derivatives(p, F, sf, sc, full=False)
                self.nit += 1
                if self.m:
                    # grad L = grad f - (J - A)'(y - 2 rho r); J and A share their slack columns
                    # (J'v summed over J's entries; v @ A a product with the contiguous A)
                    v = ys - 2.0 * rho * (self.constraint(F, p, sc) - A @ p + b)
                    Jv = np.bincount(self._con_c, weights=Jx * v[self._con_r], minlength=self.n)
                    g[self.m_in:] -= Jv - (v @ A)[self.m_in:]
                g[:self.m_in] = 0.0
            if sx is not None:
                Hs, ZH = bfgs_update(Hs, ZH, Z, p - sx, g - yg)
            try:
                pn, u, mu, d2 = self.step(p, g, ZH, basis, mu)
            except _NotPositiveDefinite:
                # rounding in the BFGS updates cost H its positive definiteness: restart it from
                # its diagonal (SOLNP's own reset when a major iteration fails) and retry once
                Hs = np.diag(np.maximum(np.abs(np.diag(Hs)), 1e-8 * max(1.0, float(np.max(np.abs(np.diag(Hs)))))))
                ZH = Z.T @ Hs @ Z
                self.hessian_resets += 1
                pn, u, mu, d2 = self.step(p, g, ZH, basis, mu)
            last = (g, Hs, u, mu, d2)
            sx, yg = p, g
            p, F, jn, obn = self.line_search(p, pn, j, st, F)
            self.x_last = p[self.m_in:].copy()
            need_grad = True
            stop = j <= obn or (j - obn) / (1 + abs(j)) < tol
            j = jn
            if stop:
                break
        if last is not None:
            y_new = self.multipliers(basis, *last)
        y_out = sf * y_new / sc if self.m else y_new
        return p, F, y_out, sf * Hs, mu


def bfgs_update(Hs: np.ndarray, ZH: np.ndarray, Z: np.ndarray, ds: np.ndarray,
                dg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """BFGS update of the symmetric H and of the reduced Z'HZ for the step ds and the gradient
    change dg:  H - (H ds)(H ds)'/(ds'H ds) + dg dg'/(ds'dg), skipped unless the curvature
    ds'dg has the sign of ds'H ds.  Returns the updated (H, Z'HZ), which callers must use.

    Two rank-one BLAS updates (ger) per matrix on its transpose: for a C-ordered matrix that
    is the Fortran-ordered array ger writes in place, with no temporary; for any other layout
    (Fortran-ordered, a strided view) SciPy's wrapper updates a copy and returns it, so the
    update is applied whatever the layout."""
    Hd = Hs @ ds
    sHs, sy = ds @ Hd, ds @ dg
    if sHs * sy > 0:
        Hs = blas.dger(-1.0 / sHs, Hd, Hd, a=Hs.T, overwrite_a=True).T
        Hs = blas.dger(1.0 / sy, dg, dg, a=Hs.T, overwrite_a=True).T
        a, c2 = Z.T @ Hd, Z.T @ dg
        ZH = blas.dger(-1.0 / sHs, a, a, a=ZH.T, overwrite_a=True).T
        ZH = blas.dger(1.0 / sy, c2, c2, a=ZH.T, overwrite_a=True).T
    return Hs, ZH


def _restore_feasibility(S: _SOLNP, x: np.ndarray) -> np.ndarray:
    """x moved by the minimum-norm Gauss-Newton step onto eq(x) = 0 that holds every
    inequality at or beyond its limit on that limit and every variable at (or pushed past) a
    bound where it is, if the step lowers max|eq|, stays inside the bounds, leaves the
    inequalities no further outside their limits than x and changes f by at most tol (1 + |f|);
    otherwise x itself."""
    F = S.rows(x)
    f, eq, ineq = S.split(F)
    viol = float(np.max(np.abs(eq)))
    if viol <= 1e-10:
        return x
    JF = jacobian(S.rows, x, F, S.groups, S.delta, S.p.lb, S.p.ub, S.rows.probes(x))
    S.njac += 1
    ilo, ihi = S.lo[:S.m_in], S.hi[:S.m_in]
    # inequalities at (or beyond) a limit are held there, so the step does not push them out
    act = np.flatnonzero(np.minimum(ineq - ilo, ihi - ineq) < 1e-6) if S.m_in else np.zeros(0, int)
    J = np.vstack([JF[S.n_el:S.n_el + S.m_eq], JF[S.n_el + S.m_eq + act]])
    rhs = np.concatenate([-eq, np.clip(ineq[act], ilo[act], ihi[act]) - ineq[act]])
    # variables at a bound (a steering or speed limit) are held there, and so are those the step
    # would push past one (re-solved without them, at most three times); the others move
    free = np.minimum(x - S.p.lb, S.p.ub - x) > 1e-8 * np.maximum(1.0, S.p.ub - S.p.lb)
    for _ in range(4):
        dx = np.zeros_like(x)
        dx[free] = _min_norm(J[:, free], rhs)
        xn = x + dx
        over = (xn < S.p.lb) | (xn > S.p.ub)
        if not over.any():
            break
        free &= ~over
    else:
        return x
    Fn = S.rows(xn)
    if not math.isfinite(Fn.sum()):
        return x
    fn, eqn, ineqn = S.split(Fn)
    out = lambda v: float(max(0.0, np.max(ilo - v), np.max(v - ihi))) if S.m_in else 0.0
    if (np.max(np.abs(eqn)) < viol and out(ineqn) <= out(ineq) and abs(fn - f) <= S.tol * (1.0 + abs(f))):
        return xn
    return x


def _stationarity(S: _SOLNP, x: np.ndarray, y: np.ndarray) -> float:
    """max |grad f - J'y| over the variables that are off their bounds, relative to
    max(1, max |grad f|): the KKT residual that decides between converged and stalled once
    SOLNP's own stopping test is met (one Jacobian at x; NaN if x's rows are not finite; the
    deadline raises BudgetExceeded)."""
    p = np.concatenate([np.zeros(S.m_in), x])
    F = S.rows(x)
    if not math.isfinite(F.sum()):
        return float("nan")
    g, A = S.derivatives(p, F, 1.0, np.ones(S.m))
    r = g[S.m_in:] - A[:, S.m_in:].T @ y if S.m else g[S.m_in:]
    lb, ub = S.p.lb, S.p.ub
    free = np.minimum(x - lb, ub - x) > 1e-3 * np.maximum(1.0, ub - lb)     # SOLNP stays strictly inside
    scale = max(1.0, float(np.max(np.abs(g)))) if g.size else 1.0
    return float(np.max(np.abs(r[free])) / scale) if free.any() else 0.0


def _pinned_solve(ZH: np.ndarray, Z: np.ndarray, w: np.ndarray, r: np.ndarray) -> np.ndarray:
    """(ZH + Z' diag(w) Z)^-1 r when a few weights w (the pinned variables P: those near their
    bounds, w > 1e8 max|diag ZH|) are so large that the reduced matrix is singular in floating point.

    By the Woodbury identity with M0 = ZH + Z_F' diag(w_F) Z_F over the other variables F and
    Z_P the pinned rows of Z:  M^-1 r = M0^-1 r - X (diag(1/w_P) + Z_P X)^-1 Z_P M0^-1 r,
    X = M0^-1 Z_P'.  Only well-scaled matrices are factored; the huge weights enter as 1/w_P.
    """
    P = w > 1e8 * max(float(np.max(np.abs(np.diag(ZH)))), 1e-300)
    if not P.any():
        raise _NotPositiveDefinite()
    ZF, ZP = Z[~P], Z[P]
    try:
        cf = la.cho_factor(ZH + (ZF.T * w[~P]) @ ZF, lower=True, check_finite=False)
        X = la.cho_solve(cf, ZP.T, check_finite=False)
        v = la.cho_solve(cf, r, check_finite=False)
        C = np.diag(1.0 / w[P]) + ZP @ X
        # C is positive definite but nearly singular when several pinned rows of Z are nearly
        # dependent; its least-squares solution is then the limit in which they do not move
        return v - X @ la.lstsq(C, ZP @ v, lapack_driver="gelsd", check_finite=False)[0]
    except la.LinAlgError:
        raise _NotPositiveDefinite() from None


def _solve_normal(G: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve G y = rhs for the symmetric positive semi-definite G by Cholesky, or by least
    squares when G is singular."""
    c, info = lapack.dpotrf(G, lower=0, clean=0)
    if info == 0:
        y, info = lapack.dpotrs(c, rhs, lower=0)
        if info == 0 and np.all(np.isfinite(y)):
            return y
    y, *_ = la.lstsq(G, rhs, cond=1e-14, check_finite=False)
    return y


def _min_norm(J: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """The minimum-norm solution of the underdetermined J dx = rhs: dx = Q R^-T rhs from the QR of
    J' when J has full row rank (LAPACK geqrf/ormqr, 3x cheaper than gelsd's SVD at 260 x 300),
    else gelsd."""
    r, n = J.shape
    if r and r <= n:
        qr, tau, _, info = lapack.dgeqrf(J.T)
        d = np.abs(np.diag(qr))
        if info == 0 and d.min() > 1e-10 * max(d.max(), 1e-300):
            w = np.zeros((n, 1), order="F")
            w[:r, 0] = la.solve_triangular(qr[:r], rhs, trans="T", lower=False, check_finite=False)
            dx, _, _ = lapack.dormqr("L", "N", qr, tau, w, lwork=64)
            return dx[:, 0]
    return la.lstsq(J, rhs, lapack_driver="gelsd", check_finite=False)[0]


def solve_solnp(problem: Problem, **options) -> Solution:
    """Solve `problem` with rtplan's SOLNP; the options are Ye's RHO, MAJIT, MINIT, DELTA, TOL
    (rho, max_major_iter, max_minor_iter, delta, tolerance), kkt_tolerance (the KKT residual a
    converged solve may keep; default sqrt(tolerance)), deadline, should_stop and warm (a
    `WarmStart` of a solve of the same shape).

    The problem is checked first (`Problem.check`: a ValueError naming the index and the rule);
    its fixed variables (lb == ub) are eliminated (`Problem.without_fixed`) and returned at their
    bound.  BLAS runs on one thread: at our sizes (N of a few hundred) threads only add
    overhead, and on a loaded machine OpenBLAS's spinning threads made one Cholesky 20 times
    slower (measured).
    """
    problem.check()
    reduced = problem.without_fixed()
    if reduced is not None and not reduced[1].any():
        return all_fixed_solution(problem, options.get("tolerance", 1e-4))
    with threadpool_limits(limits=1, user_api="blas"):
        if reduced is None:
            return _solve(problem, **options)
        return _solve_fixed(problem, *reduced, **options)


def _solve_fixed(problem: Problem, small: Problem, free: np.ndarray, **options) -> Solution:
    """`_solve` on the problem in its free variables; the solution (and its warm start, whose H
    is over [s; all variables], 1 on a fixed variable's diagonal) in all of them."""
    m_in = len(problem.ineq_lb)
    keep = np.concatenate([np.arange(m_in), m_in + np.flatnonzero(free)])
    warm = options.get("warm")
    if warm is not None:
        _check_warm(warm, problem.n_eq + m_in, m_in + len(free), m_in)
        options["warm"] = WarmStart(warm.y, warm.H[np.ix_(keep, keep)], warm.mu, warm.rho, warm.s)
    sol = _solve(small, **options)
    x = np.asarray(problem.lb, float).copy()
    x[free] = sol.x
    sol.x = x
    sol.extra["fixed_variables"] = int(np.count_nonzero(~free))
    w = sol.extra.get("warm")
    if w is not None:
        H = np.eye(m_in + len(free))
        H[np.ix_(keep, keep)] = w.H
        sol.extra["warm"] = WarmStart(w.y, H, w.mu, w.rho, w.s)
    return sol


def _check_warm(warm: WarmStart, m: int, N: int, m_in: int) -> None:
    """ValueError unless the warm start has this problem's shape (m constraints, m_in
    inequalities, N = m_in + n columns of p): a warm start of another shape is never dropped
    silently; interpolate it before the call."""
    for name, got, want in (("y", np.shape(warm.y), (m,)), ("H", np.shape(warm.H), (N, N)),
                            ("s", np.shape(warm.s), (m_in,))):
        if got != want:
            raise ValueError(f"warm start: {name} has shape {got}, this problem needs {want} "
                             f"({m} constraints, {m_in} of them inequalities, {N - m_in} variables); "
                             "a warm start must come from a problem of the same shape")


def _solve(problem: Problem, *, max_major_iter: int = 10, max_minor_iter: int = 10, delta: float = 1e-5,
           tolerance: float = 1e-4, rho: float = 1.0, kkt_tolerance: float | None = None,
           deadline: float | None = None, should_stop: Callable[[], str | None] | None = None,
           warm: WarmStart | None = None) -> Solution:
    t0 = time.perf_counter()
    lb, ub = np.asarray(problem.lb, float), np.asarray(problem.ub, float)
    span = ub - lb
    x0 = np.clip(np.asarray(problem.x0, float), lb + 1e-6 * span, ub - 1e-6 * span)
    rows = _Rows(problem, deadline, should_stop)
    S = _SOLNP(problem, rows, delta, tolerance)
    tol = tolerance
    kkt_tol = math.sqrt(tol) if kkt_tolerance is None else float(kkt_tolerance)
    if warm is not None:
        _check_warm(warm, S.m, S.N, S.m_in)
    status, message = ITERATION_LIMIT, "iteration limit reached before the tolerance was met"
    S.x_last = x0
    it = calm = retreats = 0
    calm_stop = False                  # SOLNP's own stopping test met (converged or stalled)
    p = None
    tt = [0.0, 0.0, 0.0]
    y = np.zeros(S.m)
    y_kkt, H_kkt = y, None             # the last subproblem's multipliers and H, before any reset
    try:
        F = rows(x0)
        if not math.isfinite(F.sum()):
            raise _NonFinite()
        f, eq, ineq = S.split(F)
        ilo, ihi = S.lo[:S.m_in], S.hi[:S.m_in]
        s = S.slacks(ineq, 0.5 * (ilo + ihi))
        if warm is not None:
            # the earlier slacks, moved inside their limits as x0 is: an active inequality's slack
            # sits on its limit, where the interior steps cannot move (HS071 from a perturbed
            # start took 3770 evaluations instead of 150 with its slack 1e-13 inside)
            s = np.clip(np.asarray(warm.s, float), ilo + 1e-6 * (ihi - ilo), ihi - 1e-6 * (ihi - ilo))
        p = np.concatenate([s, x0])
        tt[1] = S.violation(eq, ineq, s)
        H, mu = np.eye(S.N), float(S.n)
        if problem.hessian0 is not None:
            H[S.m_in:, S.m_in:] = problem.hessian0
        if warm is not None:
            # the multipliers and the curvature of the earlier solve, but a penalty of at least the
            # cold start's: a converged solve ends with rho ~ 0, which a perturbed start cannot use
            y, H = np.array(warm.y, float), np.array(warm.H, float, order="C")
            mu, rho = max(10.0 * warm.mu, 1e-3), max(rho, warm.rho)
        if max(tt[1] - 10 * tol, S.m_in) <= 0:
            rho = 0.0
        y_kkt, H_kkt = y, H
        j = f
        while it < max_major_iter:
            it += 1
            before = (p.copy(), F, y, H, mu, S.x_last, y_kkt, H_kkt)
            p, F, y, H, mu = S.subproblem(p, F, y, H, mu, rho, max_minor_iter)
            y_kkt, H_kkt = y, H
            f, eq, ineq = S.split(F)
            if S.m and retreats < MAX_RETREATS and f > j + max(1.0, abs(j)):
                if S.violation(eq, ineq, S.slacks(ineq, p[:S.m_in])) > tt[1]:
                    # diverged: back to the iterate before, with fresh y and H and more penalty
                    p, F, y, H, mu, S.x_last, y_kkt, H_kkt = before
                    y, H = np.zeros_like(y), np.diag(np.diag(H))
                    rho = max(10.0 * rho, 1.0)
                    retreats += 1
                    calm = 0
                    continue
            tt[0] = (j - f) / max(abs(f), 1.0)
            j = f
            if S.m:
                p[:S.m_in] = S.slacks(ineq, p[:S.m_in])
                tt[2] = S.violation(eq, ineq, p[:S.m_in])
                if tt[2] < 10 * tol:
                    rho, mu = 0.0, min(mu, tol)
                if tt[2] < 5 * tt[1]:
                    rho /= 5.0
                if tt[2] > 10 * tt[1]:
                    rho = 5.0 * max(rho, math.sqrt(tol))
                if max(tol + tt[0], tt[1] - tt[2]) <= 0:
                    y, H = np.zeros_like(y), np.diag(np.diag(H))
                tt[1] = tt[2]
            if math.hypot(tt[0], tt[1]) <= tol:
                calm += 1
                if calm >= CALM_MAJORS or it >= max_major_iter:    # a calm last iteration counts
                    calm_stop = True
                    break
            else:
                calm = 0
    except BudgetExceeded as e:
        status, message = STOPPED, str(e)
    except _NonFinite:
        status, message = NON_FINITE, "a kernel returned NaN or inf"     # at the start point
    except _Singular as e:
        status, message = ITERATION_LIMIT, f"stopped: {e}"
    x = S.x_last
    stationarity = float("nan")
    try:
        if calm_stop and S.m_eq:
            x = _restore_feasibility(S, x)
        if calm_stop or status == ITERATION_LIMIT:
            stationarity = _stationarity(S, x, y_kkt)
    except BudgetExceeded as e:
        if calm_stop:                     # the verdict needs the KKT residual: not converged
            status, message = STOPPED, f"{e} (while checking stationarity)"
        calm_stop = False
    r = problem.residuals(x)
    if calm_stop:
        viol = max(r["eq"], r["ineq"], r["bounds"])
        if viol > 10 * tol:
            status, message = STALLED, f"stalled: the steps became tiny with the constraints violated by {viol:.1e}"
        elif not stationarity <= kkt_tol:
            status, message = STALLED, (f"stalled: the steps became tiny at a KKT residual of {stationarity:.2g}"
                                        f" (tolerance {kkt_tol:.2g})")
        else:
            status, message = CONVERGED, "converged"
    seconds = time.perf_counter() - t0
    sol = Solution(x=x, fun=r["fun"], success=status == CONVERGED, status=status, message=message, nit=S.nit,
                   nfev=rows.nfev, seconds=seconds, eq_residual=r["eq"], ineq_violation=max(r["ineq"], r["bounds"]),
                   extra={"major_iterations": it, "jacobians": S.njac, "groups": S.groups.count,
                          "hessian_resets": S.hessian_resets, "retreats": retreats,
                          "stationarity": stationarity, "kkt_tolerance": kkt_tol, "nonfinite": rows.nonfinite,
                          "fixed_variables": 0,
                          "warm": WarmStart(y_kkt.copy(), H_kkt.copy(), mu, rho, p[:S.m_in].copy())
                          if status in (CONVERGED, ITERATION_LIMIT, STALLED) and p is not None else None})
    return keep_start_if_diverged(problem, sol, x0)
