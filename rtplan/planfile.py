"""Reading rtplan.plan/1 files back: the trajectory as arrays, checked key by key.

`read_plan` is what `rtplan plot`, `animate` and `export` use; a file that is not a readable plan
raises `PlanFileError` (a `ScenarioError`, so the CLI prints one line naming the key and exits 2).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .scenario import Scenario, ScenarioError

SCHEMA = "rtplan.plan/1"


class PlanFileError(ScenarioError):
    """A plan file that cannot be used; str() is one line: '<file>: <key>: <rule>'."""


@dataclass(frozen=True)
class PlanData:
    """A plan's trajectory: node times t (n,), states X (n, 4 + N) in the planner's order
    [x, y, steer, heading, articulation_1..N], controls speed and steer_command (n,)."""

    doc: dict[str, Any]
    t: np.ndarray
    X: np.ndarray
    speed: np.ndarray
    steer_command: np.ndarray

    @property
    def status(self) -> str:
        return str(self.doc.get("status"))

    @property
    def n_trailers(self) -> int:
        return self.X.shape[1] - 4


def _series(tr: dict, key: str, where: str, n: int | None) -> np.ndarray:
    if key not in tr:
        raise PlanFileError(f"{where}: trajectory.{key}", "missing")
    v = tr[key]
    if not isinstance(v, list) or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        raise PlanFileError(f"{where}: trajectory.{key}", "must be a list of numbers")
    if n is not None and len(v) != n:
        raise PlanFileError(f"{where}: trajectory.{key}", f"has {len(v)} values, trajectory.t has {n}")
    a = np.asarray(v, float)
    if not np.all(np.isfinite(a)):
        raise PlanFileError(f"{where}: trajectory.{key}", "holds a non-finite number")
    return a


def plan_data(doc: Any, where: str = "<plan>") -> PlanData:
    """Check a parsed plan document and pull out its trajectory."""
    if not isinstance(doc, dict):
        raise PlanFileError(where, "must be a JSON object")
    if doc.get("schema") != SCHEMA:
        raise PlanFileError(f"{where}: schema", f"must be {SCHEMA!r}, got {doc.get('schema')!r}")
    tr = doc.get("trajectory")
    if tr is None:
        raise PlanFileError(f"{where}: trajectory", f"missing (a plan with status {doc.get('status')!r} "
                                                    f"has no trajectory to use)")
    if not isinstance(tr, dict):
        raise PlanFileError(f"{where}: trajectory", "must be an object")
    t = _series(tr, "t", where, None)
    n = len(t)
    if n < 2 or np.any(np.diff(t) <= 0):
        raise PlanFileError(f"{where}: trajectory.t", "needs at least two increasing times")
    cols = [_series(tr, k, where, n) for k in ("x", "y", "steer", "heading")]
    art = tr.get("articulation", [])
    if not isinstance(art, list):
        raise PlanFileError(f"{where}: trajectory.articulation", "must be a list of lists (one per trailer)")
    for i in range(len(art)):
        cols.append(_series({f"articulation[{i}]": art[i]}, f"articulation[{i}]", where, n))
    return PlanData(doc, t, np.column_stack(cols), _series(tr, "speed", where, n), _series(tr, "steer_command", where, n))


def read_plan(path: str | Path) -> PlanData:
    """Read a plan file (`rtplan plan -o`, `rtplan request -o`, a study row's plan_json)."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except OSError as e:
        raise PlanFileError(str(p), f"cannot read file ({e.strerror or e})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise PlanFileError(str(p), f"not valid JSON: {e}") from None
    return plan_data(doc, str(p))


def check_matches(plan: PlanData, scenario: Scenario, where: str = "<plan>") -> None:
    """The plan must be for a vehicle with the scenario's trailer count, starting at its start."""
    n = scenario.vehicle.n_trailers
    if plan.n_trailers != n:
        raise PlanFileError(f"{where}: trajectory.articulation",
                            f"has {plan.n_trailers} series but the scenario's vehicle has {n} trailer(s)")
    d = math.hypot(*(plan.X[0, :2] - scenario.start[:2]))
    if d > 1e-3:
        raise PlanFileError(f"{where}: trajectory", f"starts {d:.3f} m from the scenario's start: not a plan "
                                                    f"for this scenario")
