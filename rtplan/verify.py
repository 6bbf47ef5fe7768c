"""Dense verification: would a vehicle that drives the plan's controls stay clear and park?

The plan's controls (first-order hold between nodes) are re-simulated from the scenario's start
by fixed-step RK4 of the N-trailer model with steps of at most 5 ms that end on every node and
every sample time (`kernels.simulate_at`; it agrees with DOP853 at rtol = atol = 1e-9 to 1e-6 m
on the paper-like plan and is 200 times faster; the tests keep DOP853 as its reference).
Every `dt` seconds each body rectangle is checked with exact polygon tests (shapely) against every
obstacle, the workspace and the other bodies (but a fifth-wheel trailer and the body that tows it,
`Vehicle.self_exempt`, which only the articulation bound limits); then the final footprint must lie
in the goal area, the final heading within tolerance, speed zero at both ends, every bound must
hold, and the planned nodes may drift at most `max_drift` from the re-simulated motion.  The same
rules as ../shared/tools/verify_plan.py, written against the planner's own data structures.

The polygon tests run over chunks of `CHUNK` samples, so memory does not grow with the plan's
duration, and `should_stop` (see `rtplan.stopping`) is asked between chunks and before the
re-simulation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely

from . import kernels as K
from .scenario import Scenario, pack_obstacles
from .stopping import ShouldStop, check

CHUNK = 2000              # dense samples per batch of polygon tests
WHERE = "the dense check"


@dataclass
class Verdict:
    passed: bool
    problems: list[str] = field(default_factory=list)
    figures: dict = field(default_factory=dict)
    dense_t: np.ndarray | None = None
    dense_states: np.ndarray | None = None   # (m, ns) re-simulated states at dense_t
    node_states: np.ndarray | None = None    # (n, ns) re-simulated states at the plan's nodes

    def as_dict(self) -> dict:
        return {"passed": self.passed, "problems": list(self.problems), **self.figures}


def resimulate(scenario: Scenario, t: np.ndarray, u1: np.ndarray, u2: np.ndarray, t_eval: np.ndarray,
               should_stop: ShouldStop | None = None, h_max: float = 0.005):
    """States at the sorted times t_eval under first-order-hold controls, from the scenario's start
    (one Numba call of some milliseconds: the stop is asked once, before it)."""
    check(should_stop, WHERE)
    v = scenario.vehicle
    U = np.ascontiguousarray(np.column_stack([u1, u2]), dtype=float)
    return K.simulate_at(scenario.start.astype(float), np.asarray(t, float), U, np.asarray(t_eval, float), h_max,
                         v.d0, v.tau, v.a, v.d)


def body_polygons(scenario: Scenario, states: np.ndarray) -> np.ndarray:
    """(m, n_bodies) shapely polygons of every body at every state."""
    v = scenario.vehicle
    rects = np.stack([K.footprints(s, v.a, v.d, v.back, v.front, v.width) for s in states])
    m, nb = rects.shape[:2]
    return shapely.polygons(rects.reshape(m * nb, 4, 2)).reshape(m, nb)


def dense_check(scenario: Scenario, t: np.ndarray, X: np.ndarray, u1: np.ndarray, u2: np.ndarray,
                dt: float = 0.01, max_drift: float = 0.3, should_stop: ShouldStop | None = None) -> Verdict:
    """Check a plan given by node times t, planned node states X (n, ns) and controls u1, u2:
    its controls, the re-simulated motion (drift, steering, articulation), every body's contacts
    every `dt` seconds, and the final pose.

    Raises `stopping.Stopped` when `should_stop` asks to stop."""
    t = np.asarray(t, float)
    if len(t) < 2 or np.any(np.diff(t) <= 0) or abs(t[0]) > 1e-9:
        return Verdict(False, ["node times must start at 0 and increase"])
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(u1)) and np.all(np.isfinite(u2))):
        return Verdict(False, ["trajectory holds non-finite numbers"])
    probs = _control_problems(scenario, X, u1, u2)
    fig: dict = {}
    ts = np.arange(0.0, t[-1] + 1e-12, dt)
    if ts[-1] < t[-1]:
        ts = np.append(ts, t[-1])
    all_t = np.union1d(ts, t)
    S = resimulate(scenario, t, u1, u2, all_t, should_stop)
    if not np.all(np.isfinite(S)):
        return Verdict(False, probs + ["re-simulation diverged (non-finite states)"])
    sim_nodes = S[np.searchsorted(all_t, t)]
    dense = S[np.searchsorted(all_t, ts)]
    probs += _motion_problems(scenario, X, sim_nodes, dense, max_drift, fig)
    contact_probs, last = _contact_problems(scenario, ts, dense, fig, should_stop)
    probs += contact_probs
    probs += _final_problems(scenario, dense[-1], last, fig)
    fig.update(direction_figures(t, u1, ts, dense))
    fig["samples"] = int(len(dense))
    return Verdict(not probs, probs, fig, ts, dense, sim_nodes)


def cusp_nodes(speed: np.ndarray) -> np.ndarray:
    """Nodes where a plan stops and changes direction: between a stretch of one sign of speed and
    a stretch of the other, the first node of the zero-speed run that separates them."""
    sg = np.sign(np.where(np.abs(speed) < 1e-9, 0.0, speed))
    out, last, first_zero = [], 0.0, -1
    for k, s in enumerate(sg):
        if s == 0.0:
            first_zero = k if first_zero < 0 else first_zero
            continue
        if last != 0.0 and s != last:
            out.append(first_zero if first_zero >= 0 else k)
        last, first_zero = s, -1
    return np.array(out, int)


def direction_figures(t: np.ndarray, u1: np.ndarray, ts: np.ndarray, dense: np.ndarray) -> dict:
    """Cusps and the distance R0 drives in reverse (along the re-simulated motion: a piece
    between samples counts as reverse where the speed at its middle is negative)."""
    mid = np.interp(0.5 * (ts[1:] + ts[:-1]), t, u1)
    step = np.hypot(*np.diff(dense[:, :2], axis=0).T)
    return {"cusps": int(cusp_nodes(np.asarray(u1, float)).size), "reverse_distance_m": float(np.sum(step[mid < 0]))}


def _control_problems(scenario: Scenario, X: np.ndarray, u1: np.ndarray, u2: np.ndarray) -> list[str]:
    """The start state, the control bounds, zero end speeds and the motion's direction."""
    v, tol = scenario.vehicle, 1e-6
    probs = []
    if np.max(np.abs(X[0] - scenario.start)) > 1e-3:
        probs.append("first node is not the start state")
    if np.max(np.abs(u1)) > v.max_speed + tol:
        probs.append(f"speed {np.max(np.abs(u1)):.4f} exceeds {v.max_speed}")
    if np.max(np.abs(u2)) > v.max_steer + tol:
        probs.append(f"steer command {np.max(np.abs(u2)):.4f} exceeds {v.max_steer:.4f}")
    if abs(u1[0]) > 1e-3 or abs(u1[-1]) > 1e-3:
        probs.append(f"speed at start/end is {u1[0]:.4f}/{u1[-1]:.4f}, not zero")
    if scenario.motion == "forward" and np.min(u1) < -tol:
        probs.append("motion is 'forward' but the plan reverses")
    if scenario.motion == "reverse" and np.max(u1) > tol:
        probs.append("motion is 'reverse' but the plan drives forward")
    return probs


def _motion_problems(scenario: Scenario, X: np.ndarray, sim_nodes: np.ndarray, dense: np.ndarray,
                     max_drift: float, fig: dict) -> list[str]:
    """Drift of the planned nodes from the re-simulated motion; steering and articulation bounds
    between the nodes."""
    v = scenario.vehicle
    probs = []
    drift = np.hypot(sim_nodes[:, 0] - X[:, 0], sim_nodes[:, 1] - X[:, 1])
    fig["max_node_drift_m"] = float(drift.max())
    if drift.max() > max_drift:
        probs.append(f"re-simulated motion leaves the planned nodes by {drift.max():.3f} m (> {max_drift} m)")
    fig["max_steer"] = float(np.max(np.abs(dense[:, 2])))
    fig["max_articulation"] = float(np.max(np.abs(dense[:, 4:]))) if v.n_trailers else 0.0
    if fig["max_steer"] > v.max_steer + 1e-3:
        probs.append(f"steering reaches {fig['max_steer']:.4f} rad (> {v.max_steer:.4f})")
    if v.n_trailers and fig["max_articulation"] > v.max_articulation + 1e-3:
        probs.append(f"articulation reaches {fig['max_articulation']:.4f} rad (> {v.max_articulation:.4f})")
    return probs


def _contact_problems(scenario: Scenario, ts: np.ndarray, dense: np.ndarray, fig: dict,
                      should_stop: ShouldStop | None) -> tuple[list[str], np.ndarray]:
    """Every body against every obstacle, the workspace and the other bodies at every sample, in
    chunks of CHUNK samples.  Returns the problems and the last sample's body polygons."""
    v = scenario.vehicle
    m, nb = len(dense), 1 + v.n_trailers
    obst = np.array([shapely.Polygon(o) for o in scenario.obstacles], dtype=object)
    hits: list[str] = []          # the first five body/obstacle contacts, in time order
    n_hits, t_out = 0, None
    t_overlap: dict[tuple[int, int], float] = {}
    for lo in range(0, m, CHUNK):
        check(should_stop, WHERE)
        polys = body_polygons(scenario, dense[lo:lo + CHUNK])
        k = len(polys)
        if len(obst):
            flat = polys.ravel()
            hit = shapely.intersects(flat[:, None], obst[None, :]).reshape(k, nb, len(obst))
            for i, b, o in np.argwhere(hit)[:5 - len(hits)]:
                hits.append(f"t={ts[lo + i]:.2f}s body {b} hits obstacle {o}")
            n_hits += int(hit.sum())
        if scenario.workspace is not None and t_out is None:
            x0, x1, y0, y1 = scenario.workspace
            rects = shapely.get_coordinates(polys.ravel()).reshape(k, nb, 5, 2)
            out = ((rects[..., 0] < x0) | (rects[..., 0] > x1) | (rects[..., 1] < y0) | (rects[..., 1] > y1)).any(axis=(1, 2))
            if out.any():
                t_out = ts[lo + int(np.argmax(out))]
        for i in range(nb):
            for j in range(i + 1, nb):
                if (i, j) not in t_overlap and not v.self_exempt[i, j]:
                    area = shapely.area(shapely.intersection(polys[:, i], polys[:, j]))
                    if np.any(area > 1e-6):
                        t_overlap[(i, j)] = ts[lo + int(np.argmax(area > 1e-6))]
        last = polys[-1]
    fig["min_clearance_m"] = _min_clearance(scenario, dense) if len(obst) else None
    probs = hits
    if n_hits > 5:
        probs.append(f"... {n_hits - 5} more body/obstacle contacts")
    if t_out is not None:
        probs.append(f"t={t_out:.2f}s a body leaves the workspace")
    for (i, j), tt in sorted(t_overlap.items()):
        probs.append(f"t={tt:.2f}s bodies {i} and {j} overlap")
    return probs, last


def _min_clearance(scenario: Scenario, dense: np.ndarray) -> float:
    """The smallest body-obstacle distance over the samples (0 where they touch): the kernels find
    the nearest pair (`kernels.nearest_approach`), shapely measures it exactly."""
    v = scenario.vehicle
    o = pack_obstacles(scenario.obstacles)
    _, m, b, i = K.nearest_approach(np.ascontiguousarray(dense), v.a, v.d, v.back, v.front, v.width, o.V, o.offs,
                                    o.edges)
    return float(shapely.distance(body_polygons(scenario, dense[m:m + 1])[0][b], shapely.Polygon(scenario.obstacles[i])))


def _final_problems(scenario: Scenario, final: np.ndarray, last_polys: np.ndarray, fig: dict) -> list[str]:
    """The final footprint inside the goal area and the final heading within its tolerance."""
    g = scenario.goal
    probs = []
    goal = shapely.Polygon(g.polygon()).buffer(1e-6)
    if not all(goal.contains(p) for p in last_polys):
        probs.append("final footprint (re-simulated) is not inside the goal area")
    herr = abs((final[3] - g.heading + math.pi) % (2 * math.pi) - math.pi)
    fig["final_heading_error"] = float(herr)
    if herr > g.heading_tolerance + 1e-6:
        probs.append(f"final heading error {herr:.3f} rad exceeds {g.heading_tolerance:.3f}")
    fig["final_pose"] = {"x": float(final[0]), "y": float(final[1]), "heading": float(final[3])}
    return probs
