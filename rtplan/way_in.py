"""Phase 1 for a vehicle with trailers that reverses into its goal: the way in, found as a way out.

A trailer backed into a dock is hard to find a way in for and easy to find a way out for.  The
forward search (`rtplan.hybrid_astar`), pulled towards the dock's mouth by its heuristic, has to
drive past the dock first, stop where a reverse can begin and then reverse along one narrow
family of curves; measured on the reverse family's trailer yards it did not reach within 20 000
expansions (docs/performance.md).  Driven forwards, a trailer follows its truck stably, and the
kinematics are driftless (x' = v g(x, delta), formats.md), so a path driven forwards out of the
goal, played backwards, is a reverse into it: the servo aside, time-reversible (issue 19's
"search from the goal outwards").

`ways_in(scenario)`, top to bottom:

1. Ways out (`ways_out`): from the straightened vehicle at the goal's aims
   (`hybrid_astar.expansion_aims`, the foremost first), forward curves of R0: a straight of L1, an
   arc of curvature k through an angle A, and a straight on until the trailers have straightened
   (every articulation below `art_tol`, at most `max_straight` straightened lengths), then on by
   `extend_shares` more (each end another staging pose).  While fewer than `min_exits` are
   found, the same family again with each of `looser_tols`: in a short aisle a semi-trailer
   meets the border before it is straight to 0.05 rad (trailer-docks yard 27 had no way out);
   the staging leg then arrives within that tolerance, a gap Phases 2-6 close.  L1 in `lead_shares` of the straightened
   length, k in `steer_shares` of the search's tightest steering, both sides, A in `turns`.  Every
   sample of every body is checked exactly (`kernels.follow`: obstacles, workspace,
   self-collision, the articulation below `art_fraction` of its bound) at the margin, which walks
   the ladder of `path.margins_to_try` as the search's does.
2. Staging (`_staging_scenario`): the end of a way out is where the reverse begins.  The same
   yard, its goal the rectangle round every body's footprint there (`slack` beyond the search's
   goal margin), and the articulations within `art_tol`: the hybrid A* (`leg_expansions`) finds
   the leg before the cusp.  At most `max_staging` staging poses, each `distinct_m` or
   `distinct_rad` from those kept, in order: first those that the shortest way round the
   obstacles from the truck's front reaches driving along their heading (`_arrives_along`; one
   facing back needs a turn on the spot that trailers cannot make in an aisle), then the others;
   within each, the straighter ways out first, then those whose arc turns `shallow_turn` or
   more before the shallower ones (the pi/6 and pi/4 arcs are for sawtooth docks, whose axis
   lies at a slant to the aisle; ranked with the others by cost they took a square dock's
   staging slots: trailer-docks yard 96), then by a rough cost (twice the way out's length,
   the search's reverse factor, plus the cheapest Dubins curve from the start by the search's
   cost rule, no shorter than R0's 2-D way round the obstacles).  Two passes: every staging pose with 1/`probe_share` of
   `leg_expansions` (a leg that is easy to find is found whichever pose the order put first),
   then those not reached with all of them.  On trailer-docks yards 9 and 13 (two trailers),
   which had no way in after 12 full leg searches, the way in is now found in the first pass
   (yard 9, 84 expansions) and in the second (yard 13).
3. The reverse leg: the way out's states in reverse order (`_reversed`), exact for the driftless
   model; the leg's end differs from the staging pose by at most the goal's slack and `art_tol`
   per articulation, a gap Phases 2-6 close.  (Following the way out's last-axle trace with the
   search's reversing law, `kernels.track_reverse`, instead left the trace by 0.7-0.9 m from the
   staging pose itself: its feed-forward is the steady turn, and a way out is a transient.)
4. The path: both legs joined, one cusp more (`rtplan.path.Path`, states and directions), with
   one continuous heading (`path.continued`: the way out's runs on from the goal's).  The
   margin is the search's own by default (`hybrid_astar.MARGIN`).

Bounded by work: the ways out are a fixed family, each leg has its expansions; `should_stop`
only cuts it short.  `runner._phase1` asks for it where `reverse_entry` holds; the runner's
candidate ladder (`runner._more_paths`) takes the later staging poses.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Iterator

import numpy as np

from . import dubins, reeds_shepp
from . import kernels as K
from .hybrid_astar import (MARGIN, DistanceMap, Tuning, distance_map, expansion_aims, point_speed, resolve_tuning,
                           search, trailer_radius, world_of)
from .path import NoPath, Path, continued, margins_to_try, r0_target, sure_clearance
from .scenario import Goal, Scenario
from .stopping import ShouldStop, check
from .verify import body_rectangles

WHERE = "phase 1 (way in)"


@dataclass(frozen=True)
class WayInTuning:
    lead_shares: tuple = (0.1, 0.3, 0.5, 0.7, 0.9, 1.1, 1.3, 1.6)    # straight out of the goal, of the straightened length
    steer_shares: tuple = (0.95, 0.8, 0.65, 0.5, 0.35)      # the arc's steering, of the search's tightest
    turns: tuple = (math.pi / 6, math.pi / 4, math.pi / 3, math.pi / 2, 2 * math.pi / 3)   # the arc's angle [rad]
    shallow_turn: float = 1.0                     # ways out that turn less come after the others
    art_fraction: float = 0.75                    # of vehicle.max_articulation, along a way out
    art_tol: float = 0.05                         # straightened: every articulation below [rad]
    looser_tols: tuple = (0.1, 0.15)              # ... or below these, while fewer than min_exits are found
    min_exits: int = 4
    extend_shares: tuple = (0.5, 0.5)             # then on by these shares, each a staging pose
    max_straight: float = 3.0                     # at most this many straightened lengths after the arc
    spacing: float = 0.05                         # of the way out's samples [m]
    max_staging: int = 12                         # staging poses tried
    probe_share: int = 8                          # first pass: each with 1/probe_share of leg_expansions
    distinct_m: float = 2.0                       # a staging pose this near one tried is skipped
    distinct_rad: float = 0.3                     # (and turned less than this from it)
    leg_expansions: int = 2000                    # of the hybrid A* to each
    leg_motion: str = "forward"                   # the leg's motion: forward primitives only, as the trailers follow
    slack: float = 0.15                           # the staging goal: round the footprint, beyond the goal margin [m]
    heading_tolerance: float = 0.1                # [rad]


@dataclass
class WayOut:
    """A way out of the goal, driven forwards: states (m, ns) from the goal pose to the staging
    pose, every `spacing` metres of R0 arc, and its R0 length."""

    states: np.ndarray
    length: float
    art_tol: float = 0.05          # the articulations at its end are below this [rad]
    turn: float = math.pi / 2      # its arc's angle [rad]


def _straightened(scenario: Scenario, x: float, y: float, heading: float) -> np.ndarray:
    """The state of the vehicle at R0 pose (x, y, heading), steering and articulations zero."""
    return np.concatenate([[x, y, 0.0, heading], np.zeros(scenario.vehicle.n_trailers)])


def ways_out(scenario: Scenario, margin: float, t: Tuning, w: WayInTuning,
             should_stop: ShouldStop | None = None) -> list[WayOut]:
    """Step 1 of the module docstring: the free ways out, shortest first."""
    v, g = scenario.vehicle, scenario.goal
    # gentler than the search's own bound: the reverse along it is the hard part of the plan,
    # and Phases 2-6 need room between their nodes
    W = world_of(scenario, margin, replace(t, art_fraction=w.art_fraction))
    rear, front = v.straight_extent()
    total = rear + front
    dmax = t.steer_fraction * v.max_steer
    speed = point_speed(v, math.tan(dmax) / v.d0)
    per = max(1, math.ceil(w.spacing / (min(t.check_spacing, margin + 0.02) / speed)))
    found = []
    starts = [aim for sg, aim in expansion_aims(scenario, t, r0_target(scenario)) if sg is None]
    e_goal = np.array([math.cos(g.heading), math.sin(g.heading)])
    # the foremost aim first: the way out is shortest from there
    starts.sort(key=lambda a: -float(a[:2] @ e_goal))

    def drive(s, kappas, lens):
        outs = np.maximum(1, np.round(np.abs(lens) / w.spacing)).astype(np.int64)
        buf = np.empty((int(outs.sum()), len(s)))
        ok = K.follow(s, np.asarray(kappas, float), np.asarray(lens, float), outs * per, outs, W.d0, W.a, W.d,
                      *W.geometry(), buf)
        return buf if ok else None

    chunk = 0.25 * total
    for aim in starts:
        s0 = _straightened(scenario, *aim)
        if not W.free(s0):
            continue
        for lead in w.lead_shares:
            check(should_stop, WHERE)
            first = drive(s0, [0.0], [lead * total])
            if first is None:
                continue
            for share in w.steer_shares:
                kap = math.tan(share * dmax) / v.d0
                for side in (1.0, -1.0):
                    for turn in w.turns:
                        arc = drive(first[-1], [side * kap], [turn / kap])
                        if arc is None:
                            continue
                        S = [s0[None, :], first, arc]
                        # straight on, a chunk at a time, until the trailers are straight
                        driven = 0.0
                        while np.any(np.abs(S[-1][-1, 4:]) >= w.art_tol) and driven < w.max_straight * total:
                            more = drive(S[-1][-1], [0.0], [chunk])
                            if more is None:
                                break
                            S.append(more)
                            driven += chunk
                        if np.any(np.abs(S[-1][-1, 4:]) >= w.art_tol):
                            continue
                        # and the same way out driven on along the straight: more staging poses
                        for more_m in (0.0,) + tuple(x * total for x in w.extend_shares):
                            if more_m > 0:
                                more = drive(S[-1][-1], [0.0], [more_m])
                                if more is None:
                                    break
                                S = S + [more]
                            states = np.vstack(S)
                            ds = np.hypot(*np.diff(states[:, :2], axis=0).T)
                            found.append(WayOut(states, float(ds.sum()), turn=turn))
        if found:
            break
    found.sort(key=lambda e: e.length)
    return found


def _staging_scenario(scenario: Scenario, s: np.ndarray, w: WayInTuning, goal_margin: float) -> Scenario:
    """The same yard with its goal the rectangle along the truck's heading at state s round every
    body's footprint there, `slack` beyond the search's goal margin on every side."""
    corners = body_rectangles(scenario, s[None, :])[0].reshape(-1, 2)
    e = np.array([math.cos(s[3]), math.sin(s[3])])
    n = np.array([-e[1], e[0]])
    pad = goal_margin + w.slack
    along, across = corners @ e, corners @ n
    lo_a, hi_a = float(along.min()) - pad, float(along.max()) + pad
    lo_c, hi_c = float(across.min()) - pad, float(across.max()) + pad
    c = 0.5 * (lo_a + hi_a) * e + 0.5 * (lo_c + hi_c) * n
    goal = Goal(float(c[0]), float(c[1]), float(s[3]), hi_a - lo_a, hi_c - lo_c, w.heading_tolerance)
    return replace(scenario, goal=goal)


def _reversed(S: np.ndarray) -> np.ndarray:
    """States S driven the other way (a driftless model: the same states in reverse order), the
    first one dropped; column 2, the steering of the step that led to a state, moves one row on."""
    R = S[::-1].copy()
    R[1:, 2] = S[::-1][:-1, 2]
    return R[1:]


def applies(scenario: Scenario) -> bool:
    """A vehicle with trailers that may change direction."""
    return bool(scenario.vehicle.n_trailers) and scenario.motion == "any"


def reverse_entry(scenario: Scenario) -> bool:
    """Is the goal entered in reverse: can the straightened vehicle not drive forwards into it
    (the goal's R0 target, moved back along the goal's axis by up to the runway, is not free: a
    dock closed at its back end, a bay against a wall)?  `runner._phase1` then asks the way in
    first."""
    t = resolve_tuning(scenario, {})
    W = world_of(scenario, 0.0, t)
    g = scenario.goal
    e = np.array([math.cos(g.heading), math.sin(g.heading)])
    target = r0_target(scenario)
    for back in np.arange(0.0, t.runway + 1e-9, 0.25):
        p = target - back * e
        if not W.free(_straightened(scenario, p[0], p[1], g.heading)):
            return True
    return False


BEHIND_SHARE = 0.5     # `goal_behind`: by at least this share of the straightened length


def goal_behind(scenario: Scenario) -> bool:
    """Does the goal lie behind the start, so that the vehicle might reverse into it without a
    cusp: is the goal's R0 target at least BEHIND_SHARE of the straightened length behind R0,
    along the start's heading?  `runner._phase1` gives the hybrid A* its first try only then.
    Measured (docs/performance.md): on the 30 traced trailer-docks yards, whose goals lie ahead
    of or beside the start, the search's first try never reached, and it was half of the planning
    time; semi_trailer_dock and three_trailers_reverse, whose docks lie 22-24 m behind, reach in
    it without a cusp."""
    s = scenario.start
    rear, front = scenario.vehicle.straight_extent()
    ahead = float((r0_target(scenario) - s[:2]) @ np.array([math.cos(s[3]), math.sin(s[3])]))
    return ahead <= -BEHIND_SHARE * (rear + front)


def ways_in(scenario: Scenario, *, margin: float = MARGIN, should_stop: ShouldStop | None = None,
            tuning: WayInTuning | None = None, **search_tuning) -> Iterator[tuple[Path | None, dict]]:
    """The paths of the module docstring, one per staging pose tried, in order: (path, record), or
    (None, record) when that staging pose leads nowhere; the record says what was done and why
    ({staging, ways_out, margin, expansions, reason}).  `search_tuning` goes to the hybrid A*.
    Yields nothing when the vehicle has no trailers or may not change direction, or no way out
    is free."""
    if not applies(scenario):
        return
    w = tuning or WayInTuning()
    v, g = scenario.vehicle, scenario.goal
    t = resolve_tuning(scenario, search_tuning)
    # the margin is a wish (as in the search): a goal too tight for it is left at a smaller one
    exits: list[WayOut] = []
    for m in margins_to_try(margin):
        for tol in (w.art_tol,) + w.looser_tols:
            if len(exits) >= w.min_exits:
                break
            exits += [replace(e, art_tol=tol) for e in ways_out(scenario, m, t, replace(w, art_tol=tol), should_stop)]
        if exits:
            margin = m
            break
    if not exits:
        return
    start = scenario.start
    # the last trailer's own turning radius: the leg must bring the trailers in straight
    radius = max(v.d0 / math.tan(t.steer_fraction * v.max_steer),
                 trailer_radius(v, t.eq_art_fraction * t.steer_fraction * v.max_steer))
    pose0 = (float(start[0]), float(start[1]), float(start[3]))
    arrival = _arrival_map(scenario, margin, t, should_stop)

    def rough_cost(e: WayOut) -> float:
        # the way out, reversed, and the cheapest curve of R0 from the start to its staging pose
        # the leg may drive (obstacles aside), both by the search's cost rule: reversing metres
        # times its reverse factor, each change of direction its switch penalty; that curve no
        # shorter than R0's way round the obstacles (both are lower bounds of the leg)
        s = e.states[-1]
        goal = (float(s[0]), float(s[1]), float(s[3]))
        if w.leg_motion == "forward":
            curves = dubins.curves(pose0, goal, radius, 1.0)
        else:
            curves = reeds_shepp.curves(pose0, goal, radius)
        best = math.inf
        for kinds, lens in curves:
            lens = np.asarray(lens, float)
            switches = int(np.count_nonzero(np.diff(np.sign(lens[lens != 0]))))
            best = min(best, float(np.sum(np.where(lens < 0, t.reverse_factor, 1.0) * np.abs(lens)))
                       + t.switch_penalty * switches)
        if arrival is not None:
            best = max(best, float(arrival(s[None, :2])[0]))
        return t.reverse_factor * e.length + best

    staging: list[WayOut] = []
    for ex in sorted(exits, key=lambda e: (not _arrives_along(arrival, e.states[-1]), e.art_tol,
                                           e.turn < w.shallow_turn, rough_cost(e))):
        end = ex.states[-1]
        if any(math.hypot(*(end[:2] - q.states[-1][:2])) < w.distinct_m
               and abs(math.remainder(end[3] - q.states[-1][3], 2 * math.pi)) < w.distinct_rad for q in staging):
            continue
        staging.append(ex)
        if len(staging) == w.max_staging:
            break
    probe = max(1, w.leg_expansions // w.probe_share)
    for expansions in (probe, w.leg_expansions):
        for k, ex in enumerate(staging):
            if ex is None:                                   # reached in the probe: handed out
                continue
            rec = {"staging": k + 1, "ways_out": len(exits), "margin": margin, "expansions": 0,
                   "way_out_m": round(ex.length, 2), "leg_expansions": expansions}
            try:
                leg, st = search(replace(_staging_scenario(scenario, ex.states[-1], w, t.goal_margin),
                                         motion=w.leg_motion),
                                 margin=margin, should_stop=should_stop, max_expansions=expansions,
                                 **search_tuning, art_goal_tol=ex.art_tol)
            except NoPath as e:
                staging[k] = None                           # no expansions would reach it
                yield None, {**rec, "reason": str(e)}
                continue
            rec["expansions"] = st.expansions
            if not leg.reached:
                yield None, {**rec, "reason": f"the search to the staging pose did not reach it in {st.expansions} "
                                              f"expansions"}
                continue
            staging[k] = None
            # one continuous heading: the leg's runs on from the start's, the way out's from the goal's
            S = np.vstack([leg.states, continued(_reversed(ex.states), leg.states[-1, 3])])
            direction = np.concatenate([leg.directions(1.0), np.full(len(ex.states) - 1, -1.0)])
            P = np.ascontiguousarray(S[:, :2])
            length = float(np.sum(np.hypot(*np.diff(P, axis=0).T)))
            yield Path(P, length, r0_target(scenario), leg.grid_nodes, leg.free_nodes, S, direction, True, margin), rec


def _arrival_map(scenario: Scenario, margin: float, t: Tuning, should_stop: ShouldStop | None) -> DistanceMap | None:
    """R0's 2-D distance round the obstacles from a point just ahead of the truck at the start,
    with the start's own bodies as obstacles: the shortest way of a vehicle that drives off
    forwards (`hybrid_astar.distance_map`); None where that point has no clearance."""
    v, s0 = scenario.vehicle, scenario.start.astype(float)
    r_keep = sure_clearance(v) + margin
    e = np.array([math.cos(s0[3]), math.sin(s0[3])])
    ahead = s0[:2] + (v.front[0] + r_keep + 0.3) * e
    bodies = [np.asarray(r, float) for r in body_rectangles(scenario, s0[None, :])[0]]
    blocked = replace(scenario, obstacles=list(scenario.obstacles) + bodies)
    try:
        dmap = distance_map(blocked, r_keep - 0.02, t.grid_resolution, ahead, should_stop)
    except NoPath:
        return None
    at_source = float(dmap(ahead[None, :])[0])
    return dmap if at_source < 1.0 else None


def _arrives_along(arrival: DistanceMap | None, s: np.ndarray, step: float = 1.0) -> bool:
    """Does the shortest way round the obstacles from the start arrive at staging state s driving
    along its heading (the distance from the start grows along it)?  A staging pose that faces
    the other way needs a turn on the spot, which a vehicle with trailers cannot make in an
    aisle: such poses are tried after the others."""
    if arrival is None:
        return True
    e = step * np.array([math.cos(s[3]), math.sin(s[3])])
    behind, ahead = arrival(np.array([s[:2] - e, s[:2] + e]))
    return bool(np.isfinite(behind) and ahead > behind)


def way_in(scenario: Scenario, **kw) -> tuple[Path, dict]:
    """The first path of `ways_in` and its record; NoPath, with every staging pose's reason, when
    there is none."""
    reasons = []
    for path, rec in ways_in(scenario, **kw):
        if path is not None:
            return path, rec
        reasons.append(f"staging {rec['staging']}: {rec['reason']}")
    raise NoPath("way in: " + ("; ".join(reasons) if reasons else "no way out of the goal is free"))
