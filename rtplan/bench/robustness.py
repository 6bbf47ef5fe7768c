"""Robustness benchmark: plan many seeded random yards (rtplan.scenarios.random) and report the
share that plan `ok`, the share of `ok` plans the independent verifier accepts, and the median
and worst planning time."""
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


def run_one(seed: int, n_trailers: int, verifier: str | None, budget_s: float, solver: str | None = None) -> dict:
    from rtplan.runner import plan, plan_document
    from rtplan.scenario import parse_scenario
    from rtplan.scenarios.random import random_scenario
    doc = random_scenario(seed, n_trailers)
    sc = parse_scenario(doc)
    t0 = time.perf_counter()
    try:
        res = plan(sc, sc.settings.with_backend(solver) if solver else None, budget_s=budget_s)
    except Exception as e:          # a bug, not a planning outcome: count it as a failure and say so
        return {"seed": seed, "trailers": n_trailers, "status": "error", "message": f"{type(e).__name__}: {e}",
                "seconds": round(time.perf_counter() - t0, 3)}
    sec = time.perf_counter() - t0
    out = {"seed": seed, "trailers": n_trailers, "status": res.status, "message": res.message, "seconds": round(sec, 3)}
    if res.status == "ok" and verifier:
        with tempfile.TemporaryDirectory() as d:
            sp, pp = Path(d) / "s.json", Path(d) / "p.json"
            sp.write_text(json.dumps(doc))
            pp.write_text(json.dumps(plan_document(res)))
            r = subprocess.run([sys.executable, verifier, str(sp), str(pp)], capture_output=True, text=True)
            try:
                rep = json.loads(r.stdout)
            except json.JSONDecodeError:
                rep = {"executable": False, "problems": [r.stderr.strip()[-200:]]}
            out["verified"] = bool(rep.get("executable"))
            out["verifier_problems"] = rep.get("problems", [])[:3]
    return out


def robustness(count: int = 50, seed: int = 0, jobs: int = 1, verifier: str | None = None, budget_s: float = 180.0,
               progress=lambda s: print(s, file=sys.stderr, flush=True), solver: str | None = None) -> dict:
    if verifier is None:
        found = default_verifier()
        verifier = str(found) if found else None
    tasks = [(seed * 100_000 + i, i % 4) for i in range(count)]
    rows = []
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        futs = [ex.submit(run_one, s, n, verifier, budget_s, solver) for s, n in tasks]
        for f in futs:
            r = f.result()
            rows.append(r)
            progress(f"robustness {len(rows)}/{count}: seed {r['seed']} ({r['trailers']} trailers) {r['status']}"
                     f" {r['seconds']:.1f} s" + (f" verified={r['verified']}" if "verified" in r else "")
                     + (f" - {r['message']}" if r["message"] else ""))
    ok = [r for r in rows if r["status"] == "ok"]
    secs = np.array([r["seconds"] for r in rows])
    summary = {
        "schema": "rtplan.robustness/1", "count": count, "seed": seed, "jobs": jobs, "solver": solver or "default",
        "ok_share": len(ok) / count,
        "verified_share_of_ok": (sum(r.get("verified", False) for r in ok) / len(ok)) if ok else None,
        "verifier": verifier is not None,
        "median_seconds": float(np.median(secs)), "worst_seconds": float(secs.max()),
        "by_trailers": {str(n): {"ok": sum(1 for r in rows if r["trailers"] == n and r["status"] == "ok"),
                                 "count": sum(1 for r in rows if r["trailers"] == n)} for n in range(4)},
        "runs": rows,
    }
    return summary
