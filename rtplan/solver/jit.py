"""Numba kernels of rtplan's SOLNP: the O(m) and O(nnz) work of a solve, which NumPy and SciPy's
sparse matrices did with more call overhead than arithmetic at our sizes (a few hundred rows, a
few thousand Jacobian entries, several hundred line-search points per solve)."""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def normal_matrix(col_ptr, col_rows, col_vals, w, m):
    """G = A diag(w) A' (m x m, dense) for A in CSC form (col_ptr, col_rows, col_vals): column k
    adds w[k] a_k a_k' over the pairs of its non-zeros, so the cost is the sum of the squared
    column counts (a transcription's columns have a few entries each)."""
    G = np.zeros((m, m))
    for k in range(col_ptr.shape[0] - 1):
        wk = w[k]
        if wk == 0.0:
            continue
        for a in range(col_ptr[k], col_ptr[k + 1]):
            i = col_rows[a]
            va = wk * col_vals[a]
            for b in range(col_ptr[k], col_ptr[k + 1]):
                G[i, col_rows[b]] += va * col_vals[b]
    return G


@njit(cache=True)
def merit_on_line(F, p, n_el, m_eq, sc, Ap0, Au, alpha, b, y, rho, sf):
    """SOLNP's merit f - y'r + rho ||r||^2 at a point with rows F and p = [s; x] on the line
    A p = Ap0 + alpha Au: f the sum of F's first n_el rows over sf, r = c(p) - A p + b the
    departure from the linearisation, with c = [eq; ineq - s] (the rows after the objective's,
    each divided by its scale sc).

    A point whose rows are not all finite has an infinite merit (Rsolnp's 1e24 for a non-finite
    objective), whatever y and rho: a NaN or an inf there must never look like a descent."""
    f = 0.0
    for i in range(n_el):
        f += F[i]
    total = f
    f /= sf
    yr = 0.0
    rr = 0.0
    for i in range(sc.shape[0]):
        c = F[n_el + i]
        total += c
        if i >= m_eq:
            c -= p[i - m_eq]
        r = c / sc[i] - (Ap0[i] + alpha * Au[i]) + b[i]
        yr += y[i] * r
        rr += r * r
    v = f - yr + rho * rr
    if not (np.isfinite(total) and np.isfinite(v)):       # NaN and inf propagate into the sums
        return np.inf
    return v


@njit(cache=True)
def strictly_inside(p, lo, hi):
    """Whether lo < p < hi in every coordinate (SOLNP's interior step must not touch a bound)."""
    for i in range(p.shape[0]):
        if not (lo[i] < p[i] < hi[i]):
            return False
    return True
