"""TPCAP parking scenes as rtplan.scenario/1 documents (`rtplan import tpcap CASE.csv`).

Source: the Trajectory Planning Competition for Automated Parking (TPCAP, IEEE IV 2022), B. Li et
al., "TPCAP: Trajectory Planning Competition for Automated Parking", IEEE Transactions on
Intelligent Vehicles 8(1):16-21, 2023; the scene files of libai1943/TPCAP_benchmarks.  Format, vehicle
and conversion: ../shared/data/tpcap/README.md.

A case is one line of comma-separated numbers,

    x0, y0, theta0, xf, yf, thetaf, N, n_1, ..., n_N, then the n_i (x, y) vertices of each obstacle,

start and target poses of the rear-axle midpoint (rtplan's R0) and N convex obstacles.  The
conversion, and the choices it makes where TPCAP and rtplan differ:

- the car (same in every case): a truck with no trailers, wheelbase 2.8 m, front overhang 0.96 m
  (ahead of the front axle), rear overhang 0.929 m (behind R0), width 1.942 m; steering bound
  0.7 rad and speed bound 2.5 m/s (those of the competition's planner templates).  TPCAP gives no
  steering dynamics; rtplan's first-order servo gets tau = 0.5 s (`STEER_TIME_CONSTANT`);
- the goal: TPCAP asks for the exact target pose, rtplan for a rectangle every body ends inside.
  The rectangle is centred on the car's footprint at the target pose, long side along the target
  heading, 1 m longer and 0.6 m wider than the car (5.689 m x 2.542 m).  Inside it the car can
  turn at most about 0.13 rad from the target heading; `heading_tolerance` = 0.2 rad does not
  bind beyond that, it only gives the planner a narrow heading window (and rules out the car
  parked the wrong way round, which the rectangle alone would admit);
- the workspace: TPCAP defines none; the box around the start and target R0 positions, 15 m on
  each side;
- motion = "any": most scenes need reversing (parallel and perpendicular slots);
- headings are wrapped into (-pi, pi] (TPCAP's may be unwrapped; only their value mod 2 pi counts);
- obstacles keep their vertices and their order (the loader accepts either orientation), except
  where rtplan cannot take them as they stand.  TPCAP's obstacles are meant to be convex, but the
  published files are not all so: 9 of the 17 cases here have simple non-convex obstacles (most
  barely, some plainly: darts, L-shaped walls) and case 19 repeats vertices.  Repeated vertices are
  dropped, and a non-convex obstacle is split into convex pieces with its own vertices whose union
  is exactly the obstacle (`convex_pieces`); a comment in the file says which obstacle became which
  pieces.  A self-intersecting or zero-area obstacle is an error;
- coordinates are kept, except in a case whose numbers exceed `LOCAL_FRAME_ABOVE` in magnitude
  (cases 13-15 lie about 1e9 m from their map's origin: beyond the +-1e9 rtplan accepts, and far
  enough that float64 geometry loses precision): there every x and y is moved by the same
  origin, the start position rounded to the kilometre, which the file names in a comment and in
  `name`.  A whole-kilometre origin keeps the move exact in float64.

Bad input raises `ScenarioError` with one line naming the file and what is wrong (the CLI's exit 2).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from .scenario import SCHEMA, ScenarioError, convex_polygon, parse_scenario

WHEELBASE = 2.8
FRONT_OVERHANG = 0.96
REAR_OVERHANG = 0.929
WIDTH = 1.942
MAX_STEER = 0.7
MAX_SPEED = 2.5
STEER_TIME_CONSTANT = 0.5
GOAL_EXTRA_LENGTH = 1.0
GOAL_EXTRA_WIDTH = 0.6
HEADING_TOLERANCE = 0.2
WORKSPACE_MARGIN = 15.0
LOCAL_FRAME_ABOVE = 1e6        # [m]: coordinates beyond this move to a local frame
ORIGIN_STEP = 1000.0           # the local origin is a multiple of this [m]

CITATION = "B. Li et al., TPCAP, IEEE T-IV 8(1):16-21, 2023"
HEAD = ("x0", "y0", "theta0", "xf", "yf", "thetaf", "N")


@dataclass(frozen=True)
class Case:
    """One TPCAP scene as read from its CSV line (headings as written, not wrapped)."""

    start: tuple[float, float, float]
    target: tuple[float, float, float]
    obstacles: list[np.ndarray]        # (n_i, 2) each, in the file's vertex order
    fields: list[tuple[int, int]]      # the first and last field (1-based) of each obstacle's vertices


def wrap_angle(a: float) -> float:
    """`a` moved by a multiple of 2 pi into (-pi, pi]."""
    w = math.remainder(a, 2 * math.pi)        # [-pi, pi], exact
    return math.pi if w <= -math.pi else w


def _fail(where: str, what: str):
    raise ScenarioError(where, what)


def parse_csv(text: str, where: str = "<csv>") -> Case:
    """Read a TPCAP case; `where` (the file name) starts every error message."""
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        _fail(where, "empty (a TPCAP case is one line of comma-separated numbers)")
    if len(lines) > 1:
        _fail(where, f"{len(lines)} lines, expected one line of comma-separated numbers")
    fields = lines[0].split(",")
    vals = []
    for k, f in enumerate(fields, 1):
        s = f.strip()
        try:
            v = float(s)
        except ValueError:
            _fail(where, f"field {k} is not a number: {s!r}" if s else f"field {k} is empty")
        if not math.isfinite(v):
            _fail(where, f"field {k} must be finite, got {s!r}")
        vals.append(v)
    if len(vals) < 7:
        _fail(where, f"wrong count of numbers: {len(vals)}, need at least 7 ({', '.join(HEAD)})")
    n_obs = vals[6]
    if not (n_obs.is_integer() and n_obs >= 0):
        _fail(where, f"N (field 7, the number of obstacles) must be a non-negative integer, got {fields[6].strip()!r}")
    n_obs = int(n_obs)
    if len(vals) < 7 + n_obs:
        _fail(where, f"wrong count of numbers: N = {n_obs} obstacles need {n_obs} vertex counts after field 7, "
                     f"got {len(vals) - 7} numbers there")
    counts = []
    for i in range(n_obs):
        c = vals[7 + i]
        if not (c.is_integer() and c >= 3):
            _fail(where, f"n_{i + 1} (field {8 + i}, the vertex count of obstacle {i + 1}) must be an integer "
                         f"of at least 3, got {fields[7 + i].strip()!r}")
        counts.append(int(c))
    expected = 7 + n_obs + 2 * sum(counts)
    if len(vals) != expected:
        _fail(where, f"wrong count of numbers: 7 + N + 2 x (n_1 + ... + n_N) = {expected} for N = {n_obs}, "
                     f"got {len(vals)}")
    obstacles, spans = [], []
    k = 7 + n_obs
    for c in counts:
        obstacles.append(np.array(vals[k:k + 2 * c], dtype=float).reshape(c, 2))
        spans.append((k + 1, k + 2 * c))
        k += 2 * c
    return Case(tuple(vals[0:3]), tuple(vals[3:6]), obstacles, spans)


def local_origin(case: Case) -> tuple[float, float]:
    """(0, 0), or for a case far from its origin the start rounded to the kilometre (see above)."""
    coords = [abs(c) for c in case.start[:2] + case.target[:2]]
    coords += [float(np.max(np.abs(P))) for P in case.obstacles]
    if max(coords) <= LOCAL_FRAME_ABOVE:
        return 0.0, 0.0
    return tuple(float(round(c / ORIGIN_STEP) * ORIGIN_STEP) for c in case.start[:2])


def _cross(o, a, b) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _in_triangle(p, a, b, c) -> bool:
    """p inside or on the counter-clockwise triangle abc."""
    return _cross(a, b, p) >= 0 and _cross(b, c, p) >= 0 and _cross(c, a, p) >= 0


def _is_convex(P: np.ndarray, tol: float) -> bool:
    e = np.roll(P, -1, axis=0) - P
    en = np.roll(e, -1, axis=0)
    return bool(np.all(e[:, 0] * en[:, 1] - e[:, 1] * en[:, 0] >= -tol))


def convex_pieces(P: np.ndarray) -> list[np.ndarray]:
    """Split a simple polygon (counter-clockwise, no repeated vertices) into convex polygons whose
    union is exactly P and whose vertices are P's own: ear clipping into triangles, then merging
    neighbours across a shared diagonal while the result stays convex (Hertel and Mehlhorn)."""
    n = len(P)
    scale = max(1.0, float(np.max(np.abs(P))))
    tol = 1e-12 * scale * scale                 # the loader's convexity tolerance
    idx = list(range(n))
    tris: list[list[int]] = []
    while len(idx) > 3:
        m = len(idx)
        best, best_cross = None, -math.inf
        for j in range(m):
            i0, i1, i2 = idx[j - 1], idx[j], idx[(j + 1) % m]
            c = _cross(P[i0], P[i1], P[i2])
            if c <= 0:
                continue
            if any(_in_triangle(P[q], P[i0], P[i1], P[i2]) for q in idx if q not in (i0, i1, i2)):
                continue
            if c > best_cross:                  # the fattest ear: no slivers where there is a choice
                best, best_cross = j, c
        if best is None:                        # only (near-)collinear vertices left: they bound no area
            break
        m = len(idx)
        tris.append([idx[best - 1], idx[best], idx[(best + 1) % m]])
        del idx[best]
    if len(idx) == 3 and _cross(P[idx[0]], P[idx[1]], P[idx[2]]) > 0:
        tris.append(idx)
    pieces = [t for t in tris]
    merged = True
    while merged:
        merged = False
        for a in range(len(pieces)):
            A = pieces[a]
            edges = {(A[i], A[(i + 1) % len(A)]): i for i in range(len(A))}
            for b in range(a + 1, len(pieces)):
                B = pieces[b]
                for j in range(len(B)):
                    u, v = B[j], B[(j + 1) % len(B)]
                    if (v, u) not in edges:
                        continue
                    i = edges[(v, u)]                       # A runs v -> u, B runs u -> v
                    A_from_u = A[i + 1:] + A[:i + 1]        # u ... v
                    B_from_v = B[j + 1:] + B[:j + 1]        # v ... u
                    cand = A_from_u + B_from_v[1:-1]
                    if _is_convex(P[cand], tol):
                        pieces[a] = cand
                        del pieces[b]
                        merged = True
                    break
                if merged:
                    break
            if merged:
                break
    return [P[p].copy() for p in pieces]


def _obstacle(P: np.ndarray, where: str, label: str) -> tuple[list[np.ndarray], str | None]:
    """The convex polygons rtplan gets for one TPCAP obstacle, and a note when they are not the
    obstacle's own vertex list.  Repeated vertices are dropped; a simple non-convex polygon is split
    (`convex_pieces`); a self-intersecting or zero-area one is an error naming the obstacle."""
    keep = [0]
    for i in range(1, len(P)):
        if math.hypot(*(P[i] - P[keep[-1]])) >= 1e-9:
            keep.append(i)
    while len(keep) > 1 and math.hypot(*(P[keep[-1]] - P[keep[0]])) < 1e-9:
        keep.pop()
    Q = P[keep]
    dropped = len(P) - len(Q)
    if len(Q) < 3:
        _fail(where, f"{label} has fewer than three distinct vertices")
    try:
        convex_polygon(Q.tolist(), "x")
        return [Q], (f"{dropped} repeated vertices dropped" if dropped else None)
    except ScenarioError as e:
        if "non-convex" not in e.rule:
            _fail(where, f"{label} {e.rule}")
    ccw = Q if shapely.Polygon(Q).exterior.is_ccw else Q[::-1].copy()
    pieces = convex_pieces(ccw)
    area = shapely.Polygon(Q).area
    if abs(sum(shapely.Polygon(q).area for q in pieces) - area) > 1e-9 * max(1.0, area):
        _fail(where, f"{label} is non-convex and could not be split into convex pieces")
    for piece in pieces:                         # the loader's own rules hold for every piece
        try:
            convex_polygon(piece.tolist(), "x")
        except ScenarioError as e:
            _fail(where, f"{label} is non-convex and one of its convex pieces {e.rule}")
    note = f"non-convex, split into {len(pieces)} convex pieces"
    return pieces, note + (f", {dropped} repeated vertices dropped" if dropped else "")


def _minus(o: float) -> str:
    return f"- {o:.0f}" if o >= 0 else f"+ {-o:.0f}"


def to_scenario(case: Case, name: str, where: str = "<csv>") -> tuple[dict[str, Any], list[str]]:
    """The rtplan.scenario/1 document of a TPCAP case and notes on what the conversion did to its
    obstacles (one line per obstacle that is not written as it stands)."""
    ox, oy = local_origin(case)
    x0, y0, th0 = case.start[0] - ox, case.start[1] - oy, wrap_angle(case.start[2])
    xf, yf, thf = case.target[0] - ox, case.target[1] - oy, wrap_angle(case.target[2])
    # the car's footprint at the target spans [-rear, wheelbase + front] along the heading from R0
    centre = 0.5 * (WHEELBASE + FRONT_OVERHANG - REAR_OVERHANG)
    length = REAR_OVERHANG + WHEELBASE + FRONT_OVERHANG
    m = WORKSPACE_MARGIN
    if (ox, oy) != (0.0, 0.0):
        name += f" (local frame: x_tpcap {_minus(ox)}, y_tpcap {_minus(oy)})"
    obstacles, notes = [], []
    for i, (P, (f0, f1)) in enumerate(zip(case.obstacles, case.fields)):
        pieces, note = _obstacle(P - [ox, oy], where, f"obstacle {i + 1} (fields {f0}-{f1})")
        if note:
            rng = f"obstacles[{len(obstacles)}]" if len(pieces) == 1 else \
                f"obstacles[{len(obstacles)}..{len(obstacles) + len(pieces) - 1}]"
            notes.append(f"{rng}: TPCAP obstacle {i + 1}, {note}")
        obstacles += [{"vertices": piece.tolist()} for piece in pieces]
    doc = {
        "schema": SCHEMA,
        "name": name,
        "motion": "any",
        "vehicle": {
            "steer_time_constant": STEER_TIME_CONSTANT, "max_steer": MAX_STEER, "max_speed": MAX_SPEED,
            "truck": {"wheelbase": WHEELBASE, "hitch_offset": 0.0, "front_overhang": FRONT_OVERHANG,
                      "rear_overhang": REAR_OVERHANG, "width": WIDTH},
        },
        "start": {"x": x0, "y": y0, "heading": th0},
        "goal": {"x": xf + centre * math.cos(thf), "y": yf + centre * math.sin(thf), "heading": thf,
                 "length": length + GOAL_EXTRA_LENGTH, "width": WIDTH + GOAL_EXTRA_WIDTH,
                 "heading_tolerance": HEADING_TOLERANCE},
        "workspace": {"x": [min(x0, xf) - m, max(x0, xf) + m], "y": [min(y0, yf) - m, max(y0, yf) + m]},
        "obstacles": obstacles,
    }
    return doc, notes


def convert(path: str | Path) -> tuple[dict[str, Any], list[str]]:
    """Read a TPCAP CSV and return (scenario document, header comment lines); the document is
    checked with rtplan's own validator, so it loads."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except OSError as e:
        raise ScenarioError(str(p), f"cannot read file ({e.strerror or e})") from None
    except UnicodeDecodeError:
        raise ScenarioError(str(p), "not a text file (a TPCAP case is one line of comma-separated numbers)") from None
    case = parse_csv(text, str(p))
    doc, obstacle_notes = to_scenario(case, f"TPCAP {p.stem}", str(p))
    try:
        parse_scenario(doc)
    except ScenarioError as e:
        raise ScenarioError(str(p), f"the converted scenario is not valid: {e}") from None
    ox, oy = local_origin(case)
    notes = [f"TPCAP scene {p.name} ({CITATION}), converted by `rtplan import tpcap`.",
             "Goal: a rectangle centred on the car's footprint at the target pose, 1 m longer and 0.6 m wider",
             "than the car; workspace: the start and target R0 positions +-15 m; motion any; see rtplan/tpcap.py."]
    if (ox, oy) != (0.0, 0.0):
        notes.append(f"Coordinates moved to a local frame: x = x_tpcap {_minus(ox)}, y = y_tpcap {_minus(oy)}.")
    return doc, notes + obstacle_notes


# ---------------------------------------------------------------------------------------------
# a small TOML writer: tables, arrays of tables, and scalars or (nested) arrays of them

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else _string(k)


def _string(s: str) -> str:
    s = s.encode("utf-8", "replace").decode("utf-8")      # no lone surrogates: TOML has no way to write them
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write {v} to TOML here")
        return repr(v)                        # shortest form that reads back to the same float
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write a {type(v).__name__} as a TOML value")


def _is_table_array(v) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def _emit(table: dict, prefix: str, out: list[str]) -> None:
    for k, v in table.items():
        if not isinstance(v, dict) and not _is_table_array(v):
            out.append(f"{_key(k)} = {_value(v)}")
    for k, v in table.items():
        name = f"{prefix}{_key(k)}"
        if isinstance(v, dict):
            out += ["", f"[{name}]"]
            _emit(v, name + ".", out)
        elif _is_table_array(v):
            for item in v:
                out += ["", f"[[{name}]]"]
                _emit(item, name + ".", out)


def dumps_toml(doc: dict, comments: list[str] = ()) -> str:
    """`doc` as TOML text, `comments` as # lines at the top."""
    out = [f"# {c}" for c in comments]
    _emit(doc, "", out)
    return "\n".join(out).lstrip("\n") + "\n"
