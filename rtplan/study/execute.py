"""Run a study's tasks on a Dask cluster and stream their rows into the results table.

Every task is submitted at once (one thread per worker: the planner is single-threaded).  As each
future completes its row goes to the table.  An "error" row (the task raised) and a future that
failed (its worker died more often than the scheduler allows, or it could not be run) are
submitted again while the task has attempts left, then kept as an error row; a worker that dies
under a task is handled by the scheduler, which runs the task elsewhere.  So every task ends as
exactly one row.  "timeout" rows are kept as they are unless `retry_timeouts` is set.
"""
from __future__ import annotations

import json
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from .spec import RunOptions, Task
from .table import TableWriter, done_ids, encode_variation, remove_table, schema
from .task import PlanFn, run_task


@dataclass
class Outcome:
    rows: int                   # rows in the table now
    new_rows: int               # rows planned by this run
    skipped: int                # tasks --resume found done
    resubmitted: int            # attempts after an error
    wall_s: float               # first submission to last row
    workers: int

    @property
    def tasks_per_minute(self) -> float | None:
        return 60.0 * self.new_rows / self.wall_s if self.wall_s > 0 and self.new_rows else None


def payload(task: Task, options: RunOptions, attempt: int, verifier: str | None) -> dict[str, Any]:
    """What a worker needs for one attempt of a task (plain data)."""
    return {"task_id": task.task_id, "scenario": task.scenario, "problem": task.problem,
            "timeout_s": options.timeout_s, "verify": options.verify, "verifier": verifier, "attempt": attempt}


def _meta(task: Task, sch) -> dict[str, Any]:
    doc = task.scenario or {}
    trs = doc.get("vehicle", {}).get("trailers") if isinstance(doc.get("vehicle"), dict) else None
    row = {"index": task.index, "task_id": task.task_id, "base": task.base, "seed": task.seed, "repeat": task.repeat,
           "scenario": doc.get("name") if isinstance(doc.get("name"), str) else None,
           "trailers": len(trs) if isinstance(trs, list) else None,
           "scenario_json": json.dumps(task.scenario) if task.scenario is not None else None}
    row.update(encode_variation(task.variation, sch))
    return row


def _lost_row(task: Task, attempt: int, exc: BaseException) -> dict[str, Any]:
    return {"task_id": task.task_id, "attempt": attempt, "status": "error",
            "message": f"the task did not return: {type(exc).__name__}: {exc}"[:2000], "error": repr(exc)[:4000]}


def run_study(tasks: list[Task], table: Path, client, options: RunOptions = RunOptions(), *, resume: bool = False,
              plan_fn: PlanFn | None = None, verifier: str | None = None, progress: bool = False,
              on_row: Callable[[dict], None] | None = None) -> Outcome:
    """Plan `tasks` on the Dask `client`'s cluster into the Parquet file `table`.

    Parameters
    ----------
    tasks:
        From `spec.build_tasks`.
    table:
        The results file; without `resume` an old one is replaced.
    client:
        A `distributed.Client`.
    options:
        Timeout, retries and verification of every task.
    resume:
        Skip tasks whose row in `table` (or its parts) has a planning outcome.
    plan_fn:
        Stand-in planner for tests (see `task.run_task`).
    verifier:
        Path of the independent verifier on the workers (None: looked up on each worker).
    progress:
        Show a progress bar on stderr.
    on_row:
        Called with each row as it is stored.

    Returns
    -------
    Outcome
        Row counts, the resubmissions, wall seconds and the number of workers.
    """
    from distributed import as_completed
    table = Path(table)
    sch = schema(t.variation for t in tasks)
    skip = done_ids(table) if resume else set()
    if not resume:
        remove_table(table)
    todo = [t for t in tasks if t.task_id not in skip]
    writer = TableWriter(table, sch)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), unit="plan", file=sys.stderr,
                   dynamic_ncols=True, smoothing=0.1)
    counts: dict[str, int] = {}
    pending: dict[str, tuple[Task, int]] = {}

    run = uuid.uuid4().hex[:8]        # keys unique to this run: an old run's futures are never reused

    def submit(task: Task, attempt: int):
        key = f"rtplan-plan-{task.task_id}-{attempt}-{run}"
        pending[key] = (task, attempt)
        return client.submit(run_task, payload(task, options, attempt, verifier), plan_fn, key=key, pure=False,
                             retries=0)

    t0 = time.monotonic()
    resubmitted = new = 0
    try:
        futures = [submit(t, 1) for t in todo]
        ac = as_completed(futures)
        del futures
        for fut in ac:
            task, attempt = pending.pop(fut.key)
            try:
                row = fut.result()
            except Exception as e:          # the future itself failed: lost worker(s), unpicklable input
                row = _lost_row(task, attempt, e)
            fut.release()
            retry = row.get("status") == "error" or (row.get("status") == "timeout" and options.retry_timeouts)
            if retry and attempt <= options.retries:
                ac.add(submit(task, attempt + 1))
                resubmitted += 1
                continue
            row = dict(row, **_meta(task, sch), attempt=attempt)
            writer.add(row)
            new += 1
            counts[row["status"]] = counts.get(row["status"], 0) + 1
            if bar is not None:
                bar.set_postfix_str(", ".join(f"{k} {v}" for k, v in sorted(counts.items())), refresh=False)
                bar.update(1)
            if on_row is not None:
                on_row(row)
        wall = time.monotonic() - t0
    finally:
        if bar is not None:
            bar.close()
        merged = writer.close()
    workers = len(client.scheduler_info().get("workers", {}))
    return Outcome(merged.num_rows if merged is not None else 0, new, len(tasks) - len(todo), resubmitted, wall, workers)
