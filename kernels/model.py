"""Kinematics of a truck with N trailers (general N, off-axle hitching).

State s = [x, y, phi0, theta0, phi_1, ..., phi_N] (R0 position, steering angle, truck heading,
articulation angles phi_i = theta_{i-1} - theta_i); inputs u1 (speed of R0) and u2 (steering
set-point of the first-order servo).

    x' = u1 cos(theta0)          y' = u1 sin(theta0)          phi0' = (u2 - phi0) / tau
    w0 = u1 tan(phi0) / d0       v0 = u1                      theta0' = w0
    w_i = (v_{i-1} sin(phi_i) - a_{i-1} w_{i-1} cos(phi_i)) / d_i
    v_i =  v_{i-1} cos(phi_i) + a_{i-1} w_{i-1} sin(phi_i)
    phi_i' = w_{i-1} - w_i

For N = 2 and a_1 = 0 this is the paper's Eq. (2), read with the brackets its printed form lost:
    x5' = u1/d0 tan(x3) - u1/d1 sin(x5) + a/(d0 d1) u1 cos(x5) tan(x3)
i.e. the a-term of x5' carries u1/d1 (and that of x6' u1/d2); that is the only dimensionally
consistent reading ([1/s] on every term).  With N = 0 it is the reduced truck model of Eq. (18).

Parameters are plain arrays: a[0..N] hitch offsets (a[0] truck), d[0..N-1] trailer lengths.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def rhs_into(s, u1, u2, d0, tau, a, d, out):
    """Write ds/dt of the N-trailer model at state `s` and inputs (u1, u2) into `out`."""
    th = s[3]
    out[0] = u1 * math.cos(th)
    out[1] = u1 * math.sin(th)
    out[2] = (u2 - s[2]) / tau
    w_prev = u1 * math.tan(s[2]) / d0
    out[3] = w_prev
    v_prev = u1
    for i in range(d.shape[0]):
        phi = s[4 + i]
        c = math.cos(phi)
        sn = math.sin(phi)
        w_i = (v_prev * sn - a[i] * w_prev * c) / d[i]
        v_i = v_prev * c + a[i] * w_prev * sn
        out[4 + i] = w_prev - w_i
        w_prev = w_i
        v_prev = v_i


@njit(cache=True)
def rhs(s, u1, u2, d0, tau, a, d):
    """ds/dt of the N-trailer model (allocating twin of `rhs_into`)."""
    out = np.empty_like(s)
    rhs_into(s, u1, u2, d0, tau, a, d, out)
    return out


@njit(cache=True)
def steady_articulation(radius, d0, a, d):
    """Articulation angles of a steady turn with the truck's R0 on a circle of `radius`.

    On a steady turn every body turns at the same rate w, and each axle point R_i moves on a
    circle of radius r_i about the common centre.  The hitch of body i-1 lies on radius
    sqrt(r_{i-1}^2 + a_{i-1}^2); trailer i's axle is on the tangent-normal of its hitch, so
    r_i = sqrt(r_{i-1}^2 + a_{i-1}^2 - d_i^2) and phi_i = atan2(a_{i-1}, r_{i-1}) + atan2(d_i, r_i)
    (both with the sign of the turn).  Used by the tests as an analytic reference.
    """
    n = d.shape[0]
    out = np.empty(n)
    sgn = 1.0 if radius >= 0 else -1.0
    r = abs(radius)
    for i in range(n):
        rq2 = r * r + a[i] * a[i]
        ri = math.sqrt(rq2 - d[i] * d[i])
        out[i] = sgn * (math.atan2(a[i], r) + math.atan2(d[i], ri))
        r = ri
    return out
