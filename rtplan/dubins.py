"""Dubins curves: the shortest paths of a car that drives in one direction only.

Dubins (1957), "On curves of minimal length with a constraint on average curvature, and with
prescribed initial and terminal positions and tangents", Amer. J. Math. 79(3): the shortest
forward path between two poses with a minimum turning radius is one of six words, LSL, LSR,
RSL, RSR, RLR, LRL (formulas as in Shkel & Lumelsky 2001).  As in `rtplan.reeds_shepp`, each
candidate is integrated in closed form and kept only if it ends on the goal pose.

Driven backwards: a car reversing with heading theta moves like a forward car with heading
theta + pi whose curvature is mirrored, so the backward curve from A to B is the forward curve
between the poses turned by pi, with every arc's side swapped and every length negated.

Curves use the form of `rtplan.reeds_shepp`: kinds (+1 left, 0 straight, -1 right, as the
curvature's sign with respect to signed arc length) and signed lengths [m].
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .reeds_shepp import advance

L, S, R = 1, 0, -1
TYPES = np.array([[L, S, L], [L, S, R], [R, S, L], [R, S, R], [R, L, R], [L, R, L]], dtype=np.int64)
TWO_PI = 2.0 * math.pi


@njit(cache=True)
def _mod(x):
    """x wrapped into [0, 2 pi)."""
    v = x - TWO_PI * math.floor(x / TWO_PI)
    return 0.0 if v >= TWO_PI else v


@njit(cache=True)
def _wrap(x):
    return _mod(x + math.pi) - math.pi


@njit(cache=True)
def words(d, alpha, beta, lens):
    """The six words for normalised distance d and the headings alpha, beta relative to the
    line from start to goal (unit radius).  lens[k] = (t, p, q) >= 0 or NaN where word k does
    not exist."""
    sa = math.sin(alpha)
    sb = math.sin(beta)
    ca = math.cos(alpha)
    cb = math.cos(beta)
    cab = math.cos(alpha - beta)
    lens[:, :] = np.nan
    p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb)               # LSL
    if p2 >= 0.0:
        tmp = math.atan2(cb - ca, d + sa - sb)
        lens[0, 0], lens[0, 1], lens[0, 2] = _mod(tmp - alpha), math.sqrt(p2), _mod(beta - tmp)
    p2 = -2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb)              # LSR
    if p2 >= 0.0:
        p = math.sqrt(p2)
        tmp = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, p)
        lens[1, 0], lens[1, 1], lens[1, 2] = _mod(tmp - alpha), p, _mod(tmp - _mod(beta))
    p2 = -2.0 + d * d + 2.0 * cab - 2.0 * d * (sa + sb)              # RSL
    if p2 >= 0.0:
        p = math.sqrt(p2)
        tmp = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, p)
        lens[2, 0], lens[2, 1], lens[2, 2] = _mod(alpha - tmp), p, _mod(beta - tmp)
    p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa)               # RSR
    if p2 >= 0.0:
        tmp = math.atan2(ca - cb, d - sa + sb)
        lens[3, 0], lens[3, 1], lens[3, 2] = _mod(alpha - tmp), math.sqrt(p2), _mod(tmp - beta)
    c = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0         # RLR
    if abs(c) <= 1.0:
        p = _mod(TWO_PI - math.acos(c))
        t = _mod(alpha - math.atan2(ca - cb, d - sa + sb) + p / 2.0)
        lens[4, 0], lens[4, 1], lens[4, 2] = t, p, _mod(alpha - beta - t + p)
    c = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0         # LRL
    if abs(c) <= 1.0:
        p = _mod(TWO_PI - math.acos(c))
        t = _mod(-alpha - math.atan2(ca - cb, d + sa - sb) + p / 2.0)
        lens[5, 0], lens[5, 1], lens[5, 2] = t, p, _mod(_mod(beta) - alpha - t + p)


@njit(cache=True)
def _end_pose(k, lens, th):
    """Closed-form end pose of word k with unit-radius piece lengths lens, from (0, 0, th)."""
    x = 0.0
    y = 0.0
    for j in range(3):
        x, y, th = advance(x, y, th, TYPES[k, j], lens[j])
    return x, y, th


@njit(cache=True)
def _solve(x0, y0, th0, x1, y1, th1, radius, lens):
    """Fill lens (6, 3) with the unit-radius lengths of the words that reach the goal (NaN
    otherwise); the frame is the world frame scaled by 1 / radius."""
    dx = (x1 - x0) / radius
    dy = (y1 - y0) / radius
    d = math.sqrt(dx * dx + dy * dy)
    theta = _mod(math.atan2(dy, dx)) if d > 0.0 else 0.0
    words(d, _mod(th0 - theta), _mod(th1 - theta), lens)
    for k in range(6):
        if math.isnan(lens[k, 0]):
            continue
        ex, ey, eth = _end_pose(k, lens[k], th0)
        if abs(ex - dx) > 1e-6 or abs(ey - dy) > 1e-6 or abs(_wrap(eth - th1)) > 1e-6:
            lens[k, :] = np.nan


@njit(cache=True)
def length(x0, y0, th0, x1, y1, th1, radius, sign):
    """Length [m] of the shortest Dubins curve driven forwards (sign = +1) or backwards (-1)."""
    lens = np.empty((6, 3))
    if sign < 0:
        th0 += math.pi
        th1 += math.pi
    _solve(x0, y0, th0, x1, y1, th1, radius, lens)
    best = np.inf
    for k in range(6):
        if not math.isnan(lens[k, 0]):
            best = min(best, lens[k, 0] + lens[k, 1] + lens[k, 2])
    return best * radius


def curves(start, goal, radius: float, sign: float = 1.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """Every Dubins curve from pose `start` to `goal`, driven forwards (sign +1) or backwards
    (-1), shortest first, as (kinds, lengths [m]) with zero-length pieces dropped."""
    th0, th1 = float(start[2]), float(goal[2])
    if sign < 0:
        th0, th1 = th0 + math.pi, th1 + math.pi
    lens = np.empty((6, 3))
    _solve(float(start[0]), float(start[1]), th0, float(goal[0]), float(goal[1]), th1, float(radius), lens)
    out = []
    for k in range(6):
        if math.isnan(lens[k, 0]):
            continue
        keep = [j for j in range(3) if lens[k, j] > 1e-9]
        kinds, ls = TYPES[k][keep].copy(), lens[k, keep] * radius
        if sign < 0:                                  # mirrored curvature, negated arc
            kinds, ls = -kinds, -ls
        out.append((kinds, ls))
    out.sort(key=lambda c: float(np.sum(np.abs(c[1]))))
    return out


@njit(cache=True)
def candidates(x0, y0, th0, x1, y1, th1, radius, sign, kinds, lens):
    """Every curve of `curves` in padded arrays, for the kernels: kinds[i, :3] (+1 / 0 / -1, or
    2 after the last piece) and lens[i, :3] signed lengths [m]; returns the count."""
    raw = np.empty((6, 3))
    if sign < 0:
        th0 += math.pi
        th1 += math.pi
    _solve(x0, y0, th0, x1, y1, th1, radius, raw)
    n = 0
    for k in range(6):
        if math.isnan(raw[k, 0]):
            continue
        m = 0
        for j in range(3):
            if raw[k, j] > 1e-9:
                kinds[n, m] = TYPES[k, j] if sign > 0 else -TYPES[k, j]
                lens[n, m] = raw[k, j] * radius * (1.0 if sign > 0 else -1.0)
                m += 1
        for j in range(m, kinds.shape[1]):
            kinds[n, j] = 2
            lens[n, j] = 0.0
        n += 1
    return n
