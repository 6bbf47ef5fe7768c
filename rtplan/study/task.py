"""One study task, run on a worker: a scenario document in, one result row out.

The task is pure (the same document gives the same plan) and never raises: a scenario the format
rejects is an "invalid" row, an exception is an "error" row with its traceback, and a plan that
takes longer than `timeout_s` is cancelled (the planner checks its cancel event at every
evaluation) and becomes a "timeout" row.  Planner settings come from the document's own
[planner] table, so a study varies them by editing that table.

The first task in a worker process first plans the tiny built-in case (`runner.warm_up`), which
compiles or loads every Numba kernel; its seconds are the row's `warmup_s` and are not counted in
the plan's own timings or its timeout.
"""
from __future__ import annotations

import os
import platform
import resource
import threading
import time
import traceback
import warnings
from datetime import datetime, timezone
from typing import Any, Callable

PlanFn = Callable[[Any, threading.Event], Any]     # (Scenario, cancel) -> runner.PlanResult

METRIC_COLUMNS = ("total_seconds", "cost", "driving_time_s", "points", "distance_m", "cumulative_steer_change_rad",
                  "max_speed_mps", "min_clearance_m", "max_articulation_rad")
PHASE_COLUMNS = tuple(f"phase{i}_s" for i in range(1, 7))
_GRACE_S = 10.0          # how long a cancelled planner may take to return

_state: dict[str, Any] = {"warm": False, "machine": None}


def default_plan(scenario, cancel: threading.Event):
    """The planner with the scenario's own [planner] settings."""
    from ..runner import plan
    return plan(scenario, cancel=cancel)


def machine_row() -> dict[str, Any]:
    """This worker's machine facts (rtplan.bench.machine), as flat row columns; read once per process."""
    if _state["machine"] is None:
        import json
        from ..bench.machine import machine_facts
        f = machine_facts()
        cpu = f.get("cpu") or {}
        _state["machine"] = {
            "hostname": platform.node(), "machine_architecture": f.get("architecture"), "machine_cpu": cpu.get("model"),
            "machine_cores": cpu.get("cores"), "machine_memory_gib": f.get("memory_gib"), "machine_os": f.get("os"),
            "machine_python": f.get("python"), "rtplan_version": (f.get("rtplan") or {}).get("version"),
            "rtplan_commit": (f.get("rtplan") or {}).get("commit"), "machine_json": json.dumps(f, sort_keys=True),
        }
    return dict(_state["machine"])


def _worker_address() -> str | None:
    try:
        from distributed import get_worker
        return get_worker().address
    except Exception:          # not on a Dask worker (a local call, a test)
        return None


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far [MiB] (Linux reports ru_maxrss in KiB)."""
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _plan_columns(doc: dict) -> dict[str, Any]:
    m = doc.get("metrics", {})
    row = {k: (float(m[k]) if m.get(k) is not None else None) for k in METRIC_COLUMNS}
    if row["points"] is not None:
        row["points"] = int(row["points"])
    ph = {c: 0.0 for c in PHASE_COLUMNS}
    rounds = 0
    for p in doc.get("phases", []):
        ph[f"phase{p['phase']}_s"] += float(p.get("seconds", 0.0))
        rounds += p["phase"] == 6
    seen = {p["phase"] for p in doc.get("phases", [])}
    row.update({c: (round(v, 4) if int(c[5]) in seen else None) for c, v in ph.items()})
    row["phase6_rounds"] = rounds
    v = doc.get("verification", {})
    row["verified"] = bool(v.get("passed"))
    row["max_node_drift_m"] = v.get("max_node_drift_m")
    return row


def run_task(task: dict[str, Any], plan_fn: PlanFn | None = None) -> dict[str, Any]:
    """Plan one task and return its row.

    Parameters
    ----------
    task:
        ``{"task_id", "scenario" (a scenario document), "timeout_s", "verify" (bool),
        "verifier" (path or None: the default beside the checkout), "attempt",
        "problem" (a reason the task cannot run, or "")}``.
    plan_fn:
        ``(Scenario, cancel Event) -> PlanResult``; the real planner by default (tests pass
        stand-ins that raise or hang).

    Returns
    -------
    dict
        The row: ``status`` (ok, infeasible, failed, invalid, error, timeout), ``message``,
        metrics and per-phase seconds, ``plan_json``, the worker's machine facts and memory.
    """
    import json
    row: dict[str, Any] = {"task_id": task["task_id"], "attempt": int(task.get("attempt", 1)),
                           "started_utc": _now(), "worker": _worker_address(), "worker_pid": os.getpid(),
                           "warmup_s": None, "error": None, "plan_json": None, "independent_verified": None}
    row.update(machine_row())
    t_task = time.perf_counter()
    try:
        if task.get("problem"):
            row.update(status="invalid", message=task["problem"])
            return row
        from ..scenario import ScenarioError, parse_scenario
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                sc = parse_scenario(task["scenario"])
            except ScenarioError as e:
                row.update(status="invalid", message=f"scenario: {e}")
                return row
        row["warnings"] = "; ".join(str(w.message) for w in caught) or None
        if task.get("warm_up", True) and not _state["warm"]:
            from ..runner import warm_up
            row["warmup_s"] = round(warm_up(), 3)
            _state["warm"] = True
            t_task = time.perf_counter()          # the task's own seconds start after the warm-up
        res, failure = _plan_with_timeout(plan_fn or default_plan, sc, float(task.get("timeout_s", 600.0)))
        if failure is not None:
            status, message, tb = failure
            row.update(status=status, message=message, error=tb)
            return row
        from ..runner import plan_document
        doc = plan_document(res)
        row.update(status=doc["status"], message=doc.get("message", ""), **_plan_columns(doc))
        row["plan_json"] = json.dumps(doc)
        if doc["status"] == "ok" and task.get("verify", False):
            row["independent_verified"] = _verify(task, doc)
    except Exception as e:           # a bug, not a planning outcome: an error row, never a lost row
        row.update(status="error", message=f"{type(e).__name__}: {e}", error=traceback.format_exc()[-4000:])
    finally:
        row["task_seconds"] = round(time.perf_counter() - t_task, 3)
        row["finished_utc"] = _now()
        row["peak_rss_mib"] = peak_rss_mib()
    return row


def _plan_with_timeout(plan_fn: PlanFn, scenario, timeout_s: float):
    """(result, None), or (None, (status, message, traceback)) for an exception or a timeout."""
    cancel = threading.Event()
    box: dict[str, Any] = {}

    def target():
        try:
            box["res"] = plan_fn(scenario, cancel)
        except BaseException as e:     # carried back to the task's thread
            box["exc"] = e
            box["tb"] = traceback.format_exc()[-4000:]

    th = threading.Thread(target=target, name="rtplan-study-plan", daemon=True)
    th.start()
    th.join(timeout_s)
    if th.is_alive():
        cancel.set()
        th.join(_GRACE_S)
        how = ("the planner stopped: " + box["res"].message) if "res" in box else (
            "the planner stopped with an exception" if "exc" in box else
            f"the planner did not stop within {_GRACE_S:g} s of being cancelled")
        return None, ("timeout", f"timed out after {timeout_s:g} s; {how}", None)
    if "exc" in box:
        e = box["exc"]
        return None, ("error", f"{type(e).__name__}: {e}", box["tb"])
    return box["res"], None


def _verify(task: dict, doc: dict) -> bool | None:
    """The independent verifier's verdict on an ok plan, or None when it is not on this worker."""
    from pathlib import Path
    from ..bench.verifier import default_verifier, verify_independently
    path = task.get("verifier") or default_verifier()
    if not path or not Path(path).exists():
        return None
    ok, _ = verify_independently(task["scenario"], doc, str(path))
    return ok
