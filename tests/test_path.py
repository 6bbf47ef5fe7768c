"""Phase 1: the grid path is collision-free at its clearance and fails cleanly when blocked."""
import math
import tomllib

import numpy as np
import pytest
import shapely
from hypothesis import given, settings, strategies as st

from conftest import EXAMPLES, REPO
from rtplan.path import NoPath, r0_target, shortest_path
from rtplan.scenario import parse_scenario


def test_path_keeps_its_clearance(paper_like):
    p = shortest_path(paper_like, kg=5, margin=0.3)
    r = 0.8 + 0.3
    obst = shapely.union_all([shapely.Polygon(o) for o in paper_like.obstacles])
    line = shapely.LineString(p.points)
    assert line.distance(obst) > r - 0.2 / 2 ** 0.5 - 1e-9   # within a grid diagonal of the inflation
    np.testing.assert_allclose(p.points[0], paper_like.start[:2])
    np.testing.assert_allclose(p.points[-1], r0_target(paper_like))
    assert p.length >= np.hypot(*(p.points[-1] - p.points[0]))
    assert p.length == pytest.approx(line.length)


def test_r0_target_centres_the_straightened_vehicle(paper_like):
    # vehicle spans 6.0 m behind R0 and 2.6 m ahead: centre 1.7 m behind R0
    np.testing.assert_allclose(r0_target(paper_like), [42.0 + 1.7, 32.0])


def test_resample_is_equally_spaced_by_arc_length():
    from rtplan.path import Path
    p = Path(np.array([[0.0, 0.0], [6.0, 0.0], [6.0, 4.0]]), 10.0, np.array([6.0, 4.0]), 0, 0)
    C = p.resample(11)                     # every 1 m of arc: 6 along x, then 4 up
    np.testing.assert_allclose(C[:7], np.column_stack([np.arange(7.0), np.zeros(7)]), atol=1e-12)
    np.testing.assert_allclose(C[6:], np.column_stack([np.full(5, 6.0), np.arange(5.0)]), atol=1e-12)


def test_walled_off_goal_has_no_path():
    d = tomllib.loads((EXAMPLES / "paper_like.toml").read_text())
    d["obstacles"].append({"vertices": [[34.0, 29.5], [36.0, 29.5], [36.0, 35.0], [34.0, 35.0]]})
    with pytest.raises(NoPath, match="not reachable"):
        shortest_path(parse_scenario(d))


def test_grid_shape_is_the_grid_phase1_builds(paper_like):
    from rtplan.path import grid_shape
    for kg in (0.5, 2.0, 5.0, 7.3):
        nx, ny = grid_shape(paper_like, kg)
        assert nx * ny == shortest_path(paper_like, kg=kg).grid_nodes


def test_should_stop_ends_phase1_between_chunks(paper_like):
    from rtplan.stopping import Stopped
    calls = []

    def stop_on_third():
        calls.append(1)
        return "cancelled" if len(calls) >= 3 else None
    with pytest.raises(Stopped, match=r"^cancelled in phase 1 \(path\)$"):
        shortest_path(paper_like, kg=5, should_stop=stop_on_third)
    assert len(calls) == 3
    # a callable that never stops changes nothing
    a, b = shortest_path(paper_like, kg=5), shortest_path(paper_like, kg=5, should_stop=lambda: None)
    np.testing.assert_array_equal(a.points, b.points)


def test_margin_ladder():
    from rtplan.path import margins_to_try
    assert margins_to_try(0.3) == [0.3, 0.15, 0.075, 0.02]
    assert margins_to_try(0.02) == [0.02]


def test_a_gap_narrower_than_the_wished_margin_is_still_a_way_through(paper_like):
    """A box in the corridor to the goal (as `rtplan drive --obstacle-at` places one) leaves gaps
    of 1.9 m: no way at the wished 0.3 m margin (2.2 m needed), one at a smaller margin of the
    ladder, and the path keeps that margin's clearance (shapely, within a grid diagonal)."""
    d = tomllib.loads((EXAMPLES / "paper_like.toml").read_text())
    d["obstacles"].append({"vertices": [[23.0, 30.9], [25.0, 30.9], [25.0, 33.1], [23.0, 33.1]]})
    sc = parse_scenario(d)
    p = shortest_path(sc, kg=5, margin=0.3)
    assert p.margin < 0.3
    obst = shapely.union_all([shapely.Polygon(o) for o in sc.obstacles])
    gap_needed = 2 * (0.8 + p.margin)
    assert gap_needed <= 1.9 + 0.2                                  # it can only have passed a 1.9 m gap at this margin
    assert shapely.LineString(p.points).distance(obst) > 0.8 + p.margin - 0.2 / 2 ** 0.5 - 1e-9
    # the same scene at the margin it found gives the same path: the ladder only goes on when blocked
    np.testing.assert_array_equal(shortest_path(sc, kg=5, margin=p.margin).points, p.points)


def _gap_scene(gap: float, at: float):
    """A car (tiny_car.toml) in the left half of a 30 x 12 m workspace, its goal in the right half,
    a wall at x = 15 with one gap of `gap` metres whose centre is `at` metres up."""
    from dataclasses import replace
    from rtplan.scenario import Goal, load_scenario
    sc = load_scenario(REPO / "rtplan" / "data" / "tiny_car.toml")
    lo, hi = at - gap / 2, at + gap / 2
    wall = [np.array([[15.0, 0.0], [15.5, 0.0], [15.5, lo], [15.0, lo]]),
            np.array([[15.0, hi], [15.5, hi], [15.5, 12.0], [15.0, 12.0]])]
    start = sc.start.copy()
    start[:4] = [5.0, 6.0, 0.0, 0.0]
    return replace(sc, workspace=(0.0, 30.0, 0.0, 12.0), obstacles=[w for w in wall if np.ptp(w[:, 1]) > 0],
                   start=start, goal=Goal(24.0, 6.0, 0.0, 6.0, 3.0, 0.3))


def _shapely_reaches(sc) -> bool:
    """The exact reference: is R0's start in the same piece as the goal rectangle of the workspace
    less every obstacle grown by R0's sure clearance (the truck's half width, rear overhang or
    front extent, the least)?"""
    v, g = sc.vehicle, sc.goal
    r = min(0.5 * v.width[0], -v.back[0], v.front[0])
    x0, x1, y0, y1 = sc.workspace
    free = shapely.box(x0, y0, x1, y1).buffer(-r).difference(
        shapely.union_all([shapely.Polygon(o).buffer(r) for o in sc.obstacles]))
    piece = next(p for p in getattr(free, "geoms", [free]) if p.covers(shapely.Point(sc.start[:2])))
    e = np.array([np.cos(g.heading), np.sin(g.heading)])
    n = np.array([-e[1], e[0]])
    c = np.array([g.x, g.y])
    box = shapely.Polygon([c + sa * g.length / 2 * e + sb * g.width / 2 * n for sa, sb in ((1, 1), (-1, 1), (-1, -1), (1, -1))])
    return piece.intersects(box)


@settings(max_examples=40, deadline=None)
@given(gap=st.floats(0.3, 4.0), at=st.floats(2.5, 9.5))
def test_the_proof_of_no_plan_is_sound_against_shapely(gap, at):
    """r0_cannot_reach_goal says "no plan" only where the exact free space (shapely) has no way
    from the start to the goal; and it does say so for every gap narrower than R0's sure
    clearance allows by more than the grid's relaxation (1.42 cells of 0.25 m)."""
    from rtplan.path import r0_cannot_reach_goal
    sc = _gap_scene(gap, at)
    v = sc.vehicle
    r = min(0.5 * v.width[0], -v.back[0], v.front[0])
    proved = r0_cannot_reach_goal(sc)
    if proved:
        assert not _shapely_reaches(sc)
    if gap < 2 * r - 2 * 0.71 * 0.25 - 1e-6:
        assert proved
    if gap > 2 * r + 0.05:
        assert not proved


@given(st.floats(-10.0, 10.0), st.floats(-3.1, 3.1), st.integers(-3, 3))
@settings(max_examples=50, deadline=None)
def test_continued_moves_headings_by_whole_turns_to_the_nearest(heading, offset, turns):
    """`path.continued`: every row moved by the same 2 pi k, the first heading within pi of the
    given one, and nothing else changed."""
    from rtplan.path import continued
    S = np.array([[1.0, 2.0, 0.1, heading + offset + 2 * math.pi * turns, 0.2],
                  [1.5, 2.1, 0.0, heading + offset + 2 * math.pi * turns + 0.05, 0.1]])
    out = continued(S, heading)
    shift = out[:, 3] - S[:, 3]
    assert np.allclose(shift, shift[0]) and abs(shift[0] / (2 * math.pi) - round(shift[0] / (2 * math.pi))) < 1e-9
    assert abs(out[0, 3] - heading) <= math.pi + 1e-9
    assert np.array_equal(np.delete(out, 3, axis=1), np.delete(S, 3, axis=1))
