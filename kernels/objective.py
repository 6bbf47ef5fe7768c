"""The phase cost as per-interval elements (Eqs. 15, 21, 25, 32) and the probe bookkeeping that
lets a finite-difference probe re-integrate only the intervals it moved.

Element k (k = 0..n-2) holds every cost term that depends on nodes k and k+1 only, element n-1
the terms of node 0 and of T; SOLNP's grouped differences need exactly that partial
separability (see `rtplan.transcription.OCP.pattern`).  Weights w = (track, time, du1, du2,
length, ref), with `time` already multiplied by the reference speed (Eq. 15's time term in
metres, the dimensionally consistent reading); w_art (n-1,) weighs the articulation changes of
each interval (our addition: non-zero on the reverse segments, where trailers are unstable).
"""
from __future__ import annotations

import math

from numba import njit


STEER_EPS = 0.01     # [rad]: below this a steering change costs quadratically, above it linearly


@njit(cache=True)
def objective_elements(X, U, T, q, track, ref_xy, w, w_art, out):
    """out[k] = q[k] + the tracking (Eqs. 15, 21), smoothness (Eqs. 21, 25, 32), length
    (Eqs. 25, 32) and warm-start reference (Eq. 32) terms of interval k and node k+1, and the
    articulation-change term w_art[k] (1/N) sum_i (phi_i,k+1 - phi_i,k)^2;
    out[n-1] = the node-0 terms and the time term u1_ref * T.

    Smoothness: (1/N) (u_k - u_{k+1})^2 per interval, halved on the first and the last (N = n);
    reference: (1/N) |R0_n - R0ref_n|^2 per node.  `track` and `ref_xy` are read only where their
    weight is non-zero; q and w_art may be empty (no collision cost, no articulation term).
    Ours, where w has a 7th weight w_steer: w_steer (sqrt(dphi^2 + eps^2) - eps) per interval,
    dphi the change of the steering state phi0 and eps = STEER_EPS: a smooth L1 norm of the
    steering's changes, the plan's cumulative steering change, which the L2 smoothness terms
    leave to wiggle in small steps.
    """
    n = X.shape[0]
    w_track, w_time, w_du1, w_du2, w_len, w_ref = w[0], w[1], w[2], w[3], w[4], w[5]
    w_steer = w[6] if w.shape[0] > 6 else 0.0
    for k in range(n - 1):
        e = q[k] if q.shape[0] else 0.0
        if w_art.shape[0] and w_art[k] != 0.0:
            a = 0.0
            for i in range(4, X.shape[1]):
                dphi = X[k + 1, i] - X[k, i]
                a += dphi * dphi
            e += w_art[k] * a / n
        if w_track != 0.0:
            e += w_track * math.hypot(X[k + 1, 0] - track[k + 1, 0], X[k + 1, 1] - track[k + 1, 1])
        half = 0.5 if k == 0 or k == n - 2 else 1.0
        if half != 1.0 and n == 2:
            half = 0.25
        if w_du1 != 0.0:
            du = U[k, 0] - U[k + 1, 0]
            e += w_du1 * (du * du / n * half)
        if w_du2 != 0.0:
            du = U[k, 1] - U[k + 1, 1]
            e += w_du2 * (du * du / n * half)
        if w_len != 0.0:
            e += w_len * math.hypot(X[k + 1, 0] - X[k, 0], X[k + 1, 1] - X[k, 1])
        if w_ref != 0.0:
            dx = X[k + 1, 0] - ref_xy[k + 1, 0]
            dy = X[k + 1, 1] - ref_xy[k + 1, 1]
            e += w_ref * (dx * dx + dy * dy) / n
        if w_steer != 0.0:
            dphi = X[k + 1, 2] - X[k, 2]
            e += w_steer * (math.sqrt(dphi * dphi + STEER_EPS * STEER_EPS) - STEER_EPS)
        out[k] = e
    e = 0.0
    if w_track != 0.0:
        e += w_track * math.hypot(X[0, 0] - track[0, 0], X[0, 1] - track[0, 1])
    e += w_time * T
    if w_ref != 0.0:
        dx = X[0, 0] - ref_xy[0, 0]
        dy = X[0, 1] - ref_xy[0, 1]
        e += w_ref * (dx * dx + dy * dy) / n
    out[n - 1] = e


@njit(cache=True)
def probe_intervals(ref_z, n_refs, z, k_lo, k_hi, moved, ks):
    """Choose, among the cached points ref_z[:n_refs], the one z differs from in the fewest
    coordinates, and list in ks the intervals that must be re-integrated from it: those whose
    start state, inputs or duration changed (variable j moves intervals k_lo[j]..k_hi[j]; slot
    n_intervals means "none"; a free segment duration moves every interval of its segment).

    Returns (index of the chosen point or -1, number of intervals in ks).  `moved` is a work
    array of n_intervals + 1 booleans.
    """
    n_int = moved.shape[0] - 1
    best, best_count = -1, z.shape[0] + 1
    for r in range(n_refs):
        c = 0
        for j in range(z.shape[0]):
            if z[j] != ref_z[r, j]:
                c += 1
        if c < best_count:
            best, best_count = r, c
    if best < 0:
        for k in range(n_int):
            ks[k] = k
        return -1, n_int
    return best, moved_intervals(ref_z[best], z, k_lo, k_hi, moved, ks)


@njit(cache=True)
def moved_intervals(ref, z, k_lo, k_hi, moved, ks):
    """List in ks the intervals whose start state, inputs or duration differ between z and ref
    (variable j moves intervals k_lo[j]..k_hi[j]; slot n_intervals means "none"); returns how
    many.  `moved` is a work array of n_intervals + 1 booleans."""
    n_int = moved.shape[0] - 1
    moved[:] = False
    for j in range(z.shape[0]):
        if z[j] != ref[j]:
            for k in range(k_lo[j], k_hi[j] + 1):
                moved[k] = True
    m = 0
    for k in range(n_int):
        if moved[k]:
            ks[m] = k
            m += 1
    return m


@njit(cache=True)
def find_point(ref_z, n_refs, z):
    """Index of the cached point ref_z[:n_refs] equal to z in every coordinate, or -1."""
    for r in range(n_refs):
        same = True
        for j in range(z.shape[0]):
            if ref_z[r, j] != z[j]:
                same = False
                break
        if same:
            return r
    return -1
