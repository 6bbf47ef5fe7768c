"""Independent NumPy/shapely twins of the kernels, written from ../shared/spec/formats.md and the
paper's equations, not from the kernels' code.  Tests compare the Numba kernels against these."""
from __future__ import annotations

import math

import numpy as np
import shapely


def rhs(s, u1, u2, d0, tau, a, d):
    """General N-trailer model exactly as formats.md writes it."""
    s = np.asarray(s, float)
    ds = np.zeros_like(s)
    ds[0] = u1 * np.cos(s[3])
    ds[1] = u1 * np.sin(s[3])
    ds[2] = (u2 - s[2]) / tau
    w = [u1 * np.tan(s[2]) / d0]
    vv = [u1]
    ds[3] = w[0]
    for i in range(len(d)):
        phi = s[4 + i]
        w.append((vv[i] * np.sin(phi) - a[i] * w[i] * np.cos(phi)) / d[i])
        vv.append(vv[i] * np.cos(phi) + a[i] * w[i] * np.sin(phi))
        ds[4 + i] = w[i] - w[i + 1]
    return ds


def paper_eq2(s, u1, u2, d0, tau, a, d1, d2):
    """The paper's Eq. (2) (N = 2, on-axle second hitch) with the brackets restored."""
    x1, x2, x3, x4, x5, x6 = s
    return np.array([
        u1 * math.cos(x4),
        u1 * math.sin(x4),
        -x3 / tau + u2 / tau,
        u1 / d0 * math.tan(x3),
        u1 / d0 * math.tan(x3) - u1 / d1 * math.sin(x5) + a / d0 * u1 / d1 * math.cos(x5) * math.tan(x3),
        u1 / d1 * math.sin(x5) - a / d0 * u1 / d1 * math.cos(x5) * math.tan(x3)
        - u1 / d2 * math.sin(x6) * math.cos(x5) - a / d0 * u1 / d2 * math.sin(x6) * math.sin(x5) * math.tan(x3),
    ])


def rk4_defects(X, U, h, nsub, d0, tau, a, d):
    """Eqs. (9)-(11) with nsub first-order-hold sub-steps."""
    n = len(X)
    D = np.zeros((n - 1, X.shape[1]))
    for k in range(n - 1):
        x = X[k].astype(float).copy()
        hs = h / nsub
        for j in range(nsub):
            ua = U[k] + (U[k + 1] - U[k]) * j / nsub
            um = U[k] + (U[k + 1] - U[k]) * (j + 0.5) / nsub
            ub = U[k] + (U[k + 1] - U[k]) * (j + 1) / nsub
            k1 = rhs(x, *ua, d0, tau, a, d)
            k2 = rhs(x + hs / 2 * k1, *um, d0, tau, a, d)
            k3 = rhs(x + hs / 2 * k2, *um, d0, tau, a, d)
            k4 = rhs(x + hs * k3, *ub, d0, tau, a, d)
            x = x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        D[k] = X[k + 1] - x
    return D


def footprints(s, a, d, back, front, width):
    """Body rectangles from formats.md's geometry section."""
    out = []
    R = np.array(s[:2], float)
    th = s[3]
    for i in range(len(back)):
        if i > 0:
            Q = R - a[i - 1] * np.array([np.cos(th), np.sin(th)])
            th = th - s[3 + i]
            R = Q - d[i - 1] * np.array([np.cos(th), np.sin(th)])
        e = np.array([np.cos(th), np.sin(th)])
        n = np.array([-e[1], e[0]]) * width[i] / 2
        out.append([R + back[i] * e - n, R + front[i] * e - n, R + front[i] * e + n, R + back[i] * e + n])
    return np.array(out)


def barrier(sd, W1, W2, q_inf, eps=1e-3):
    if sd >= W2:
        return 0.0
    if sd > eps:
        return -W1 * math.log(sd / W2)
    return -W1 * math.log(eps / W2) + q_inf * (eps - sd)


def signed_distance(A, B):
    """shapely distance when apart; minus the smallest edge-normal overlap when overlapping."""
    pa, pb = shapely.Polygon(A), shapely.Polygon(B)
    # GEOS can return an empty intersection for a polygon nested in another along a shared edge
    # (seen: a 0.5 x 2 rectangle inside a 2 x 2 one, same centre and angle); it is one way round
    # only, so the overlap area is the larger of both orders
    if max(pa.intersection(pb).area, pb.intersection(pa).area) <= 1e-12 and not (pa.within(pb) or pb.within(pa)):
        return float(pa.distance(pb))
    best = np.inf
    for P in (np.asarray(A), np.asarray(B)):
        for i in range(len(P)):
            e = P[(i + 1) % len(P)] - P[i]
            nrm = np.array([e[1], -e[0]]) / np.hypot(*e)
            pa_, pb_ = np.asarray(A) @ nrm, np.asarray(B) @ nrm
            best = min(best, min(pa_.max(), pb_.max()) - max(pa_.min(), pb_.min()))
    return -best


def collision_cost(state, a, d, back, front, width, obstacles, margin, W1, W2, q_inf, art_lim, self_margin,
                   rides_over=()):
    """`rides_over`: indices i of the trailers coupled by fifth wheel; the pair (body i, body i + 1)
    is not checked against each other (formats.md)."""
    rects = footprints(state, a, d, back, front, width)
    q = 0.0
    for b, r in enumerate(rects):
        for o in obstacles:
            q += barrier(signed_distance(r, o) - margin, W1, W2, q_inf)
        for c in range(b + 1, len(rects)):
            if c == b + 1 and b in rides_over:
                continue
            sd = signed_distance(rects[b], rects[c])
            if sd < self_margin:
                q += q_inf * (self_margin - sd)
        if b > 0:
            q += q_inf * max(0.0, abs(state[3 + b]) - art_lim)
    return q


def objective_elements(X, U, T, q, track, ref_xy, w, w_art=None):
    """Twin of `kernels.objective_elements`, written from the module doc's formulas with NumPy."""
    n = len(X)
    w_track, w_time, w_du1, w_du2, w_len, w_ref = w[:6]
    w_steer = w[6] if len(w) > 6 else 0.0
    e = np.zeros(n)
    if w_steer:                     # the smooth L1 norm of the steering state's changes, eps = 0.01 rad
        e[:-1] += w_steer * (np.sqrt(np.diff(X[:, 2]) ** 2 + 0.01 ** 2) - 0.01)
    e[:-1] += q
    if w_art is not None and len(w_art):
        e[:-1] += np.asarray(w_art) * np.sum(np.diff(X[:, 4:], axis=0) ** 2, axis=1) / n
    if w_track:
        e[:-1] += w_track * np.hypot(X[1:, 0] - track[1:, 0], X[1:, 1] - track[1:, 1])
        e[-1] += w_track * np.hypot(X[0, 0] - track[0, 0], X[0, 1] - track[0, 1])
    e[-1] += w_time * T
    for col, wu in ((0, w_du1), (1, w_du2)):
        t = np.diff(U[:, col]) ** 2 / n
        t[0] *= 0.5
        t[-1] *= 0.5
        e[:-1] += wu * t
    e[:-1] += w_len * np.hypot(np.diff(X[:, 0]), np.diff(X[:, 1]))
    if w_ref:
        r2 = (X[:, 0] - ref_xy[:, 0]) ** 2 + (X[:, 1] - ref_xy[:, 1]) ** 2
        e[:-1] += w_ref * r2[1:] / n
        e[-1] += w_ref * r2[0] / n
    return e
