"""One point of a phase's NLP in one call: unpack the decision vector, integrate the intervals it
moves, assemble the rows [objective elements; RK4 defects; goal containment] (Eqs. 10, 14, 24,
28-29); and a whole Jacobian's grouped finite-difference probes in one call (`probe_rows`), so
that no probe pays Python's per-call overhead (it was about 45 us a point against 27 us of RK4
on the paper-like Phase 2).

The layout is that of `rtplan.transcription.OCP` (its docstring has the decision vector), passed
as arrays: layout = [ns, nx, i_u2, i_u1, i_T, free_time]; goal = [cx, cy, heading, bodies (0 or 1),
heading window (0 or 1)].  X[0] (the start) and U[:, 0] of the nodes without a speed variable
are preset by the caller and never written here.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from .geometry import collision_probe, footprints_into, goal_frame_into, interval_collision_cost
from .objective import moved_intervals, objective_elements, probe_intervals
from .rk4 import ends_at


@njit(cache=True)
def unpack_into(z, layout, u1_nodes, seg_intervals, of_interval, T_fixed, X, U, h):
    """X[1:], U and (with free segment durations) the intervals' steps h from z; returns T."""
    ns, i_u2, i_u1, i_T, free_time = layout[0], layout[2], layout[3], layout[4], layout[5]
    n = X.shape[0]
    for k in range(1, n):
        for i in range(ns):
            X[k, i] = z[(k - 1) * ns + i]
    for k in range(n):
        U[k, 1] = z[i_u2 + k]
    for j in range(i_u1, i_T):
        U[u1_nodes[j - i_u1], 0] = z[j]
    if not free_time:
        return T_fixed
    T = 0.0
    for s in range(z.shape[0] - i_T):
        T += z[i_T + s]
    for k in range(h.shape[0]):
        s = of_interval[k]
        h[k] = z[i_T + s] / seg_intervals[s]
    return T


@njit(cache=True)
def rows_into(X, U, T, E, q, track, ref_xy, w, w_art, goal, a, d, back, front, width, F):
    """F = [objective elements (`objective_elements`, n); defects X[k+1] - E[k] (Eq. 10, row-major);
    the goal-frame coordinates of R0 (goal[3] = 0, Eq. 14) or of every body's vertices (Eqs. 24,
    28-29); the last heading when goal[4] is set]."""
    n, ns = X.shape
    objective_elements(X, U, T, q, track, ref_xy, w, w_art, F[:n])
    r = n
    for k in range(n - 1):
        for i in range(ns):
            F[r] = X[k + 1, i] - E[k, i]
            r += 1
    xN = X[n - 1]
    if goal[3] == 0.0:
        P = xN[:2].reshape((1, 2))
    else:
        fp = np.empty((back.shape[0], 4, 2))
        footprints_into(xN, a, d, back, front, width, fp)
        P = fp.reshape((back.shape[0] * 4, 2))
    goal_frame_into(P, goal[0], goal[1], goal[2], F[r:r + 2 * P.shape[0]].reshape((P.shape[0], 2)))
    r += 2 * P.shape[0]
    if goal[4] != 0.0:
        F[r] = xN[3]
        r += 1
    return r


@njit(cache=True)
def probe_rows(base, ZP, layout, u1_nodes, seg_intervals, of_interval, T_fixed, h_fixed, k_lo, k_hi, X, U,
               ref_E, ref_q, ref_S, grad, q_obs, near, nsub, d0, tau, a, d, back, front, width, q_inf, art_lim,
               self_margin, exempt, track, ref_xy, w, w_art, goal, FP):
    """FP[p] = the rows (`rows_into`) at each probe ZP[p] of `base`, from base's per-interval end
    states ref_E and collision costs ref_q: the intervals a probe moves are re-integrated, their
    collision cost expanded about base's sub-step states ref_S (`collision_probe` with base's
    linearisation grad, q_obs, near; grad with no rows: no obstacles, the cost stays ref_q)."""
    n_int = ref_E.shape[0]
    moved = np.zeros(n_int + 1, np.bool_)
    ks = np.empty(n_int, np.int64)
    S = np.empty((n_int, nsub, X.shape[1]))
    h = h_fixed.copy()
    E = np.empty_like(ref_E)
    q = np.empty_like(ref_q)
    for p in range(ZP.shape[0]):
        z = ZP[p]
        T = unpack_into(z, layout, u1_nodes, seg_intervals, of_interval, T_fixed, X, U, h)
        m = moved_intervals(base, z, k_lo, k_hi, moved, ks)
        E[:] = ref_E
        q[:] = ref_q
        kk = ks[:m]
        ends_at(X, U, h, nsub, d0, tau, a, d, kk, E, S)
        if grad.shape[0]:
            collision_probe(S, kk, a, d, back, front, width, q_inf, art_lim, self_margin, exempt, ref_S, grad, q_obs,
                            near, q)
        rows_into(X, U, T, E, q, track, ref_xy, w, w_art, goal, a, d, back, front, width, FP[p])


@njit(cache=True)
def evaluate_rows(z, full, layout, u1_nodes, seg_intervals, of_interval, T_fixed, h, k_lo, k_hi, X, U, ref_z,
                  ref_E, ref_q, ref_S, ref_linearised, ring, counts, S, nsub, d0, tau, a, d, back, front, width,
                  collide, V, offs, edges, centres, radii, frames, margin, W1, W2, q_inf, art_lim, self_margin, exempt,
                  hint, track, ref_xy, w, w_art, goal, F):
    """The rows at z (`rows_into`), exact, with each interval integrated only where z differs from
    the nearest cached point (`probe_intervals`) in its start state, inputs or duration.

    The cache is a ring of points ref_z with their end states ref_E, collision costs ref_q and
    sub-step states ref_S; ring = [filled, next slot].  A full evaluation (every interval moved, no
    cached point yet, or `full`) becomes a cached point, its ref_linearised flag cleared; counts[0]
    counts full evaluations, counts[1] partial ones.  Without `collide` the collision cost is 0;
    `hint` (features per interval, sub-step, body and obstacle, or no rows) speeds it up
    (`interval_collision_cost`).
    """
    T = unpack_into(z, layout, u1_nodes, seg_intervals, of_interval, T_fixed, X, U, h)
    n_int = ref_E.shape[1]
    moved = np.zeros(n_int + 1, np.bool_)
    ks = np.empty(n_int, np.int64)
    r, m = probe_intervals(ref_z, ring[0], z, k_lo, k_hi, moved, ks)
    if r >= 0 and m < n_int and not full:
        E = ref_E[r].copy()
        q = ref_q[r].copy()
        counts[1] += 1
    else:
        E = np.empty((n_int, X.shape[1]))
        q = np.zeros(n_int)
        counts[0] += 1
        r = -1
        m = n_int
        for k in range(n_int):
            ks[k] = k
    kk = ks[:m]
    ends_at(X, U, h, nsub, d0, tau, a, d, kk, E, S)
    if collide:
        interval_collision_cost(S, kk, a, d, back, front, width, V, offs, edges, centres, radii, frames, margin, W1, W2,
                                q_inf, art_lim, self_margin, exempt, q, hint)
    if r < 0:
        i = ring[1]
        ref_z[i] = z
        ref_E[i] = E
        ref_q[i] = q
        ref_S[i] = S
        ref_linearised[i] = False
        ring[1] = (i + 1) % ref_z.shape[0]
        ring[0] = min(ring[0] + 1, ref_z.shape[0])
    rows_into(X, U, T, E, q, track, ref_xy, w, w_art, goal, a, d, back, front, width, F)
