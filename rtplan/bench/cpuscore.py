"""rtplan's own single-core CPU score (GeekBench is closed and uploads its results).

Three Numba workloads shaped like the planner's time: RK4 defects over a 40-node, 6-state
horizon with 4 sub-steps; the collision cost of 200 states (3 bodies, 14 obstacles); and a
dense LU solve of a 300 x 300 system written without BLAS, as pysolnp's wheel factorises.
Each is compiled first (compile time excluded), then timed in batches of at least 0.15 s; the
best per-call time of four batches counts (about 4 s in all).  score = 1000 * geometric mean(reference / time),
so a faster machine scores higher and the reference machine (REFERENCE below: the 2-core x86
CI machine this project is developed on) scores 1000.
"""
from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from .. import kernels as K

# per-call seconds on the reference machine (2-core x86 CI box, 2026-12).  The collision kernel
# became faster three times, and each time its reference was multiplied by the new/old ratio measured
# side by side on one machine, so scores stay comparable with earlier reports: rectangle-frame
# distances and precomputed obstacle edges (1.47e-3 s x 0.978 / 1.976 ms = 7.28e-4 s), then the
# closed-form rectangle pair distance and pruned corners (x 0.43: 194 / 432 us and 196 / 479 us,
# the minima of four runs each), then the bounding-circle test on squared distances (x 0.939:
# 170.5 / 181.6 us, minima of six alternating runs).
REFERENCE = {"rk4_defects": 6.5e-05, "collision": 2.94e-04, "dense_lu": 7.5e-03}
REFERENCE_NAME = "rtplan CI machine (2-core x86_64), 2026-12"


@njit(cache=True)
def lu_solve(A, b):
    """Gaussian elimination with partial pivoting, plain loops (no BLAS)."""
    n = A.shape[0]
    M = A.copy()
    x = b.copy()
    for k in range(n):
        p = k
        best = abs(M[k, k])
        for i in range(k + 1, n):
            if abs(M[i, k]) > best:
                best = abs(M[i, k])
                p = i
        if p != k:
            for j in range(n):
                M[k, j], M[p, j] = M[p, j], M[k, j]
            x[k], x[p] = x[p], x[k]
        for i in range(k + 1, n):
            f = M[i, k] / M[k, k]
            for j in range(k, n):
                M[i, j] -= f * M[k, j]
            x[i] -= f * x[k]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for j in range(i + 1, n):
            s -= M[i, j] * x[j]
        x[i] = s / M[i, i]
    return x


def workloads() -> dict:
    """{name: a no-argument call of one workload} (the bench's warm-up compiles them too)."""
    rng = np.random.default_rng(7)
    a, d = np.array([0.3, 0.0, 0.0]), np.array([2.6, 2.6])
    back, front, width = np.full(3, -0.5), np.array([2.6, 1.8, 1.6]), np.full(3, 1.6)
    X = rng.normal(size=(40, 6)) * [5, 5, 0.3, 1, 0.3, 0.3]
    U = np.column_stack([rng.uniform(0, 2, 40), rng.uniform(-0.5, 0.5, 40)])
    D, S = np.empty((39, 6)), np.empty((39, 4, 6))
    states = np.column_stack([rng.uniform(0, 50, 200), rng.uniform(0, 40, 200), np.zeros(200),
                              rng.uniform(-3, 3, 200), rng.uniform(-0.8, 0.8, (200, 2))])
    polys = []
    for i in range(14):
        c = rng.uniform([0, 0], [50, 40])
        polys.append(c + np.array([[0, 0], [4, 0], [4, 3], [0, 3.0]]))
    V = np.ascontiguousarray(np.concatenate(polys))
    offs = np.arange(0, 4 * 15, 4).astype(np.int64)
    cen = np.array([p.mean(axis=0) for p in polys])
    rad = np.full(14, 2.5)
    edges = K.obstacle_edges(V, offs)
    general = np.full((14, 6), -1.0)     # no rectangle frames: the general distance, as the reference timed it
    q = np.empty(200)
    A = rng.normal(size=(300, 300)) + 300 * np.eye(300)
    b = rng.normal(size=300)
    return {
        "rk4_defects": lambda: K.defects(X, U, 1.0, 4, 2.0, 0.5, a, d, D, S),
        "collision": lambda: K.collision_cost(states, a, d, back, front, width, V, offs, edges, cen, rad, general, 0.15, 0.001, 10.0,
                                              100.0, 1.0, 0.1, np.zeros((3, 3), bool), q),
        "dense_lu": lambda: lu_solve(A, b),
    }


def _time(fn, batch_s: float = 0.15, batches: int = 4) -> float:
    fn()                                    # compile / load from cache
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        dt = time.perf_counter() - t0
        if dt >= batch_s:
            break
        n *= 2
    best = dt / n
    for _ in range(batches - 1):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def cpu_score(batch_s: float = 0.15) -> dict:
    t0 = time.perf_counter()
    parts = {name: _time(fn, batch_s) for name, fn in workloads().items()}
    ratios = [REFERENCE[k] / v for k, v in parts.items()]
    score = 1000.0 * math.exp(sum(math.log(r) for r in ratios) / len(ratios))
    return {"score": round(score, 1), "seconds_per_call": parts, "reference": REFERENCE_NAME,
            "reference_seconds_per_call": REFERENCE, "seconds": round(time.perf_counter() - t0, 2)}
