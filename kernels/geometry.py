"""Footprints, collision tests and the proximity barrier (Eq. 22, Algorithms 1-3, Eqs. 24, 28-29).

Conventions: a body rectangle is a (4, 2) array ordered back-right, front-right, front-left,
back-left (counter-clockwise).  Obstacles are convex polygons stored flat: V (n_vertices, 2)
counter-clockwise, offs (n_obstacles + 1) start indices, with bounding circles (centres, radii).

What we changed against the paper:
* Eq. (22) ("a vertex of one quadrilateral lies inside the other") misses two rectangles that
  cross like a plus sign with no vertex inside the other, and with strict inequalities also
  identical or edge-aligned polygons; overlap is decided by the separating-axis theorem instead
  (`convex_overlap`, `penetration_depth`), which is exact for convex polygons.  `vertex_in_quad`
  keeps Eq. (22) itself.
* Algorithm 3's printed form is lost from our copy of the paper; we keep its parts - a log barrier
  W1 * -log(d / W2) on the distance d between a body and an obstacle, and a finite q_inf for a
  collision - but make the collision branch continuous and growing with the penetration depth
  (q_inf per metre), so a finite-difference gradient points out of the obstacle instead of being
  flat inside and a cliff at the boundary (SOLNP differences its functions numerically).
* Distances are measured to obstacles inflated by a safety `margin` (the paper's outlook).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _towed_axle(rx, ry, th, a_prev, d, phi):
    """Axle midpoint and heading of the body towed by the one at (rx, ry, th):
    hitch Q = R - a_prev e(th);  theta' = th - phi;  R' = Q - d e(theta')."""
    qx = rx - a_prev * math.cos(th)
    qy = ry - a_prev * math.sin(th)
    th = th - phi
    return qx - d * math.cos(th), qy - d * math.sin(th), th


@njit(cache=True)
def footprints_into(s, a, d, back, front, width, out):
    """Rectangles of the truck and each trailer for state s = [x, y, phi0, theta0, phi_1..].

    Hitch Q_{i-1} = R_{i-1} - a_{i-1} e_{i-1};  R_i = Q_{i-1} - d_i e_i;  theta_i = theta_{i-1} - phi_i.
    Body i spans [R_i + back_i e_i, R_i + front_i e_i] along its axis, `width_i` across.
    """
    nb = back.shape[0]
    rx = s[0]
    ry = s[1]
    th = s[3]
    for i in range(nb):
        if i > 0:
            rx, ry, th = _towed_axle(rx, ry, th, a[i - 1], d[i - 1], s[3 + i])
        ex = math.cos(th)
        ey = math.sin(th)
        hw = 0.5 * width[i]
        nx = -ey * hw
        ny = ex * hw
        bx = rx + back[i] * ex
        by = ry + back[i] * ey
        fx = rx + front[i] * ex
        fy = ry + front[i] * ey
        out[i, 0, 0] = bx - nx
        out[i, 0, 1] = by - ny
        out[i, 1, 0] = fx - nx
        out[i, 1, 1] = fy - ny
        out[i, 2, 0] = fx + nx
        out[i, 2, 1] = fy + ny
        out[i, 3, 0] = bx + nx
        out[i, 3, 1] = by + ny


@njit(cache=True)
def footprints(s, a, d, back, front, width):
    """Allocating twin of `footprints_into`: (n_bodies, 4, 2)."""
    out = np.empty((back.shape[0], 4, 2))
    footprints_into(s, a, d, back, front, width, out)
    return out


@njit(cache=True)
def vertex_in_quad(kx, ky, quad):
    """Eq. (22): 0 < AK.AB < AB.AB  and  0 < AK.AD < AD.AD  (A, B, D = quad[0], quad[1], quad[3]).

    Exact for parallelograms (every body rectangle).  Strict inequalities: a vertex on the
    boundary is not inside.
    """
    ax = quad[0, 0]
    ay = quad[0, 1]
    abx = quad[1, 0] - ax
    aby = quad[1, 1] - ay
    adx = quad[3, 0] - ax
    ady = quad[3, 1] - ay
    akx = kx - ax
    aky = ky - ay
    p = akx * abx + aky * aby
    q = akx * adx + aky * ady
    return 0.0 < p < abx * abx + aby * aby and 0.0 < q < adx * adx + ady * ady


@njit(cache=True)
def point_in_convex(px, py, P, n):
    """Strictly inside the counter-clockwise convex polygon P[:n] (the Eq. 22 test for any convex shape)."""
    for i in range(n):
        j = (i + 1) % n
        cr = (P[j, 0] - P[i, 0]) * (py - P[i, 1]) - (P[j, 1] - P[i, 1]) * (px - P[i, 0])
        if cr <= 0.0:
            return False
    return True


@njit(cache=True)
def convex_overlap(A, na, B, nb):
    """Do convex polygons A[:na] and B[:nb] (counter-clockwise) share interior points?

    Exact by the separating-axis theorem: they are disjoint or only touch exactly when some edge
    normal of either separates their projections (overlap <= 0).  This replaces Eq. (22)'s
    vertex-in test plus edge crossings, which missed identical polygons, overlapping boxes with
    collinear edges and a diamond inscribed in a square (no vertex strictly inside, no proper
    crossing).  Polygons that only touch along an edge or at a vertex do not overlap.
    """
    return penetration_depth(A, na, B, nb) > 0.0


@njit(cache=True)
def point_segment_distance2(px, py, ax, ay, bx, by):
    """Squared Euclidean distance from P to segment AB."""
    abx = bx - ax
    aby = by - ay
    l2 = abx * abx + aby * aby
    t = 0.0
    if l2 > 0.0:
        t = ((px - ax) * abx + (py - ay) * aby) / l2
        if t < 0.0:
            t = 0.0
        elif t > 1.0:
            t = 1.0
    dx = px - (ax + t * abx)
    dy = py - (ay + t * aby)
    return dx * dx + dy * dy


@njit(cache=True)
def point_segment_distance(px, py, ax, ay, bx, by):
    """Euclidean distance from P to segment AB."""
    return math.sqrt(point_segment_distance2(px, py, ax, ay, bx, by))


@njit(cache=True)
def _vertices_to_edges2(A, na, B, nb):
    """Smallest squared distance from a vertex of A to an edge of B."""
    best = np.inf
    for i in range(na):
        for j in range(nb):
            j2 = (j + 1) % nb
            best = min(best, point_segment_distance2(A[i, 0], A[i, 1], B[j, 0], B[j, 1], B[j2, 0], B[j2, 1]))
    return best


@njit(cache=True)
def boundary_distance(A, na, B, nb):
    """Smallest distance between the boundaries of polygons A and B (vertex-to-edge both ways)."""
    return math.sqrt(min(_vertices_to_edges2(A, na, B, nb), _vertices_to_edges2(B, nb, A, na)))


@njit(cache=True)
def _projection(P, n, nx, ny):
    """(min, max) of the vertices of P[:n] projected on the axis (nx, ny)."""
    lo = np.inf
    hi = -np.inf
    for k in range(n):
        v = P[k, 0] * nx + P[k, 1] * ny
        lo = min(lo, v)
        hi = max(hi, v)
    return lo, hi


@njit(cache=True)
def _axis_overlap(A, na, B, nb, P, n, i, best):
    """min(best, overlap of A and B projected on the unit normal of P's edge i); <= 0: separated."""
    i2 = (i + 1) % n
    ex = P[i2, 0] - P[i, 0]
    ey = P[i2, 1] - P[i, 1]
    ln = math.sqrt(ex * ex + ey * ey)
    if ln == 0.0:
        return best
    nx = ey / ln
    ny = -ex / ln
    amin, amax = _projection(A, na, nx, ny)
    bmin, bmax = _projection(B, nb, nx, ny)
    return min(best, min(amax, bmax) - max(amin, bmin))


@njit(cache=True)
def penetration_depth(A, na, B, nb):
    """Separating-axis depth of two convex polygons: the smallest overlap of their projections on
    the edge normals of A and B, the length of the shortest translation along an edge normal that
    pulls them apart; 0 if some normal separates them (or they only touch)."""
    best = np.inf
    for i in range(na):
        best = _axis_overlap(A, na, B, nb, A, na, i, best)
        if best <= 0.0:
            return 0.0
    for i in range(nb):
        best = _axis_overlap(A, na, B, nb, B, nb, i, best)
        if best <= 0.0:
            return 0.0
    return best


@njit(cache=True)
def signed_distance(A, na, B, nb):
    """Distance between convex polygons when apart, minus the penetration depth when they overlap
    (one separating-axis pass decides which, and gives the depth)."""
    depth = penetration_depth(A, na, B, nb)
    if depth > 0.0:
        return -depth
    return boundary_distance(A, na, B, nb)


@njit(cache=True)
def barrier(sd, W1, W2, q_inf, eps=1e-3):
    """Proximity cost of one body-obstacle pair at signed distance sd (Algorithm 3, see module doc).

    sd >= W2: 0;   eps < sd < W2: -W1 log(sd / W2);
    sd <= eps: -W1 log(eps / W2) + q_inf (eps - sd)   (q_inf per metre of penetration).
    Continuous everywhere, so a forward difference across the obstacle boundary stays bounded.
    (The branches live in `barrier_factor`.)
    """
    f, l = barrier_factor(sd, W2, q_inf, eps)
    return -W1 * math.log(f) + l


@njit(cache=True)
def barrier_factor(sd, W2, q_inf, eps=1e-3):
    """(f, l) with `barrier`(sd, W1, W2, q_inf, eps) = -W1 log(f) + l: a sum of barriers is then
    -W1 log(product of the f) + sum of the l, one logarithm per sample instead of one per pair
    (a logarithm cost as much as a rectangle-pair distance)."""
    if sd >= W2:
        return 1.0, 0.0
    if sd > eps:
        return sd / W2, 0.0
    return eps / W2, q_inf * (eps - sd)


@njit(cache=True)
def _barrier_add(prod, logs, lin, sd, W2, q_inf):
    """(prod, logs, lin) with the barrier at sd added (`barrier_factor`): the product of factors
    folded into logs before it can underflow (a sample has at most bodies x obstacles pairs, each
    factor >= 1e-4)."""
    f, l = barrier_factor(sd, W2, q_inf)
    prod *= f
    if prod < 1e-250:
        logs += math.log(prod)
        prod = 1.0
    return prod, logs, lin + l


@njit(cache=True)
def _barrier_total(prod, logs, lin, W1):
    """The barrier sum accumulated as (product of factors, logarithms taken so far, linear part)."""
    return lin - W1 * (logs + math.log(prod))


@njit(cache=True)
def obstacle_edges(V, offs):
    """Per obstacle edge (one row per vertex, the edge from it to the next): unit direction
    (tx, ty), length, and the obstacle's projection [lo, hi] on the edge's outward unit normal
    (ty, -tx).  Computed once per scenario for `rect_obstacle_distance`."""
    E = np.zeros((V.shape[0], 5))
    for o in range(offs.shape[0] - 1):
        i0 = offs[o]
        n = offs[o + 1] - i0
        for i in range(n):
            j = i0 + (i + 1) % n
            ex = V[j, 0] - V[i0 + i, 0]
            ey = V[j, 1] - V[i0 + i, 1]
            ln = math.sqrt(ex * ex + ey * ey)
            tx = ex / ln if ln > 0.0 else 1.0
            ty = ey / ln if ln > 0.0 else 0.0
            lo = np.inf
            hi = -np.inf
            for k in range(i0, i0 + n):
                pr = V[k, 0] * ty - V[k, 1] * tx
                lo = min(lo, pr)
                hi = max(hi, pr)
            E[i0 + i, 0] = tx
            E[i0 + i, 1] = ty
            E[i0 + i, 2] = ln
            E[i0 + i, 3] = lo
            E[i0 + i, 4] = hi
    return E


@njit(cache=True)
def obstacle_frames(V, offs):
    """Per obstacle its rectangle frame (centre x, centre y, unit axis x, axis y, half-length,
    half-width) where it is a rectangle (four vertices, right angles to 1e-12), else a row with
    half-length -1.  A rectangle's distance to a body then takes `rect_rect_distance`'s closed
    form, 2.3 times faster than the general `rect_obstacle_distance` on the paper-like Phase 6
    (every obstacle and wall of the examples is a rectangle).  Computed once per scenario."""
    F = np.zeros((offs.shape[0] - 1, 6))
    for o in range(offs.shape[0] - 1):
        F[o, 4] = -1.0
        i0 = offs[o]
        if offs[o + 1] - i0 != 4:
            continue
        right = True
        for i in range(4):
            ax = V[i0 + (i + 1) % 4, 0] - V[i0 + i, 0]
            ay = V[i0 + (i + 1) % 4, 1] - V[i0 + i, 1]
            bx = V[i0 + (i + 2) % 4, 0] - V[i0 + (i + 1) % 4, 0]
            by = V[i0 + (i + 2) % 4, 1] - V[i0 + (i + 1) % 4, 1]
            la2 = ax * ax + ay * ay
            lb2 = bx * bx + by * by
            if la2 == 0.0 or lb2 == 0.0 or abs(ax * bx + ay * by) > 1e-12 * math.sqrt(la2 * lb2):
                right = False
        if not right:
            continue
        ex = V[i0 + 1, 0] - V[i0, 0]
        ey = V[i0 + 1, 1] - V[i0, 1]
        ln = math.sqrt(ex * ex + ey * ey)
        wx = V[i0 + 2, 0] - V[i0 + 1, 0]
        wy = V[i0 + 2, 1] - V[i0 + 1, 1]
        F[o, 0] = 0.25 * (V[i0, 0] + V[i0 + 1, 0] + V[i0 + 2, 0] + V[i0 + 3, 0])
        F[o, 1] = 0.25 * (V[i0, 1] + V[i0 + 1, 1] + V[i0 + 2, 1] + V[i0 + 3, 1])
        F[o, 2] = ex / ln
        F[o, 3] = ey / ln
        F[o, 4] = 0.5 * ln
        F[o, 5] = 0.5 * math.sqrt(wx * wx + wy * wy)
    return F


@njit(cache=True)
def _box_distance2(u, v, hl, hw):
    """Squared distance from the point (u, v) to the box [-hl, hl] x [-hw, hw] (0 inside)."""
    du = max(abs(u) - hl, 0.0)
    dv = max(abs(v) - hw, 0.0)
    return du * du + dv * dv


@njit(cache=True)
def _box_frame_extent(cx, cy, ex, ey, V, i0, n):
    """(u min, u max, v min, v max) of the polygon V[i0:i0+n] in the frame of a box centred at
    (cx, cy) with axis (ex, ey): its bounding box there."""
    umin = np.inf
    umax = -np.inf
    vmin = np.inf
    vmax = -np.inf
    for k in range(i0, i0 + n):
        px = V[k, 0] - cx
        py = V[k, 1] - cy
        u = px * ex + py * ey
        v = -px * ey + py * ex
        umin = min(umin, u)
        umax = max(umax, u)
        vmin = min(vmin, v)
        vmax = max(vmax, v)
    return umin, umax, vmin, vmax


@njit(cache=True)
def rect_obstacle_distance(cx, cy, ex, ey, hl, hw, V, E, i0, n, cap=np.inf):
    """`signed_distance` of a rectangle (centre, unit axis e, half-length hl, half-width hw) and
    the convex obstacle V[i0:i0+n] with its precomputed edge table E (`obstacle_edges`).

    Exact (up to rounding) whenever the result is below `cap`; a pair at least `cap` apart
    returns a separating-axis lower bound of its distance that is itself >= cap (the barrier is 0
    there, so its exact value is never needed).

    Computed in the rectangle's frame, where it is the box [-hl, hl] x [-hw, hw]: its two axes
    test the obstacle's vertices (u, v) against the box, its projection on an obstacle normal is
    c.n +- (hl |e.n| + hw |e_perp.n|).  Apart, the nearest pair has a vertex of one polygon in it
    (disjoint convex polygons), so the distance is the smaller of the obstacle vertices' box
    distances and the box corners' distances to the obstacle's edges; a corner is tried only
    when the obstacle's bounding box in this frame reaches that corner's normal cone (otherwise
    the obstacle cannot touch the quadrant in which the corner would be nearest).
    """
    umin, umax, vmin, vmax = _box_frame_extent(cx, cy, ex, ey, V, i0, n)
    best = min(min(umax, hl) - max(umin, -hl), min(vmax, hw) - max(vmin, -hw))
    if best > 0.0:
        for k in range(i0, i0 + n):
            nx = E[k, 1]
            ny = -E[k, 0]
            c = cx * nx + cy * ny
            r = hl * abs(ex * nx + ey * ny) + hw * abs(-ey * nx + ex * ny)
            best = min(best, min(c + r, E[k, 4]) - max(c - r, E[k, 3]))
            if best <= 0.0:
                break
    if best > 0.0:
        return -best
    gap = max(max(umin - hl, -hl - umax), max(vmin - hw, -hw - vmax))
    if gap >= cap:
        return gap
    # apart (or touching): the nearest vertex-to-polygon pair, both ways
    d2 = np.inf
    for k in range(i0, i0 + n):
        px = V[k, 0] - cx
        py = V[k, 1] - cy
        d2 = min(d2, _box_distance2(px * ex + py * ey, -px * ey + py * ex, hl, hw))
    for corner in range(4):
        if not _corner_reachable(corner, umin, umax, vmin, vmax, hl, hw):
            continue
        for k in range(i0, i0 + n):
            d2 = min(d2, _corner_edge_distance2(cx, cy, ex, ey, hl, hw, corner, V, E, k))
    return math.sqrt(d2)


# Features of a rectangle-obstacle pair (`rect_obstacle_feature`): the term of the minimum that
# decides their signed distance, coded kind | i << 3 | j << 23.
FEATURE_NONE = 0        # at least cap apart: the barrier is 0
FEATURE_AXIS_U = 1      # overlap on the box's long axis, between obstacle vertices i (min) and j (max)
FEATURE_AXIS_V = 2      # overlap on the box's short axis, likewise
FEATURE_NORMAL = 3      # overlap on the outward normal of obstacle edge i
FEATURE_VERTEX = 4      # apart: obstacle vertex i to the box
FEATURE_CORNER = 5      # apart: box corner j (0..3) to obstacle edge i


@njit(cache=True)
def _feature(kind, i, j):
    return kind | (i << 3) | (j << 23)


@njit(cache=True)
def rect_obstacle_feature(cx, cy, ex, ey, hl, hw, V, E, i0, n, cap=np.inf):
    """(signed distance, feature): `rect_obstacle_distance`, same terms in the same order, and
    which term of its minimum attains it (the FEATURE_* codes), for `rect_obstacle_gradient`.
    A separate function because keeping track of the minimising term made the distance itself
    25 % slower (measured on the paper-like Phase 6), and only the linearisation needs it."""
    umin, umax, vmin, vmax = _box_frame_extent(cx, cy, ex, ey, V, i0, n)
    ou = min(umax, hl) - max(umin, -hl)
    ov = min(vmax, hw) - max(vmin, -hw)
    best = min(ou, ov)
    feat = FEATURE_NONE
    if best > 0.0:
        kbest = -1
        tie = 1e-12 * (1.0 + best)
        for k in range(i0, i0 + n):
            nx = E[k, 1]
            ny = -E[k, 0]
            c = cx * nx + cy * ny
            r = hl * abs(ex * nx + ey * ny) + hw * abs(-ey * nx + ex * ny)
            o = min(c + r, E[k, 4]) - max(c - r, E[k, 3])
            # an obstacle normal takes over the feature only when clearly smaller: one that ties
            # with a box axis is parallel to it, and the axis' term has no kink of |e.n| there
            if o < (best - tie if kbest < 0 else best):
                kbest = k
            best = min(best, o)
            if best <= 0.0:
                break
        if best > 0.0:
            if kbest >= 0:
                feat = _feature(FEATURE_NORMAL, kbest, 0)
            else:                 # an axis of the box: which vertices span the obstacle on it
                kind = FEATURE_AXIS_U if ou <= ov else FEATURE_AXIS_V
                lo, hi, ilo, ihi = np.inf, -np.inf, i0, i0
                for k in range(i0, i0 + n):
                    px = V[k, 0] - cx
                    py = V[k, 1] - cy
                    w = px * ex + py * ey if kind == FEATURE_AXIS_U else -px * ey + py * ex
                    if w < lo:
                        lo, ilo = w, k
                    if w > hi:
                        hi, ihi = w, k
                feat = _feature(kind, ilo, ihi)
    if best > 0.0:
        return -best, feat
    gap = max(max(umin - hl, -hl - umax), max(vmin - hw, -hw - vmax))
    if gap >= cap:
        return gap, FEATURE_NONE
    # apart (or touching): the nearest vertex-to-polygon pair, both ways
    d2 = np.inf
    for k in range(i0, i0 + n):
        px = V[k, 0] - cx
        py = V[k, 1] - cy
        dk = _box_distance2(px * ex + py * ey, -px * ey + py * ex, hl, hw)
        if dk < d2:
            d2, feat = dk, _feature(FEATURE_VERTEX, k, 0)
    for corner in range(4):
        if not _corner_reachable(corner, umin, umax, vmin, vmax, hl, hw):
            continue
        for k in range(i0, i0 + n):
            dk = _corner_edge_distance2(cx, cy, ex, ey, hl, hw, corner, V, E, k)
            if dk < d2:
                d2, feat = dk, _feature(FEATURE_CORNER, k, corner)
    return math.sqrt(d2), feat


@njit(cache=True)
def rect_obstacle_distance_hinted(cx, cy, ex, ey, hl, hw, V, E, i0, n, cap, feat):
    """`rect_obstacle_distance`, trying first the feature `feat` found at a nearby pose
    (`rect_obstacle_feature`), exact either way: the feature's distance where
    `_verified_distance` accepts it, else the full search.  A line search's points lie close to
    the iterate whose features the Jacobian found, so most pairs pass."""
    sd = _verified_distance(cx, cy, ex, ey, hl, hw, V, E, i0, n, feat)
    if sd >= 0.0:
        return sd
    return rect_obstacle_distance(cx, cy, ex, ey, hl, hw, V, E, i0, n, cap)


@njit(cache=True)
def _verified_distance(cx, cy, ex, ey, hl, hw, V, E, i0, n, feat):
    """The distance of an apart feature's pair (an obstacle vertex and its nearest box point, or
    a box corner and its nearest point inside an obstacle edge) if it is a mutual nearest pair,
    each point the other polygon's nearest to it (a Voronoi-region test, two or three dot
    products); else -1.  For convex sets a mutual nearest pair is the closest pair (|p - q|^2 is
    convex and differentiable, so optimality in p and in q separately is optimality in both), and
    the distance is the one the full search finds, by the same formula."""
    kind = feat & 7
    i = (feat >> 3) & ((1 << 20) - 1)
    if kind == FEATURE_VERTEX:
        px = V[i, 0] - cx
        py = V[i, 1] - cy
        u = px * ex + py * ey
        v = -px * ey + py * ex
        d2 = _box_distance2(u, v, hl, hw)
        if d2 > 0.0:
            wu = min(max(u, -hl), hl) - u           # nearest box point minus the vertex, box frame
            wv = min(max(v, -hw), hw) - v
            wx = wu * ex - wv * ey
            wy = wu * ey + wv * ex
            nx_ = i0 + (i - i0 + 1) % n
            pv = i0 + (i - i0 + n - 1) % n
            if (wx * (V[nx_, 0] - V[i, 0]) + wy * (V[nx_, 1] - V[i, 1]) <= 0.0
                    and wx * (V[pv, 0] - V[i, 0]) + wy * (V[pv, 1] - V[i, 1]) <= 0.0):
                return math.sqrt(d2)
    elif kind == FEATURE_CORNER:
        corner = feat >> 23
        sa = -1.0 if corner < 2 else 1.0
        sb = -1.0 if corner % 2 == 0 else 1.0
        wx = cx + sa * hl * ex - sb * hw * ey - V[i, 0]
        wy = cy + sa * hl * ey + sb * hw * ex - V[i, 1]
        t = wx * E[i, 0] + wy * E[i, 1]
        if 0.0 < t < E[i, 2] and wx * E[i, 1] - wy * E[i, 0] > 0.0:
            qx = V[i, 0] + t * E[i, 0] - cx         # the edge point, relative to the centre
            qy = V[i, 1] + t * E[i, 1] - cy
            if sa * (qx * ex + qy * ey) >= hl and sb * (-qx * ey + qy * ex) >= hw:
                return math.sqrt(_corner_edge_distance2(cx, cy, ex, ey, hl, hw, corner, V, E, i))
    return -1.0


@njit(cache=True)
def _corner_reachable(corner, umin, umax, vmin, vmax, hl, hw):
    """Whether an obstacle whose bounding box in the box's frame is [umin, umax] x [vmin, vmax]
    reaches the normal cone of box corner `corner` (`_corner_edge_distance2`'s numbering), the
    only place where that corner can be the nearest point to it."""
    sa = -1.0 if corner < 2 else 1.0
    sb = -1.0 if corner % 2 == 0 else 1.0
    return not (((umax < hl) if sa > 0.0 else (umin > -hl)) or ((vmax < hw) if sb > 0.0 else (vmin > -hw)))


@njit(cache=True)
def _corner_edge_distance2(cx, cy, ex, ey, hl, hw, corner, V, E, k):
    """Squared distance from box corner `corner` (0..3: (-,-), (-,+), (+,-), (+,+) in (u, v)) to
    obstacle edge k."""
    sa = -1.0 if corner < 2 else 1.0
    sb = -1.0 if corner % 2 == 0 else 1.0
    wx = cx + sa * hl * ex - sb * hw * ey - V[k, 0]
    wy = cy + sa * hl * ey + sb * hw * ex - V[k, 1]
    t = wx * E[k, 0] + wy * E[k, 1]
    if t < 0.0:
        t = 0.0
    elif t > E[k, 2]:
        t = E[k, 2]
    dx = wx - t * E[k, 0]
    dy = wy - t * E[k, 1]
    return dx * dx + dy * dy


@njit(cache=True)
def rect_obstacle_gradient(cx, cy, ex, ey, hl, hw, V, E, feat):
    """(d sd/d cx, d sd/d cy, d sd/d theta): the gradient of the signed distance of a rectangle
    and an obstacle with respect to the rectangle's pose (centre c, heading theta of its axis e),
    on the term `feat` of `rect_obstacle_feature`'s minimum that attains it.

    A point with box coordinates (u, v) sits at c + u e + v e_perp, so a world point P has
    u_P = (P - c).e, v_P = (P - c).e_perp with du_P = -e.dc + v_P dtheta, dv_P = -e_perp.dc -
    u_P dtheta.  Apart, the distance is |Q - P| between a box point Q and an obstacle point P and
    (envelope theorem) its gradient is that of |Q - P| with both held on their polygons; the
    penetration depths differentiate their min/max terms where they are not clamped.  Zero for
    FEATURE_NONE and where the pair touches (distance 0: the gradient is not defined).  Where two
    terms tie exactly (edges parallel to the box's axes at an exact overlap), it is the gradient
    of the term `rect_obstacle_feature` chose, which may differ from the distance's own one-sided
    derivatives: a probe there differentiates that term (a set of measure zero).
    """
    kind = feat & 7
    i = (feat >> 3) & ((1 << 20) - 1)
    j = feat >> 23
    px = -ey                    # e_perp
    py = ex
    if kind == FEATURE_VERTEX:
        wx = V[i, 0] - cx
        wy = V[i, 1] - cy
        u = wx * ex + wy * ey
        v = wx * px + wy * py
        du = max(abs(u) - hl, 0.0)
        dv = max(abs(v) - hw, 0.0)
        dist = math.sqrt(du * du + dv * dv)
        if dist == 0.0:
            return 0.0, 0.0, 0.0
        gu = math.copysign(du, u) / dist
        gv = math.copysign(dv, v) / dist
        return -gu * ex - gv * px, -gu * ey - gv * py, gu * v - gv * u
    if kind == FEATURE_CORNER:
        sa = -1.0 if j < 2 else 1.0
        sb = -1.0 if j % 2 == 0 else 1.0
        wx = cx + sa * hl * ex + sb * hw * px - V[i, 0]
        wy = cy + sa * hl * ey + sb * hw * py - V[i, 1]
        t = wx * E[i, 0] + wy * E[i, 1]
        t = min(max(t, 0.0), E[i, 2])
        rx = wx - t * E[i, 0]
        ry = wy - t * E[i, 1]
        dist = math.sqrt(rx * rx + ry * ry)
        if dist == 0.0:
            return 0.0, 0.0, 0.0
        rx /= dist
        ry /= dist
        # the corner moves by dc + (sa hl e_perp - sb hw e) dtheta
        return rx, ry, rx * (sa * hl * px - sb * hw * ex) + ry * (sa * hl * py - sb * hw * ey)
    if kind == FEATURE_NORMAL:
        nx = E[i, 1]
        ny = -E[i, 0]
        sc = cx * nx + cy * ny
        en = ex * nx + ey * ny
        pn = px * nx + py * ny
        r = hl * abs(en) + hw * abs(pn)
        a1 = 1.0 if sc + r < E[i, 4] else 0.0
        a2 = 1.0 if sc - r > E[i, 3] else 0.0
        # |.|'s derivative taken as 0 where its argument is 0 (an edge exactly parallel to a box
        # axis: the symmetric choice, and the one that agrees with the tied box-axis term)
        dr = hl * _sign(en) * pn - hw * _sign(pn) * en
        return -(a1 - a2) * nx, -(a1 - a2) * ny, -(a1 + a2) * dr
    if kind == FEATURE_AXIS_U or kind == FEATURE_AXIS_V:
        ax, ay = (ex, ey) if kind == FEATURE_AXIS_U else (px, py)
        h = hl if kind == FEATURE_AXIS_U else hw
        gx = gy = gt = 0.0
        for k, sign in ((j, 1.0), (i, -1.0)):
            wx = V[k, 0] - cx
            wy = V[k, 1] - cy
            w = wx * ax + wy * ay
            if (w < h) if sign > 0.0 else (w > -h):
                # d w = -a.dc + (P - c).(d a / d theta) dtheta, with d e/d theta = e_perp, d e_perp/d theta = -e
                dth = (wx * px + wy * py) if kind == FEATURE_AXIS_U else -(wx * ex + wy * ey)
                gx -= sign * -ax
                gy -= sign * -ay
                gt -= sign * dth
        return gx, gy, gt
    return 0.0, 0.0, 0.0


@njit(cache=True)
def _sign(x):
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(cache=True)
def barrier_slope(sd, W1, W2, q_inf, eps=1e-3):
    """d barrier / d sd (`barrier`): 0 beyond W2, -W1 / sd on the log branch, -q_inf inside."""
    if sd >= W2:
        return 0.0
    if sd > eps:
        return -W1 / sd
    return -q_inf


@njit(cache=True)
def _interval_overlap(h, c, r):
    """Length of [-h, h] intersected with [c - r, c + r]; negative: their gap."""
    return min(h, c + r) - max(-h, c - r)


@njit(cache=True)
def rect_rect_distance(c1x, c1y, e1x, e1y, hl1, hw1, c2x, c2y, e2x, e2y, hl2, hw2, cap=np.inf):
    """Signed distance of two rectangles, each given by its centre, unit axis, half-length and
    half-width: the distance when apart, minus the separating-axis penetration depth when they
    overlap (the same quantity as `signed_distance` of their corner arrays).

    Everything in closed form: on each of the four axes the overlap is the length of the
    intersection of the two projections, each the centre's coordinate +- its half-extent; apart, the distance is the smallest distance of
    a corner of either rectangle to the other one's box (the nearest pair of disjoint convex
    polygons has a vertex in it).  As in `rect_obstacle_distance`, a pair at least `cap` apart
    returns a separating-axis lower bound >= cap instead of the exact distance.
    """
    dx = c2x - c1x
    dy = c2y - c1y
    cs = e1x * e2x + e1y * e2y          # rectangle 2's axis in rectangle 1's frame: (cs, sn)
    sn = e1x * e2y - e1y * e2x
    acs = abs(cs)
    asn = abs(sn)
    u2 = dx * e1x + dy * e1y            # centre 2 in frame 1
    v2 = -dx * e1y + dy * e1x
    u1 = -(dx * e2x + dy * e2y)         # centre 1 in frame 2
    v1 = -(-dx * e2y + dy * e2x)
    depth = min(min(_interval_overlap(hl1, u2, hl2 * acs + hw2 * asn), _interval_overlap(hw1, v2, hl2 * asn + hw2 * acs)),
                min(_interval_overlap(hl2, u1, hl1 * acs + hw1 * asn), _interval_overlap(hw2, v1, hl1 * asn + hw1 * acs)))
    if depth > 0.0:
        return -depth
    if -depth >= cap:
        return -depth
    d2 = np.inf
    for sa in (-1.0, 1.0):
        for sb in (-1.0, 1.0):
            d2 = min(d2, _box_distance2(u2 + sa * hl2 * cs - sb * hw2 * sn, v2 + sa * hl2 * sn + sb * hw2 * cs,
                                        hl1, hw1))
            d2 = min(d2, _box_distance2(u1 + sa * hl1 * cs + sb * hw1 * sn, v1 - sa * hl1 * sn + sb * hw1 * cs,
                                        hl2, hw2))
    return math.sqrt(d2)


@njit(cache=True)
def _overlap_slope(h, c, r, dc, dr):
    """d `_interval_overlap`(h, c, r) for changes dc of c and dr of r (the clamped ends do not move)."""
    return (dc + dr if c + r < h else 0.0) - (dc - dr if c - r > -h else 0.0)


@njit(cache=True)
def rect_rect_gradient(c1x, c1y, e1x, e1y, hl1, hw1, c2x, c2y, e2x, e2y, hl2, hw2, cap=np.inf):
    """(signed distance, d sd/d c1x, d sd/d c1y, d sd/d theta1): `rect_rect_distance` (the same
    terms in the same order, so the same value to the bit) and its gradient in rectangle 1's pose,
    rectangle 2 held, on the term of its minimum that attains it (the first of equal ones).

    With d = c2 - c1, e1' = d e1/d theta1 = e1_perp and (cs, sn) = (cos, sin)(theta2 - theta1):
    u2 = d.e1 and v2 = d.e1_perp move by -e1.dc1 + v2 dtheta and -e1_perp.dc1 - u2 dtheta,
    u1 = -d.e2 and v1 = -d.e2_perp by e2.dc1 and e2_perp.dc1, and dcs = sn dtheta, dsn = -cs
    dtheta; an overlap term min(h, c + r) - max(-h, c - r) moves with the unclamped ends.  Apart,
    the distance is that of a corner to the other box, |(du, dv)| with du = max(|u| - h, 0), whose
    gradient follows from the corner's (u, v).  Zero beyond cap and where the two touch.
    """
    dx = c2x - c1x
    dy = c2y - c1y
    cs = e1x * e2x + e1y * e2y
    sn = e1x * e2y - e1y * e2x
    acs = abs(cs)
    asn = abs(sn)
    u2 = dx * e1x + dy * e1y
    v2 = -dx * e1y + dy * e1x
    u1 = -(dx * e2x + dy * e2y)
    v1 = -(-dx * e2y + dy * e2x)
    r1 = hl2 * acs + hw2 * asn
    r2 = hl2 * asn + hw2 * acs
    r3 = hl1 * acs + hw1 * asn
    r4 = hl1 * asn + hw1 * acs
    o1 = _interval_overlap(hl1, u2, r1)
    o2 = _interval_overlap(hw1, v2, r2)
    o3 = _interval_overlap(hl2, u1, r3)
    o4 = _interval_overlap(hw2, v1, r4)
    depth = min(min(o1, o2), min(o3, o4))
    if depth > 0.0 or -depth >= cap:
        if -depth >= cap:
            return -depth, 0.0, 0.0, 0.0
        # d|cs|/dtheta = sign(cs) sn, d|sn|/dtheta = -sign(sn) cs
        dacs = _sign(cs) * sn
        dasn = -_sign(sn) * cs
        if o1 == depth:
            gx = _overlap_slope(hl1, u2, r1, -e1x, 0.0)
            gy = _overlap_slope(hl1, u2, r1, -e1y, 0.0)
            gt = _overlap_slope(hl1, u2, r1, v2, hl2 * dacs + hw2 * dasn)
        elif o2 == depth:
            gx = _overlap_slope(hw1, v2, r2, e1y, 0.0)
            gy = _overlap_slope(hw1, v2, r2, -e1x, 0.0)
            gt = _overlap_slope(hw1, v2, r2, -u2, hl2 * dasn + hw2 * dacs)
        elif o3 == depth:
            gx = _overlap_slope(hl2, u1, r3, e2x, 0.0)
            gy = _overlap_slope(hl2, u1, r3, e2y, 0.0)
            gt = _overlap_slope(hl2, u1, r3, 0.0, hl1 * dacs + hw1 * dasn)
        else:
            gx = _overlap_slope(hw2, v1, r4, -e2y, 0.0)
            gy = _overlap_slope(hw2, v1, r4, e2x, 0.0)
            gt = _overlap_slope(hw2, v1, r4, 0.0, hl1 * dasn + hw1 * dacs)
        return -depth, -gx, -gy, -gt
    d2 = np.inf
    best_u = best_v = 0.0
    best_h = best_w = 0.0
    mine = False            # the nearest corner is rectangle 1's (in frame 2), else rectangle 2's
    bsa = bsb = 0.0
    for sa in (-1.0, 1.0):
        for sb in (-1.0, 1.0):
            u = u2 + sa * hl2 * cs - sb * hw2 * sn
            v = v2 + sa * hl2 * sn + sb * hw2 * cs
            t = _box_distance2(u, v, hl1, hw1)
            if t < d2:
                d2, best_u, best_v, best_h, best_w, mine = t, u, v, hl1, hw1, False
            u = u1 + sa * hl1 * cs + sb * hw1 * sn
            v = v1 - sa * hl1 * sn + sb * hw1 * cs
            t = _box_distance2(u, v, hl2, hw2)
            if t < d2:
                d2, best_u, best_v, best_h, best_w, mine = t, u, v, hl2, hw2, True
                bsa, bsb = sa, sb
    dist = math.sqrt(d2)
    if dist == 0.0 or dist >= cap:
        return dist, 0.0, 0.0, 0.0
    du = max(abs(best_u) - best_h, 0.0)
    dv = max(abs(best_v) - best_w, 0.0)
    gu = math.copysign(du, best_u) / dist
    gv = math.copysign(dv, best_v) / dist
    if not mine:
        # a corner P of rectangle 2 in frame 1: du = -e1.dc1 + v dtheta, dv = -e1_perp.dc1 - u dtheta
        return dist, -gu * e1x + gv * e1y, -gu * e1y - gv * e1x, gu * best_v - gv * best_u
    # a corner Q = c1 + sa hl1 e1 + sb hw1 e1_perp of rectangle 1 in frame 2: dQ = dc1 + (sa hl1
    # e1_perp - sb hw1 e1) dtheta, du = e2.dQ, dv = e2_perp.dQ
    qx = -bsa * hl1 * e1y - bsb * hw1 * e1x
    qy = bsa * hl1 * e1x - bsb * hw1 * e1y
    gx = gu * e2x - gv * e2y
    gy = gu * e2y + gv * e2x
    return dist, gx, gy, gx * qx + gy * qy


@njit(cache=True)
def body_frames_into(s, a, d, back, front, width, out):
    """Each body as (centre x, centre y, axis x, axis y, half-length, half-width) in out (nb, 6):
    the rectangles of `footprints_into` in the form the distance kernels take."""
    rx = s[0]
    ry = s[1]
    th = s[3]
    for i in range(back.shape[0]):
        if i > 0:
            rx, ry, th = _towed_axle(rx, ry, th, a[i - 1], d[i - 1], s[3 + i])
        ex = math.cos(th)
        ey = math.sin(th)
        mid = 0.5 * (back[i] + front[i])
        out[i, 0] = rx + mid * ex
        out[i, 1] = ry + mid * ey
        out[i, 2] = ex
        out[i, 3] = ey
        out[i, 4] = 0.5 * (front[i] - back[i])
        out[i, 5] = 0.5 * width[i]


@njit(cache=True)
def collision_cost(states, a, d, back, front, width, V, offs, edges, centres, radii, frames, margin, W1, W2, q_inf,
                   art_lim, self_margin, exempt, out):
    """Proximity cost q of every sampled state (out[m]): all bodies against all obstacles and each other.

    Body-obstacle pairs use `barrier(signed_distance - margin)`: `rect_rect_distance` for the
    obstacles with a rectangle frame (`obstacle_frames`), `rect_obstacle_distance` with the edge
    table `edges` of `obstacle_edges` for the others; pairs whose bounding circles, or whose projections on
    one of the body's axes, are farther apart than margin + W2 contribute exactly 0 and cost no
    distance computation.  Body-body pairs (jack-knifing) cost q_inf * (self_margin - signed
    distance) while closer than self_margin (`rect_rect_distance`, cut off at self_margin), except
    the pairs with exempt[b, c] set (a fifth-wheel trailer and the body that tows it, which overlap
    by design), and every articulation beyond art_lim costs q_inf per radian: both hold between
    the nodes too, where the node bounds do not reach.
    """
    _collision_cost(states, a, d, back, front, width, V, offs, edges, centres, radii, frames, margin, W1, W2, q_inf,
                    art_lim, self_margin, exempt, np.zeros((0, 0, 0), np.int64), out)


@njit(cache=True)
def _collision_cost(states, a, d, back, front, width, V, offs, edges, centres, radii, frames, margin, W1, W2, q_inf,
                    art_lim, self_margin, exempt, hint, out):
    """`collision_cost`, with each distance to an obstacle without a rectangle frame tried first
    on the feature hint[m, b, o] (`rect_obstacle_distance_hinted`; exact either way) when hint
    has rows."""
    nb = back.shape[0]
    nobs = offs.shape[0] - 1
    fr = np.empty((nb, 6))
    reach = margin + W2
    hinted = hint.shape[0] > 0
    for m in range(states.shape[0]):
        body_frames_into(states[m], a, d, back, front, width, fr)
        # the barriers' sum as -W1 log(product of factors) + linear parts (`barrier_factor`): one
        # logarithm per sample; a product near underflow is folded into logs
        prod, logs, lin = 1.0, 0.0, 0.0
        for b in range(nb):
            cx, cy, ex, ey, hl, hw = fr[b, 0], fr[b, 1], fr[b, 2], fr[b, 3], fr[b, 4], fr[b, 5]
            rb = math.sqrt(hl * hl + hw * hw)
            for o in range(nobs):
                gx = cx - centres[o, 0]
                gy = cy - centres[o, 1]
                far = reach + rb + radii[o]          # bounding circles farther apart than reach
                if gx * gx + gy * gy >= far * far:
                    continue
                if frames[o, 4] > 0.0:
                    sd = rect_rect_distance(cx, cy, ex, ey, hl, hw, frames[o, 0], frames[o, 1], frames[o, 2],
                                            frames[o, 3], frames[o, 4], frames[o, 5], reach)
                elif hinted:
                    sd = rect_obstacle_distance_hinted(cx, cy, ex, ey, hl, hw, V, edges, offs[o], offs[o + 1] - offs[o],
                                                       reach, hint[m, b, o])
                else:
                    sd = rect_obstacle_distance(cx, cy, ex, ey, hl, hw, V, edges, offs[o], offs[o + 1] - offs[o], reach)
                prod, logs, lin = _barrier_add(prod, logs, lin, sd - margin, W2, q_inf)
        out[m] = _barrier_total(prod, logs, lin, W1) + _self_cost(fr, states[m], q_inf, art_lim, self_margin, exempt)


@njit(cache=True)
def _self_cost(fr, s, q_inf, art_lim, self_margin, exempt):
    """The body-body and articulation terms of `collision_cost` for one state s with body frames fr."""
    return _body_pairs_cost(fr, q_inf, self_margin, exempt) + _articulation_cost(s, fr.shape[0], q_inf, art_lim)


@njit(cache=True)
def _body_pairs_cost(fr, q_inf, self_margin, exempt):
    """q_inf * (self_margin - signed distance) over the body pairs closer than self_margin."""
    q = 0.0
    nb = fr.shape[0]
    for b in range(nb):
        for c in range(b + 1, nb):
            if exempt[b, c]:
                continue
            sd = rect_rect_distance(fr[b, 0], fr[b, 1], fr[b, 2], fr[b, 3], fr[b, 4], fr[b, 5], fr[c, 0], fr[c, 1],
                                    fr[c, 2], fr[c, 3], fr[c, 4], fr[c, 5], self_margin)
            if sd < self_margin:
                q += q_inf * (self_margin - sd)
    return q


@njit(cache=True)
def _articulation_cost(s, nb, q_inf, art_lim):
    """q_inf per radian of every articulation beyond art_lim."""
    q = 0.0
    for b in range(1, nb):
        over = abs(s[3 + b]) - art_lim
        if over > 0.0:
            q += q_inf * over
    return q


# A probe reuses its base's body-body terms (all zero) where every pair there is this much beyond
# self_margin and no state of the sample moved by more than PROBE_REACH: a body then moves by less
# than PROBE_REACH times its lever arm (tens of metres), far below the guard.
SELF_GUARD = 0.01
PROBE_REACH = 1e-4


@njit(cache=True)
def _pose_to_state_gradient(fr, g, a, d, back, front, out):
    """out = dq/ds for a state s whose bodies have frames fr and pose gradients g[b] = (dq/dcx,
    dq/dcy, dq/dtheta_b) (theta_b turning body b about its centre c_b).

    With theta_b = theta_0 - phi_1 - ... - phi_b and c_b = R0 + sum_{j<=b} kappa_bj e(theta_j),
    kappa_bj = -a_j - d_{j-1} (j < b; d_{-1} = 0), kappa_bb = mid_b - d_{b-1} (`_towed_axle`):
    dq/dx, dq/dy sum the g's; with w_j = g_j,theta + e_perp(theta_j).sum_{b>=j} kappa_bj g_b,xy,
    dq/dtheta_0 = sum_j w_j and dq/dphi_i = -sum_{j>=i} w_j; the steering angle moves no body."""
    nb = fr.shape[0]
    out[:] = 0.0
    tail = 0.0
    for j in range(nb - 1, -1, -1):
        sx = 0.0
        sy = 0.0
        for b in range(j, nb):
            if b == j:
                kap = 0.5 * (back[b] + front[b]) - (d[b - 1] if b > 0 else 0.0)
            else:
                kap = -a[j] - (d[j - 1] if j > 0 else 0.0)
            sx += kap * g[b, 0]
            sy += kap * g[b, 1]
        w = g[j, 2] - fr[j, 3] * sx + fr[j, 2] * sy          # e_perp = (-ey, ex)
        tail += w
        if j > 0:
            out[3 + j] = -tail
        out[0] += g[j, 0]
        out[1] += g[j, 1]
    out[3] = tail


@njit(cache=True)
def interval_collision_cost(S, ks, a, d, back, front, width, V, offs, edges, centres, radii, frames, margin, W1, W2,
                            q_inf, art_lim, self_margin, exempt, q, hint):
    """q[k] = summed `collision_cost` of the sub-step states S[k] of each interval k in `ks`, the
    pairs' features hint[k] (n_intervals, n_sub, n_bodies, n_obstacles) tried first when hint
    has rows (`collision_linearisation` found them at a nearby point; exact either way)."""
    buf = np.empty(S.shape[1])
    none = np.zeros((0, 0, 0), np.int64)
    for k in ks:
        _collision_cost(S[k], a, d, back, front, width, V, offs, edges, centres, radii, frames, margin, W1, W2, q_inf,
                        art_lim, self_margin, exempt, hint[k] if hint.shape[0] else none, buf)
        q[k] = np.sum(buf)


@njit(cache=True)
def collision_linearisation(S, a, d, back, front, width, V, offs, edges, centres, radii, frames, margin, W1, W2, q_inf,
                            self_margin, exempt, grad, q_obs, near, feat):
    """The body-obstacle part of `collision_cost` at the sub-step states S (n_intervals, n_sub, ns)
    and its gradient in the state: q_obs[k, j] the barrier sum of sample j of interval k and
    grad[k, j] = d q_obs / d S[k, j] (the pose gradient of each body, barrier_slope times the
    distance's pose gradient over the obstacles within reach - `rect_rect_gradient` for those
    with a rectangle frame, `rect_obstacle_gradient` for the others - taken to the state by
    `_pose_to_state_gradient`); near[k, j] whether a body pair there is within self_margin +
    SELF_GUARD (its body-body term must be evaluated at a probe); feat[k, j, b, o] each polygon
    pair's feature (FEATURE_NONE beyond reach and for rectangles), the hints of
    `interval_collision_cost`.  `collision_probe` expands about it.  (Its own features are found
    by the full search: trying the previous point's first saved ~3 % of a Phase 6 and changed
    nothing measurable over 30 perturbed plans, so it was left out.)"""
    nb = back.shape[0]
    nobs = offs.shape[0] - 1
    fr = np.empty((nb, 6))
    gp = np.empty((nb, 3))
    reach = margin + W2
    for k in range(S.shape[0]):
        for m in range(S.shape[1]):
            body_frames_into(S[k, m], a, d, back, front, width, fr)
            prod, logs, lin_part = 1.0, 0.0, 0.0           # as in `_collision_cost`, same order
            for b in range(nb):
                cx, cy, ex, ey, hl, hw = fr[b, 0], fr[b, 1], fr[b, 2], fr[b, 3], fr[b, 4], fr[b, 5]
                rb = math.sqrt(hl * hl + hw * hw)
                gx = gy = gt = 0.0
                for o in range(nobs):
                    hx = cx - centres[o, 0]
                    hy = cy - centres[o, 1]
                    far = reach + rb + radii[o]
                    if hx * hx + hy * hy >= far * far:
                        feat[k, m, b, o] = FEATURE_NONE
                        continue
                    rect = frames[o, 4] > 0.0
                    dx = dy = dt = 0.0
                    f = FEATURE_NONE                           # rectangles need no hint: the closed form is exact
                    if rect:
                        sd, dx, dy, dt = rect_rect_gradient(cx, cy, ex, ey, hl, hw, frames[o, 0], frames[o, 1],
                                                            frames[o, 2], frames[o, 3], frames[o, 4], frames[o, 5], reach)
                    else:
                        sd, f = rect_obstacle_feature(cx, cy, ex, ey, hl, hw, V, edges, offs[o], offs[o + 1] - offs[o],
                                                      reach)
                    feat[k, m, b, o] = f
                    slope = barrier_slope(sd - margin, W1, W2, q_inf)
                    if slope != 0.0:
                        if not rect:
                            dx, dy, dt = rect_obstacle_gradient(cx, cy, ex, ey, hl, hw, V, edges, f)
                        gx += slope * dx
                        gy += slope * dy
                        gt += slope * dt
                    prod, logs, lin_part = _barrier_add(prod, logs, lin_part, sd - margin, W2, q_inf)
                gp[b, 0] = gx
                gp[b, 1] = gy
                gp[b, 2] = gt
            q_obs[k, m] = _barrier_total(prod, logs, lin_part, W1)
            _pose_to_state_gradient(fr, gp, a, d, back, front, grad[k, m])
            near[k, m] = _body_pairs_cost(fr, 1.0, self_margin + SELF_GUARD, exempt) > 0.0


@njit(cache=True)
def collision_probe(S, ks, a, d, back, front, width, q_inf, art_lim, self_margin, exempt, S_base, grad, q_obs, near,
                    q):
    """q[k] for each interval k in `ks` at sub-step states S near the states S_base that
    `collision_linearisation` expanded about: the body-obstacle barrier to first order in the
    state, q_obs + grad.(S - S_base), the articulation terms exactly, and the body-body terms
    exactly where they can be non-zero (near, or a state moved by more than PROBE_REACH; else
    they are 0 at base and stay 0).  For finite-difference probes: a step of 1e-5 leaves an
    error of O(1e-5) in the difference quotient, the order of the forward difference's own, at
    the cost of a dot product per sample instead of every body-obstacle distance (and of the
    body frames, whose sines and cosines cost more than the expansion in the bodies' poses)."""
    nb = back.shape[0]
    ns = S.shape[2]
    fr = np.empty((nb, 6))
    for k in ks:
        total = 0.0
        for m in range(S.shape[1]):
            dq = 0.0
            moved = 0.0
            for i in range(ns):
                ds = S[k, m, i] - S_base[k, m, i]
                dq += grad[k, m, i] * ds
                moved = max(moved, abs(ds))
            total += q_obs[k, m] + dq + _articulation_cost(S[k, m], nb, q_inf, art_lim)
            if near[k, m] or moved > PROBE_REACH:
                body_frames_into(S[k, m], a, d, back, front, width, fr)
                total += _body_pairs_cost(fr, q_inf, self_margin, exempt)
        q[k] = total


@njit(cache=True)
def goal_coordinates(rects, cx, cy, heading):
    """Every vertex of every body in the goal frame (along, across): the left sides of Eqs. (24), (28)-(29).

    rects (nb, 4, 2) -> (nb * 4, 2); the goal rectangle is centred at (cx, cy), long side along heading.
    """
    out = np.empty((rects.shape[0] * 4, 2))
    goal_frame_into(rects.reshape((rects.shape[0] * 4, 2)), cx, cy, heading, out)
    return out


@njit(cache=True)
def goal_frame_into(P, cx, cy, heading, out):
    """out[m] = point P[m] (m, 2) in the frame of the goal centred at (cx, cy) with its long side
    along heading: (along, across)."""
    ex = math.cos(heading)
    ey = math.sin(heading)
    for m in range(P.shape[0]):
        px = P[m, 0] - cx
        py = P[m, 1] - cy
        out[m, 0] = px * ex + py * ey
        out[m, 1] = -px * ey + py * ex


@njit(cache=True)
def nearest_approach(states, a, d, back, front, width, V, offs, edges):
    """(distance, sample, body, obstacle) of the closest body-obstacle pair over all sampled
    states: the smallest `rect_obstacle_distance` (negative inside), to find where a plan comes
    nearest so that an exact polygon test can measure it there."""
    nb = back.shape[0]
    fr = np.empty((nb, 6))
    best, bm, bb, bo = np.inf, -1, -1, -1
    for m in range(states.shape[0]):
        body_frames_into(states[m], a, d, back, front, width, fr)
        for b in range(nb):
            for o in range(offs.shape[0] - 1):
                sd = rect_obstacle_distance(fr[b, 0], fr[b, 1], fr[b, 2], fr[b, 3], fr[b, 4], fr[b, 5], V, edges,
                                            offs[o], offs[o + 1] - offs[o], best)
                if sd < best:
                    best, bm, bb, bo = sd, m, b, o
    return best, bm, bb, bo
