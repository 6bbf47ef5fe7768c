"""The hybrid A* Phase 1 (rtplan.hybrid_astar) against independent references: the RK4 simulator
and analytic circles for the primitives, shapely for collisions and the goal, closed-form
integration (and rsplan where installed) for the curves; the example manoeuvres; the known traps
of public hybrid A* trackers (reverse penalties ignored by the analytic expansion, over-long
reverse expansions, tiny segments at the goal, searches that hang)."""
import dataclasses
import math
import time
import tomllib

import numpy as np
import pytest
import shapely

from conftest import EXAMPLES
from rtplan import dubins, reeds_shepp
from rtplan import kernels as K
from rtplan import hybrid_astar as H
from rtplan.path import NoPath
from rtplan.scenario import load_scenario, parse_scenario
from rtplan.stopping import Stopped
from rtplan.verify import body_polygons

MARGIN = 0.2


def _doc(name):
    return tomllib.loads((EXAMPLES / name).read_text())


def world_of(sc, margin=MARGIN, **tuning):
    t = H.resolve_tuning(sc, tuning)
    return H.world_of(sc, margin, t), t


def _free_world(W):
    """The same vehicle with no obstacles and no workspace."""
    return dataclasses.replace(W, V=np.zeros((0, 2)), offs=np.zeros(1, np.int64), edges=np.zeros((0, 5)),
                               centres=np.zeros((0, 2)), radii=np.zeros(0), ws=np.array([-1e9, 1e9, -1e9, 1e9]))


def _integrate(pose, kinds, lens, radius, n=4000):
    """End pose of a curve by midpoint integration of the unicycle (independent of the closed forms)."""
    x, y, th = (float(c) for c in pose)
    for k, ln in zip(kinds, lens):
        ds = ln / n
        for _ in range(n):
            thm = th + 0.5 * k / radius * ds
            x, y, th = x + ds * math.cos(thm), y + ds * math.sin(thm), th + k / radius * ds
    return np.array([x, y, th])


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


# ---------------------------------------------------------------------------------------------
# primitives

def test_open_loop_primitive_matches_the_rk4_simulator(paper_like):
    """A held-steering primitive with two trailers ends where rtplan.kernels.simulate puts it
    (unit speed, the steering state already at its command, so the servo does nothing)."""
    W, _ = world_of(paper_like)
    Wf = _free_world(W)
    v = paper_like.vehicle
    for sgn, delta in ((1.0, 0.4), (-1.0, -0.15)):
        s0 = np.array([3.0, 4.0, delta, 0.3, 0.1, -0.05])
        out = np.empty((4, 6))
        assert K.drive(s0, sgn, delta, False, np.zeros(2), np.zeros(2), 3.0, 60, 4, 1.0, Wf.d0, Wf.a, Wf.d,
                       *Wf.geometry(), out)
        U = np.tile([sgn, delta], (301, 1))
        ref = K.simulate(s0, U, 0.01, 1, v.d0, v.tau, v.a, v.d)
        np.testing.assert_allclose(out[-1], ref[-1], atol=1e-7)


def test_truck_primitive_is_an_analytic_circle():
    sc = load_scenario(EXAMPLES / "car_parallel_park.toml")
    W, _ = world_of(sc)
    Wf = _free_world(W)
    delta, L = 0.5, 2.0
    R = sc.vehicle.d0 / math.tan(delta)
    for sgn in (1.0, -1.0):
        out = np.empty((5, 4))
        assert K.drive(np.zeros(4), sgn, delta, False, np.zeros(0), np.zeros(0), L, 40, 5, 1.0, Wf.d0, Wf.a, Wf.d,
                       *Wf.geometry(), out)
        th = sgn * L / R
        np.testing.assert_allclose(out[-1], [R * math.sin(th), R * (1 - math.cos(th)), delta, th], atol=1e-9)


def test_closed_loop_reversing_holds_the_trailers_where_open_loop_jackknifes():
    sc = load_scenario(EXAMPLES / "paper_reverse_bay.toml")
    W, t = world_of(sc)
    Wf = _free_world(W)
    prims = H._primitives(sc, t, 0.9 * sc.vehicle.max_steer)
    straight_rev = int(np.flatnonzero((prims.sgns < 0) & (prims.deltas == 0))[0])
    assert prims.closed[straight_rev]
    s0 = np.array([0.0, 0.0, 0.0, 0.0, 0.05, -0.05])
    out = np.empty((10, 6))
    free = dataclasses.replace(Wf, art_lim=10.0)
    assert K.drive(s0, -1.0, 0.0, True, prims.gains[straight_rev], prims.phi_eqs[straight_rev], 10.0, 400, 10, 1.0,
                   free.d0, free.a, free.d, *free.geometry(), out)
    closed_art = np.max(np.abs(out[-1, 4:]))
    assert closed_art < 0.02
    # open loop the same start jackknifes: the bodies fold into each other within the 10 m
    assert not K.drive(s0, -1.0, 0.0, False, np.zeros(2), np.zeros(2), 10.0, 400, 10, 1.0, free.d0, free.a, free.d,
                       *free.geometry(), out)


# ---------------------------------------------------------------------------------------------
# collision and goal tests against shapely

def test_vehicle_free_agrees_with_shapely(paper_like):
    rng = np.random.default_rng(0)
    sc = paper_like
    W, _ = world_of(sc)
    W = dataclasses.replace(W, art_lim=10.0)
    obst = shapely.union_all([shapely.Polygon(o) for o in sc.obstacles])
    x0, x1, y0, y1 = sc.workspace
    inner = shapely.box(x0 + MARGIN, y0 + MARGIN, x1 - MARGIN, y1 - MARGIN)
    fr = np.empty((3, 6))
    agree = checked = 0
    for _ in range(3000):
        s = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1), 0.0, rng.uniform(-math.pi, math.pi),
                      rng.uniform(-1.4, 1.4), rng.uniform(-1.4, 1.4)])
        polys = body_polygons(sc, s[None, :])[0]
        dist = min(shapely.distance(p, obst) for p in polys)
        self_d = min(shapely.distance(polys[i], polys[j]) for i, j in ((0, 1), (0, 2), (1, 2)))
        if abs(dist - MARGIN) < 1e-6 or abs(self_d - W.self_margin) < 1e-6:
            continue
        expect = dist >= MARGIN and all(inner.contains(p) for p in polys) and self_d >= W.self_margin
        got = K.vehicle_free(s, W.a, W.d, *W.geometry(), fr)
        checked += 1
        agree += got == expect
    assert checked > 2900 and agree == checked


def test_fifth_wheel_pair_is_exempt_from_self_collision():
    sc = load_scenario(EXAMPLES / "semi_trailer_dock.toml")
    W, _ = world_of(sc)
    fr = np.empty((2, 6))
    s = np.array([30.0, 20.0, 0.0, 0.0, 0.0])           # the straight rig overlaps by 2.6 m x 2.5 m
    assert K.vehicle_free(s, W.a, W.d, *W.geometry(), fr)
    W2 = dataclasses.replace(W, exempt=np.zeros((2, 2), bool))
    assert not K.vehicle_free(s, W2.a, W2.d, *W2.geometry(), fr)


def test_in_goal_agrees_with_shapely(paper_like):
    rng = np.random.default_rng(1)
    sc, g = paper_like, paper_like.goal
    W, _ = world_of(sc)
    goal = shapely.Polygon(g.polygon(0.1))
    fr = np.empty((3, 6))
    n_in = 0
    for _ in range(2000):
        s = np.array([rng.uniform(42, 47), rng.uniform(31, 33), 0.0, rng.normal(0, 0.1), rng.normal(0, 0.05),
                      rng.normal(0, 0.05)])
        polys = body_polygons(sc, s[None, :])[0]
        expect = all(goal.buffer(1e-9).contains(p) for p in polys) and np.all(np.abs(s[4:]) <= 0.1)
        got = K.in_goal(s, W.a, W.d, W.back, W.front, W.width, g.x, g.y, g.heading, g.length / 2 - 0.1,
                        g.width / 2 - 0.1, g.heading_tolerance, 0.1, fr)
        assert got == expect
        n_in += expect
    assert 100 < n_in < 1900


# ---------------------------------------------------------------------------------------------
# curves

def test_reeds_shepp_curves_end_on_the_goal_pose():
    rng = np.random.default_rng(2)
    for _ in range(40):
        a = rng.uniform([-5, -5, -math.pi], [5, 5, math.pi])
        b = rng.uniform([-10, -10, -math.pi], [10, 10, math.pi])
        r = rng.uniform(0.5, 4.0)
        cs = reeds_shepp.curves(a, b, r)
        assert cs and len(cs[0][0]) <= 5
        assert reeds_shepp.length(*a, *b, r) == pytest.approx(np.sum(np.abs(cs[0][1])))
        for kinds, lens in cs[:3]:
            e = _integrate(a, kinds, lens, r)
            assert np.hypot(*(e[:2] - b[:2])) < 1e-4 and abs(_wrap(e[2] - b[2])) < 1e-4


def test_reeds_shepp_lengths_match_rsplan():
    planner = pytest.importorskip("rsplan.planner", reason="rsplan is not installed: no second RS implementation")
    rng = np.random.default_rng(3)
    for _ in range(100):
        b = rng.uniform([-10, -10, -math.pi], [10, 10, math.pi])
        r = rng.uniform(0.5, 3.0)
        ref = min(sum(abs(s.length) for s in p.segments) for p in planner._solve_path((0, 0, 0), tuple(b), r, 0.05))
        assert reeds_shepp.length(0.0, 0.0, 0.0, *b, r) == pytest.approx(ref, abs=1e-6)


def test_dubins_curves_forwards_and_backwards():
    rng = np.random.default_rng(4)
    for _ in range(40):
        a = rng.uniform([-5, -5, -math.pi], [5, 5, math.pi])
        b = rng.uniform([-10, -10, -math.pi], [10, 10, math.pi])
        r = rng.uniform(0.5, 4.0)
        for sign in (1.0, -1.0):
            kinds, lens = dubins.curves(a, b, r, sign)[0]
            assert np.all(np.sign(lens) == sign)
            e = _integrate(a, kinds, lens, r)
            assert np.hypot(*(e[:2] - b[:2])) < 1e-4 and abs(_wrap(e[2] - b[2])) < 1e-4
            L = dubins.length(*a, *b, r, sign)
            assert L == pytest.approx(np.sum(np.abs(lens))) and L >= reeds_shepp.length(*a, *b, r) - 1e-9
    assert dubins.length(0, 0, 0, -5, 0, 0, 1.0, 1.0) == pytest.approx(5 + 2 * math.pi)   # turn around
    assert dubins.length(0, 0, 0, -5, 0, 0, 1.0, -1.0) == pytest.approx(5.0)              # straight back


# ---------------------------------------------------------------------------------------------
# the examples

CASES = {"semi_trailer_dock.toml": None, "paper_reverse_bay.toml": None, "car_parallel_park.toml": None,
         "three_point_turn.toml": None, "paper_like.toml": "forward"}


@pytest.fixture(scope="module", params=sorted(CASES))
def planned(request):
    d = _doc(request.param)
    if CASES[request.param]:
        d["motion"] = CASES[request.param]
    sc = parse_scenario(d)
    t0 = time.perf_counter()
    path, stats = H.search(sc, margin=MARGIN)
    return request.param, sc, path, stats, time.perf_counter() - t0


def test_example_is_reached(planned):
    name, sc, path, stats, _ = planned
    assert path.reached and stats.outcome == "reached", (name, stats)
    ns = sc.vehicle.n_states
    assert path.states.shape == (len(path.points), ns) and path.direction.shape == (len(path.points) - 1,)
    np.testing.assert_array_equal(path.states[0], sc.start)
    np.testing.assert_array_equal(path.points, path.states[:, :2])
    step = np.hypot(*np.diff(path.points, axis=0).T)
    assert np.all(step > 1e-6) and np.all(step < 0.6) and np.median(step) > 0.15
    g = sc.goal
    final = body_polygons(sc, path.states[-1:])[0]
    assert all(shapely.Polygon(g.polygon(0.0)).contains(p) for p in final)
    assert abs(_wrap(path.states[-1, 3] - g.heading)) <= g.heading_tolerance


def test_example_path_is_collision_free_and_within_bounds(planned):
    name, sc, path, _, _ = planned
    polys = body_polygons(sc, path.states)
    obst = shapely.union_all([shapely.Polygon(o) for o in sc.obstacles])
    assert np.min(shapely.distance(polys, obst)) >= MARGIN - 1e-9
    x0, x1, y0, y1 = sc.workspace
    assert shapely.box(x0, y0, x1, y1).contains(shapely.union_all(polys.ravel()))
    v = sc.vehicle
    if v.n_trailers:
        assert np.max(np.abs(path.states[:, 4:])) <= v.max_articulation
        for i in range(v.n_trailers + 1):
            for j in range(i + 1, v.n_trailers + 1):
                if not v.self_exempt[i, j]:
                    assert np.max(shapely.area(shapely.intersection(polys[:, i], polys[:, j]))) < 1e-9
    assert np.max(np.abs(path.states[1:, 2])) <= v.max_steer


def test_example_path_drives_as_its_directions_say(planned):
    """Each piece moves R0 along (forwards) or against (backwards) the truck's heading, as
    `direction` says; the motion rule of the scenario holds; every run of a path with a cusp is
    at least min_segment long."""
    name, sc, path, stats, _ = planned
    dp = np.diff(path.points, axis=0)
    th = path.states[:-1, 3]
    along = dp[:, 0] * np.cos(th) + dp[:, 1] * np.sin(th)
    assert np.all(np.sign(along) == path.direction)
    if sc.motion == "forward":
        assert np.all(path.direction > 0)
    if sc.motion == "reverse":
        assert np.all(path.direction < 0)
    segs = path.segments(1.0)
    if len(segs) > 1:
        for a, b, _ in segs:
            assert np.sum(np.hypot(*np.diff(path.points[a:b + 1], axis=0).T)) >= 0.95 * stats.tuning.min_segment


def test_example_cusps(planned):
    name, sc, path, _, seconds = planned
    cusps = len(path.segments(1.0)) - 1
    if name == "car_parallel_park.toml":
        assert cusps >= 1
    if name == "three_point_turn.toml":
        assert cusps >= 2


def test_search_is_deterministic():
    sc = load_scenario(EXAMPLES / "car_parallel_park.toml")
    p1, s1 = H.search(sc)
    p2, s2 = H.search(sc)
    np.testing.assert_array_equal(p1.states, p2.states)
    np.testing.assert_array_equal(p1.direction, p2.direction)
    assert s1.expansions == s2.expansions and s1.cost == s2.cost


# ---------------------------------------------------------------------------------------------
# known traps of public trackers

def _empty_lot(start, goal_xy, goal_heading=0.0, size=60.0, motion="any"):
    d = _doc("car_parallel_park.toml")
    d["motion"] = motion
    d["obstacles"] = []
    d["workspace"] = {"x": [-size / 2, size / 2], "y": [-size / 2, size / 2]}
    d["start"] = {"x": start[0], "y": start[1], "heading": start[2]}
    d["goal"] = {"x": goal_xy[0], "y": goal_xy[1], "heading": goal_heading, "length": 5.0, "width": 2.2,
                 "heading_tolerance": 0.1}
    return parse_scenario(d)


def _reverse_length(path):
    step = np.hypot(*np.diff(path.points, axis=0).T)
    return float(np.sum(step[path.direction < 0]))


def test_expansion_cost_charges_reversing_and_direction_changes():
    c = H._Costs(reverse_factor=3.0, switch_penalty=4.0, steer_penalty=0.0, steer_change_penalty=0.0, dmax=0.5)
    assert H.curve_cost(c, [0], [-10.0], 4.0, 2.7) == pytest.approx(30.0)
    assert H.curve_cost(c, [0, 0], [5.0, -5.0], 4.0, 2.7) == pytest.approx(5.0 + 15.0 + 4.0)
    assert H.curve_cost(c, [0], [-5.0], 4.0, 2.7, prev_sgn=1.0) == pytest.approx(15.0 + 4.0)   # the cusp at the node


def test_reverse_penalty_steers_the_analytic_expansion():
    """The goal lies 12 m straight behind the car: the shortest curve is one reverse straight.
    Cheap reversing takes it; expensive reversing must not (a tracker that ranks its expansions
    by length alone reverses anyway)."""
    sc = _empty_lot((6.0, 0.0, 0.0), (-3.75, 0.0))
    cheap, s1 = H.search(sc, reverse_factor=1.0, max_reverse_shot=20.0)
    dear, s2 = H.search(sc, reverse_factor=6.0, max_reverse_shot=20.0, settle_after_goal=10 ** 6)
    assert cheap.reached and dear.reached
    assert _reverse_length(cheap) > 10.0 and np.all(cheap.direction < 0)
    assert _reverse_length(dear) < 0.5 * _reverse_length(cheap)
    assert s2.cost >= 6.0 * _reverse_length(dear) - 1e-6


def test_expansions_never_reverse_further_than_the_cap():
    sc = _empty_lot((20.0, 0.0, 0.0), (-3.75, 0.0))
    t = H.resolve_tuning(sc, {"max_reverse_shot": 6.0})
    assert not H.shot_allowed([0], [-7.0], 0.0, 0.0, 0, t, "any")
    assert H.shot_allowed([0], [-5.0], 0.0, 0.0, 0, t, "any")
    assert H.shot_allowed([0], [-7.0], 0.0, 0.0, 0, t, "reverse")     # motion "reverse": only max_shot
    path, stats = H.search(sc, max_reverse_shot=6.0)
    assert path.reached
    assert all(length <= 6.0 + 1e-6 for sign, length in stats.shot_runs if sign < 0)


def test_no_tiny_runs_at_a_cusp():
    sc = load_scenario(EXAMPLES / "car_parallel_park.toml")
    t = H.resolve_tuning(sc, {})
    assert t.min_segment >= 1.0
    # the shortest curve into the gap from the lane ends with a 0.35 m forward correction: refused
    assert not H.shot_allowed([-1, 1, 1], [-3.17, -2.81, 0.35], 1.0, 9.0, 0, t, "any")
    assert H.shot_allowed([-1, 1], [-3.17, -2.81], 1.0, 9.0, 0, t, "any")
    assert not H.shot_allowed([0], [-3.0], 1.0, 0.5, 0, t, "any")           # turning back after 0.5 m
    assert H.shot_allowed([0], [0.4], 0.0, 0.0, 0, t, "any")                 # a path without cusps may be short


def _pocket_narrower_than_the_car():
    """A pocket narrower than the car (but wide enough for R0's sure clearance, so the 2-D map
    lets the search try) in an open lot."""
    d = _doc("car_parallel_park.toml")
    d["obstacles"] = [{"vertices": [[15.0, -0.95], [26.0, -0.95], [26.0, -3.0], [15.0, -3.0]]},
                      {"vertices": [[15.0, 0.95], [26.0, 0.95], [26.0, 3.0], [15.0, 3.0]]},
                      {"vertices": [[26.0, -3.0], [27.0, -3.0], [27.0, 3.0], [26.0, 3.0]]}]
    d["workspace"] = {"x": [-30.0, 30.0], "y": [-30.0, 30.0]}
    d["start"] = {"x": -20.0, "y": 0.0, "heading": 0.0}
    d["goal"] = {"x": 22.0, "y": 0.0, "heading": 0.0, "length": 7.0, "width": 1.95, "heading_tolerance": 0.1}
    return parse_scenario(d)


def test_unreachable_goal_ends_at_the_expansions_bound():
    """The search is bounded by work: an unreachable pocket ends after exactly max_expansions
    (over every margin) with its best guess, whatever the clock says."""
    sc = _pocket_narrower_than_the_car()
    path, stats = H.search(sc, max_expansions=1500)
    assert not path.reached and stats.outcome == "expansions" and stats.expansions == 1500
    np.testing.assert_array_equal(path.states[0], sc.start)


def test_a_slow_machine_gets_the_same_path():
    """A machine ten times slower (every stop check sleeps) expands the same nodes and returns
    the same best guess: the clock decides nothing."""
    sc = _pocket_narrower_than_the_car()
    fast, s1 = H.search(sc, max_expansions=600)
    naps = []
    slow, s2 = H.search(sc, max_expansions=600, should_stop=lambda: naps.append(time.sleep(0.01)))
    np.testing.assert_array_equal(fast.states, slow.states)
    assert (s1.expansions, s1.nodes, s1.cost) == (s2.expansions, s2.nodes, s2.cost)
    assert len(naps) >= 600 // H.STOP_EVERY                 # it was slowed at every stop check


def test_the_wall_clock_cap_only_cuts_the_search_short():
    """`budget_s` ends a search with Stopped (the run then fails), never with another path."""
    sc = _pocket_narrower_than_the_car()
    with pytest.raises(Stopped, match=r"^search budget of 0.05 s exhausted in phase 1 \(hybrid A\*\)$"):
        H.search(sc, budget_s=0.05, should_stop=lambda: time.sleep(0.01))


def test_walled_off_goal_raises_no_path():
    d = _doc("car_parallel_park.toml")
    d["obstacles"].append({"vertices": [[4.0, 0.0], [12.5, 0.0], [12.5, 0.25], [4.0, 0.25]]})
    d["obstacles"].append({"vertices": [[4.4, 2.1], [12.1, 2.1], [12.1, 2.4], [4.4, 2.4]]})   # a lid on the gap
    with pytest.raises(NoPath, match="cannot be reached"):
        H.hybrid_astar(parse_scenario(d))


def test_should_stop_ends_the_search():
    sc = _empty_lot((-20.0, 0.0, 0.0), (20.0, 5.0), goal_heading=math.pi)
    calls = []

    def stop_on_third():
        calls.append(1)
        return "cancelled" if len(calls) >= 3 else None
    with pytest.raises(Stopped, match=r"^cancelled in phase 1 \(hybrid A\*\)$"):
        H.hybrid_astar(sc, should_stop=stop_on_third)


def test_unknown_tuning_is_refused(paper_like):
    with pytest.raises(TypeError, match="unknown tuning"):
        H.hybrid_astar(paper_like, xy_bins=0.5)


# ---------------------------------------------------------------------------------------------
# tight starts and tight slots (TPCAP, B. Li et al. 2023)

TPCAP = EXAMPLES.parent.parent / "shared" / "data" / "tpcap"


def _tpcap(n):
    if not (TPCAP / f"Case{n}.csv").exists():
        pytest.skip(f"{TPCAP} is absent")
    from rtplan import tpcap
    return parse_scenario(tpcap.convert(TPCAP / f"Case{n}.csv")[0])


def test_a_start_closer_than_the_margin_is_not_no_path():
    """The car starts 0.12 m from a wall, below the 0.2 m margin: the search starts at a margin
    the start allows instead of calling a solvable scene infeasible."""
    sc = _empty_lot((0.0, 0.0, 0.0), (15.0, 0.0))
    d = _doc("car_parallel_park.toml")
    d["motion"], d["workspace"] = "any", {"x": [-30.0, 30.0], "y": [-30.0, 30.0]}
    d["start"], d["goal"] = {"x": 0.0, "y": 0.0, "heading": 0.0}, {"x": 15.0, "y": 0.0, "heading": 0.0, "length": 5.0,
                                                                  "width": 2.2, "heading_tolerance": 0.1}
    w = float(sc.vehicle.width[0])
    d["obstacles"] = [{"vertices": [[-3.0, 0.5 * w + 0.12], [3.0, 0.5 * w + 0.12], [3.0, 0.5 * w + 1.0],
                                    [-3.0, 0.5 * w + 1.0]]}]
    path, stats = H.search(parse_scenario(d))
    assert path.reached and stats.margin < 0.12


def test_tpcap_case20_tight_start_is_reached():
    """TPCAP Case20 starts 0.148 m from an obstacle, and its way out is closed at 0.1 m: it was a
    false NoPath after 1 expansion."""
    sc = _tpcap(20)
    path, stats = H.search(sc)
    assert path.reached and stats.outcome == "reached"
    assert stats.margin <= 0.05


@pytest.mark.parametrize("n", [1, 16])
def test_tpcap_tight_parallel_slot_is_reached(n):
    """A parallel slot 1 m longer than the car: found from inside (`_escape`) and reached."""
    sc = _tpcap(n)
    path, stats = H.search(sc)
    assert path.reached and stats.outcome == "reached" and stats.via_exit, stats
    g = sc.goal
    final = body_polygons(sc, path.states[-1:])[0]
    assert all(shapely.Polygon(g.polygon(0.0)).contains(p) for p in final)
    polys = body_polygons(sc, path.states)
    obst = shapely.union_all([shapely.Polygon(o) for o in sc.obstacles])
    assert np.min(shapely.distance(polys, obst)) >= MARGIN * 0.1 - 1e-9
    dp = np.diff(path.points, axis=0)
    along = dp[:, 0] * np.cos(path.states[:-1, 3]) + dp[:, 1] * np.sin(path.states[:-1, 3])
    assert np.all(np.sign(along) == path.direction)


def test_a_moving_start_cusps_only_once_it_can_have_stopped():
    """The goal lies 15 m straight ahead, but the car is reversing at 1 m/s with |du1/dt| <= 0.125:
    at rest the search drives straight ahead; moving, its first run is backwards and at least
    the stopping distance v^2 / (2 a) = 4 m long before the cusp (longer than the 2 m run rule)."""
    at_rest = _empty_lot((0.0, 0.0, 0.0), (15.0, 0.0))
    path, _ = H.search(at_rest)
    assert path.reached and np.all(path.direction > 0)
    d = _doc("car_parallel_park.toml")
    d["motion"], d["obstacles"] = "any", []
    d["workspace"] = {"x": [-30.0, 30.0], "y": [-30.0, 30.0]}
    d["vehicle"]["max_accel"] = 0.125
    d["start"] = {"x": 0.0, "y": 0.0, "heading": 0.0, "speed": -1.0}
    d["goal"] = {"x": 15.0, "y": 0.0, "heading": 0.0, "length": 5.0, "width": 2.2, "heading_tolerance": 0.1}
    path, _ = H.search(parse_scenario(d))
    assert path.reached
    first, last, sign = path.segments(1.0)[0]
    assert sign < 0 and len(path.segments(1.0)) >= 2
    run = np.sum(np.hypot(*np.diff(path.points[first:last + 1], axis=0).T))
    assert run >= 1.0 ** 2 / (2 * 0.125) - 1e-6
