"""Robustness benchmark: plan many seeded random yards (rtplan.scenarios.random) and report the
share that plan `ok`, the share of `ok` plans the independent verifier accepts, and the median
and worst planning time.

Two ways to run the same yards: `robustness` plans them in local processes (`--jobs`), and
`robustness_on_dask` sends them through the study machinery (rtplan.study) to a Dask cluster
(`--scheduler`), which also streams every row into a Parquet table.  Both give the same report.
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np


def default_verifier() -> Path | None:
    """../shared/tools/verify_plan.py beside the checkout, if it is there."""
    here = Path(__file__).resolve()
    for up in here.parents:
        cand = up.parent / "shared" / "tools" / "verify_plan.py"
        if cand.exists():
            return cand
    return None


# the smallest planner settings (those of runner.warm_up): a smoke run of the machinery (--quick)
SMOKE = {"nodes": 6, "refine_nodes": [8], "kg": 2}


def run_one(seed: int, n_trailers: int, verifier: str | None, budget_s: float, planner: dict | None = None) -> dict:
    from rtplan.runner import plan, plan_document
    from rtplan.scenario import parse_scenario
    from rtplan.scenarios.random import random_scenario
    doc = random_scenario(seed, n_trailers)
    if planner:
        doc["planner"] = dict(planner)
    sc = parse_scenario(doc)
    t0 = time.perf_counter()
    try:
        res = plan(sc, budget_s=budget_s)
    except Exception as e:          # a bug, not a planning outcome: count it as a failure and say so
        return {"seed": seed, "trailers": n_trailers, "status": "error", "message": f"{type(e).__name__}: {e}",
                "seconds": round(time.perf_counter() - t0, 3)}
    sec = time.perf_counter() - t0
    out = {"seed": seed, "trailers": n_trailers, "status": res.status, "message": res.message, "seconds": round(sec, 3)}
    if res.status == "ok" and verifier:
        out["verified"], out["verifier_problems"] = verify_independently(doc, plan_document(res), verifier)
    return out


def verify_independently(scenario_doc: dict, plan_doc: dict, verifier: str) -> tuple[bool, list[str]]:
    """Run the independent verifier script on a scenario and plan: (executable, first problems)."""
    with tempfile.TemporaryDirectory() as d:
        sp, pp = Path(d) / "s.json", Path(d) / "p.json"
        sp.write_text(json.dumps(scenario_doc))
        pp.write_text(json.dumps(plan_doc))
        r = subprocess.run([sys.executable, verifier, str(sp), str(pp)], capture_output=True, text=True)
        try:
            rep = json.loads(r.stdout)
        except json.JSONDecodeError:
            rep = {"executable": False, "problems": [r.stderr.strip()[-200:]]}
    return bool(rep.get("executable")), list(rep.get("problems", []))[:3]


def robustness(count: int = 50, seed: int = 0, jobs: int = 1, verifier: str | None = None, budget_s: float = 180.0,
               progress=lambda s: print(s, file=sys.stderr, flush=True), planner: dict | None = None) -> dict:
    if verifier is None:
        found = default_verifier()
        verifier = str(found) if found else None
    tasks = [(seed * 100_000 + i, i % 4) for i in range(count)]
    rows = []
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        futs = [ex.submit(run_one, s, n, verifier, budget_s, planner) for s, n in tasks]
        for f in futs:
            r = f.result()
            rows.append(r)
            progress(f"robustness {len(rows)}/{count}: seed {r['seed']} ({r['trailers']} trailers) {r['status']}"
                     f" {r['seconds']:.1f} s" + (f" verified={r['verified']}" if "verified" in r else "")
                     + (f" - {r['message']}" if r["message"] else ""))
    return summarise(rows, count, seed, verifier is not None, jobs=jobs)


def summarise(rows: list[dict], count: int, seed: int, verifier: bool, **extra) -> dict:
    """The rtplan.robustness/1 report of planned yards (rows: seed, trailers, status, message,
    seconds and, for ok plans the verifier checked, verified)."""
    ok = [r for r in rows if r["status"] == "ok"]
    secs = np.array([r["seconds"] for r in rows])
    checked = [r for r in ok if r.get("verified") is not None]
    return {
        "schema": "rtplan.robustness/1", "count": count, "seed": seed, **extra,
        "ok_share": len(ok) / count,
        "verified_share_of_ok": (sum(bool(r["verified"]) for r in checked) / len(checked)) if checked else None,
        "verifier": verifier,
        "median_seconds": float(np.median(secs)), "worst_seconds": float(secs.max()),
        "by_trailers": {str(n): {"ok": sum(1 for r in rows if r["trailers"] == n and r["status"] == "ok"),
                                 "count": sum(1 for r in rows if r["trailers"] == n)} for n in range(4)},
        "runs": rows,
    }


def robustness_on_dask(scheduler: str, table: Path, count: int = 50, seed: int = 0, verifier: str | None = None,
                       budget_s: float = 180.0, planner: dict | None = None, progress: bool = False) -> dict:
    """The same yards as `robustness`, planned on the Dask cluster at `scheduler` through the
    study machinery (timeouts, retries, error rows); the rows also go to the Parquet `table`."""
    import pandas as pd
    from distributed import Client
    from rtplan.study.execute import run_study
    from rtplan.study.spec import build_tasks, parse_spec
    if verifier is None:
        found = default_verifier()
        verifier = str(found) if found else None
    study = parse_spec({"schema": "rtplan.study/1", "name": f"robustness seed {seed}",
                        "base": {"random": {"count": count, "seed": seed}},
                        "planner": dict(planner or {}, budget_s=budget_s),
                        "run": {"verify": verifier is not None, "timeout_s": budget_s + 60.0}})
    with Client(scheduler, timeout=20) as client:
        out = run_study(build_tasks(study), table, client, study.run, verifier=verifier, progress=progress)
    df = pd.read_parquet(table)
    rows = []
    for r in df.itertuples(index=False):
        secs = r.total_seconds if pd.notna(r.total_seconds) else r.task_seconds
        row = {"seed": int(r.seed), "trailers": int(r.trailers), "status": r.status, "message": r.message or "",
               "seconds": round(float(secs), 3)}
        if r.status == "ok" and pd.notna(r.independent_verified):
            row["verified"] = bool(r.independent_verified)
        rows.append(row)
    return summarise(rows, count, seed, verifier is not None, scheduler=scheduler, workers=out.workers,
                     table=str(table), tasks_per_minute=out.tasks_per_minute)
