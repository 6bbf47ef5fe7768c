"""The Python API: `rtplan.load_scenario`, `rtplan.plan`, `rtplan.replan`, `rtplan.plan_document`,
`rtplan.read_plan`.

    import rtplan
    sc = rtplan.load_scenario("examples/paper_like.toml")
    res = rtplan.plan(sc, budget_s=120)
    if res.status == "ok":
        print(res.trajectory.T, res.verdict.figures["min_clearance_m"])
    doc = rtplan.plan_document(res)          # the rtplan.plan/1 JSON object

Planner settings always come from the scenario's [planner] table; `plan(..., planner={...})`
merges entries into that table and re-validates the document, exactly as if they had been
written in the file.
"""
from __future__ import annotations

import copy
import threading
import warnings
from pathlib import Path
from typing import Any, Callable, Mapping

from .planfile import PlanData, read_plan as _read_plan
from .scenario import Scenario, ScenarioError, parse_scenario, read_document

__all__ = ["load_scenario", "plan", "replan", "plan_document", "read_plan", "Scenario", "ScenarioError", "PlanData"]


def load_scenario(source: str | Path | Mapping[str, Any]) -> Scenario:
    """Read and validate a scenario.

    Parameters
    ----------
    source:
        A scenario file (rtplan.scenario/1 as TOML, or JSON by its extension) or the parsed
        document itself (a mapping).

    Returns
    -------
    Scenario
        ``name``, ``motion``, ``vehicle`` (``n_trailers``, dimensions as arrays), ``start``
        (the state [x, y, steer, heading, articulation_1..N]), ``goal``, ``workspace``,
        ``obstacles`` (convex polygons, counter-clockwise), ``planner`` (the [planner] table) and
        ``source`` (the document).

    Raises
    ------
    ScenarioError
        The document breaks a rule of the format; ``str(e)`` is one line naming the key.
        Unknown keys are ``UserWarning``\\ s, not errors.
    """
    doc = dict(source) if isinstance(source, Mapping) else read_document(source)
    return parse_scenario(doc)


def plan(scenario: Scenario | str | Path | Mapping[str, Any], *, planner: Mapping[str, Any] | None = None,
         budget_s: float | None = None, progress: Callable[[dict], None] | None = None,
         cancel: threading.Event | None = None):
    """Plan a parking manoeuvre.

    Parameters
    ----------
    scenario:
        A loaded `Scenario`, a scenario file or a scenario document.
    planner:
        Entries merged into the scenario's [planner] table (e.g. ``{"nodes": 20}``); validated
        like the file's own table.
    budget_s:
        Wall-clock budget of the whole run [s] (default: the [planner] table's ``budget_s``,
        300 s if it has none).
    progress:
        Called with one dict per phase (``phase``, ``name``, ``seconds``, solver figures).
    cancel:
        Set it from another thread to stop the run at the next evaluation.

    Returns
    -------
    rtplan.runner.PlanResult
        ``status`` ("ok" only when the dense check passed, "infeasible", "failed"), ``message``
        (why, when not ok), ``scenario``, ``trajectory`` (``t`` node times, ``X`` states
        (n, 4 + N) as [x, y, steer, heading, articulation...], ``U`` controls (n, 2) as
        [speed, steer_command], ``T`` duration; None when no phase ran), ``verdict`` (the dense
        check: ``passed``, ``problems``, ``figures``, ``dense_t``/``dense_states``, ``node_states``),
        ``phases`` (one dict per phase), ``cost`` and ``seconds``.

    Raises
    ------
    ScenarioError
        Only for a scenario (or `planner` entry) that does not validate; a scenario that loads
        never makes `plan` raise.
    """
    from .runner import plan as run_plan
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if planner:
        doc = copy.deepcopy(scenario.source)
        table = doc.get("planner", {})
        doc["planner"] = dict(table if isinstance(table, dict) else {}, **copy.deepcopy(dict(planner)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")        # the file's own warnings were given when it loaded
            scenario = parse_scenario(doc)
    return run_plan(scenario, budget_s=budget_s, progress=progress, cancel=cancel)


def replan(scenario: Scenario | str | Path | Mapping[str, Any], plan: PlanData | str | Path | Mapping[str, Any],
           at: float, *, offset: tuple[float, float, float] = (0.0, 0.0, 0.0), obstacles=(),
           budget_s: float | None = None, progress: Callable[[dict], None] | None = None,
           cancel: threading.Event | None = None):
    """Plan again from where the vehicle is: `at` seconds into `plan`, displaced by `offset`.

    Parameters
    ----------
    scenario:
        The scenario `plan` was made for (a `Scenario`, a file or a document).
    plan:
        The plan being driven (`PlanData`, a plan file or its document).
    at:
        Seconds into `plan`: the state there (re-simulated from its controls) and its speed are
        the new start.
    offset:
        (dx, dy, dheading) in the world frame: dx, dy move R0, dheading turns the whole vehicle
        about R0 (steering and articulations unchanged): where the vehicle really is.
    obstacles:
        Obstacles that appeared since, each a list of vertices [[x, y], ...].
    budget_s, progress, cancel:
        As for `plan`.

    Returns
    -------
    rtplan.runner.PlanResult
        As `plan`'s, for the moving scenario (``result.scenario``, whose ``source`` is the
        document to verify the new plan against); ``warm_started`` says whether the plan came
        from the old plan's remainder (True) or from scratch after that was rejected (False).
    """
    from .planfile import plan_data
    from .replanning import replan as run_replan
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if isinstance(plan, Mapping):
        plan = plan_data(dict(plan))
    elif not isinstance(plan, PlanData):
        plan = _read_plan(plan)
    return run_replan(scenario, plan, at, offset=offset, obstacles=obstacles, budget_s=budget_s, progress=progress,
                      cancel=cancel)


def plan_document(result) -> dict[str, Any]:
    """The rtplan.plan/1 JSON object of a `plan` result (what ``rtplan plan -o`` writes).

    Parameters
    ----------
    result:
        A `PlanResult` from `plan`.

    Returns
    -------
    dict
        ``schema``, ``status``, ``message``, ``scenario``, ``trajectory`` (t, x, y, heading,
        steer, articulation, speed, steer_command; for an ok plan the re-simulated states),
        ``metrics``, ``phases``, ``verification``.
    """
    from .runner import plan_document as doc
    return doc(result)


def read_plan(path: str | Path) -> PlanData:
    """Read a plan file back.

    Parameters
    ----------
    path:
        An rtplan.plan/1 JSON file.

    Returns
    -------
    PlanData
        ``doc`` (the document), ``t``, ``X`` (n, 4 + N) [x, y, steer, heading, articulation...],
        ``speed``, ``steer_command``, ``status``, ``n_trailers``.

    Raises
    ------
    rtplan.planfile.PlanFileError
        (a ScenarioError) naming the file and key that is missing or malformed.
    """
    return _read_plan(path)
