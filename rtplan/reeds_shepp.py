"""Reeds-Shepp curves: the shortest paths of a car that drives forwards and backwards.

Reeds & Shepp (1990), "Optimal paths for a car that goes both forwards and backwards", Pacific
J. Math. 145(2): between two poses the shortest path of a car with a minimum turning radius,
allowed to reverse, is one of 48 words of at most five arcs (C) and straights (S) with at most
two cusps (CSC, CCC, CCCC, CCSC, CCSCC and their time-flipped and reflected forms).  The
formulas are the paper's 8.1-8.11 as OMPL's ReedsSheppStateSpace writes them; each candidate
word is integrated in closed form afterwards and dropped unless it ends on the goal pose (to
1e-6 of the radius), so a slip in a formula can only lose a candidate, never return a wrong
curve.  rtplan's hybrid A* (`rtplan.hybrid_astar`) uses every candidate, not only the shortest,
so that it can rank them by its own cost (reverse factor, direction-change penalty).

A curve is two arrays: `kinds` (+1 left arc, 0 straight, -1 right arc) and signed `lengths`
(metres of R0 arc; negative = reversing).  The curvature of a piece is kind / radius with respect
to signed arc length, so a left arc driven backwards turns the heading clockwise.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

ZERO = 1e-9
MAX_WORDS = 48
L, S, R, N = 1, 0, -1, 2          # N: no piece
TYPES = np.array([
    [L, R, L, N, N], [R, L, R, N, N], [L, R, L, R, N], [R, L, R, L, N],
    [L, R, S, L, N], [R, L, S, R, N], [L, S, R, L, N], [R, S, L, R, N],
    [L, R, S, R, N], [R, L, S, L, N], [R, S, R, L, N], [L, S, L, R, N],
    [L, S, R, N, N], [R, S, L, N, N], [L, S, L, N, N], [R, S, R, N, N],
    [L, R, S, L, R], [R, L, S, R, L]], dtype=np.int64)
HALF_PI = 0.5 * math.pi


@njit(cache=True)
def _mod2pi(x):
    """x wrapped into [-pi, pi] (OMPL's mod2pi)."""
    v = x - 2.0 * math.pi * math.trunc(x / (2.0 * math.pi))     # C's fmod
    if v < -math.pi:
        v += 2.0 * math.pi
    elif v > math.pi:
        v -= 2.0 * math.pi
    return v


@njit(cache=True)
def _polar(x, y):
    return math.sqrt(x * x + y * y), math.atan2(y, x)


@njit(cache=True)
def _tau_omega(u, v, xi, eta, phi):
    delta = _mod2pi(u - v)
    A = math.sin(u) - math.sin(delta)
    B = math.cos(u) - math.cos(delta) - 1.0
    t1 = math.atan2(eta * A - xi * B, xi * A + eta * B)
    t2 = 2.0 * (math.cos(delta) - math.cos(v) - math.cos(u)) + 3.0
    tau = _mod2pi(t1 + math.pi) if t2 < 0 else _mod2pi(t1)
    return tau, _mod2pi(tau - u + v - phi)


@njit(cache=True)
def _lpslp(x, y, phi):                        # formula 8.1
    u, t = _polar(x - math.sin(phi), y - 1.0 + math.cos(phi))
    if t >= -ZERO:
        v = _mod2pi(phi - t)
        if v >= -ZERO:
            return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _lpsrp(x, y, phi):                        # formula 8.2
    u1, t1 = _polar(x + math.sin(phi), y - 1.0 - math.cos(phi))
    u1 = u1 * u1
    if u1 >= 4.0:
        u = math.sqrt(u1 - 4.0)
        t = _mod2pi(t1 + math.atan2(2.0, u))
        v = _mod2pi(t - phi)
        if t >= -ZERO and v >= -ZERO:
            return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _lprml(x, y, phi):                        # formulas 8.3 / 8.4
    u1, theta = _polar(x - math.sin(phi), y - 1.0 + math.cos(phi))
    if u1 <= 4.0:
        u = -2.0 * math.asin(0.25 * u1)
        t = _mod2pi(theta + 0.5 * u + math.pi)
        v = _mod2pi(phi - t + u)
        if t >= -ZERO and u <= ZERO:
            return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _lprupluml(x, y, phi):                    # formula 8.7: L+ R+ L- R-
    xi = x + math.sin(phi)
    eta = y - 1.0 - math.cos(phi)
    rho = 0.25 * (2.0 + math.sqrt(xi * xi + eta * eta))
    if rho <= 1.0:
        u = math.acos(rho)
        t, v = _tau_omega(u, -u, xi, eta, phi)
        if t >= -ZERO and v <= ZERO:
            return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _lprumlumrp(x, y, phi):                   # formula 8.8: L+ R- L- R+
    xi = x + math.sin(phi)
    eta = y - 1.0 - math.cos(phi)
    rho = (20.0 - xi * xi - eta * eta) / 16.0
    if 0.0 <= rho <= 1.0:
        u = -math.acos(rho)
        if u >= -HALF_PI:
            t, v = _tau_omega(u, u, xi, eta, phi)
            if t >= -ZERO and v >= -ZERO:
                return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _lprmsmlm(x, y, phi):                     # formula 8.9
    rho, theta = _polar(x - math.sin(phi), y - 1.0 + math.cos(phi))
    if rho >= 2.0:
        r = math.sqrt(rho * rho - 4.0)
        u = 2.0 - r
        t = _mod2pi(theta + math.atan2(r, -2.0))
        v = _mod2pi(phi - HALF_PI - t)
        if t >= -ZERO and u <= ZERO and v <= ZERO:
            return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _lprmsmrm(x, y, phi):                     # formula 8.10
    xi = x + math.sin(phi)
    eta = y - 1.0 - math.cos(phi)
    rho, theta = _polar(-eta, xi)
    if rho >= 2.0:
        t = theta
        u = 2.0 - rho
        v = _mod2pi(t + HALF_PI - phi)
        if t >= -ZERO and u <= ZERO and v <= ZERO:
            return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _lprmslmrp(x, y, phi):                    # formula 8.11
    xi = x + math.sin(phi)
    eta = y - 1.0 - math.cos(phi)
    rho, theta = _polar(xi, eta)
    if rho >= 2.0:
        u = 4.0 - math.sqrt(rho * rho - 4.0)
        if u <= ZERO:
            t = _mod2pi(math.atan2((4.0 - u) * xi - 2.0 * eta, -2.0 * xi + (u - 4.0) * eta))
            v = _mod2pi(t - phi)
            if t >= -ZERO and v >= -ZERO:
                return True, t, u, v
    return False, 0.0, 0.0, 0.0


@njit(cache=True)
def _put(types, lens, n, k, l0, l1, l2, l3, l4):
    types[n] = k
    lens[n, 0] = l0
    lens[n, 1] = l1
    lens[n, 2] = l2
    lens[n, 3] = l3
    lens[n, 4] = l4
    return n + 1


@njit(cache=True)
def advance(x, y, th, kind, length):
    """The pose after one piece of a unit-radius curve, in closed form, from pose (x, y, th):
    kind +1 left, 0 straight, -1 right (the codes of TYPES, and of `rtplan.dubins`), signed
    length in radians of turn (metres / radius on a straight)."""
    if kind == S:
        return x + length * math.cos(th), y + length * math.sin(th), th
    sg = float(kind)
    return (x + sg * (math.sin(th + sg * length) - math.sin(th)), y + sg * (-math.cos(th + sg * length) + math.cos(th)),
            th + sg * length)


@njit(cache=True)
def _end_pose(k, lens):
    """Closed-form end pose of word k with unit-radius piece lengths lens, from (0, 0, 0)."""
    x = 0.0
    y = 0.0
    th = 0.0
    for j in range(5):
        if TYPES[k, j] == N:
            break
        x, y, th = advance(x, y, th, TYPES[k, j], lens[j])
    return x, y, th


@njit(cache=True)
def words(x, y, phi, types, lens):
    """Every Reeds-Shepp word from (0, 0, 0) to (x, y, phi) on a unit turning radius.

    Fills types[:n] (rows of TYPES) and lens[:n, :5] (signed unit-radius piece lengths) and
    returns n; each word is checked to end on the goal pose."""
    n = 0
    # CSC (8.1, 8.2) and its time-flip / reflection
    for sx, sy, sp, flip, k in ((1.0, 1.0, 1.0, 1.0, 14), (-1.0, 1.0, -1.0, -1.0, 14),
                                (1.0, -1.0, -1.0, 1.0, 15), (-1.0, -1.0, 1.0, -1.0, 15)):
        ok, t, u, v = _lpslp(sx * x, sy * y, sp * phi)
        if ok:
            n = _put(types, lens, n, k, flip * t, flip * u, flip * v, 0.0, 0.0)
    for sx, sy, sp, flip, k in ((1.0, 1.0, 1.0, 1.0, 12), (-1.0, 1.0, -1.0, -1.0, 12),
                                (1.0, -1.0, -1.0, 1.0, 13), (-1.0, -1.0, 1.0, -1.0, 13)):
        ok, t, u, v = _lpsrp(sx * x, sy * y, sp * phi)
        if ok:
            n = _put(types, lens, n, k, flip * t, flip * u, flip * v, 0.0, 0.0)
    # CCC (8.3, 8.4), forwards and backwards
    xb = x * math.cos(phi) + y * math.sin(phi)
    yb = x * math.sin(phi) - y * math.cos(phi)
    for sx, sy, sp, flip, k in ((1.0, 1.0, 1.0, 1.0, 0), (-1.0, 1.0, -1.0, -1.0, 0),
                                (1.0, -1.0, -1.0, 1.0, 1), (-1.0, -1.0, 1.0, -1.0, 1)):
        ok, t, u, v = _lprml(sx * x, sy * y, sp * phi)
        if ok:
            n = _put(types, lens, n, k, flip * t, flip * u, flip * v, 0.0, 0.0)
        ok, t, u, v = _lprml(sx * xb, sy * yb, sp * phi)
        if ok:
            n = _put(types, lens, n, k, flip * v, flip * u, flip * t, 0.0, 0.0)
    # CCCC (8.7, 8.8)
    for sx, sy, sp, flip, k in ((1.0, 1.0, 1.0, 1.0, 2), (-1.0, 1.0, -1.0, -1.0, 2),
                                (1.0, -1.0, -1.0, 1.0, 3), (-1.0, -1.0, 1.0, -1.0, 3)):
        ok, t, u, v = _lprupluml(sx * x, sy * y, sp * phi)
        if ok:
            n = _put(types, lens, n, k, flip * t, flip * u, -flip * u, flip * v, 0.0)
        ok, t, u, v = _lprumlumrp(sx * x, sy * y, sp * phi)
        if ok:
            n = _put(types, lens, n, k, flip * t, flip * u, flip * u, flip * v, 0.0)
    # CCSC (8.9, 8.10), forwards and backwards
    for sx, sy, sp, flip, k1, k2, k3, k4 in ((1.0, 1.0, 1.0, 1.0, 4, 8, 6, 10), (-1.0, 1.0, -1.0, -1.0, 4, 8, 6, 10),
                                             (1.0, -1.0, -1.0, 1.0, 5, 9, 7, 11), (-1.0, -1.0, 1.0, -1.0, 5, 9, 7, 11)):
        ok, t, u, v = _lprmsmlm(sx * x, sy * y, sp * phi)
        if ok:
            n = _put(types, lens, n, k1, flip * t, -flip * HALF_PI, flip * u, flip * v, 0.0)
        ok, t, u, v = _lprmsmrm(sx * x, sy * y, sp * phi)
        if ok:
            n = _put(types, lens, n, k2, flip * t, -flip * HALF_PI, flip * u, flip * v, 0.0)
        ok, t, u, v = _lprmsmlm(sx * xb, sy * yb, sp * phi)
        if ok:
            n = _put(types, lens, n, k3, flip * v, flip * u, -flip * HALF_PI, flip * t, 0.0)
        ok, t, u, v = _lprmsmrm(sx * xb, sy * yb, sp * phi)
        if ok:
            n = _put(types, lens, n, k4, flip * v, flip * u, -flip * HALF_PI, flip * t, 0.0)
    # CCSCC (8.11)
    for sx, sy, sp, flip, k in ((1.0, 1.0, 1.0, 1.0, 16), (-1.0, 1.0, -1.0, -1.0, 16),
                                (1.0, -1.0, -1.0, 1.0, 17), (-1.0, -1.0, 1.0, -1.0, 17)):
        ok, t, u, v = _lprmslmrp(sx * x, sy * y, sp * phi)
        if ok:
            n = _put(types, lens, n, k, flip * t, -flip * HALF_PI, flip * u, -flip * HALF_PI, flip * v)
    # keep only the words that really end on the goal
    m = 0
    for i in range(n):
        ex, ey, eth = _end_pose(types[i], lens[i])
        if abs(ex - x) < 1e-6 and abs(ey - y) < 1e-6 and abs(_mod2pi(eth - phi)) < 1e-6:
            types[m] = types[i]
            for j in range(5):
                lens[m, j] = lens[i, j]
            m += 1
    return m


@njit(cache=True)
def _relative(x0, y0, th0, x1, y1, th1, radius):
    dx = x1 - x0
    dy = y1 - y0
    c = math.cos(th0)
    s = math.sin(th0)
    return (c * dx + s * dy) / radius, (-s * dx + c * dy) / radius, th1 - th0


@njit(cache=True)
def length(x0, y0, th0, x1, y1, th1, radius):
    """Length [m] of the shortest Reeds-Shepp curve between two poses (inf if none was found)."""
    x, y, phi = _relative(x0, y0, th0, x1, y1, th1, radius)
    types = np.empty(MAX_WORDS, np.int64)
    lens = np.empty((MAX_WORDS, 5))
    n = words(x, y, phi, types, lens)
    best = np.inf
    for i in range(n):
        tot = 0.0
        for j in range(5):
            tot += abs(lens[i, j])
        best = min(best, tot)
    return best * radius


def curves(start, goal, radius: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Every Reeds-Shepp curve from pose `start` (x, y, heading) to `goal` with turning radius
    `radius`, shortest first: a list of (kinds, lengths [m]) with zero-length pieces dropped."""
    x, y, phi = _relative(float(start[0]), float(start[1]), float(start[2]),
                          float(goal[0]), float(goal[1]), float(goal[2]), float(radius))
    types = np.empty(MAX_WORDS, np.int64)
    lens = np.empty((MAX_WORDS, 5))
    n = words(x, y, phi, types, lens)
    out = []
    for i in range(n):
        k = TYPES[types[i]]
        keep = [j for j in range(5) if k[j] != N and abs(lens[i, j]) > ZERO]
        out.append((k[keep].copy(), lens[i, keep] * radius))
    out.sort(key=lambda c: float(np.sum(np.abs(c[1]))))
    return out


@njit(cache=True)
def candidates(x0, y0, th0, x1, y1, th1, radius, kinds, lens):
    """Every curve of `curves` in padded arrays, for the kernels: kinds[i, :5] (+1 / 0 / -1, or
    N = 2 after the last piece) and lens[i, :5] signed lengths [m]; returns the count."""
    x, y, phi = _relative(x0, y0, th0, x1, y1, th1, radius)
    types = np.empty(MAX_WORDS, np.int64)
    raw = np.empty((MAX_WORDS, 5))
    n = words(x, y, phi, types, raw)
    for i in range(n):
        m = 0
        for j in range(5):
            c = TYPES[types[i], j]
            if c != N and abs(raw[i, j]) > ZERO:
                kinds[i, m] = c
                lens[i, m] = raw[i, j] * radius
                m += 1
        for j in range(m, kinds.shape[1]):
            kinds[i, j] = N
            lens[i, j] = 0.0
    return n
