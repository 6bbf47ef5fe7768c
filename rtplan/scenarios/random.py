"""Seeded random yards around a feasible corridor, for robustness benchmarks.

`random_scenario(seed, n_trailers)` builds a scenario document (rtplan.scenario/1) in three steps:
1. a vehicle: the paper-like truck and trailers with dimensions varied by up to +-15 %;
2. a corridor: start at the left of the yard heading east, two or three waypoints, a goal area at
   the end aligned with the last leg; the corridor is the polyline buffered by a half width that
   leaves room for the trailers' off-tracking;
3. obstacles: random rotated rectangles anywhere in the yard that keep clear of the corridor and
   of the goal area, plus two walls flanking the goal slot.
The corridor guarantees that a plan exists for a vehicle that can turn within it; the planner is
not told where the corridor is.
"""
from __future__ import annotations

import math

import numpy as np
import shapely
import shapely.affinity
import shapely.geometry


def _vehicle(rng: np.random.Generator, n_trailers: int) -> dict:
    f = lambda x: float(round(x * rng.uniform(0.85, 1.15), 3))
    trailers = []
    for _ in range(n_trailers):
        length = f(2.6)
        # the body ahead ends 0.5 m behind this trailer's hitch: keep a gap of at least 0.4 m
        trailers.append({"length": length, "hitch_offset": 0.0, "front_overhang": min(f(1.7), length - 0.9),
                         "rear_overhang": 0.5, "width": 1.6})
    return {"steer_time_constant": float(round(rng.uniform(0.2, 0.6), 3)), "max_steer": 1.0471975511965976,
            "max_speed": 3.0, "max_articulation": 1.0471975511965976,
            "truck": {"wheelbase": f(2.0), "hitch_offset": f(0.3), "front_overhang": 0.6, "rear_overhang": 0.5,
                      "width": 1.6},
            "trailers": trailers}


def _length(v: dict) -> float:
    t = v["truck"]
    behind = t["rear_overhang"]
    acc = 0.0
    a = t["hitch_offset"]
    for tr in v["trailers"]:
        acc += a + tr["length"]
        behind = max(behind, acc + tr["rear_overhang"])
        a = tr["hitch_offset"]
    return behind + t["wheelbase"] + t["front_overhang"]


def random_scenario(seed: int, n_trailers: int | None = None) -> dict:
    rng = np.random.default_rng(seed)
    if n_trailers is None:
        n_trailers = int(rng.integers(0, 4))
    v = _vehicle(rng, n_trailers)
    L = _length(v)
    W, H = float(rng.uniform(45, 60)), float(rng.uniform(32, 42))
    start = np.array([L + 2.0, float(rng.uniform(4, 8))])
    # corridor: east, then north, then east into the goal slot (with random jitter)
    x1 = float(rng.uniform(0.3, 0.5)) * W
    y_goal = H - float(rng.uniform(5, 9))
    p1 = np.array([x1, start[1]])
    p2 = np.array([x1 + rng.uniform(-4, 4), y_goal])
    goal_len = L + float(rng.uniform(3.0, 4.5))
    goal_c = np.array([W - goal_len / 2 - 1.5, y_goal])
    way = np.array([start, p1, p2, goal_c + np.array([goal_len / 2, 0.0])])
    half = 3.2 + 0.5 * n_trailers
    corridor = shapely.LineString(way).buffer(half, join_style="round")
    goal_w = float(rng.uniform(3.0, 3.6))
    goal = shapely.box(goal_c[0] - goal_len / 2, y_goal - goal_w / 2, goal_c[0] + goal_len / 2, y_goal + goal_w / 2)
    keep_clear = corridor.union(goal.buffer(0.6)).union(shapely.Point(start).buffer(L + 1.0))
    obstacles = []
    # walls flanking the goal slot, from just behind its rear edge to the east wall
    gx0 = goal_c[0] - goal_len / 2 + 1.0
    for sgn in (-1, 1):
        y0 = y_goal + sgn * (goal_w / 2 + 0.5)
        obstacles.append(shapely.box(gx0, min(y0, y0 + sgn * 1.5), W, max(y0, y0 + sgn * 1.5)))
    tries = 0
    while len(obstacles) < 10 and tries < 400:
        tries += 1
        c = rng.uniform([0, 0], [W, H])
        lw = rng.uniform([2.0, 2.0], [10.0, 8.0])
        th = float(rng.uniform(0, math.pi))
        r = shapely.affinity.rotate(shapely.box(-lw[0] / 2, -lw[1] / 2, lw[0] / 2, lw[1] / 2), th, use_radians=True)
        r = shapely.affinity.translate(r, *c)
        r = r.intersection(shapely.box(-1, -1, W + 1, H + 1))
        if r.is_empty or r.intersects(keep_clear) or any(r.distance(o) < 1.0 for o in obstacles):
            continue
        r = r.convex_hull
        if r.geom_type == "Polygon" and r.area > 2.0:
            obstacles.append(r)
    obs = []
    for o in obstacles:
        o = shapely.geometry.polygon.orient(shapely.Polygon(o.exterior.coords).simplify(1e-6), 1.0)
        obs.append({"vertices": [[round(x, 3), round(y, 3)] for x, y in o.exterior.coords[:-1]]})
    return {
        "schema": "rtplan.scenario/1",
        "name": f"random yard {seed} ({n_trailers} trailer{'s' if n_trailers != 1 else ''})",
        "vehicle": v,
        "start": {"x": float(start[0]), "y": float(start[1]), "heading": 0.0, "steer": 0.0,
                  "articulation": [0.0] * n_trailers},
        "goal": {"x": float(goal_c[0]), "y": float(goal_c[1]), "heading": 0.0, "length": float(goal_len),
                 "width": goal_w, "heading_tolerance": 0.5},
        "workspace": {"x": [0.0, W], "y": [0.0, H]},
        "obstacles": obs,
    }


def random_scenarios(count: int, seed: int = 0) -> list[dict]:
    """`count` scenarios, trailers cycling 0, 1, 2, 3."""
    return [random_scenario(seed * 100_000 + i, i % 4) for i in range(count)]
