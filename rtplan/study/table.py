"""The results table: rows streamed into Parquet parts as they arrive, one table at the end.

While a study runs, every few rows (or seconds) the new rows are written as one small Parquet
file in `<table>.parts/`, so a study that is killed keeps every row it had flushed.  `close()`
(also after an interruption) merges the previous table, if any, and the parts into `<table>`
(written beside it and renamed into place) and removes the parts.  A task planned twice (an error
row re-run by `--resume`) keeps its last row.

`done_ids` is what `--resume` skips: tasks whose row has a planning outcome (ok, infeasible,
failed, invalid); error and timeout rows are planned again.
"""
from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any, Iterable

import pyarrow as pa
import pyarrow.parquet as pq

from .spec import is_number

FINAL_STATUSES = ("ok", "infeasible", "failed", "invalid")

_STR = ("task_id", "base", "scenario", "status", "message", "error", "warnings", "worker", "hostname",
        "machine_architecture", "machine_cpu", "machine_os", "machine_python", "rtplan_version", "rtplan_commit",
        "machine_json", "started_utc", "finished_utc", "scenario_json", "plan_json")
_INT = ("index", "seed", "repeat", "trailers", "attempt", "worker_pid", "points", "phase6_rounds", "machine_cores")
_FLOAT = ("total_seconds", "cost", "driving_time_s", "distance_m", "cumulative_steer_change_rad", "max_speed_mps",
          "min_clearance_m", "max_articulation_rad", "max_node_drift_m", "phase1_s", "phase2_s", "phase3_s",
          "phase4_s", "phase5_s", "phase6_s", "warmup_s", "task_seconds", "peak_rss_mib", "machine_memory_gib")
_BOOL = ("verified", "independent_verified")
ORDER = ("index", "task_id", "base", "seed", "repeat", "scenario", "trailers")


def var_column(key: str) -> str:
    return f"var.{key}"


def schema(variations: Iterable[dict[str, Any]]) -> pa.Schema:
    """The table's columns: the fixed ones and one `var.<key>` per varied key (float when every
    value is a number, else the value as JSON text)."""
    values: dict[str, list] = {}
    for v in variations:
        for k, x in v.items():
            values.setdefault(k, []).append(x)
    fields = {c: pa.int64() for c in _INT}
    fields.update({c: pa.string() for c in _STR})
    fields.update({c: pa.float64() for c in _FLOAT})
    fields.update({c: pa.bool_() for c in _BOOL})
    for k, xs in values.items():
        fields[var_column(k)] = pa.float64() if all(is_number(x, finite=False) for x in xs) else pa.string()
    names = list(ORDER) + sorted(c for c in fields if c.startswith("var.")) + [
        c for c in ("status", "message", "verified", "independent_verified") if c in fields]
    names += [c for c in fields if c not in names]
    return pa.schema([(n, fields[n]) for n in names])


def encode_variation(variation: dict[str, Any], sch: pa.Schema) -> dict[str, Any]:
    """Variation values as their row columns (JSON text where the column is a string)."""
    out = {}
    for k, x in variation.items():
        col = var_column(k)
        out[col] = json.dumps(x) if sch.field(col).type == pa.string() else float(x)
    return out


def parts_dir(table: Path) -> Path:
    return table.with_name(table.name + ".parts")


def read_rows(table: Path) -> pa.Table | None:
    """The finished table and any parts an interrupted run left, merged (last row per task), or None."""
    tables = []
    if table.exists():
        tables.append(pq.read_table(table))
    pdir = parts_dir(table)
    if pdir.is_dir():
        tables += [pq.read_table(p) for p in sorted(pdir.glob("part-*.parquet"))]
    if not tables:
        return None
    merged = pa.concat_tables(tables, promote_options="permissive")
    ids = merged.column("task_id").to_pylist()
    last = {tid: i for i, tid in enumerate(ids)}
    return merged.take(sorted(last.values())).sort_by("index")


def done_ids(table: Path) -> set[str]:
    """Task ids whose row has a planning outcome (what --resume skips)."""
    t = read_rows(table)
    if t is None:
        return set()
    return {tid for tid, st in zip(t.column("task_id").to_pylist(), t.column("status").to_pylist())
            if st in FINAL_STATUSES}


class TableWriter:
    """Streams rows into `<table>.parts/` and merges them into `<table>` on close."""

    def __init__(self, table: Path, sch: pa.Schema, flush_rows: int = 8, flush_s: float = 5.0):
        self.table, self.schema = Path(table), sch
        self.flush_rows, self.flush_s = flush_rows, flush_s
        self.buffer: list[dict[str, Any]] = []
        self.last_flush = time.monotonic()
        self.pdir = parts_dir(self.table)
        self.pdir.mkdir(parents=True, exist_ok=True)
        self.part = len(list(self.pdir.glob("part-*.parquet")))
        self.rows_written = 0

    def add(self, row: dict[str, Any]) -> None:
        self.buffer.append(row)
        if len(self.buffer) >= self.flush_rows or time.monotonic() - self.last_flush > self.flush_s:
            self.flush()

    def flush(self) -> None:
        if self.buffer:
            names = set(self.schema.names)
            rows = [{k: v for k, v in r.items() if k in names} for r in self.buffer]
            t = pa.Table.from_pylist(rows, schema=self.schema)
            tmp = self.pdir / f".part-{self.part:06d}.tmp"
            pq.write_table(t, tmp)
            tmp.rename(self.pdir / f"part-{self.part:06d}.parquet")
            self.part += 1
            self.rows_written += len(rows)
            self.buffer.clear()
        self.last_flush = time.monotonic()

    def close(self) -> pa.Table | None:
        """Flush, merge everything into the table file, remove the parts; the merged table."""
        self.flush()
        merged = read_rows(self.table)
        if merged is not None:
            tmp = self.table.with_name(f".{self.table.name}.tmp")
            pq.write_table(merged, tmp)
            tmp.replace(self.table)
        shutil.rmtree(self.pdir, ignore_errors=True)
        return merged


def remove_table(table: Path) -> None:
    """Delete a table and its parts (a fresh study over an old one)."""
    Path(table).unlink(missing_ok=True)
    shutil.rmtree(parts_dir(Path(table)), ignore_errors=True)
