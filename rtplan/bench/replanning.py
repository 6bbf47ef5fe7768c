"""`python -m rtplan.bench --replan`: the replan's planning time beside a full plan's, per case.

For each case (and each objective, alternating, where several are asked for) and each of K runs
(after a warm-up run): plan it from scratch, write the plan out and read it back as a plan file
(rtplan.planfile.plan_data, as `rtplan replan` does), then replan from `at` of its duration
(default REPLAN_AT, AT_BY_CASE for the cases whose issue names another point) displaced by
`offset` (default OFFSET: 0.3 m, -0.2 m, 0.05 rad, issue 21) through rtplan.replanning.replan.
Both planning times are the plans' own metrics.total_seconds (the kernels' first compile excluded),
measured side by side in one process; the report keeps their medians and the ratio, the replan's
status, warm_started (the warm plan passed, or the cold fallback ran), its start speed, the
evaluations of both, what both plans drive, and the independent verifier's verdict on the last
ok replan against the moving scenario it was planned for (`result.scenario.source`).

The report is an rtplan.bench/1 document with no `cases` and a `replans` list (report.replan_rows
prints it).
"""
from __future__ import annotations

import copy
import json
import statistics
import sys
from pathlib import Path

from .harness import QUICK, driving_figures, load_case, prepare, report_head

REPLAN_AT = 0.4                                   # share of the plan's duration (issue 21)
AT_BY_CASE = {"paper_reverse_bay": 0.5}           # issue 21 names 50 % for the reverse bay
OFFSET = (0.3, -0.2, 0.05)                        # world-frame dx [m], dy [m], dheading [rad]


def _stats(xs: list[float]) -> dict | None:
    if not xs:
        return None
    return {"min": round(min(xs), 4), "median": round(statistics.median(xs), 4), "max": round(max(xs), 4)}


def _evaluations(res) -> int:
    return int(sum(p.get("evaluations", 0) or 0 for p in res.phases))


def case_scenario(doc: dict, quick: bool, objective: str | None):
    """The case's scenario with the --quick settings and the objective written into its
    [planner] table, so that the moving scenario a replan derives from its source keeps them."""
    from rtplan.scenario import parse_scenario
    doc = copy.deepcopy(doc)
    table = dict(doc.get("planner") or {})
    if quick:
        table.update(QUICK)
    if objective:
        table["objective"] = objective
    if table:
        doc["planner"] = table
    return parse_scenario(doc)


def replan_case(path: Path, repeat: int, quick: bool, progress, at: float | None = None,
                offset: tuple[float, float, float] = OFFSET, budget_s: float | None = None,
                verifier: str | None = None, objectives: list[str] | None = None) -> list[dict]:
    """Plan and replan one case `repeat` times after a warm-up, under each of `objectives`
    (default: the scenario's own) in turn within each run; one record per objective."""
    from rtplan import runner
    from rtplan.planfile import plan_data
    from rtplan.replanning import replan
    _, sha, doc = load_case(path)
    objs = list(objectives) if objectives else [None]
    scenarios = {o: case_scenario(doc, quick, o) for o in objs}
    share = AT_BY_CASE.get(path.stem, REPLAN_AT) if at is None else at
    runs: dict = {o: [] for o in objs}
    for k in range(repeat + 1):
        for o in objs:
            sc = scenarios[o]
            label = "warm-up" if k == 0 else f"run {k}/{repeat}"
            full = runner.plan(sc, budget_s=budget_s)
            rec = {"full": full, "replan": None, "at_s": None, "error": None}
            if full.status == "ok":
                plan = plan_data(json.loads(json.dumps(runner.plan_document(full))), f"{path.stem} plan")
                rec["at_s"] = share * float(plan.t[-1])
                try:
                    rec["replan"] = replan(sc, plan, rec["at_s"], offset=offset, budget_s=budget_s)
                except ValueError as e:          # PlanFileError is a ScenarioError, a ValueError
                    rec["error"] = f"{type(e).__name__}: {e}"
            rp = rec["replan"]
            progress(f"bench --replan {path.stem} [{sc.settings.objective}] {label}: full {full.status} in "
                     f"{full.seconds:.2f} s; replan "
                     + (f"{rp.status} in {rp.seconds:.3f} s (warm_started={rp.warm_started})" if rp is not None
                        else rec["error"] or "skipped (the full plan is not ok)"))
            if k > 0:
                runs[o].append(rec)
    return [_record(path, sha, scenarios[o], runs[o], share, offset, verifier, progress) for o in objs]


def _record(path: Path, sha: str, sc, runs: list[dict], share: float, offset, verifier: str | None, progress) -> dict:
    from rtplan import runner
    last = runs[-1]
    full, rp = last["full"], last["replan"]
    full_s = _stats([r["full"].seconds for r in runs])
    rp_s = _stats([r["replan"].seconds for r in runs if r["replan"] is not None])
    replan_out: dict = {"status": "skipped", "message": last["error"] or "the full plan is not ok",
                        "warm_started": None, "total_seconds": None}
    if rp is not None:
        independent = None
        if rp.status == "ok" and verifier:
            from .verifier import verify_independently
            ok, problems = verify_independently(rp.scenario.source, runner.plan_document(rp), verifier)
            independent = {"executable": ok, "problems": problems}
            if not ok:
                progress(f"bench --replan {path.stem}: the independent verifier rejects the ok replan: "
                         f"{'; '.join(problems)}")
        replan_out = {"status": rp.status, "message": rp.message, "warm_started": rp.warm_started,
                      "statuses": [r["replan"].status for r in runs if r["replan"] is not None],
                      "warm": [r["replan"].warm_started for r in runs if r["replan"] is not None],
                      "total_seconds": rp_s, "evaluations": _evaluations(rp),
                      "start_speed_mps": float(rp.scenario.start_speed),
                      "verified": bool(rp.verdict.passed) if rp.verdict is not None else False,
                      "independent_verifier": independent, "plan": driving_figures(rp)}
    # the ratio of ok replans only: a replan refused at once (its start inside an obstacle) says nothing
    ok = rp is not None and rp.status == "ok" and full_s and full_s["median"] > 0
    ratio = rp_s["median"] / full_s["median"] if ok else None
    return {"name": path.stem, "file": str(path), "scenario_sha256": sha, "objective": sc.settings.objective,
            "at_share": share, "at_s": last["at_s"], "offset": list(offset),
            "full": {"status": full.status, "message": full.message, "total_seconds": full_s,
                     "statuses": [r["full"].status for r in runs], "evaluations": _evaluations(full),
                     "plan": driving_figures(full)},
            "replan": replan_out, "ratio": None if ratio is None else round(ratio, 4)}


def run_replan_bench(cases: list[Path], repeat: int = 3, quick: bool = False, label: str | None = None,
                     geekbench: dict | None = None, jit: bool = True,
                     progress=lambda s: print(s, file=sys.stderr, flush=True), at: float | None = None,
                     offset: tuple[float, float, float] = OFFSET, budget_s: float | None = None,
                     verifier: str | None = None, objectives: list[str] | None = None) -> dict:
    """The --replan report of `cases` (see the module docstring)."""
    jit_fig, score = prepare(quick, jit, progress)
    replans = []
    for c in cases:
        replans += replan_case(c, repeat, quick, progress, at, offset, budget_s, verifier, objectives)
    return dict(report_head(label, geekbench, jit_fig, score),
                settings={"repeat": repeat, "quick": quick, "replan": True, "at_share": at, "offset": list(offset),
                          "budget_s": budget_s, "verifier": verifier, "objectives": objectives},
                cases=[], replans=replans)
