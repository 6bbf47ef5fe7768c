"""Sparse products of rtplan's SOLNP in Numba: the O(nnz) work that SciPy's sparse matrices did
with more overhead than arithmetic at our sizes (a few hundred rows, a few thousand entries)."""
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
