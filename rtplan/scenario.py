"""Scenario files (rtplan.scenario/1, ../shared/spec/formats.md): load, validate, pack for the kernels.

Every rule names the key it checks (`obstacles[3].vertices`) so a user can fix the file from the
message alone; `ScenarioError` is the only exception `load_scenario` raises for bad input.
Unknown keys are reported as warnings, not errors: each is given to `warnings.warn` and kept, in
order, in `Scenario.warnings`, so a caller (the service) can report them without touching the
process-wide warning filters.
"""
from __future__ import annotations

import json
import math
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from .settings import Settings, SettingsError, parse_settings

SCHEMA = "rtplan.scenario/1"
MOTIONS = ("forward", "reverse", "any")
COUPLINGS = ("drawbar", "fifth_wheel")   # how a trailer hangs on the body ahead (formats.md)
MAX_MAGNITUDE = 1e9     # no length [m], angle, time or setting of a yard comes near this
MAX_DEPTH = 16          # tables and arrays nested deeper than this are not a scenario


def one_line(text: str) -> str:
    """`text` with every line break escaped as in repr: a key of the document may be any string."""
    return "".join(repr(c)[1:-1] if len(f"a{c}b".splitlines()) > 1 else c for c in text)


class ScenarioError(ValueError):
    """A scenario that breaks a rule of the format; str() is one line naming the key."""

    def __init__(self, key: str, rule: str):
        self.key = key
        self.rule = rule
        super().__init__(one_line(f"{key}: {rule}"))

    def __reduce__(self):          # picklable, so it can cross a process pool
        return (ScenarioError, (self.key, self.rule))


@dataclass(frozen=True)
class Vehicle:
    """Truck + N trailers as arrays (the kernels' parameter layout).

    a[0..N]: hitch offsets (a[0] the truck's), d[0..N-1]: trailer lengths,
    back/front/width[0..N]: body extents along each body's axis from its axle point R_i.
    fifth_wheel[0..N-1]: trailer i + 1 rides over body i (coupling = "fifth_wheel"), so that pair
    may overlap in plan view; `self_exempt` (N+1, N+1) is the same as a symmetric pair mask, the
    form the kernels take (True: the pair is not checked for self-collision).
    """

    tau: float
    max_steer: float
    max_speed: float
    max_articulation: float
    d0: float
    a: np.ndarray
    d: np.ndarray
    back: np.ndarray
    front: np.ndarray
    width: np.ndarray
    fifth_wheel: np.ndarray | None = None     # None: every trailer on a drawbar
    max_accel: float | None = None            # bound on |du1/dt| [m/s^2]; None: none (the paper's model)
    max_reverse_speed: float | None = None    # bound on -u1 [m/s]; None: max_speed
    self_exempt: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        n = self.d.shape[0]
        fw = np.zeros(n, bool) if self.fifth_wheel is None else np.asarray(self.fifth_wheel, bool).copy()
        if fw.shape != (n,):
            raise ValueError(f"fifth_wheel needs one flag per trailer ({n}), got shape {fw.shape}")
        exempt = np.zeros((n + 1, n + 1), bool)
        for i in np.flatnonzero(fw):
            exempt[i, i + 1] = exempt[i + 1, i] = True
        object.__setattr__(self, "fifth_wheel", fw)
        object.__setattr__(self, "self_exempt", exempt)
        if self.max_reverse_speed is None:
            object.__setattr__(self, "max_reverse_speed", self.max_speed)

    @property
    def n_trailers(self) -> int:
        return int(self.d.shape[0])

    @property
    def n_states(self) -> int:
        return 4 + self.n_trailers

    def truck_only(self) -> "Vehicle":
        """The truck alone: the reduced model and footprint of Phases 2-4."""
        return Vehicle(self.tau, self.max_steer, self.max_speed, self.max_articulation, self.d0,
                       self.a[:1].copy(), self.d[:0].copy(), self.back[:1].copy(), self.front[:1].copy(),
                       self.width[:1].copy(), np.zeros(0, bool), self.max_accel, self.max_reverse_speed)

    def straight_extent(self) -> tuple[float, float]:
        """(rear, front): how far the straightened vehicle reaches behind and ahead of R0."""
        behind = 0.0
        rear = -self.back[0]
        for i in range(self.n_trailers):
            behind += self.a[i] + self.d[i]
            rear = max(rear, behind - self.back[i + 1])
        return float(rear), float(self.front[0])


@dataclass(frozen=True)
class Goal:
    x: float
    y: float
    heading: float
    length: float
    width: float
    heading_tolerance: float

    def polygon(self, shrink: float = 0.0) -> np.ndarray:
        """Corners (4, 2) counter-clockwise, each side moved inwards by `shrink`."""
        e = np.array([math.cos(self.heading), math.sin(self.heading)])
        n = np.array([-e[1], e[0]])
        c = np.array([self.x, self.y])
        hl, hw = self.length / 2 - shrink, self.width / 2 - shrink
        return np.array([c - hl * e - hw * n, c + hl * e - hw * n, c + hl * e + hw * n, c - hl * e + hw * n])


@dataclass(frozen=True)
class Scenario:
    name: str
    motion: str
    vehicle: Vehicle
    start: np.ndarray            # [x, y, phi0, theta0, phi_1..phi_N]
    goal: Goal
    workspace: tuple[float, float, float, float] | None   # xmin, xmax, ymin, ymax
    obstacles: list[np.ndarray]  # convex, counter-clockwise (k, 2)
    planner: dict[str, Any] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)  # the raw document, for plan files
    settings: Settings = Settings()                        # the [planner] table, parsed
    warnings: tuple[str, ...] = ()                         # every warning the load gave, in order
    start_speed: float = 0.0                               # u1 at t = 0 ([start] speed: a replan moves)


# ---------------------------------------------------------------------------------------------
# low-level readers: each names the key and the rule it enforces

def _number(doc: dict, key: str, path: str, default=None, *, positive=False, nonneg=False):
    if key not in doc:
        if default is None:
            raise ScenarioError(f"{path}{key}", "missing required key")
        return float(default)
    v = doc[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(f"{path}{key}", f"must be a number, got {type(v).__name__}")
    v = float(v)
    if not math.isfinite(v):
        raise ScenarioError(f"{path}{key}", f"must be finite, got {v}")
    if positive and v <= 0:
        raise ScenarioError(f"{path}{key}", f"must be positive, got {v:g}")
    if nonneg and v < 0:
        raise ScenarioError(f"{path}{key}", f"must be non-negative, got {v:g}")
    return v


def _table(doc: dict, key: str, path: str, required=True) -> dict:
    if key not in doc:
        if required:
            raise ScenarioError(f"{path}{key}", "missing required table")
        return {}
    v = doc[key]
    if not isinstance(v, dict):
        raise ScenarioError(f"{path}{key}", f"must be a table, got {type(v).__name__}")
    return v


def _angle_bound(doc: dict, key: str, path: str, default=None) -> float:
    v = _number(doc, key, path, default)
    if not 0.0 < v < math.pi / 2:
        raise ScenarioError(f"{path}{key}", f"must lie in (0, pi/2), got {v:g}")
    return v


def _unknown(doc: dict, known: set[str], path: str, said: list[str]) -> None:
    """Warn of every key of `doc` not in `known`, and add the message to `said`."""
    for k in doc:
        if k not in known:
            said.append(one_line(f"{path}{k}: unknown key, ignored"))
            warnings.warn(said[-1], stacklevel=3)


def convex_polygon(raw, key: str) -> np.ndarray:
    """`raw` ([[x, y], ...]) as a convex polygon with its vertices counter-clockwise, or a
    ScenarioError naming `key` (too few, repeated, collinear, self-intersecting or non-convex)."""
    if not isinstance(raw, list) or len(raw) < 3:
        raise ScenarioError(key, "must be a list of at least three [x, y] vertices")
    pts = []
    for i, p in enumerate(raw):
        if (not isinstance(p, list) or len(p) != 2
                or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in p)):
            raise ScenarioError(f"{key}[{i}]", "must be a pair of numbers [x, y]")
        if not all(math.isfinite(c) for c in p):
            raise ScenarioError(f"{key}[{i}]", "must be finite")
        pts.append((float(p[0]), float(p[1])))
    P = np.array(pts)
    e = np.roll(P, -1, axis=0) - P
    if np.any(np.hypot(e[:, 0], e[:, 1]) < 1e-9):
        raise ScenarioError(key, "has repeated consecutive vertices")
    scale = max(1.0, float(np.max(np.abs(P))))
    if np.linalg.svd(P - P.mean(axis=0), compute_uv=False)[-1] < 1e-9 * scale:
        raise ScenarioError(key, "is degenerate (zero area)")
    if not shapely.LinearRing(P).is_simple:
        raise ScenarioError(key, "must be a convex polygon with vertices in order (self-intersecting)")
    area2 = float(np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1]))
    if area2 < 0:
        P = P[::-1].copy()
    e = np.roll(P, -1, axis=0) - P
    e_next = np.roll(e, -1, axis=0)
    cross = e[:, 0] * e_next[:, 1] - e[:, 1] * e_next[:, 0]
    if np.any(cross < -1e-12 * scale * scale):
        raise ScenarioError(key, "must be a convex polygon with vertices in order (non-convex)")
    return P


def _check_numbers(doc: dict) -> None:
    """Every number anywhere in the document (the [planner] table and unknown keys included) is
    finite and at most MAX_MAGNITUDE in size, and nesting stays within MAX_DEPTH; the first
    offence is a ScenarioError naming its key.  Iterative, so hostile nesting cannot recurse."""
    stack: list[tuple[str, Any, int]] = [(k, v, 1) for k, v in reversed(list(doc.items()))]
    while stack:
        key, v, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise ScenarioError(key, f"nested more than {MAX_DEPTH} levels deep")
        if isinstance(v, dict):
            stack += [(f"{key}.{k}", x, depth + 1) for k, x in reversed(list(v.items()))]
        elif isinstance(v, list):
            stack += [(f"{key}[{i}]", x, depth + 1) for i, x in reversed(list(enumerate(v)))]
        elif isinstance(v, float) and not math.isfinite(v):
            raise ScenarioError(key, f"must be finite, got {v}")
        elif isinstance(v, (int, float)) and not isinstance(v, bool) and abs(v) > MAX_MAGNITUDE:
            raise ScenarioError(key, f"must lie within +-{MAX_MAGNITUDE:g}")


# ---------------------------------------------------------------------------------------------

def parse_scenario(doc: dict[str, Any]) -> Scenario:
    """Validate a scenario document (the parsed TOML/JSON) and build the `Scenario`: one parser
    per table, then the checks that tie tables together."""
    if not isinstance(doc, dict):
        raise ScenarioError("<document>", "must be a table")
    _check_numbers(doc)
    said: list[str] = []
    _unknown(doc, {"schema", "name", "motion", "vehicle", "start", "goal", "workspace", "obstacles", "planner"}, "", said)
    if doc.get("schema") != SCHEMA:
        raise ScenarioError("schema", f"must be {SCHEMA!r}, got {doc.get('schema')!r}")
    name = doc.get("name", "")
    if not isinstance(name, str):
        raise ScenarioError("name", "must be a string")
    motion = doc.get("motion", "forward")
    if motion not in MOTIONS:
        raise ScenarioError("motion", f"must be one of {', '.join(MOTIONS)}, got {motion!r}")
    vehicle = _parse_vehicle(_table(doc, "vehicle", ""), said)
    start = _parse_start(_table(doc, "start", ""), vehicle, said)
    goal = _parse_goal(_table(doc, "goal", ""), said)
    workspace = _parse_workspace(_table(doc, "workspace", ""), said) if "workspace" in doc else None
    planner = doc.get("planner", {})
    if not isinstance(planner, dict):
        raise ScenarioError("planner", "must be a table")
    try:
        settings = parse_settings(planner)
    except SettingsError as e:
        raise ScenarioError(f"planner.{e.args[0]}", e.args[1]) from None
    _check_fit(vehicle, start, goal, workspace, settings.goal_margin)
    obstacles = _parse_obstacles(doc.get("obstacles", []), said)
    return Scenario(name, motion, vehicle, start, goal, workspace, obstacles, planner, doc, settings, tuple(said),
                    _start_speed(doc["start"], vehicle, motion))


def _parse_vehicle(v: dict, said: list[str]) -> Vehicle:
    """[vehicle], its [vehicle.truck] and up to three [[vehicle.trailers]]."""
    _unknown(v, {"steer_time_constant", "max_steer", "max_speed", "max_articulation", "max_accel",
                 "max_reverse_speed", "truck", "trailers"}, "vehicle.", said)
    tau = _number(v, "steer_time_constant", "vehicle.", positive=True)
    max_steer = _angle_bound(v, "max_steer", "vehicle.")
    max_speed = _number(v, "max_speed", "vehicle.", positive=True)
    max_accel = _number(v, "max_accel", "vehicle.", positive=True) if "max_accel" in v else None
    max_rev = _number(v, "max_reverse_speed", "vehicle.", positive=True) if "max_reverse_speed" in v else None
    if max_rev is not None and max_rev > max_speed:
        raise ScenarioError("vehicle.max_reverse_speed", f"{max_rev:g} exceeds vehicle.max_speed {max_speed:g}")
    max_art = _angle_bound(v, "max_articulation", "vehicle.", default=1.5707963267948966 - 1e-9)
    t = _table(v, "truck", "vehicle.")
    _unknown(t, {"wheelbase", "hitch_offset", "front_overhang", "rear_overhang", "width"}, "vehicle.truck.", said)
    d0 = _number(t, "wheelbase", "vehicle.truck.", positive=True)
    a = [_number(t, "hitch_offset", "vehicle.truck.", 0.0)]
    front = [d0 + _number(t, "front_overhang", "vehicle.truck.", nonneg=True)]
    back = [-_number(t, "rear_overhang", "vehicle.truck.", nonneg=True)]
    width = [_number(t, "width", "vehicle.truck.", positive=True)]
    trailers = v.get("trailers", [])
    if not isinstance(trailers, list):
        raise ScenarioError("vehicle.trailers", "must be an array of tables")
    if len(trailers) > 3:
        raise ScenarioError("vehicle.trailers", f"at most 3 trailers are supported, got {len(trailers)}")
    d, fifth_wheel = [], []
    for i, tr in enumerate(trailers):
        p = f"vehicle.trailers[{i}]."
        if not isinstance(tr, dict):
            raise ScenarioError(p[:-1], "must be a table")
        _unknown(tr, {"length", "hitch_offset", "front_overhang", "rear_overhang", "width", "coupling"}, p, said)
        d.append(_number(tr, "length", p, positive=True))
        a.append(_number(tr, "hitch_offset", p, 0.0))
        front.append(_number(tr, "front_overhang", p, nonneg=True))
        back.append(-_number(tr, "rear_overhang", p, nonneg=True))
        width.append(_number(tr, "width", p, positive=True))
        if front[-1] - back[-1] <= 0:
            raise ScenarioError(p + "front_overhang", "body has zero length")
        coupling = tr.get("coupling", "drawbar")
        if coupling not in COUPLINGS:
            raise ScenarioError(p + "coupling", f"must be one of {', '.join(COUPLINGS)}, got {coupling!r}")
        fifth_wheel.append(coupling == "fifth_wheel")
    return Vehicle(tau, max_steer, max_speed, max_art, d0, np.array(a), np.array(d),
                   np.array(back), np.array(front), np.array(width), np.array(fifth_wheel, bool), max_accel, max_rev)


def _parse_start(s: dict, vehicle: Vehicle, said: list[str]) -> np.ndarray:
    """[start] as the state [x, y, steer, heading, articulation...] within the vehicle's bounds."""
    n = vehicle.n_trailers
    _unknown(s, {"x", "y", "heading", "steer", "articulation", "speed"}, "start.", said)
    art = s.get("articulation", [0.0] * n)
    if not isinstance(art, list):
        raise ScenarioError("start.articulation", "must be an array of numbers")
    if len(art) != n:
        raise ScenarioError("start.articulation", f"needs one angle per trailer ({n}), got {len(art)}")
    art_vals = [_number({f"[{i}]": x}, f"[{i}]", "start.articulation") for i, x in enumerate(art)]
    steer = _number(s, "steer", "start.", 0.0)
    if abs(steer) > vehicle.max_steer:
        raise ScenarioError("start.steer", f"|{steer:g}| exceeds vehicle.max_steer {vehicle.max_steer:g}")
    for i, phi in enumerate(art_vals):
        if abs(phi) > vehicle.max_articulation:
            raise ScenarioError(f"start.articulation[{i}]",
                                f"|{phi:g}| exceeds vehicle.max_articulation {vehicle.max_articulation:g}")
    return np.array([_number(s, "x", "start."), _number(s, "y", "start."), steer,
                     _number(s, "heading", "start.")] + art_vals)


def _start_speed(s: dict, vehicle: Vehicle, motion: str) -> float:
    """[start] speed: u1 at t = 0 (default 0; a replan starts moving), within the vehicle's speed
    bounds and the motion's direction."""
    v = _number(s, "speed", "start.", 0.0)
    if v > vehicle.max_speed or -v > vehicle.max_reverse_speed:
        raise ScenarioError("start.speed", f"{v:g} m/s exceeds the vehicle's speed bounds "
                                           f"(-{vehicle.max_reverse_speed:g} to {vehicle.max_speed:g} m/s)")
    if (motion == "forward" and v < 0) or (motion == "reverse" and v > 0):
        raise ScenarioError("start.speed", f"{v:g} m/s goes against motion {motion!r}")
    return v


def _parse_goal(g: dict, said: list[str]) -> Goal:
    _unknown(g, {"x", "y", "heading", "length", "width", "heading_tolerance"}, "goal.", said)
    htol = _number(g, "heading_tolerance", "goal.", math.pi / 2, positive=True)
    if htol > math.pi:
        raise ScenarioError("goal.heading_tolerance", f"must be at most pi, got {htol:g}")
    return Goal(_number(g, "x", "goal."), _number(g, "y", "goal."), _number(g, "heading", "goal.", 0.0),
                _number(g, "length", "goal.", positive=True), _number(g, "width", "goal.", positive=True), htol)


def _parse_workspace(w: dict, said: list[str]) -> tuple[float, float, float, float]:
    _unknown(w, {"x", "y"}, "workspace.", said)
    lim = []
    for k in ("x", "y"):
        if k not in w:
            raise ScenarioError(f"workspace.{k}", "missing required key")
        r = w[k]
        if (not isinstance(r, list) or len(r) != 2
                or any(isinstance(c, bool) or not isinstance(c, (int, float)) for c in r)):
            raise ScenarioError(f"workspace.{k}", "must be a pair of numbers [min, max]")
        if not all(math.isfinite(c) for c in r):
            raise ScenarioError(f"workspace.{k}", "must be finite")
        if not r[0] < r[1]:
            raise ScenarioError(f"workspace.{k}", f"min must be below max, got {r}")
        lim += [float(r[0]), float(r[1])]
    return tuple(lim)


def _check_fit(vehicle: Vehicle, start: np.ndarray, goal: Goal, workspace, goal_margin: float) -> None:
    """The goal area holds the straightened vehicle with the planner's `goal_margin` on every side
    (else the goal boxes of Phases 2-6, `phases.Context.r0_box`, would be empty or inverted) and
    R0 starts inside the workspace."""
    rear, front_ext = vehicle.straight_extent()
    width = float(np.max(vehicle.width))
    margin = f" with planner.goal_margin {goal_margin:g} m at each " if goal_margin > 0 else ""
    if rear + front_ext + 2 * goal_margin >= goal.length:
        raise ScenarioError("goal.length", f"{goal.length:g} m cannot hold the straightened vehicle "
                                           f"({rear + front_ext:.2f} m long)" + (margin and margin + "end"))
    if width + 2 * goal_margin >= goal.width:
        raise ScenarioError("goal.width", f"{goal.width:g} m cannot hold the vehicle ({width:g} m wide)"
                            + (margin and margin + "side"))
    if workspace is not None and not (workspace[0] < start[0] < workspace[1] and workspace[2] < start[1] < workspace[3]):
        raise ScenarioError("start", f"R0 at ({start[0]:g}, {start[1]:g}) lies outside the workspace")


def _parse_obstacles(obs, said: list[str]) -> list[np.ndarray]:
    if not isinstance(obs, list):
        raise ScenarioError("obstacles", "must be an array of tables")
    obstacles = []
    for i, o in enumerate(obs):
        if not isinstance(o, dict):
            raise ScenarioError(f"obstacles[{i}]", "must be a table")
        _unknown(o, {"vertices"}, f"obstacles[{i}].", said)
        if "vertices" not in o:
            raise ScenarioError(f"obstacles[{i}].vertices", "missing required key")
        obstacles.append(convex_polygon(o["vertices"], f"obstacles[{i}].vertices"))
    return obstacles


def read_document(path: str | Path) -> dict[str, Any]:
    """Parse a scenario file (TOML, or JSON by extension) without validating it."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise ScenarioError(str(p), f"cannot read file ({e.strerror or e})") from None
    try:
        if p.suffix.lower() == ".json":
            return json.loads(raw.decode("utf-8"))
        return tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ScenarioError(str(p), f"not valid {'JSON' if p.suffix.lower() == '.json' else 'TOML'}: {e}") from None


def load_scenario(path: str | Path) -> Scenario:
    return parse_scenario(read_document(path))


def builtin_scenario_path() -> Path:
    """The paper-like case study shipped with the package (used when no scenario is given)."""
    return Path(__file__).with_name("data") / "paper_like.toml"


# ---------------------------------------------------------------------------------------------
# packing for the kernels

@dataclass(frozen=True)
class ObstacleArrays:
    """Convex obstacles flattened for `kernels.geometry.collision_cost`."""

    V: np.ndarray
    offs: np.ndarray
    edges: np.ndarray      # per edge: unit direction, length, projection on its normal (kernels.obstacle_edges)
    centres: np.ndarray
    radii: np.ndarray
    frames: np.ndarray     # per obstacle its rectangle frame, half-length -1 if not a rectangle (kernels.obstacle_frames)


def pack_obstacles(polys: list[np.ndarray]) -> ObstacleArrays:
    from . import kernels as K
    if not polys:
        return ObstacleArrays(np.zeros((0, 2)), np.zeros(1, np.int64), np.zeros((0, 5)), np.zeros((0, 2)), np.zeros(0),
                              np.zeros((0, 6)))
    V = np.ascontiguousarray(np.concatenate(polys), dtype=float)
    offs = np.cumsum([0] + [len(p) for p in polys]).astype(np.int64)
    centres = np.array([p.mean(axis=0) for p in polys])
    radii = np.array([np.max(np.hypot(*(p - c).T)) for p, c in zip(polys, centres)])
    return ObstacleArrays(V, offs, K.obstacle_edges(V, offs), centres, radii, K.obstacle_frames(V, offs))


def workspace_walls(workspace, thickness: float = 5.0) -> list[np.ndarray]:
    """The workspace border as four rectangles just outside it, so the barrier keeps bodies inside."""
    if workspace is None:
        return []
    x0, x1, y0, y1 = workspace
    t = thickness
    boxes = [(x0 - t, x0, y0 - t, y1 + t), (x1, x1 + t, y0 - t, y1 + t),
             (x0, x1, y0 - t, y0), (x0, x1, y1, y1 + t)]
    return [np.array([[a, c], [b, c], [b, e], [a, e]], float) for a, b, c, e in boxes]
