"""Phase 1: shortest path of R0 on a grid (the paper's Section 2.3.1, Dijkstra).

The workspace is sampled with k_g nodes per metre; a node is free when its exact distance to
every obstacle (and to the workspace border) exceeds the vehicle's half width plus a margin.
Free nodes are joined 8-connected and searched with Dijkstra on a sparse graph
(scipy.sparse.csgraph).

What we changed: the paper builds a dense N x N transition matrix (64 GB for k_g = 5 on its
case); the sparse graph holds 8 edges a node (a few MB).  The path starts with a short straight
departure along the start heading and ends with a straight approach along the goal heading
(the length of the straightened vehicle), so the trailers arrive aligned.  An edge costs its
length times (1 + w_clear (1 - slack / slack_pref)) while its clearance slack beyond the
inflation radius is below slack_pref: the path keeps to the middle of gaps where it can, which
leaves room for the trailers' off-tracking at corners (the shortest path hugs every corner).
The grid staircase is then smoothed by a moving average over about 1.5 m.

The margin is a wish, not a verdict (as in the hybrid A*): when the goal area is not reachable
at `margin`, the search runs again at the smaller margins of `margins_to_try` (half, quarter, then
MIN_MARGIN) on the same clearances; NoPath only when it is unreachable at the smallest.  A gap
narrower than the vehicle plus twice the wished margin (an obstacle that appeared on the path,
a tight yard) is then still a way through; the later phases keep every body clear exactly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from .scenario import Scenario
from .stopping import ShouldStop, check

CLEARANCE_CHUNK = 65536    # grid points per clearance computation between stop checks
MIN_MARGIN = 0.02          # the smallest margin of a ladder (`margins_to_try`) [m]


class NoPath(Exception):
    """Phase 1 found no collision-free path: the scenario admits no plan at this clearance."""


@dataclass(frozen=True)
class Path:
    """Phase 1's result: a polyline of R0 from the start to the goal area.

    The grid search gives points only, driven in the scenario's one direction.  A search over
    the whole vehicle (`rtplan.hybrid_astar`) also gives the vehicle's state at every point and
    the sign of motion of every piece; a change of sign is a cusp (the vehicle stops there).
    """

    points: np.ndarray   # (k, 2) polyline of R0 from the start to the R0 target
    length: float
    target: np.ndarray   # R0 target in the goal area
    grid_nodes: int
    free_nodes: int
    states: np.ndarray | None = None      # (k, ns) whole-vehicle states at the points, or None
    direction: np.ndarray | None = None   # (k - 1,) +1 / -1 per piece, or None: the scenario's sign
    reached: bool = True                  # False: a search's best attempt when its budget ran out
    margin: float = math.nan              # the clearance margin it was found at [m]

    def directions(self, sign: float) -> np.ndarray:
        """(k - 1,) sign of motion of every piece (`sign` everywhere when the path has none)."""
        k = len(self.points)
        return np.full(k - 1, float(sign)) if self.direction is None else np.asarray(self.direction, float)

    def segments(self, sign: float) -> list[tuple[int, int, float]]:
        """(first point, last point, sign) of every stretch of one direction, in order; the last
        point of one segment is the first of the next (the cusp)."""
        dirs = self.directions(sign)
        cuts = [0] + [i + 1 for i in range(len(dirs) - 1) if dirs[i + 1] != dirs[i]] + [len(dirs)]
        return [(cuts[j], cuts[j + 1], float(dirs[cuts[j]])) for j in range(len(cuts) - 1)]

    def resample(self, n: int) -> np.ndarray:
        """n points equally spaced by arc length along the polyline (the C_n of Eqs. 15, 21)."""
        seg = np.hypot(*np.diff(self.points, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        q = np.linspace(0.0, s[-1], n)
        return np.column_stack([np.interp(q, s, self.points[:, 0]), np.interp(q, s, self.points[:, 1])])


def continued(S: np.ndarray, heading: float) -> np.ndarray:
    """States S (rows [x, y, steer, heading, ...]) with their headings moved by the whole turns
    (2 pi k) that bring the first one nearest `heading`, so that a path joined from pieces found
    from different ends has one continuous heading.  Phases 2-6 read a path's states as one
    motion: a jump of 2 pi where a way out of the goal (its heading continuous from the goal's)
    meets a leg from the start made their guess and their goal heading a full turn apart
    (trailer-docks yards 15, 23, 29 and 99 stalled on every attempt from such ways in)."""
    out = np.array(S, float)
    out[:, 3] += 2 * math.pi * round((heading - float(out[0, 3])) / (2 * math.pi))
    return out


def margins_to_try(margin: float, smallest: float = MIN_MARGIN) -> list[float]:
    """The margins of the ladder, largest first: margin, its half, its quarter, then `smallest`."""
    out = [m for m in (margin, 0.5 * margin, 0.25 * margin) if m > smallest + 1e-9]
    return out + [min(margin, smallest)]


def motion_sign(scenario: Scenario) -> float:
    """+1 when the vehicle drives forward into the goal, -1 when it reverses in."""
    return -1.0 if scenario.motion == "reverse" else 1.0


def r0_target(scenario: Scenario) -> np.ndarray:
    """R0 where the straightened vehicle is centred in the goal rectangle (heading = goal heading)."""
    rear, front = scenario.vehicle.straight_extent()
    g = scenario.goal
    e = np.array([math.cos(g.heading), math.sin(g.heading)])
    return np.array([g.x, g.y]) - 0.5 * (front - rear) * e


def bounds_of(scenario: Scenario) -> tuple[float, float, float, float]:
    if scenario.workspace is not None:
        return scenario.workspace
    pts = [scenario.start[:2], np.array([scenario.goal.x, scenario.goal.y])] + scenario.obstacles
    allp = np.vstack([np.atleast_2d(p) for p in pts])
    lo, hi = allp.min(axis=0) - 15.0, allp.max(axis=0) + 15.0
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


class Clearance:
    """Exact distance from points to the nearest obstacle or workspace border."""

    def __init__(self, scenario: Scenario):
        self.obst = shapely.union_all([shapely.Polygon(o) for o in scenario.obstacles]) if scenario.obstacles else None
        self.ws = scenario.workspace

    def __call__(self, pts: np.ndarray) -> np.ndarray:
        d = np.full(len(pts), np.inf)
        if self.obst is not None:
            d = shapely.distance(shapely.points(pts), self.obst)
            d = np.where(shapely.contains_xy(self.obst, pts[:, 0], pts[:, 1]), -1.0, d)
        if self.ws is not None:
            x0, x1, y0, y1 = self.ws
            d = np.minimum(d, np.minimum.reduce([pts[:, 0] - x0, x1 - pts[:, 0], pts[:, 1] - y0, y1 - pts[:, 1]]))
        return d


def grid_shape(scenario: Scenario, kg: float) -> tuple[int, int]:
    """(nx, ny) of the Phase 1 grid at kg nodes per metre, without building it (np.arange's length)."""
    x0, x1, y0, y1 = bounds_of(scenario)
    hstep = 1.0 / kg
    return (max(0, math.ceil((x1 + 1e-9 - x0) / hstep)), max(0, math.ceil((y1 + 1e-9 - y0) / hstep)))


def grid_points(scenario: Scenario, step: float) -> tuple[np.ndarray, int, int]:
    """The points (nx * ny, 2) of a grid over the planning area at `step` metres (x-major, as
    `grid_shape` counts them), and nx, ny."""
    x0, x1, y0, y1 = bounds_of(scenario)
    xs = np.arange(x0, x1 + 1e-9, step)
    ys = np.arange(y0, y1 + 1e-9, step)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return np.column_stack([gx.ravel(), gy.ravel()]), len(xs), len(ys)


def grid_graph(slack: np.ndarray, step: float, factor=None, should_stop: ShouldStop | None = None,
               where: str = "phase 1 (path)"):
    """The 8-connected graph (CSR) between the grid points with slack > 0 (slack (nx, ny)): an
    edge costs its length, times factor(mean slack of its ends) when a factor is given."""
    nx, ny = slack.shape
    idx = np.arange(nx * ny).reshape(nx, ny)
    rows, cols, w = [], [], []
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):   # each undirected 8-neighbour pair once
        check(should_stop, where)
        jlo, jhi = max(0, -dj), ny - max(0, dj)
        sa, ia = slack[0:nx - di, jlo:jhi], idx[0:nx - di, jlo:jhi]
        sb, ib = slack[di:nx, jlo + dj:jhi + dj], idx[di:nx, jlo + dj:jhi + dj]
        m = (sa > 0) & (sb > 0)
        rows.append(ia[m])
        cols.append(ib[m])
        length = step * math.hypot(di, dj)
        w.append(np.full(int(m.sum()), length) if factor is None else length * factor(0.5 * (sa[m] + sb[m])))
    rows, cols, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    return coo_matrix((w, (rows, cols)), shape=(nx * ny, nx * ny)).tocsr()


def sure_clearance(vehicle, body: int = 0) -> float:
    """The radius of the disc round body `body`'s reference point (R0 for the truck, the axle of a
    trailer) that lies inside its rectangle: min(half width, rear overhang, front extent).  A
    collision-free body keeps its reference point at least this far from every obstacle."""
    return min(0.5 * float(vehicle.width[body]), -float(vehicle.back[body]), float(vehicle.front[body]))


def _clearances(clear: Clearance, pts: np.ndarray, should_stop: ShouldStop | None) -> np.ndarray:
    """clear(pts), a CLEARANCE_CHUNK at a time between stop checks."""
    dist = np.empty(len(pts))
    for lo in range(0, len(pts), CLEARANCE_CHUNK):
        check(should_stop, "phase 1 (path)")
        dist[lo:lo + CLEARANCE_CHUNK] = clear(pts[lo:lo + CLEARANCE_CHUNK])
    return dist


def r0_cannot_reach_goal(scenario: Scenario, res: float = 0.25, should_stop: ShouldStop | None = None) -> bool:
    """A proof that the scenario has no plan (True), or no verdict (False): R0 cannot get from
    the start into the goal rectangle round the obstacles.

    R0 keeps a sure clearance r (`sure_clearance`: the disc of radius r round R0 lies inside the
    truck's rectangle), so along any plan R0 stays at least r
    from every obstacle and the workspace border.  On a grid of step `res`, a point is free when
    its clearance exceeds r - 0.71 res: every point R0 passes lies within half a cell diagonal of
    a grid point, which is then free, and the cells a continuous curve passes through are
    8-neighbours in turn.  The free grid's 8-connected components therefore over-approximate
    R0's reachable set: no free grid point within 0.71 res of the goal rectangle in the start's
    component means no plan.  (Without a workspace, `bounds_of` keeps 15 m of free ring round
    everything, so no way round lies off the grid.)  The hybrid A* and the grid path are limited
    by their resolution: that they ran out is not such a proof."""
    g = scenario.goal
    r = sure_clearance(scenario.vehicle)
    pts, nx, ny = grid_points(scenario, res)
    slack = _clearances(Clearance(scenario), pts, should_stop) - (r - 0.71 * res)
    free = slack > 0
    d0 = np.sum((pts - scenario.start[:2]) ** 2, axis=1)
    src = int(np.argmin(np.where(free, d0, np.inf)))
    if not free[src] or d0[src] > (0.71 * res) ** 2:
        return False
    G = grid_graph(slack.reshape(nx, ny), res, should_stop=should_stop)
    check(should_stop, "phase 1 (path)")
    dist = dijkstra(G, directed=False, indices=src)
    e = np.array([math.cos(g.heading), math.sin(g.heading)])
    rel = pts - np.array([g.x, g.y])
    in_goal = ((np.abs(rel @ e) <= 0.5 * g.length + 0.71 * res)
               & (np.abs(rel @ np.array([-e[1], e[0]])) <= 0.5 * g.width + 0.71 * res))
    return not bool(np.any(np.isfinite(dist[in_goal & free])))


def _segment_free(clear: Clearance, p, q, r, step) -> bool:
    n = max(2, int(math.ceil(np.hypot(*(q - p)) / step)) + 1)
    s = np.linspace(0.0, 1.0, n)[:, None]
    return bool(np.all(clear(p + s * (q - p)) > r))


def shortest_path(scenario: Scenario, kg: float = 5.0, margin: float = 0.3, w_clear: float = 2.0,
                  slack_pref: float = 2.0, should_stop: ShouldStop | None = None) -> Path:
    """Phase 1.  Raises NoPath when start and goal are not connected at any margin of the ladder
    (module docstring), and `stopping.Stopped` when `should_stop` asks to stop (checked between
    chunks of the grid)."""
    where = "phase 1 (path)"
    check(should_stop, where)
    half = 0.5 * float(np.max(scenario.vehicle.width))
    pts, nx, ny = grid_points(scenario, 1.0 / kg)
    clear = Clearance(scenario)
    dist = _clearances(clear, pts, should_stop)
    reasons = []
    for m in margins_to_try(margin):
        try:
            return _shortest_at(scenario, kg, half + m, m, pts, dist.reshape(nx, ny), clear, w_clear, slack_pref,
                                should_stop)
        except NoPath as e:
            reasons.append(str(e))
    raise NoPath(reasons[0] if len(reasons) == 1 else f"{reasons[0]}, nor at any margin down to "
                 f"{min(margin, MIN_MARGIN)} m")


def _shortest_at(scenario: Scenario, kg: float, r: float, margin: float, pts: np.ndarray, dist: np.ndarray,
                 clear: Clearance, w_clear: float, slack_pref: float, should_stop: ShouldStop | None) -> Path:
    """The grid path at one inflation radius r (= half width + margin) over the grid `pts` whose
    clearances are `dist` (nx, ny); NoPath when the goal area is not reachable at r."""
    where = "phase 1 (path)"
    veh = scenario.vehicle
    hstep = 1.0 / kg
    nx, ny = dist.shape
    slack = dist - r
    free = slack > 0
    G = grid_graph(slack, hstep, lambda mid: 1.0 + w_clear * np.maximum(0.0, 1.0 - mid / slack_pref), should_stop,
                   where)

    sgn = motion_sign(scenario)
    start = scenario.start[:2].copy()
    th0 = scenario.start[3]
    target = r0_target(scenario)
    g = scenario.goal
    rear, front = veh.straight_extent()
    eg = np.array([math.cos(g.heading), math.sin(g.heading)])
    e0 = np.array([math.cos(th0), math.sin(th0)])
    # straight departure and approach legs (kept only where they are free)
    depart = start + sgn * min(3.0, rear + front) * e0
    approach = target - sgn * (rear + front) * eg
    head = [start] + ([depart] if _segment_free(clear, start, depart, r, hstep / 2) else [])
    tail = ([approach] if _segment_free(clear, approach, target, r, hstep / 2) else []) + [target]

    flat_free = free.ravel()
    fidx = np.flatnonzero(flat_free)
    if fidx.size == 0:
        raise NoPath(f"no grid node has {r:.2f} m clearance from the obstacles")

    def nearest_free(p):
        d2 = np.sum((pts[fidx] - p) ** 2, axis=1)
        return int(fidx[int(np.argmin(d2))])

    s_node, t_node = nearest_free(head[-1]), nearest_free(tail[0])
    check(should_stop, where)
    dist, pred = dijkstra(G, directed=False, indices=s_node, return_predecessors=True)
    if not np.isfinite(dist[t_node]):
        raise NoPath(f"the goal area is not reachable with {r:.2f} m clearance (vehicle half width + {margin} m)")
    chain = [t_node]
    while chain[-1] != s_node:
        chain.append(int(pred[chain[-1]]))
    grid_pts = pts[np.array(chain[::-1])]
    win = max(1, int(round(1.5 * kg)))
    if len(grid_pts) > 2 * win + 1:
        kern = np.ones(2 * win + 1) / (2 * win + 1)
        padded = np.vstack([np.repeat(grid_pts[:1], win, 0), grid_pts, np.repeat(grid_pts[-1:], win, 0)])
        smooth = np.column_stack([np.convolve(padded[:, j], kern, mode="valid") for j in range(2)])
        ok = clear(smooth) > r
        grid_pts = np.where(ok[:, None], smooth, grid_pts)
    grid_pts = np.vstack([grid_pts[:-1:max(1, int(round(0.5 * kg)))], grid_pts[-1:]])
    raw = np.vstack(head + [grid_pts] + tail)
    keep = np.concatenate([[True], np.hypot(*np.diff(raw, axis=0).T) > 1e-9])
    out = raw[keep]
    P = np.array(out)
    length = float(np.sum(np.hypot(*np.diff(P, axis=0).T)))
    return Path(P, length, target, nx * ny, int(flat_free.sum()), margin=margin)
