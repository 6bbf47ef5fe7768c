"""Plans for other software: a CSV table and a ROS 2 nav_msgs/Path-shaped JSON document.

CSV: one row per node, a header line ``t,x,y,heading,steer,articulation_1..N,speed,steer_command``;
numbers are written in Python's shortest round-trip form, so reading them back gives the plan's
values bit for bit.

Path: the JSON form of a ROS 2 ``nav_msgs/msg/Path`` (no ROS needed to write or read it)::

    {"header": {"stamp": {"sec": S, "nanosec": NS}, "frame_id": "map"},
     "poses": [{"header": {"stamp": {...}, "frame_id": "map"},
                "pose": {"position": {"x": x, "y": y, "z": 0.0},
                         "orientation": {"x": 0.0, "y": 0.0, "z": sin(heading/2), "w": cos(heading/2)}}}, ...]}

Each pose is the truck's reference point R0 (middle of its rear axle) at a node, stamped
`stamp` + t; the path's own stamp is `stamp`.  The quaternion is the heading as a yaw rotation
about +z.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from .planfile import PlanData


def csv_header(n_trailers: int) -> list[str]:
    return (["t", "x", "y", "heading", "steer"] + [f"articulation_{i + 1}" for i in range(n_trailers)]
            + ["speed", "steer_command"])


def write_csv(plan: PlanData, path: str | Path) -> None:
    """Write the plan's nodes as CSV (header line, one row per node)."""
    X = plan.X
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(csv_header(plan.n_trailers))
        for k in range(len(plan.t)):
            vals = [plan.t[k], X[k, 0], X[k, 1], X[k, 3], X[k, 2]] + list(X[k, 4:]) + [plan.speed[k],
                                                                                         plan.steer_command[k]]
            w.writerow([repr(float(v)) for v in vals])


def stamp(seconds: float, offset: float = 0.0) -> dict[str, int]:
    """builtin_interfaces/Time of `offset` + `seconds`, to the nanosecond.  The two are rounded
    to nanoseconds apart: an epoch offset (~1.7e9 s) plus t in one double would lose ~0.2 us."""
    whole = math.floor(offset)
    ns = whole * 1_000_000_000 + round((offset - whole) * 1e9) + round(seconds * 1e9)
    return {"sec": int(ns // 1_000_000_000), "nanosec": int(ns % 1_000_000_000)}


def yaw_quaternion(yaw: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2.0), "w": math.cos(yaw / 2.0)}


def path_document(plan: PlanData, frame_id: str = "map", start_stamp: float = 0.0) -> dict[str, Any]:
    """The nav_msgs/Path-shaped document of a plan."""
    poses = []
    for k in range(len(plan.t)):
        poses.append({"header": {"stamp": stamp(float(plan.t[k]), start_stamp), "frame_id": frame_id},
                      "pose": {"position": {"x": float(plan.X[k, 0]), "y": float(plan.X[k, 1]), "z": 0.0},
                               "orientation": yaw_quaternion(float(plan.X[k, 3]))}})
    return {"header": {"stamp": stamp(0.0, start_stamp), "frame_id": frame_id}, "poses": poses}


def write_path(plan: PlanData, path: str | Path, frame_id: str = "map", start_stamp: float = 0.0) -> None:
    Path(path).write_text(json.dumps(path_document(plan, frame_id, start_stamp), indent=1))
