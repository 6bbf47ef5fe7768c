"""RK4 transcription of the N-trailer model: differential defects, Eqs. (9)-(11).

    x_{k+1} = x_k + h/6 (k1 + 2 k2 + 2 k3 + k4)                                  (9)
    xi_k    = x_{k+1} - x_k - h/6 (k1 + 2 k2 + 2 k3 + k4)                        (10)
    k1 = f(x_k, u_k), k2 = f(x_k + h/2 k1, (u_k + u_{k+1})/2),
    k3 = f(x_k + h/2 k2, (u_k + u_{k+1})/2), k4 = f(x_k + h k3, u_{k+1})          (11)

What we changed: an interval may be split into `nsub` equal RK4 sub-steps with the input
interpolated linearly (first-order hold) at each sub-step's stage times.  With nsub = 1 this is
Eq. (11) exactly (the midpoint input is the average).  The steering servo is stiff when tau is
small against h (RK4 is unstable for h/tau > 2.79 and inaccurate well before); sub-steps keep the
defects an accurate model of the motion a vehicle would drive.

Arrays: X (n_nodes, ns) states, U (n_nodes, 2) inputs [u1, u2]; model parameters as in `model`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .model import rhs_into


@njit(cache=True)
def rk4_interval(x0, ua, ub, h, nsub, d0, tau, a, d, out, subs):
    """Integrate one interval of length h from x0 with inputs ramping from ua to ub.

    Writes the end state into `out` and the state at the end of every sub-step j into
    subs[j] (subs has shape (nsub, ns); subs[nsub-1] equals out).
    """
    ns = x0.shape[0]
    k1 = np.empty(ns)
    k2 = np.empty(ns)
    k3 = np.empty(ns)
    k4 = np.empty(ns)
    tmp = np.empty(ns)
    x = x0.copy()
    hs = h / nsub
    for j in range(nsub):
        s0 = j / nsub
        sm = (j + 0.5) / nsub
        s1 = (j + 1.0) / nsub
        u1a = ua[0] + s0 * (ub[0] - ua[0])
        u2a = ua[1] + s0 * (ub[1] - ua[1])
        u1m = ua[0] + sm * (ub[0] - ua[0])
        u2m = ua[1] + sm * (ub[1] - ua[1])
        u1b = ua[0] + s1 * (ub[0] - ua[0])
        u2b = ua[1] + s1 * (ub[1] - ua[1])
        rhs_into(x, u1a, u2a, d0, tau, a, d, k1)
        for i in range(ns):
            tmp[i] = x[i] + 0.5 * hs * k1[i]
        rhs_into(tmp, u1m, u2m, d0, tau, a, d, k2)
        for i in range(ns):
            tmp[i] = x[i] + 0.5 * hs * k2[i]
        rhs_into(tmp, u1m, u2m, d0, tau, a, d, k3)
        for i in range(ns):
            tmp[i] = x[i] + hs * k3[i]
        rhs_into(tmp, u1b, u2b, d0, tau, a, d, k4)
        for i in range(ns):
            x[i] = x[i] + hs / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            subs[j, i] = x[i]
    for i in range(ns):
        out[i] = x[i]


@njit(cache=True)
def ends_at(X, U, h, nsub, d0, tau, a, d, ks, E, S):
    """Eq. (9)'s prediction on the intervals in `ks`: E[k] = the RK4 end state from X[k] under
    inputs U[k] -> U[k+1] over h[k] seconds, S[k] its sub-step states.  The defect of Eq. (10)
    is X[k+1] - E[k]: it depends on X[k+1] only through that difference, which the planner uses
    to skip re-integrating an interval whose start and inputs did not change.

    What we changed: h is one step per interval (the paper's h = T/(N-1) everywhere), so that
    the segments of a manoeuvre with cusps can each have their own duration."""
    for k in ks:
        rk4_interval(X[k], U[k], U[k + 1], h[k], nsub, d0, tau, a, d, E[k], S[k])


@njit(cache=True)
def defects_at(X, U, h, nsub, d0, tau, a, d, ks, D, S):
    """Eq. (10) on the intervals listed in `ks` only (rows ks of D and S are written).

    A forward-difference probe moves one node's state or input, which changes two intervals:
    the planner re-evaluates just those and keeps the rest.
    """
    ns = X.shape[1]
    end = np.empty(ns)
    for k in ks:
        rk4_interval(X[k], U[k], U[k + 1], h, nsub, d0, tau, a, d, end, S[k])
        for i in range(ns):
            D[k, i] = X[k + 1, i] - end[i]


@njit(cache=True)
def defects(X, U, h, nsub, d0, tau, a, d, D, S):
    """Eq. (10) over the whole horizon.

    D (n_nodes-1, ns) receives xi_k; S (n_nodes-1, nsub, ns) receives every sub-step end state
    (the points at which the collision cost samples the motion between nodes).
    """
    defects_at(X, U, h, nsub, d0, tau, a, d, np.arange(X.shape[0] - 1), D, S)


@njit(cache=True)
def simulate(x0, U, h, nsub, d0, tau, a, d):
    """Roll the RK4 scheme forward from x0 under inputs U: the nodes Eq. (9) predicts."""
    n = U.shape[0]
    ns = x0.shape[0]
    X = np.empty((n, ns))
    X[0] = x0
    subs = np.empty((nsub, ns))
    end = np.empty(ns)
    for k in range(n - 1):
        rk4_interval(X[k], U[k], U[k + 1], h, nsub, d0, tau, a, d, end, subs)
        X[k + 1] = end
    return X


@njit(cache=True)
def simulate_at(x0, t_nodes, U, t_eval, h_max, d0, tau, a, d):
    """States at the sorted times t_eval under first-order-hold inputs U at t_nodes, from x0.

    Fixed-step RK4 with steps of at most h_max that end exactly on every node time and every
    t_eval point, so the input is linear within each step (`rk4_interval` with one sub-step is
    exact for that hold) and no step straddles a kink of the input.  For the dense check.
    """
    ns = x0.shape[0]
    m = t_eval.shape[0]
    out = np.empty((m, ns))
    x = x0.copy()
    end = np.empty(ns)
    sub = np.empty((1, ns))
    ua = np.empty(2)
    ub = np.empty(2)
    t = t_nodes[0]
    j = 0
    while j < m and t_eval[j] <= t:
        out[j] = x
        j += 1
    for k in range(t_nodes.shape[0] - 1):
        t0 = t_nodes[k]
        t1 = t_nodes[k + 1]
        span = t1 - t0
        while t < t1:
            target = t1 if j >= m else min(t1, t_eval[j])
            n = max(1, int(math.ceil((target - t) / h_max - 1e-9)))
            h = (target - t) / n
            for i in range(n):
                ta = t + i * h
                tb = target if i == n - 1 else t + (i + 1) * h
                sa = (ta - t0) / span
                sb = (tb - t0) / span
                for c in range(2):
                    ua[c] = U[k, c] + sa * (U[k + 1, c] - U[k, c])
                    ub[c] = U[k, c] + sb * (U[k + 1, c] - U[k, c])
                rk4_interval(x, ua, ub, tb - ta, 1, d0, tau, a, d, end, sub)
                x[:] = end
            t = target
            while j < m and t_eval[j] <= t + 1e-12:
                out[j] = x
                j += 1
    while j < m:
        out[j] = x
        j += 1
    return out
