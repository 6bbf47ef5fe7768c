"""Footprints, Eq. (22), overlap, distance and barrier kernels against shapely and NumPy twins."""
import math

import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings, strategies as st

import reference as ref
from rtplan import kernels as K
from rtplan.scenario import pack_obstacles

coord = st.floats(-10, 10)


def rect(cx, cy, th, L, W):
    e = np.array([math.cos(th), math.sin(th)])
    n = np.array([-e[1], e[0]])
    c = np.array([cx, cy])
    return np.array([c - L / 2 * e - W / 2 * n, c + L / 2 * e - W / 2 * n, c + L / 2 * e + W / 2 * n,
                     c - L / 2 * e + W / 2 * n])


def drawbars(back):
    """The self-collision exemption mask of a train on drawbars only: no pair exempt."""
    return np.zeros((len(back), len(back)), bool)


rects = st.builds(rect, coord, coord, st.floats(-4, 4), st.floats(0.5, 8), st.floats(0.5, 4))


@st.composite
def convex_polygons(draw):
    """Random convex polygon: the hull of 3-8 random points, counter-clockwise."""
    pts = draw(st.lists(st.tuples(coord, coord), min_size=3, max_size=8))
    hull = shapely.MultiPoint(pts).convex_hull
    assume(hull.geom_type == "Polygon" and hull.area > 0.5)
    hull = shapely.orient_polygons(hull) if hasattr(shapely, "orient_polygons") else shapely.geometry.polygon.orient(hull)
    P = np.array(hull.exterior.coords[:-1])
    e = np.roll(P, -1, 0) - P
    assume(np.all(np.hypot(*e.T) > 1e-3))
    # strictly convex and simple, as the scenario loader demands (hulls of points with subnormal
    # coordinates can keep a collinear vertex that folds an edge back over another)
    turn = e[:, 0] * np.roll(e, -1, 0)[:, 1] - e[:, 1] * np.roll(e, -1, 0)[:, 0]
    assume(np.all(turn > 1e-9) and shapely.Polygon(P).is_valid)
    return P


def _vehicle_state(s, n):
    """A state from seven numbers in [-1, 1] and the geometry (a, d, back, front, width) of a
    truck with n trailers, off-axle hitches included."""
    state = np.array([s[0] * 20, s[1] * 20, s[2], s[3] * 7] + s[4:4 + n])
    return state, (np.array([0.3, 0.2, 0.0, 0.1])[:n + 1], np.array([2.6, 3.1, 2.0])[:n],
                   -np.array([0.5, 0.6, 0.5, 0.4])[:n + 1], np.array([2.6, 1.8, 1.6, 1.2])[:n + 1],
                   np.array([1.6, 1.7, 1.5, 1.6])[:n + 1])


@settings(max_examples=100, deadline=None)
@given(s=st.lists(st.floats(-1, 1), min_size=7, max_size=7), n=st.integers(0, 3))
def test_footprints_match_twin(s, n):
    s, (a, d, back, front, width) = _vehicle_state(s, n)
    np.testing.assert_allclose(K.footprints(s, a, d, back, front, width), ref.footprints(s, a, d, back, front, width),
                               atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(q=rects, px=coord, py=coord)
def test_vertex_in_quad_is_shapely_contains(q, px, py):
    poly = shapely.Polygon(q)
    assume(poly.exterior.distance(shapely.Point(px, py)) > 1e-9)
    assert K.vertex_in_quad(px, py, q) == poly.contains(shapely.Point(px, py))
    assert K.point_in_convex(px, py, q, 4) == poly.contains(shapely.Point(px, py))


@settings(max_examples=300, deadline=None)
@given(A=rects, B=convex_polygons())
def test_overlap_and_signed_distance_match_shapely(A, B):
    pa, pb = shapely.Polygon(A), shapely.Polygon(B)
    area = pa.intersection(pb).area
    assume(area > 1e-6 or pa.distance(pb) > 1e-6)     # not a boundary touch
    assert K.convex_overlap(A, 4, B, len(B)) == (area > 1e-6)
    np.testing.assert_allclose(K.signed_distance(A, 4, B, len(B)), ref.signed_distance(A, B), atol=1e-9)
    # a translation by the reported depth along some edge normal separates them
    if area > 1e-6:
        assert K.penetration_depth(A, 4, B, len(B)) > 0


def test_crossing_rectangles_with_no_vertex_inside_are_seen():
    """A plus sign: Eq. (22) alone finds no vertex of either inside the other."""
    A, B = rect(0, 0, 0, 10, 1), rect(0, 0, math.pi / 2, 10, 1)
    assert not any(K.vertex_in_quad(x, y, B) for x, y in A)
    assert not any(K.vertex_in_quad(x, y, A) for x, y in B)
    assert K.convex_overlap(A, 4, B, 4)
    assert K.signed_distance(A, 4, B, 4) == pytest.approx(-1.0)


def test_barrier_shape_and_continuity():
    W1, W2, q = 0.001, 10.0, 100.0
    assert K.barrier(10.0, W1, W2, q) == 0.0 and K.barrier(25.0, W1, W2, q) == 0.0
    assert K.barrier(1.0, W1, W2, q) == pytest.approx(-W1 * math.log(0.1))
    e = 1e-3
    assert K.barrier(e + 1e-12, W1, W2, q) == pytest.approx(K.barrier(e - 1e-12, W1, W2, q), abs=1e-9)
    assert K.barrier(-0.5, W1, W2, q) == pytest.approx(-W1 * math.log(e / W2) + q * (0.5 + e))
    xs = np.linspace(-1, 12, 500)
    vals = [K.barrier(x, W1, W2, q) for x in xs]
    assert np.all(np.diff(vals) <= 1e-15)      # never increases as the body moves away


@given(sds=st.lists(st.floats(-2, 12), min_size=1, max_size=300))
def test_barrier_factors_sum_the_barriers(sds):
    """-W1 log(product of `barrier_factor`s) + their linear parts is the sum of `barrier`s, with
    the product folded into logarithms before it underflows (300 pairs at 1e-4 each)."""
    W1, W2, q = 0.001, 10.0, 100.0
    prod, logs, lin = 1.0, 0.0, 0.0
    for sd in sds:
        f, l = K.barrier_factor(sd, W2, q)
        prod *= f
        lin += l
        if prod < 1e-250:
            logs += math.log(prod)
            prod = 1.0
    assert lin - W1 * (logs + math.log(prod)) == pytest.approx(sum(K.barrier(sd, W1, W2, q) for sd in sds),
                                                                rel=1e-12, abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(x=st.floats(0, 30), y=st.floats(0, 20), th=st.floats(-3.2, 3.2), p1=st.floats(-1, 1), p2=st.floats(-1, 1),
       margin=st.floats(0, 0.4))
def test_collision_cost_matches_twin(x, y, th, p1, p2, margin):
    obst = [rect(12, 8, 0.3, 6, 3), rect(25, 4, -0.7, 4, 8), np.array([[2.0, 14], [8, 12], [9, 18], [4, 19]])]
    o = pack_obstacles(obst)
    a, d = np.array([0.3, 0.0, 0.0]), np.array([2.6, 2.6])
    back, front, width = np.full(3, -0.5), np.array([2.6, 1.8, 1.6]), np.full(3, 1.6)
    s = np.array([x, y, 0.0, th, p1 * 2.5, p2 * 2.5])
    out = np.empty(1)
    K.collision_cost(s[None], a, d, back, front, width, o.V, o.offs, o.edges, o.centres, o.radii, o.frames, margin, 0.001, 10.0, 100.0,
                     0.9, 0.1, drawbars(back), out)
    expect = ref.collision_cost(s, a, d, back, front, width, obst, margin, 0.001, 10.0, 100.0, 0.9, 0.1)
    np.testing.assert_allclose(out[0], expect, rtol=1e-9, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(cx=coord, cy=coord, th=st.floats(-4, 4), L=st.floats(0.5, 8), W=st.floats(0.5, 4), start=st.integers(0, 3),
       x=st.floats(-15, 15), y=st.floats(-15, 15), heading=st.floats(-3.2, 3.2), margin=st.floats(0, 0.4))
def test_rectangle_frames_give_the_general_distance(cx, cy, th, L, W, start, x, y, heading, margin):
    """`obstacle_frames` finds a rectangle's centre, axis and half-sizes whichever vertex its
    polygon starts at, marks a kite and a pentagon as no rectangle, and the collision cost through
    the rectangle's closed form equals the general polygon distance's (frames switched off)."""
    R = np.roll(rect(cx, cy, th, L, W), -start, axis=0)
    kite = np.array([[0.0, -1], [3, 0], [0, 1], [-1, 0]])
    pent = np.array([[0.0, 0], [2, 0], [3, 1], [1, 3], [-1, 1]])
    o = pack_obstacles([R, kite + [cx, cy], pent + [cx, cy]])
    F = o.frames
    assert F[1, 4] == -1.0 and F[2, 4] == -1.0
    np.testing.assert_allclose(F[0, :2], [cx, cy], atol=1e-12)
    e = R[1] - R[0]
    np.testing.assert_allclose(F[0, 2:4], e / np.linalg.norm(e), atol=1e-12)
    np.testing.assert_allclose(F[0, 4:6], [L / 2, W / 2] if start % 2 == 0 else [W / 2, L / 2], rtol=1e-12)
    a, d = np.array([0.3, 0.0]), np.array([2.6])
    back, front, width = np.full(2, -0.5), np.array([2.6, 1.8]), np.full(2, 1.6)
    s = np.array([[x, y, 0.0, heading, 0.4]])
    out, general = np.empty(1), np.empty(1)
    args = (margin, 0.001, 10.0, 100.0, 0.9, 0.1, np.zeros((2, 2), bool))
    K.collision_cost(s, a, d, back, front, width, o.V, o.offs, o.edges, o.centres, o.radii, o.frames, *args, out)
    K.collision_cost(s, a, d, back, front, width, o.V, o.offs, o.edges, o.centres, o.radii, np.full_like(F, -1.0), *args,
                     general)
    np.testing.assert_allclose(out[0], general[0], rtol=1e-9, atol=1e-9)


def test_goal_coordinates_rotate_into_goal_frame():
    rects_ = np.array([rect(5, 6, 0.4, 4, 2)])
    g = K.goal_coordinates(rects_, 5.0, 6.0, 0.4)
    np.testing.assert_allclose(np.abs(g), [[2, 1]] * 4, atol=1e-12)


def test_extreme_states_stay_finite_and_agree():
    """Articulation at its bound, heading wrapped by 2 pi many times, coordinates near 1e4."""
    a, d = np.array([0.3, 0.0, 0.0, 0.0]), np.array([2.6, 2.6, 2.6])
    back, front, width = np.full(4, -0.5), np.array([2.6, 1.8, 1.6, 1.6]), np.full(4, 1.6)
    lim = 1.0471975511965976
    for s in (np.array([1e4, -1e4, lim, 2 * math.pi * 80 + 0.3, lim, -lim, lim]),
              np.array([-9999.5, 9999.5, -lim, -2 * math.pi * 200, -lim, lim, -lim])):
        fp = K.footprints(s, a, d, back, front, width)
        assert np.all(np.isfinite(fp))
        np.testing.assert_allclose(fp, ref.footprints(s, a, d, back, front, width), atol=1e-8)
        wrapped = s.copy()
        wrapped[3] = math.remainder(s[3], 2 * math.pi)
        np.testing.assert_allclose(fp, K.footprints(wrapped, a, d, back, front, width), atol=1e-8)
        obst = [rect(s[0] + 3, s[1] + 4, 0.2, 2, 2)]
        o = pack_obstacles(obst)
        out = np.empty(1)
        K.collision_cost(s[None], a, d, back, front, width, o.V, o.offs, o.edges, o.centres, o.radii, o.frames, 0.1, 0.001, 10.0, 100.0,
                         0.97 * lim, 0.1, drawbars(back), out)
        assert np.isfinite(out[0])
        np.testing.assert_allclose(out[0], ref.collision_cost(s, a, d, back, front, width, obst, 0.1, 0.001, 10.0, 100.0,
                                                              0.97 * lim, 0.1), rtol=1e-7, atol=1e-7)
        U = np.array([[3.0, lim], [3.0, -lim]])
        X = np.stack([s, s])
        Dk, S = np.empty((1, 7)), np.empty((1, 4, 7))
        K.defects(X, U, 1.0, 4, 2.0, 0.5, a, d, Dk, S)
        assert np.all(np.isfinite(Dk))


@settings(max_examples=300, deadline=None)
@given(A=rects, B=convex_polygons())
def test_rect_obstacle_distance_matches_shapely(A, B):
    """The planner's fast rectangle-obstacle kernel (precomputed edges, rectangle frame) against
    the shapely twin, overlapping or apart."""
    o = pack_obstacles([B])
    c = A.mean(axis=0)
    L, W = np.hypot(*(A[1] - A[0])), np.hypot(*(A[3] - A[0]))
    e = (A[1] - A[0]) / L
    sd = K.rect_obstacle_distance(c[0], c[1], e[0], e[1], L / 2, W / 2, o.V, o.edges, 0, len(B))
    np.testing.assert_allclose(sd, ref.signed_distance(A, B), atol=1e-9)


def _frame(A):
    c = A.mean(axis=0)
    L, W = np.hypot(*(A[1] - A[0])), np.hypot(*(A[3] - A[0]))
    e = (A[1] - A[0]) / L
    return c[0], c[1], e[0], e[1], L / 2, W / 2


@settings(max_examples=300, deadline=None)
@given(A=rects, B=convex_polygons(), cap=st.floats(0.0, 6.0))
def test_rect_obstacle_distance_is_exact_below_its_cap(A, B, cap):
    """With a cap, the kernel is exact while the pair is closer than the cap, and otherwise
    returns a value that is at least the cap and at most the true distance (a lower bound)."""
    o = pack_obstacles([B])
    sd = K.rect_obstacle_distance(*_frame(A), o.V, o.edges, 0, len(B), cap)
    true = ref.signed_distance(A, B)
    if true < cap - 1e-9:
        np.testing.assert_allclose(sd, true, atol=1e-9)
    else:
        assert cap <= sd <= true + 1e-9


@settings(max_examples=400, deadline=None)
@given(A=rects, B=rects, cap=st.sampled_from([np.inf, 0.1, 1.0]))
def test_rect_rect_distance_matches_shapely(A, B, cap):
    """The closed-form rectangle pair distance of the self-collision cost against the shapely
    twin, overlapping or apart, exact below its cap and a lower bound >= cap above it."""
    sd = K.rect_rect_distance(*_frame(A), *_frame(B), cap)
    true = ref.signed_distance(A, B)
    if true < cap - 1e-9:
        np.testing.assert_allclose(sd, true, atol=1e-9)
    else:
        assert cap <= sd <= true + 1e-9
    np.testing.assert_allclose(K.rect_rect_distance(*_frame(B), *_frame(A)), true, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(s=st.lists(st.floats(-1, 1), min_size=7, max_size=7), n=st.integers(0, 3))
def test_body_frames_describe_the_footprints(s, n):
    """Centre, axis and half sizes of each body rebuild the rectangles of the NumPy twin."""
    s, (a, d, back, front, width) = _vehicle_state(s, n)
    fr = np.empty((n + 1, 6))
    K.body_frames_into(s, a, d, back, front, width, fr)
    for f, R in zip(fr, ref.footprints(s, a, d, back, front, width)):
        np.testing.assert_allclose(rect(f[0], f[1], math.atan2(f[3], f[2]), 2 * f[4], 2 * f[5]), R, atol=1e-9)


@pytest.mark.parametrize("A,B", [
    (rect(0, 0, 0.3, 4, 2), rect(0, 0, 0.3, 4, 2)),                                      # identical
    (rect(0, 0, 0, 4, 2), rect(1, 0, 0, 4, 2)),                                          # collinear edges
    (rect(0, 0, 0, 2, 2), np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])),  # diamond in a square
    (rect(0, 0, 0, 4, 2), rect(0, 0, 0, 2, 1)),                                          # one inside the other
])
def test_degenerate_overlaps_are_overlaps(A, B):
    """Cases the vertex-in test plus proper crossings missed: no vertex strictly inside, no crossing."""
    area = shapely.Polygon(A).intersection(shapely.Polygon(B)).area
    assert area > 0.5
    assert K.convex_overlap(A, 4, B, len(B)) and K.convex_overlap(B, len(B), A, 4)
    sd = K.signed_distance(A, 4, B, len(B))
    assert sd < 0 and sd == pytest.approx(ref.signed_distance(A, B), abs=1e-12)
    o = pack_obstacles([B])
    c, L, W = A.mean(axis=0), np.hypot(*(A[1] - A[0])), np.hypot(*(A[3] - A[0]))
    e = (A[1] - A[0]) / L
    assert K.rect_obstacle_distance(c[0], c[1], e[0], e[1], L / 2, W / 2, o.V, o.edges, 0, len(B)) == \
        pytest.approx(ref.signed_distance(A, B), abs=1e-12)


def test_touching_polygons_do_not_overlap():
    A, B = rect(0, 0, 0, 2, 2), rect(2, 0, 0, 2, 2)          # share the edge x = 1
    assert not K.convex_overlap(A, 4, B, 4)
    assert K.signed_distance(A, 4, B, 4) == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=150, deadline=None)
@given(x=st.floats(-50, 50), y=st.floats(-50, 50), th=st.floats(-20, 20), arts=st.lists(st.floats(-1.0, 1.0), min_size=2,
       max_size=2), kind=st.sampled_from(["inside", "same", "far", "edge"]), margin=st.floats(0.0, 0.5))
def test_collision_cost_finite_and_equal_to_its_twin_in_degenerate_geometry(x, y, th, arts, kind, margin):
    """Deep inside an obstacle, an obstacle identical to the truck's footprint, far away, or
    sharing an edge with it: the cost is finite and equals the shapely-based twin."""
    s = np.array([x, y, 0.1, th] + arts)
    a, d = np.array([0.3, 0.0, 0.0]), np.array([2.6, 2.6])
    back, front, width = np.full(3, -0.5), np.array([2.6, 1.8, 1.6]), np.full(3, 1.6)
    truck = ref.footprints(s, a, d, back, front, width)[0]
    c = truck.mean(axis=0)
    obst = {"inside": [rect(c[0], c[1], 0.7, 12, 12)], "same": [truck[:]],
            "far": [rect(c[0] + 900, c[1] - 900, 0.0, 3, 3)],
            "edge": [truck + (truck[3] - truck[0])]}[kind]
    o = pack_obstacles(obst)
    out = np.empty(1)
    K.collision_cost(s[None], a, d, back, front, width, o.V, o.offs, o.edges, o.centres, o.radii, o.frames, margin, 0.001, 10.0,
                     100.0, 1.0, 0.1, drawbars(back), out)
    assert np.isfinite(out[0])
    np.testing.assert_allclose(out[0], ref.collision_cost(s, a, d, back, front, width, obst, margin, 0.001, 10.0, 100.0,
                                                          1.0, 0.1), rtol=1e-7, atol=1e-7)


# ---- fifth-wheel couplings: the semi-trailer and its tractor may overlap -------------------------
# The tractor and 13.6 m semi-trailer of examples/semi_trailer_forward.toml: kingpin 0.3 m ahead of
# the rear axle R0 (a0 = -0.3), trailer axle 7.7 m behind the kingpin, its body from 4.4 m behind
# that axle to 9.2 m ahead of it (1.5 m ahead of the kingpin); tractor body from 0.8 m behind R0 to
# 4.7 m ahead of it.
SEMI_A, SEMI_D = np.array([-0.3, 0.0]), np.array([7.7])
SEMI_BACK, SEMI_FRONT, SEMI_WIDTH = np.array([-0.8, -4.4]), np.array([4.7, 9.2]), np.array([2.5, 2.55])
NO_OBST = pack_obstacles([])


def _semi_cost(s, exempt, art_lim=1.0, self_margin=0.1):
    out = np.empty(1)
    K.collision_cost(np.asarray(s, float)[None], SEMI_A, SEMI_D, SEMI_BACK, SEMI_FRONT, SEMI_WIDTH, NO_OBST.V, NO_OBST.offs,
                     NO_OBST.edges, NO_OBST.centres, NO_OBST.radii, NO_OBST.frames, 0.1, 0.001, 10.0, 100.0, art_lim, self_margin,
                     exempt, out)
    return out[0]


def _straight_semi_by_hand(x, y, th):
    """The two bodies of the straight tractor-semi as shapely polygons, formats.md's geometry written
    out for phi_1 = 0 (R1 = R0 - (a0 + d1) e): no footprint code of rtplan or of the twin."""
    e, n = np.array([math.cos(th), math.sin(th)]), np.array([-math.sin(th), math.cos(th)])
    r0 = np.array([x, y])
    r1 = r0 - (-0.3 + 7.7) * e

    def body(r, lo, hi, w):
        return shapely.Polygon([r + lo * e - w / 2 * n, r + hi * e - w / 2 * n, r + hi * e + w / 2 * n, r + lo * e + w / 2 * n])
    return body(r0, -0.8, 4.7, 2.5), body(r1, -4.4, 9.2, 2.55)


FIFTH = np.array([[False, True], [True, False]])


@pytest.mark.parametrize("x,y,th", [(20.0, 7.0, 0.0), (-3.0, 41.5, 2.2), (0.0, 0.0, -math.pi / 2)])
def test_a_fifth_wheel_pair_costs_nothing_where_the_same_drawbar_pair_pays(x, y, th):
    tractor, trailer = _straight_semi_by_hand(x, y, th)
    overlap = tractor.intersection(trailer)
    assert overlap.area == pytest.approx(2.6 * 2.5)      # 0.8 m behind R0 to 1.8 m ahead, the tractor's width
    s = [x, y, 0.0, th, 0.0]
    assert _semi_cost(s, FIFTH) == 0.0
    # as a drawbar pair: q_inf (self_margin + depth), the depth across (2.5 m) below the 2.6 m along
    assert _semi_cost(s, drawbars(SEMI_BACK)) == pytest.approx(100.0 * (0.1 + 2.5), rel=1e-9)


def test_a_fifth_wheel_pair_keeps_its_articulation_limit():
    lim = 0.8
    assert _semi_cost([5.0, 5.0, 0.0, 0.3, lim - 0.05], FIFTH, art_lim=lim) == 0.0
    assert _semi_cost([5.0, 5.0, 0.0, 0.3, lim + 0.2], FIFTH, art_lim=lim) == pytest.approx(100.0 * 0.2, rel=1e-9)
    assert _semi_cost([5.0, 5.0, 0.0, 0.3, -(lim + 0.3)], FIFTH, art_lim=lim) == pytest.approx(100.0 * 0.3, rel=1e-9)


def _pairs_mask(nb, rides_over):
    m = np.zeros((nb, nb), bool)
    for i in rides_over:
        m[i, i + 1] = m[i + 1, i] = True
    return m


def test_pairs_other_than_the_fifth_wheel_one_still_count():
    """Tractor, semi-trailer (fifth wheel) and a drawbar trailer folded back onto the semi: the
    tractor-semi overlap is free, the semi-drawbar overlap (shapely says it is there) is not."""
    a, d = np.array([-0.3, 1.0, 0.0]), np.array([7.7, 4.0])
    back, front, width = np.array([-0.8, -4.4, -1.0]), np.array([4.7, 9.2, 4.0]), np.array([2.5, 2.55, 2.5])
    s = np.array([10.0, 4.0, 0.0, 0.4, 0.1, 2.6])
    R = ref.footprints(s, a, d, back, front, width)
    P = [shapely.Polygon(r) for r in R]
    assert P[0].intersection(P[1]).area > 1.0 and P[1].intersection(P[2]).area > 1.0
    obst = [rect(30.0, 30.0, 0.0, 2.0, 2.0)]
    o = pack_obstacles(obst)
    out = np.empty(1)
    K.collision_cost(s[None], a, d, back, front, width, o.V, o.offs, o.edges, o.centres, o.radii, o.frames, 0.1, 0.001, 10.0, 100.0,
                     3.0, 0.1, _pairs_mask(3, [0]), out)
    expect = ref.collision_cost(s, a, d, back, front, width, obst, 0.1, 0.001, 10.0, 100.0, 3.0, 0.1, rides_over=(0,))
    assert out[0] > 100.0
    np.testing.assert_allclose(out[0], expect, rtol=1e-9)
    drawbar = ref.collision_cost(s, a, d, back, front, width, obst, 0.1, 0.001, 10.0, 100.0, 3.0, 0.1)
    assert expect < drawbar - 100.0                 # the skipped pair was a real overlap


@settings(max_examples=80, deadline=None)
@given(x=st.floats(0, 30), y=st.floats(0, 20), th=st.floats(-3.2, 3.2), arts=st.lists(st.floats(-1, 1), min_size=3, max_size=3),
       rides_over=st.sets(st.integers(0, 2)), margin=st.floats(0, 0.4))
def test_collision_cost_with_any_couplings_matches_twin(x, y, th, arts, rides_over, margin):
    """A truck and three trailers, each on a drawbar or a fifth wheel, folded up to 2.5 rad."""
    obst = [rect(12, 8, 0.3, 6, 3), rect(25, 4, -0.7, 4, 8)]
    o = pack_obstacles(obst)
    a, d = np.array([-0.3, 0.5, 0.0, 0.0]), np.array([4.0, 3.0, 2.6])
    back, front, width = np.array([-0.8, -1.5, -0.5, -0.5]), np.array([4.7, 5.5, 2.0, 1.6]), np.array([2.5, 2.5, 2.4, 2.0])
    s = np.array([x, y, 0.0, th] + [p * 2.5 for p in arts])
    out = np.empty(1)
    K.collision_cost(s[None], a, d, back, front, width, o.V, o.offs, o.edges, o.centres, o.radii, o.frames, margin, 0.001, 10.0,
                     100.0, 0.9, 0.1, _pairs_mask(4, rides_over), out)
    expect = ref.collision_cost(s, a, d, back, front, width, obst, margin, 0.001, 10.0, 100.0, 0.9, 0.1,
                                rides_over=tuple(rides_over))
    np.testing.assert_allclose(out[0], expect, rtol=1e-9, atol=1e-9)
