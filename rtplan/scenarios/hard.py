"""The "hard" family of seeded random yards: forward-solvable by construction, from a driven witness.

`hard_yard(seed, n_trailers=None, slot=None)` builds one yard; `hard_scenario(seed, n_trailers)`
returns its scenario document (rtplan.scenario/1, the keys of ../shared/spec/formats.md only).
Where the kind family (rtplan.scenarios.random) draws a corridor as a polyline and trusts its
width, this one *drives* the corridor first, so that a forward plan is known to exist:

1. Vehicle.  A truck (wheelbase 2-3.5 m, width 1.6-2.0 m, drawbar hitch 0.3-1.2 m behind its rear
   axle) and 0-3 drawbar trailers (length 2.2-4.5 m).  Each trailer but the last is on-axle
   (hitch_offset 0) or off-axle (hitch_offset 0.5-1.5 m) at random; the gap between a body and
   the next one's front is at least 0.5 m when straight.
2. Start.  R0 anywhere, any heading; every articulation drawn within +-0.35 rad (the limit is
   max_articulation = 60 deg) and a small steering angle; redrawn until the bodies do not overlap.
3. Witness.  A control program: speed ramps from rest to a cruise speed (1-2 m/s), the steering
   command moves by linear ramps (2-3 s) between straight legs and constant-curvature turns of
   radius 7-14 m (grown with the trailer count), and the speed ramps to rest at the end.  The legs:
   a departure straight; one free turn of up to 100 deg (or none); an aisle straight; then the
   slot manoeuvre of the yard's `slot` kind:
     * "perpendicular": a 90 deg turn out of the aisle into the slot;
     * "angled": a 30-60 deg turn into the slot;
     * "parallel": an S (turn by 20-35 deg and back) that moves the vehicle sideways from the aisle
       onto the kerb lane, entered forward along the kerb direction;
   and a final straight of twice the vehicle's length plus 3 m, which straightens the trailers.
   The program is integrated with RK4 (first-order hold controls at 0.1 s nodes, 0.02 s steps): the
   general N-trailer model of formats.md, by the planner's own kernel (rtplan.kernels.rk4_interval)
   on the planner's own reading of the vehicle (rtplan.scenario.Vehicle); footprints are
   rtplan.kernels.footprints.  The result is a plan (`witness_plan`) that
   ../shared/tools/verify_plan.py can check like any other.
4. Checks on the witness: steering and articulation within their bounds (articulation with 0.05 rad
   to spare), no two bodies closer than 0.05 m at any node (self-collision).  A failed check
   redraws steps 2-3 (up to 20 attempts).
5. Goal.  The rectangle centred on the straightened vehicle at the witness's final pose, along its
   heading: longer than the vehicle by 2-3.5 m, wider by 1.0-1.6 m; heading tolerance 0.25-0.5 rad.
   The final footprint must lie inside it with 0.1 m to spare (else: redraw).
6. Corridor.  The union of every body's footprint over the witness, buffered by c_narrow
   (0.5-0.8 m): no obstacle may touch it, nor the goal rectangle grown by 0.1 m.
7. Obstacles, all convex, each pushed away from the corridor (bisection on its offset) until clear,
   and dropped when that takes more than a few metres or it would touch another obstacle:
     * the slot's surroundings, in the goal's frame: for perpendicular and angled slots the
       neighbouring slots of the row (parked-vehicle boxes, pitched along the aisle) and a kerb
       strip beyond the slot's far end; for parallel slots a kerb strip along the slot's outer side
       and parked boxes ahead of and behind the slot;
     * narrow passages: 1-3 gates, irregular polygons on both sides of the witness path, pushed
       out to the corridor's edge (a passage c_narrow wider than the swept path on either side);
     * clutter: irregular convex polygons (3-8 vertices: a convex hull of points on a jittered,
       rotated ellipse) anywhere in the yard, kept c_clutter (0.9-1.5 m) clear of the swept path.
8. Workspace: the swept path's bounding box grown by 3-6 m (so the witness stays inside).

A yard is forward-feasible by construction when the checks of steps 4-5 pass: the witness itself is
a plan of it.  After 20 failed attempts the last draw is returned with `forward_feasible = False`;
the robustness bench counts such yards apart, never as a success or failure of the planner.
The planner is told none of this (not the corridor, not the witness, not the slot kind).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely
import shapely.affinity
import shapely.geometry

from .. import kernels as K
from ..scenario import SCHEMA, Vehicle, parse_scenario

SLOTS = ("perpendicular", "angled", "parallel")
DT_NODE = 0.1           # witness node spacing [s]
SUBSTEPS = 5            # RK4 steps per node
ATTEMPTS = 20           # redraws before a yard is marked forward_feasible = False
ART_SPARE = 0.05        # articulation the witness keeps below the bound [rad]
SELF_GAP = 0.05         # closest two bodies of the witness may come [m]
GOAL_SPARE = 0.1        # the witness's final footprint lies this far inside the goal [m]


@dataclass
class HardYard:
    doc: dict                       # the scenario document (rtplan.scenario/1)
    slot: str                       # one of SLOTS
    forward_feasible: bool          # the witness passed its checks (else: count the yard apart)
    attempts: int
    witness: dict                   # t, X (nodes, 4 + N states), U (nodes, 2 controls)
    corridor: shapely.Geometry      # the swept footprint of the witness, buffered by c_narrow
    swept: shapely.Geometry = field(repr=False, default=None)
    problems: list[str] = field(default_factory=list)   # why the last draw's witness failed


# ---------------------------------------------------------------------------------------------
# 1. vehicle and 2. start

def drawbar_vehicle(rng: np.random.Generator, n: int) -> dict:
    """The [vehicle] table of step 1: a truck and n drawbar trailers."""
    truck = {"wheelbase": round(float(rng.uniform(2.0, 3.5)), 3), "hitch_offset": round(float(rng.uniform(0.3, 1.2)), 3),
             "front_overhang": round(float(rng.uniform(0.5, 1.0)), 3), "rear_overhang": 0.0,
             "width": round(float(rng.uniform(1.6, 2.0)), 3)}
    # the truck's rear reaches a little behind its drawbar hitch or stops short of it
    truck["rear_overhang"] = round(float(rng.uniform(0.3, truck["hitch_offset"] + 0.2)), 3)
    trailers = []
    a_prev, back_prev = truck["hitch_offset"], truck["rear_overhang"]
    for i in range(n):
        d = round(float(rng.uniform(2.2, 4.5)), 3)
        last = i == n - 1
        a = 0.0 if (last or rng.random() < 0.5) else round(float(rng.uniform(0.5, 1.5)), 3)
        # its front stops at least 0.5 m behind the body ahead (straight): d - front >= back_prev - a_prev + 0.5
        front_max = d - (back_prev - a_prev) - 0.5
        front = round(float(min(rng.uniform(0.8, 2.0), front_max)), 3)
        if front < 0.3:                     # a long drawbar: the body starts well behind the hitch
            front = round(float(front_max), 3)
        back = round(float(rng.uniform(0.4, 1.0) + (a if a > 0 else 0.0) * rng.uniform(0.0, 0.6)), 3)
        trailers.append({"length": d, "hitch_offset": a, "front_overhang": front, "rear_overhang": back,
                         "width": round(float(min(truck["width"] + 0.2, rng.uniform(1.5, 2.1))), 3),
                         "coupling": "drawbar"})
        a_prev, back_prev = a, back
    return {"steer_time_constant": round(float(rng.uniform(0.2, 0.6)), 3), "max_steer": 1.0471975511965976,
            "max_speed": round(float(rng.uniform(2.5, 3.0)), 3), "max_articulation": 1.0471975511965976,
            "truck": truck, "trailers": trailers}


def vehicle_model(v: dict) -> Vehicle:
    """The planner's own reading of a generated [vehicle] table: rtplan.scenario's `Vehicle`
    (the kernels' parameter arrays), parsed from a document that holds nothing else of note."""
    n = len(v["trailers"])
    doc = {"schema": SCHEMA, "vehicle": v, "start": {"x": 0.0, "y": 0.0, "heading": 0.0, "articulation": [0.0] * n},
           "goal": {"x": 0.0, "y": 0.0, "length": 1e3, "width": 1e3}}
    return parse_scenario(doc).vehicle


def body_polygons(p: Vehicle, s: np.ndarray) -> list[shapely.Polygon]:
    """The truck's and each trailer's rectangle at state s = [x, y, steer, heading, phi_1..phi_N]
    (rtplan.kernels.footprints)."""
    return list(shapely.polygons(K.footprints(np.asarray(s, float), p.a, p.d, p.back, p.front, p.width)))


def self_clear(polys: list[shapely.Polygon], gap: float, rides_over=()) -> bool:
    """No two bodies closer than `gap`, but a fifth-wheel trailer (rides_over[i]: trailer i + 1
    rides over body i, `Vehicle.fifth_wheel`) and the body that tows it, which overlap by design
    (formats.md)."""
    return all(polys[i].distance(polys[j]) >= gap for i in range(len(polys)) for j in range(i + 1, len(polys))
               if not (j == i + 1 and i < len(rides_over) and rides_over[i]))


def _start(rng: np.random.Generator, p: Vehicle) -> np.ndarray:
    n = len(p.d)
    for _ in range(50):
        s = np.array([0.0, 0.0, float(rng.uniform(-0.15, 0.15)), float(rng.uniform(-math.pi, math.pi))]
                     + [float(rng.uniform(-0.35, 0.35)) for _ in range(n)])
        if self_clear(body_polygons(p, s), SELF_GAP):
            return s
    s[4:] = 0.0
    return s


# ---------------------------------------------------------------------------------------------
# 3. the witness: a control program, integrated

def _program(rng: np.random.Generator, p: Vehicle, slot: str, length: float) -> tuple[list, list, float, float]:
    """The control program: knots (t, steer command) and (t, speed), both piecewise linear; the
    side (+1 left, -1 right) the slot manoeuvre turns to, and the time it begins (the aisle's end)."""
    n = len(p.d)
    v = float(rng.uniform(1.0, 2.0))
    ramp = float(rng.uniform(2.0, 3.0))                 # steering ramp time [s]
    t_acc = 2.0                                         # speed ramp time [s]
    r_lo = 7.0 + 1.5 * n
    steer_knots = [(0.0, 0.0)]
    t = t_acc + float(rng.uniform(1.0, 4.0)) / v        # departure straight (speed ramp included)

    def straight(dist: float):
        nonlocal t
        t += dist / v
        steer_knots.append((t, 0.0))

    def turn(angle: float):
        """A signed heading change at a radius drawn in [r_lo, r_lo + 6]."""
        nonlocal t
        radius = float(rng.uniform(r_lo, r_lo + 6.0))
        delta = math.atan(p.d0 / radius) * (1 if angle > 0 else -1)
        # heading rate v tan(delta) / d0 over the hold plus (about) one ramp
        hold = max(0.0, abs(angle) * p.d0 / (v * abs(math.tan(delta))) - ramp)
        steer_knots.append((t + ramp, delta))
        steer_knots.append((t + ramp + hold, delta))
        t += 2 * ramp + hold
        steer_knots.append((t, 0.0))

    steer_knots.append((t, 0.0))
    if rng.random() < 0.7:
        turn(float(rng.choice([-1, 1]) * rng.uniform(0.3, 1.75)))
        straight(float(rng.uniform(2.0, 6.0)))
    straight(float(rng.uniform(4.0, 10.0)))            # the aisle
    t_slot = t
    side = float(rng.choice([-1, 1]))
    if slot == "perpendicular":
        turn(side * math.pi / 2)
    elif slot == "angled":
        turn(side * float(rng.uniform(math.pi / 6, math.pi / 3)))
    else:
        beta = side * float(rng.uniform(0.35, 0.6))
        turn(beta)
        straight(float(rng.uniform(0.0, 1.5)))
        turn(-beta)
    straight(2 * length + 3.0)                         # straightens the trailers; the speed ramps down in it
    t_end = t
    speed_knots = [(0.0, 0.0), (t_acc, v), (t_end - t_acc, v), (t_end, 0.0)]
    return steer_knots, speed_knots, side, t_slot


def _integrate(p: Vehicle, s0: np.ndarray, steer_knots: list, speed_knots: list) -> dict:
    t_end = speed_knots[-1][0]
    t = np.arange(0.0, t_end + 1e-9, DT_NODE)
    if t[-1] < t_end - 1e-9:
        t = np.append(t, t_end)
    st, sv = np.array(steer_knots), np.array(speed_knots)
    U = np.column_stack([np.interp(t, sv[:, 0], sv[:, 1]), np.interp(t, st[:, 0], st[:, 1])])
    X = np.empty((len(t), len(s0)))
    X[0] = s = np.array(s0, float)
    for k in range(len(t) - 1):
        X[k + 1] = s = rk4_interval(p, s, U[k], U[k + 1], t[k + 1] - t[k])
    return {"t": t, "X": X, "U": U}


def rk4_interval(p: Vehicle, s: np.ndarray, u_a: np.ndarray, u_b: np.ndarray, dt: float,
                 substeps: int = SUBSTEPS) -> np.ndarray:
    """The state `dt` after s under controls that move linearly from u_a to u_b (first-order
    hold between two nodes): `substeps` classical RK4 steps of rtplan.kernels.rk4_interval."""
    s = np.asarray(s, float)
    out, subs = np.empty(s.shape[0]), np.empty((substeps, s.shape[0]))
    K.rk4_interval(s, np.asarray(u_a, float), np.asarray(u_b, float), float(dt), substeps, p.d0, p.tau, p.a, p.d,
                   out, subs)
    return out


def _witness_problems(p: Vehicle, w: dict) -> list[str]:
    X = w["X"]
    out = []
    if np.max(np.abs(X[:, 2])) > p.max_steer:
        out.append("steering beyond its bound")
    if X.shape[1] > 4 and np.max(np.abs(X[:, 4:])) > p.max_articulation - ART_SPARE:
        out.append(f"articulation {np.max(np.abs(X[:, 4:])):.3f} rad beyond {p.max_articulation - ART_SPARE:.3f}")
    if X.shape[1] > 4 and not all(self_clear(body_polygons(p, s), SELF_GAP) for s in X[::2]):
        out.append("two bodies come closer than the self-collision gap")
    return out


# ---------------------------------------------------------------------------------------------
# 7. obstacles

def irregular_polygon(rng: np.random.Generator, centre, size: tuple[float, float] = (0.8, 4.5)) -> shapely.Polygon:
    """A convex polygon of 3-8 vertices: the hull of points on a jittered, rotated ellipse."""
    for _ in range(20):
        k = int(rng.integers(3, 9))
        ang = np.sort(rng.uniform(0, 2 * math.pi, k))
        ra, rb = rng.uniform(*size, 2)
        rad = rng.uniform(0.75, 1.0, k)
        pts = np.column_stack([ra * rad * np.cos(ang), rb * rad * np.sin(ang)])
        poly = shapely.convex_hull(shapely.MultiPoint(pts))
        if poly.geom_type == "Polygon" and poly.area > 1.0 and 3 <= len(poly.exterior.coords) - 1 <= 8:
            poly = shapely.affinity.rotate(poly, float(rng.uniform(0, 2 * math.pi)), origin=(0, 0), use_radians=True)
            return shapely.affinity.translate(poly, float(centre[0]), float(centre[1]))
    return shapely.affinity.translate(shapely.box(-1, -1, 1, 1), float(centre[0]), float(centre[1]))


def rect(c, e, length: float, width: float) -> shapely.Polygon:
    """The rectangle centred on c, `length` along the unit vector e and `width` across it."""
    e = np.asarray(e, float)
    n = np.array([-e[1], e[0]])
    c = np.asarray(c, float)
    hl, hw = length / 2, width / 2
    return shapely.Polygon([c - hl * e - hw * n, c + hl * e - hw * n, c + hl * e + hw * n, c - hl * e + hw * n])


def _push_clear(poly: shapely.Polygon, direction, keep: shapely.Geometry, limit: float) -> shapely.Polygon | None:
    """`poly` moved along `direction` by the least offset in [0, limit] (bisection) that clears
    `keep`; None when even `limit` does not."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    at = lambda s: shapely.affinity.translate(poly, float(d[0] * s), float(d[1] * s))
    if not at(0.0).intersects(keep):
        return at(0.0)
    if at(limit).intersects(keep):
        return None
    lo, hi = 0.0, limit
    for _ in range(14):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if not at(mid).intersects(keep) else (mid, hi)
    return at(hi)


def _slot_obstacles(rng, slot: str, side: float, goal: dict, aisle_dir, keep, gw_pitch: float) -> list:
    """The slot's surroundings in the goal's frame (see the module docstring)."""
    g = np.array([goal["x"], goal["y"]])
    e = np.array([math.cos(goal["heading"]), math.sin(goal["heading"])])
    n = np.array([-e[1], e[0]])
    hl, hw = goal["length"] / 2, goal["width"] / 2
    out = []
    if slot in ("perpendicular", "angled"):
        u = np.asarray(aisle_dir, float)
        un = float(u @ n)
        step = gw_pitch / un if abs(un) > 0.3 else None
        for k in (-2, -1, 1, 2):
            if step is None:
                break
            c = g + k * step * u + e * float(rng.uniform(-0.5, 0.5))
            box = rect(c, e, goal["length"] - float(rng.uniform(0.0, 1.5)), gw_pitch - float(rng.uniform(0.6, 1.2)))
            out.append((box, (np.sign(k) * n, e), 3.0))
        kerb_c = g + e * (hl + 0.5 + float(rng.uniform(0.2, 0.8)) + 0.75)
        out.append((rect(kerb_c, u if step is not None else n, 5 * gw_pitch, 1.5), (e,), 3.0))
    else:
        kerb_c = g + side * n * (hw + float(rng.uniform(0.2, 0.6)) + 0.75)
        out.append((rect(kerb_c, e, goal["length"] * 3.0, 1.5), (side * n,), 2.0))
        for sgn in (1, -1):                  # parked vehicles at the kerb, ahead of and behind the slot
            lp, bw = float(rng.uniform(3.0, 6.0)), float(rng.uniform(1.6, min(2.2, goal["width"] - 0.3)))
            c = g + sgn * e * (hl + float(rng.uniform(0.3, 1.0)) + lp / 2) + side * n * (hw - bw / 2)
            out.append((rect(c, e, lp, bw), (sgn * e,), 25.0 if sgn < 0 else 3.0))
    placed = []
    for poly, directions, limit in out:       # pushed along the first direction that clears it in time
        for direction in directions:
            q = _push_clear(poly, direction, shapely.union_all([keep] + [o.buffer(0.3) for o in placed]), limit)
            if q is not None:
                placed.append(q)
                break
    return placed


def _orient(poly: shapely.Polygon) -> list[list[float]]:
    """Vertices counter-clockwise, rounded to mm, without the closing repeat.

    The hull is taken again after rounding: moving two close vertices by half a millimetre can
    make a convex polygon reflex at one of them (seeds 141 and 190 of the bench's yards were
    refused by the loader as non-convex)."""
    poly = shapely.geometry.polygon.orient(shapely.Polygon(poly.exterior.coords).simplify(1e-6), 1.0)
    pts = [(round(x, 3), round(y, 3)) for x, y in poly.exterior.coords[:-1]]
    hull = shapely.geometry.polygon.orient(shapely.convex_hull(shapely.MultiPoint(pts)), 1.0)
    return [[x, y] for x, y in hull.exterior.coords[:-1]]


# ---------------------------------------------------------------------------------------------
# the family

def _draw(rng: np.random.Generator, n: int, slot: str):
    v = drawbar_vehicle(rng, n)
    p = vehicle_model(v)
    rear, front = p.straight_extent()
    length = rear + front
    s0 = _start(rng, p)
    steer_knots, speed_knots, side, t_slot = _program(rng, p, slot, length)
    w = _integrate(p, s0, steer_knots, speed_knots)
    problems = _witness_problems(p, w)
    fin = w["X"][-1]
    e = np.array([math.cos(fin[3]), math.sin(fin[3])])
    centre = fin[:2] + 0.5 * (front - rear) * e
    maxw = float(np.max(p.width))
    goal = {"x": float(centre[0]), "y": float(centre[1]), "heading": float(math.atan2(e[1], e[0])),
            "length": round(length + float(rng.uniform(2.0, 3.5)), 3), "width": round(maxw + float(rng.uniform(1.0, 1.6)), 3),
            "heading_tolerance": round(float(rng.uniform(0.25, 0.5)), 3)}
    gpoly = rect(centre, e, goal["length"], goal["width"])
    if not all(gpoly.buffer(-GOAL_SPARE).contains(b) for b in body_polygons(p, fin)):
        problems.append("the witness's final footprint is not inside the goal")
    aisle = np.array([math.cos(_state_at(w, t_slot)[3]), math.sin(_state_at(w, t_slot)[3])])
    return v, p, s0, w, goal, gpoly, side, aisle, problems


def _state_at(w: dict, t: float) -> np.ndarray:
    """The witness's state at the node nearest time t."""
    return w["X"][int(np.argmin(np.abs(w["t"] - t)))]


def witness_corridor(rng: np.random.Generator, p: Vehicle, X: np.ndarray, gpoly: shapely.Polygon,
                     narrow: tuple[float, float]):
    """(swept, c_narrow, c_clutter, corridor, keep): every body's footprint over the witness's
    nodes united, the corridor margin c_narrow drawn from `narrow` and the clutter margin from
    0.9-1.5 m (in that order), the swept path buffered by c_narrow, and that with the goal area
    (grown by 0.1 m): the region no obstacle may touch."""
    swept = shapely.union_all([b for s in X for b in body_polygons(p, s)])
    c_narrow = float(rng.uniform(*narrow))
    c_clutter = float(rng.uniform(0.9, 1.5))
    corridor = swept.buffer(c_narrow)
    return swept, c_narrow, c_clutter, corridor, corridor.union(gpoly.buffer(0.1))


def workspace_around(rng: np.random.Generator, swept: shapely.Geometry) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1): the swept path's bounding box grown by 3-6 m on each side."""
    x0, y0, x1, y1 = swept.bounds
    m = [float(rng.uniform(3.0, 6.0)) for _ in range(4)]
    return (x0 - m[0], x1 + m[1], y0 - m[2], y1 + m[3])


def scatter_clutter(rng: np.random.Generator, ws, clutter_keep: shapely.Geometry, obstacles: list, want: int) -> None:
    """Append up to `want` irregular polygons anywhere in the workspace `ws` to `obstacles`, each
    clear of `clutter_keep` and more than 0.3 m from every other obstacle (300 tries at most)."""
    placed, tries = 0, 0
    while placed < want and tries < 300:
        tries += 1
        q = irregular_polygon(rng, rng.uniform([ws[0], ws[2]], [ws[1], ws[3]]))
        if not q.intersects(clutter_keep) and all(q.distance(o) > 0.3 for o in obstacles):
            obstacles.append(q)
            placed += 1


def shift_to_origin(ws, obstacles: list, keep: shapely.Geometry, X: np.ndarray, goal: dict):
    """Move the yard so that its workspace starts at (0, 0): (obstacle vertex lists, rounded and
    oriented; states X; goal; dx; dy).  A rounded vertex may move 0.5 mm: only obstacles that still
    clear `keep` (moved too) are kept."""
    dx, dy = -ws[0], -ws[2]
    obs = [_orient(shapely.affinity.translate(o, dx, dy)) for o in obstacles]
    keep_shift = shapely.affinity.translate(keep, dx, dy)
    obs = [o for o in obs if not shapely.Polygon(o).intersects(keep_shift)]
    X = X.copy()
    X[:, 0] += dx
    X[:, 1] += dy
    return obs, X, dict(goal, x=goal["x"] + dx, y=goal["y"] + dy), dx, dy


def yard_document(name: str, motion: str, vehicle: dict, X: np.ndarray, goal: dict, ws, obstacles: list) -> dict:
    """The rtplan.scenario/1 document of a yard shifted to the origin (`shift_to_origin`): the
    start is the witness's first state X[0], the workspace is ws moved to start at (0, 0)."""
    return {
        "schema": "rtplan.scenario/1",
        "name": name,
        "motion": motion,
        "vehicle": vehicle,
        "start": {"x": float(X[0, 0]), "y": float(X[0, 1]), "heading": float(X[0, 3]), "steer": float(X[0, 2]),
                  "articulation": [float(a) for a in X[0, 4:]]},
        "goal": goal,
        "workspace": {"x": [0.0, round(ws[1] - ws[0], 3)], "y": [0.0, round(ws[3] - ws[2], 3)]},
        "obstacles": [{"vertices": o} for o in obstacles],
    }


def hard_yard(seed: int, n_trailers: int | None = None, slot: str | None = None) -> HardYard:
    """One yard of the hard family (the module docstring says how it is built)."""
    if n_trailers is not None and (isinstance(n_trailers, bool) or n_trailers not in (0, 1, 2, 3)):
        raise ValueError(f"n_trailers must be 0, 1, 2 or 3, got {n_trailers!r}")
    if slot is not None and slot not in SLOTS:
        raise ValueError(f"slot must be one of {', '.join(SLOTS)}, got {slot!r}")
    rng = np.random.default_rng([int(seed), 0x4A2D])
    n = int(rng.integers(0, 4)) if n_trailers is None else int(n_trailers)
    slot = str(rng.choice(SLOTS)) if slot is None else slot
    for attempt in range(1, ATTEMPTS + 1):
        v, p, s0, w, goal, gpoly, side, aisle, problems = _draw(rng, n, slot)
        if not problems:
            break
    X = w["X"]
    # 6. the corridor: every body's swept footprint (every node), buffered
    swept, c_narrow, c_clutter, corridor, keep = witness_corridor(rng, p, X, gpoly, (0.5, 0.8))
    pitch = goal["width"] + float(rng.uniform(0.4, 1.0))     # of the slot row
    obstacles: list[shapely.Polygon] = []

    def add(q: shapely.Polygon | None) -> None:
        if q is not None and not q.intersects(keep) and all(q.distance(o) > 0.3 for o in obstacles):
            obstacles.append(q)

    for q in _slot_obstacles(rng, slot, side, goal, aisle, keep, pitch):
        add(q)
    # narrow passages: gates across the witness path, away from its ends
    ng = int(rng.integers(1, 4))
    for _ in range(ng):
        k = int(rng.integers(len(X) // 8, max(len(X) // 8 + 1, (len(X) * 5) // 8)))
        e = np.array([math.cos(X[k, 3]), math.sin(X[k, 3])])
        nrm = np.array([-e[1], e[0]])
        for sgn in (1, -1):
            q = irregular_polygon(rng, X[k, :2], (0.8, 2.5))
            add(_push_clear(q, sgn * nrm, shapely.union_all([keep] + [o.buffer(0.3) for o in obstacles]), 12.0))
    # workspace and clutter
    ws = workspace_around(rng, swept)
    clutter_keep = keep.union(swept.buffer(c_clutter))
    scatter_clutter(rng, ws, clutter_keep, obstacles, int(rng.integers(6, 15)))
    # 8. shift the yard so that its workspace starts at (0, 0)
    obs, X, goal, dx, dy = shift_to_origin(ws, obstacles, keep, X, goal)
    doc = yard_document(f"hard yard {seed} ({n} trailer{'s' if n != 1 else ''}, {slot} slot)", "forward", v, X, goal,
                        ws, obs)
    return HardYard(doc, slot, not problems, attempt, {"t": w["t"], "X": X, "U": w["U"]},
                    shapely.affinity.translate(corridor, dx, dy), shapely.affinity.translate(swept, dx, dy), problems)


def hard_scenario(seed: int, n_trailers: int | None = None) -> dict:
    """The scenario document of `hard_yard(seed, n_trailers)`."""
    return hard_yard(seed, n_trailers).doc


def witness_plan(yard: HardYard) -> dict:
    """The witness as an rtplan.plan/1 document (what ../shared/tools/verify_plan.py reads); any
    yard with a scenario `doc` and a `witness` {t, X, U} will do (the reverse family's too)."""
    w = yard.witness
    X, U = w["X"], w["U"]
    return {"schema": "rtplan.plan/1", "status": "ok", "message": "", "scenario": yard.doc["name"],
            "trajectory": {"t": w["t"].tolist(), "x": X[:, 0].tolist(), "y": X[:, 1].tolist(),
                           "heading": X[:, 3].tolist(), "steer": X[:, 2].tolist(),
                           "articulation": [X[:, 4 + i].tolist() for i in range(X.shape[1] - 4)],
                           "speed": U[:, 0].tolist(), "steer_command": U[:, 1].tolist()}}


def hard_scenarios(count: int, seed: int = 0) -> list[dict]:
    """`count` scenarios, trailers cycling 0, 1, 2, 3 (the robustness bench's seeds)."""
    return [hard_scenario(seed * 100_000 + i, i % 4) for i in range(count)]
