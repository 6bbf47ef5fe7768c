"""Stand-in planners for the study tests.  The tests pickle this module by value, so Dask
workers (separate processes that cannot import tests/) run these functions too.

Each writes a marker file `<marker_dir>/<label>-<pid>-<ns>` when it starts, so a test can count
the attempts of a task and see which worker process ran it."""
from __future__ import annotations

import os
import time
from pathlib import Path


def _mark(marker_dir: str, label: str) -> None:
    Path(marker_dir, f"{label}-{os.getpid()}-{time.monotonic_ns()}").touch()


def slow_real(scenario, cancel, marker_dir: str, sleep_s: float):
    """The real planner after a pause (time to kill the worker under it); marker label = task id."""
    from rtplan.study.spec import task_id
    from rtplan.study.task import default_plan
    _mark(marker_dir, task_id(scenario.source, 0, ""))
    time.sleep(sleep_s)
    return default_plan(scenario, cancel)


def scripted(scenario, cancel, marker_dir: str, raise_names=(), hang_names=()):
    """By scenario name: raise, hang until cancelled, or return an 'infeasible' result at once."""
    from rtplan.runner import PlanResult
    _mark(marker_dir, scenario.name)
    if scenario.name in raise_names:
        raise RuntimeError(f"boom in {scenario.name}")
    if scenario.name in hang_names:
        while not cancel.wait(0.05):
            pass
        return PlanResult("failed", "cancelled", scenario)
    return PlanResult("infeasible", "stand-in planner", scenario)


def markers(marker_dir: str, label: str) -> list[int]:
    """Worker pids of every start of `label`, in order."""
    found = sorted(Path(marker_dir).glob(f"{label}-*"), key=lambda p: int(p.name.rsplit("-", 1)[1]))
    return [int(p.name.rsplit("-", 2)[1]) for p in found]
