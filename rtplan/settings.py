"""Planner settings: the scenario's optional [planner] table, parsed once when the scenario loads.

The one home of every planner setting and its accepted range.  `parse_settings` turns the table
into a frozen `Settings`; `rtplan.scenario` calls it while validating and the `Scenario` carries
the result, so the runner, the CLI, the service and the bench never parse the table again.

    [planner]
    nodes = 26                    # nodes of Phases 2-5
    refine_nodes = [40, 52]       # Phase 6 node counts, tried in turn until the dense check passes
    margins = [0.15, 0.25]        # obstacle margin of Phases 4-5, then of the Phase 6 rounds [m]
    solver = "solnp"              # backend: "solnp" (rtplan's own) or "pysolnp" (the reference)
    [planner.solver]              # or a table: SOLNP settings of every phase (may name `backend`)
    [planner.phase5]              # SOLNP settings of one phase (2..6)
    objective = "time"            # "time" (default): minimum time from Phase 3 on; "paper": T from Phase 2

`SettingsError(key, rule)` names the offending key; the scenario loader reports it as
`planner.<key>: <rule>`.  This module imports nothing else of rtplan but the solver package's
list of backends (`rtplan.solver.BACKENDS`, their one home).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from .solver import BACKENDS


# Iteration caps (major, minor) of each backend when a scenario sets none.  rtplan's SOLNP costs
# about a tenth of pysolnp per iteration, so its caps let every phase of the examples converge
# (30 x 10); pysolnp keeps the 10 x 10 that made it affordable.
DEFAULT_CAPS = {"solnp": (30, 10), "pysolnp": (10, 10)}


@dataclass(frozen=True)
class SolverSettings:
    """One phase's SOLNP settings (the names of Ye's SOLNP: MAJIT, MINIT, DELTA, TOL); an unset
    iteration cap is the backend's (`DEFAULT_CAPS`)."""

    backend: str = "solnp"
    max_major_iter: int | None = None
    max_minor_iter: int | None = None
    delta: float = 1e-5
    tolerance: float = 1e-4

    def caps(self) -> tuple[int, int]:
        """(max_major_iter, max_minor_iter) with the backend's defaults filled in."""
        major, minor = DEFAULT_CAPS[self.backend]
        return (major if self.max_major_iter is None else self.max_major_iter,
                minor if self.max_minor_iter is None else self.max_minor_iter)


@dataclass(frozen=True)
class Settings:
    """Planner settings; every field can be set in the scenario's optional [planner] table."""

    kg: float = 5.0                  # Phase 1 grid nodes per metre
    path_margin: float = 0.3         # Phase 1 clearance beyond the half width [m]
    nodes: int = 26                  # nodes of Phases 2-5
    refine_nodes: tuple[int, ...] = (40, 52)   # Phase 6 node counts, tried in turn
    margins: tuple[float, ...] = (0.15, 0.25)  # obstacle margin of Phase 5 and each Phase 6 round [m]
    truck_margin: float = 0.4        # extra Phase-4 margin of the truck, room for the trailers [m]
    goal_margin: float = 0.05        # containment margin inside the goal rectangle [m]
    W1: float = 0.001                # Algorithm 3 weights
    W2: float = 10.0
    q_inf: float = 100.0
    objective: str = "time"          # "time": T free from Phase 3 on, weighted; "paper": T from Phase 2
    time_weight: float = 4.0         # weight of T [1/s] in Phases 3-6 under objective "time"
    steer_weight: float = 3.0        # weight of the steering changes' L1 norm [1/rad] under objective "time"
    budget_s: float = 300.0          # wall-clock budget of the whole run
    search_expansions: int = 20_000  # work bound of Phase 1's search over the whole vehicle (expansions)
    search_budget_s: float | None = None   # optional wall-clock cap of that search (past it the run fails)
    solver: SolverSettings = SolverSettings()
    phase_solver: dict[int, SolverSettings] = field(default_factory=dict)

    def solver_for(self, phase: int) -> SolverSettings:
        return self.phase_solver.get(phase, self.solver)

    def with_backend(self, backend: str) -> "Settings":
        """The same settings with every phase on `backend` (the CLI's --solver)."""
        if backend not in BACKENDS:
            raise SettingsError("solver", f"must be one of {', '.join(BACKENDS)}, got {backend!r}")
        return replace(self, solver=replace(self.solver, backend=backend),
                       phase_solver={k: replace(v, backend=backend) for k, v in self.phase_solver.items()})


_RANGES = {  # key: (lowest, highest) accepted value
    "kg": (0.5, 20.0), "path_margin": (0.0, 5.0), "nodes": (4, 200), "truck_margin": (0.0, 3.0),
    "goal_margin": (0.0, 1.0), "W1": (0.0, 1e3), "W2": (1e-3, 1e3), "q_inf": (1e-3, 1e9), "budget_s": (1e-3, 1e6), "search_budget_s": (1e-3, 1e5),
    "search_expansions": (100, 5_000_000), "time_weight": (0.0, 1e3), "steer_weight": (0.0, 1e3),
    "max_major_iter": (1, 10_000), "max_minor_iter": (1, 10_000), "delta": (1e-12, 1.0), "tolerance": (1e-14, 1.0),
}
_LISTS = {"refine_nodes": (int, 4, 400), "margins": (float, 0.0, 3.0)}
_CHOICES = {"objective": ("time", "paper")}


class SettingsError(ValueError):
    """A [planner] entry that is unknown, of the wrong type or out of range; args = (key, rule)."""


def _number(key: str, value: Any, like: int | float):
    """`value` as the type of `like`, finite and inside the key's range."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SettingsError(key, f"must be a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise SettingsError(key, f"must be finite, got {value}")
    if isinstance(like, int) and value != int(value):
        raise SettingsError(key, f"must be a whole number, got {value}")
    v = type(like)(value)
    lo, hi = _RANGES.get(key.rpartition(".")[2], (-math.inf, math.inf))
    if not lo <= v <= hi:
        raise SettingsError(key, f"must lie in [{lo:g}, {hi:g}], got {value}")
    return v


def _backend(key: str, value: Any) -> str:
    if value not in BACKENDS:
        raise SettingsError(key, f"must be one of {', '.join(BACKENDS)}, got {value!r}")
    return value


def _solver(table: Any, base: SolverSettings, path: str) -> SolverSettings:
    if isinstance(table, str):
        return replace(base, backend=_backend(path, table))
    if not isinstance(table, dict):
        raise SettingsError(path, "must be a table or a backend name")
    kw = {}
    for k, v in table.items():
        if k == "backend":
            kw[k] = _backend(f"{path}.{k}", v)
        elif k in SolverSettings.__dataclass_fields__:
            kw[k] = _number(f"{path}.{k}", v, 0 if k.startswith("max_") else 0.0)
        else:
            raise SettingsError(f"{path}.{k}", "unknown planner setting")
    return replace(base, **kw)


def _number_list(key: str, value: Any) -> tuple:
    like, lo, hi = _LISTS[key]
    if not isinstance(value, list) or not value:
        raise SettingsError(key, "must be a non-empty list of numbers")
    out = []
    for i, x in enumerate(value):
        x = _number(f"{key}[{i}]", x, like())
        if not lo <= x <= hi:
            raise SettingsError(f"{key}[{i}]", f"must lie in [{lo:g}, {hi:g}], got {x}")
        out.append(x)
    return tuple(out)


def parse_settings(table: Any, base: Settings = Settings()) -> Settings:
    """`base` with the scenario's [planner] table applied; SettingsError names a bad key.

    The whole-run solver table is applied before the per-phase ones, so `[planner.phase5]`
    starts from `[planner.solver]` whatever the order of the keys.
    """
    if not isinstance(table, dict):
        raise SettingsError("planner", "must be a table")
    kw: dict[str, Any] = {}
    solver = _solver(table["solver"], base.solver, "solver") if "solver" in table else base.solver
    phase_solver = dict(base.phase_solver)
    for k, v in table.items():
        if k == "solver":
            kw["solver"] = solver
        elif k.startswith("phase") and k[5:].isdigit() and 2 <= int(k[5:]) <= 6:
            phase_solver[int(k[5:])] = _solver(v, solver, k)
        elif k in _LISTS:
            kw[k] = _number_list(k, v)
        elif k in _CHOICES:
            if v not in _CHOICES[k]:
                raise SettingsError(k, f"must be one of {', '.join(map(repr, _CHOICES[k]))}, got {v!r}")
            kw[k] = v
        elif k in Settings.__dataclass_fields__ and k != "phase_solver":
            kw[k] = _number(k, v, 0.0 if getattr(base, k) is None else getattr(base, k))
        else:
            raise SettingsError(k, "unknown planner setting")
    return replace(base, phase_solver=phase_solver, **kw)
