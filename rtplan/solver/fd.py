"""Structured forward differences: a whole Jacobian from a few grouped probes (Curtis, Powell & Reid 1974).

A `Problem` may describe its functions as rows F(x) = [objective elements; equalities;
inequalities] (the objective is the sum of its elements) with a sparsity `pattern`: which
columns of x each row depends on.  Columns that share no row may be perturbed together - one
probe then gives every one of their partial derivatives, each row seeing exactly one perturbed
column.  `colour_columns` finds such groups greedily; for a direct transcription (defect k
depends on nodes k and k+1) it finds 2q + 1 groups (q variables per node, one for a free time)
where plain forward differences need one probe per variable.

A problem without a pattern is dense: one group per column, which is exactly forward
differences.  A probe that meets a non-finite value is taken again on the other side and closer
(`_repair`), so a kernel's NaN near a point does not end a solve.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from numba import njit


@dataclass(frozen=True)
class Groups:
    """Column groups of a sparsity pattern and, per group, the (row, column) entries it yields."""

    columns: list[np.ndarray]       # columns perturbed together
    rows: list[np.ndarray]          # rows of the entries a probe of that group determines
    cols: list[np.ndarray]          # and their columns (the one perturbed column of each row)
    shape: tuple[int, int]

    @cached_property
    def entries(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(group, row, column) of every Jacobian entry, flat: the scatter `jacobian` does once
        (computed on first use and kept)."""
        if not self.columns:
            e = np.zeros(0, np.int64)
            return e, e, e
        g = np.concatenate([np.full(r.size, i, np.int64) for i, r in enumerate(self.rows)])
        return g, np.concatenate(self.rows), np.concatenate(self.cols)

    @cached_property
    def perturbed(self) -> tuple[np.ndarray, np.ndarray]:
        """(group, column) of every perturbed column: the probe points in one scatter."""
        if not self.columns:
            e = np.zeros(0, np.int64)
            return e, e
        return (np.concatenate([np.full(c.size, i, np.int64) for i, c in enumerate(self.columns)]),
                np.concatenate(self.columns).astype(np.int64))

    @property
    def count(self) -> int:
        return len(self.columns)


def colour_columns(pattern: sp.spmatrix) -> Groups:
    """Greedy column colouring of `pattern` (rows x columns, nonzero = depends on) in column order.

    Two columns get different colours when some row depends on both; the result is a partition of
    the columns whose every group touches each row at most once.
    """
    P = sp.csc_matrix(pattern, dtype=bool)
    P.eliminate_zeros()
    P.sort_indices()
    m, n = P.shape
    R = P.tocsr()
    R.sort_indices()
    colour = _greedy_colours(P.indptr.astype(np.int64), P.indices.astype(np.int64), R.indptr.astype(np.int64),
                             R.indices.astype(np.int64), n)
    k = int(colour.max()) + 1 if n else 0
    columns, rows_g, cols_g = [], [], []
    coo = P.tocoo()
    entry_colour = colour[coo.col]
    for c in range(k):
        columns.append(np.flatnonzero(colour == c))
        sel = entry_colour == c
        rows_g.append(coo.row[sel].astype(np.int64))
        cols_g.append(coo.col[sel].astype(np.int64))
    return Groups(columns, rows_g, cols_g, (m, n))


@njit(cache=True)
def _greedy_colours(col_ptr, col_rows, row_ptr, row_cols, n):
    """Each column j, in order, takes the smallest colour that no earlier column sharing a row
    with it has (columns of the pattern in CSC, its rows in CSR)."""
    colour = np.full(n, -1, np.int64)
    mark = np.full(n + 1, -1, np.int64)          # mark[c] == j: colour c is taken for column j
    for j in range(n):
        for a in range(col_ptr[j], col_ptr[j + 1]):
            r = col_rows[a]
            for b in range(row_ptr[r], row_ptr[r + 1]):
                c = colour[row_cols[b]]
                if c >= 0:
                    mark[c] = j
        c = 0
        while mark[c] == j:
            c += 1
        colour[j] = c
    return colour


def dense_groups(m: int, n: int) -> Groups:
    """Plain forward differences: every row depends on every column."""
    return colour_columns(sp.csc_matrix(np.ones((m, n), bool)))


def jacobian(rows_at, x: np.ndarray, F0: np.ndarray, groups: Groups, delta: float,
             lb: np.ndarray, ub: np.ndarray, rows_many=None) -> np.ndarray:
    """Dense Jacobian dF/dx at x by one probe per group (`rows_at(x)` returns the row vector F;
    `rows_many(XP)`, where given, the rows at all probes XP at once).

    Each column steps by +delta, or by -delta where +delta would leave its upper bound.
    """
    _, r, c = groups.entries
    J = np.zeros(groups.shape)
    J[r, c] = differences(rows_at, x, F0, groups, delta, lb, ub, rows_many)
    return J


def differences(rows_at, x: np.ndarray, F0: np.ndarray, groups: Groups, delta: float,
                lb: np.ndarray, ub: np.ndarray, rows_many=None) -> np.ndarray:
    """`jacobian`'s non-zero entries only, in the order of `groups.entries`."""
    m, n = groups.shape
    pg, pc = groups.perturbed
    XP, step = _probe_points(x, delta, lb, ub, pg, pc, groups.count)
    FP = rows_many(XP) if rows_many is not None else np.array([rows_at(xp) for xp in XP]).reshape(groups.count, m)
    g, r, c = groups.entries
    out = _quotients(FP, F0, g, r, c, step)
    if not math.isfinite(out.sum()):             # NaN and inf propagate into the sum
        _repair(out, rows_at, x, F0, groups, step, lb, ub)
    return out


# A probe whose rows are not finite is taken again on the other side of x, then closer to it
# (the same step times these factors); an entry still not finite after all of them is set to 0.
_RETRY = (-1.0, 0.1, -0.1, 0.01, -0.01)


def _repair(out: np.ndarray, rows_at, x: np.ndarray, F0: np.ndarray, groups: Groups, step: np.ndarray,
            lb: np.ndarray, ub: np.ndarray) -> None:
    """Replace `out`'s non-finite quotients in place: each group with one is probed again by
    `rows_at` alone (one point per try) with its step reversed, then shortened (`_RETRY`),
    inside the bounds; an entry no try makes finite becomes 0 (its derivative unknown: the line
    search, which takes a non-finite point as an infinite merit, then keeps the solve away).

    Only a probe that met a non-finite value comes here, so a solve without one costs no more."""
    g, r, c = groups.entries
    bad = ~np.isfinite(out)
    for gi in np.unique(g[bad]):
        cols = groups.columns[gi]
        todo = np.flatnonzero(bad & (g == gi))
        for factor in _RETRY:
            h = factor * step[cols]
            if np.any(x[cols] + h < lb[cols]) or np.any(x[cols] + h > ub[cols]):
                continue
            xp = x.copy()
            xp[cols] += h
            F = rows_at(xp)
            q = (F[r[todo]] - F0[r[todo]]) / (factor * step[c[todo]])
            ok = np.isfinite(q)
            out[todo[ok]] = q[ok]
            todo = todo[~ok]
            if not todo.size:
                break
        out[todo] = 0.0


@njit(cache=True)
def _probe_points(x, delta, lb, ub, pg, pc, count):
    """The probes XP[i] = x + step on group i's columns, and the steps: +delta, or -delta where
    +delta would leave the upper bound (and -delta would not leave the lower one)."""
    step = np.empty_like(x)
    for j in range(x.shape[0]):
        step[j] = delta if (x[j] + delta <= ub[j] or x[j] - delta < lb[j]) else -delta
    XP = np.empty((count, x.shape[0]))
    for i in range(count):
        XP[i] = x
    for e in range(pg.shape[0]):
        XP[pg[e], pc[e]] += step[pc[e]]
    return XP, step


@njit(cache=True)
def _quotients(FP, F0, g, r, c, step):
    """(FP[g, r] - F0[r]) / step[c] for every entry (group g, row r, column c)."""
    out = np.empty(g.shape[0])
    for e in range(g.shape[0]):
        out[e] = (FP[g[e], r[e]] - F0[r[e]]) / step[c[e]]
    return out
