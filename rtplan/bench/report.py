"""The `rtplan.bench/1` report: its schema, a validator, and the cross-machine comparison table.

A report is one JSON object:
    schema        "rtplan.bench/1"
    created       ISO 8601 time (UTC)
    label         short name of the machine/configuration (a column header in `compare`)
    machine       facts (rtplan.bench.machine.machine_facts)
    cpu_score     {"score": float, "seconds_per_call": {...}, "reference": str, ...}
    geekbench6    null or {"single": int, "multi": int} as measured by the user
    jit           {"compile_s": float|null, "cache_load_s": float|null}
    settings      {"repeat": int, "quick": bool, "skip_phase": int|null, "objectives": [str]|null, ...}
    cases         [{"name", "file", "variant" ("full" | "skip-phase-4", "-pysolnp" appended for that
                    backend), "objective" (the [planner] objective asked for), "status", "verified",
                    "independent_verifier": null | {"executable", "problems"},
                    "total_seconds": {"min","median","max"}        (planning time),
                    "plan": {"objective" (the returned plan's), "driving_time_s", "distance_m",
                             "cumulative_steer_change_rad", "cusps", "max_accel_mps2"},
                    "phases": [{"phase", "name", "seconds": {"min","median","max"},
                                "evaluations", "iterations", "nodes", "converged"}]}]
    by_objective  {objective: objective_summary figures} (a run with --objective)
    replans       [replan records] (a run with --replan, rtplan.bench.replanning; then no cases)

Older reports lack "objective", "plan", "by_objective" and "replans"; they still load.
"""
from __future__ import annotations

import json
import statistics
from pathlib import Path

SCHEMA = "rtplan.bench/1"
# what a plan drives, from its metrics (runner.metrics), in a case's "plan": reported together,
# never the driving time alone
DRIVING_KEYS = ("objective", "driving_time_s", "distance_m", "cumulative_steer_change_rad", "cusps",
                "max_accel_mps2")
PAPER = {"label": "paper (MATLAB fmincon, i7-11390H)", "paper_like": 363.8}

_REQUIRED = {"schema": str, "created": str, "label": str, "machine": dict, "cpu_score": dict, "jit": dict,
             "settings": dict, "cases": list}
_CASE = {"name": str, "variant": str, "status": str, "verified": bool, "total_seconds": dict, "phases": list}
_PHASE = {"phase": int, "name": str, "seconds": dict}


class ReportError(ValueError):
    pass


def validate(doc: dict) -> dict:
    """Raise ReportError naming the first field that breaks the schema; return doc."""
    def need(obj, spec, where):
        for k, t in spec.items():
            if k not in obj:
                raise ReportError(f"{where}{k}: missing")
            if not isinstance(obj[k], t):
                raise ReportError(f"{where}{k}: must be {t.__name__}")
    if not isinstance(doc, dict):
        raise ReportError("report must be a JSON object")
    need(doc, _REQUIRED, "")
    if doc["schema"] != SCHEMA:
        raise ReportError(f"schema: must be {SCHEMA!r}")
    if not isinstance(doc["cpu_score"].get("score"), (int, float)) or doc["cpu_score"]["score"] <= 0:
        raise ReportError("cpu_score.score: must be a positive number")
    for i, c in enumerate(doc["cases"]):
        need(c, _CASE, f"cases[{i}].")
        for s in ("min", "median", "max"):
            if not isinstance(c["total_seconds"].get(s), (int, float)):
                raise ReportError(f"cases[{i}].total_seconds.{s}: must be a number")
        for j, p in enumerate(c["phases"]):
            need(p, _PHASE, f"cases[{i}].phases[{j}].")
    return doc


def load(path: str | Path) -> dict:
    try:
        return validate(json.loads(Path(path).read_text()))
    except (OSError, json.JSONDecodeError) as e:
        raise ReportError(f"{path}: {e}") from None
    except ReportError as e:
        raise ReportError(f"{path}: {e}") from None


def _case(doc: dict, name: str, variant: str = "full", objective: str | None = None) -> dict | None:
    """The case `name` of a report; "full" is the default backend's run, "full-pysolnp" the
    reference's; under `objective` if given, else the first objective planned."""
    return next((c for c in doc["cases"] if c["name"] == name and c["variant"] == variant
                 and (objective is None or c.get("objective") == objective)), None)


def _phase_medians(case: dict) -> dict[int, float]:
    out: dict[int, float] = {}
    for p in case["phases"]:
        out[p["phase"]] = out.get(p["phase"], 0.0) + p["seconds"]["median"]   # Phase 6 rounds add up
    return out


def compare_rows(reports: list[dict], case: str = "paper_like", estimates: dict[str, float] | None = None,
                 objective: str | None = None) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the comparison table for one case (one column per report), under
    `objective` where the reports planned several (default: each report's first)."""
    estimates = estimates or {}
    cols = [r["label"] for r in reports] + [f"{k} (estimate)" for k in estimates] + [PAPER["label"]]
    fmt = lambda x, p=2: "-" if x is None else f"{x:.{p}f}"
    cases = [_case(r, case, objective=objective) for r in reports]
    base_norm = None
    norms = []
    for r, c in zip(reports, cases):
        norm = c["total_seconds"]["median"] * r["cpu_score"]["score"] / 1000.0 if c else None
        norms.append(norm)
        if base_norm is None:
            base_norm = norm
    rows: list[list[str]] = []
    phase_ids = sorted({p for c in cases if c for p in _phase_medians(c)})
    for ph in phase_ids:
        row = [f"phase {ph} median [s]"]
        for c in cases:
            row.append(fmt(_phase_medians(c).get(ph)) if c else "-")
        row += ["-"] * len(estimates) + ["-"]
        rows.append(row)
    totals = [c["total_seconds"]["median"] if c else None for c in cases]
    est_totals = [base_norm * 1000.0 / s if base_norm else None for s in estimates.values()]
    rows.append(["total median [s]"] + [fmt(t) for t in totals] + [fmt(t) for t in est_totals]
                + [fmt(PAPER.get(case), 1) if case in PAPER else "-"])
    rows.append(["status / verified"] + [f"{c['status']} / {'yes' if c['verified'] else 'no'}" if c else "-" for c in cases]
                + ["-"] * len(estimates) + ["ok / -" if case in PAPER else "-"])
    drive = [(c.get("plan") or {}) if c else {} for c in cases]
    rows.append(["objective"] + [c.get("objective") or "-" if c else "-" for c in cases] + ["-"] * len(estimates)
                + ["paper" if case in PAPER else "-"])
    for key, label, p in _DRIVING_ROWS:
        rows.append([label] + [fmt(d.get(key), p) for d in drive] + ["-"] * len(estimates) + ["-"])
    rows.append(["CPU score (rtplan)"] + [fmt(r["cpu_score"]["score"], 0) for r in reports]
                + [fmt(s, 0) for s in estimates.values()] + ["-"])
    gb = [r.get("geekbench6") or {} for r in reports]
    if any(gb):
        rows.append(["GeekBench 6 single/multi"] + [f"{g.get('single', '-')}/{g.get('multi', '-')}" if g else "-" for g in gb]
                    + ["-"] * len(estimates) + ["-"])
    rows.append(["total x score/1000 [s]"] + [fmt(n) for n in norms] + [fmt(base_norm) if base_norm else "-"] * len(estimates) + ["-"])
    first = totals[0] if totals and totals[0] else None
    ratio = [fmt(t / first) if (t and first) else "-" for t in totals] + [fmt(t / first) if (t and first) else "-" for t in est_totals]
    paper_ratio = fmt(PAPER[case] / first) if (case in PAPER and first) else "-"
    rows.append(["time / first column"] + ratio + [paper_ratio])
    skipped = [_case(r, case, "skip-phase-4", objective) for r in reports]
    if any(skipped):
        rows.append(["total without phase 4 [s]"] + [fmt(c["total_seconds"]["median"]) if c else "-" for c in skipped]
                    + ["-"] * len(estimates) + ["-"])
    jit = [r["jit"].get("compile_s") for r in reports]
    rows.append(["JIT compile, cold cache [s]"] + [fmt(j) for j in jit] + ["-"] * len(estimates) + ["-"])
    return [f"{case}"] + cols, rows


# the plan's driving figures in the tables: (key of a case's "plan", row label, decimals)
_DRIVING_ROWS = (("driving_time_s", "driving time [s]", 1), ("distance_m", "distance [m]", 1),
                 ("cumulative_steer_change_rad", "steering change [rad]", 2), ("cusps", "cusps", 0))


def backend_rows(report: dict) -> tuple[list[str], list[list[str]]]:
    """Both backends side by side, one row per case and phase of one report (`--solver solnp
    pysolnp`): median seconds, evaluations, iterations and violation of each, and the speed-up."""
    header = ["case", "phase", "solnp [s]", "evals", "its", "violation", "pysolnp [s]", "evals", "its", "violation",
              "speed-up"]
    rows = []
    for c in report["cases"]:
        if c["variant"] != "full":
            continue
        ref = _case(report, c["name"], "full-pysolnp", c.get("objective"))
        if ref is None:
            continue
        fmt = lambda x, f: "-" if x is None else format(x, f)
        ours_p, ref_p = {}, {}
        for d, case in ((ours_p, c), (ref_p, ref)):
            for p in case["phases"]:
                d.setdefault(p["phase"], p)          # the first Phase 6 round
        for ph in sorted(ours_p):
            a, b = ours_p[ph], ref_p.get(ph)
            if b is None:
                continue
            sa, sb = a["seconds"]["median"], b["seconds"]["median"]
            rows.append([c["name"], str(ph), f"{sa:.2f}", fmt(a.get("evaluations"), "d"), fmt(a.get("iterations"), "d"),
                         fmt(a.get("violation"), ".1e"), f"{sb:.2f}", fmt(b.get("evaluations"), "d"),
                         fmt(b.get("iterations"), "d"), fmt(b.get("violation"), ".1e"),
                         f"{sb / sa:.1f}x" if sa > 0 else "-"])
        ta, tb = c["total_seconds"]["median"], ref["total_seconds"]["median"]
        rows.append([c["name"], "total", f"{ta:.2f}", "", "", f"{c['status']}/{'yes' if c['verified'] else 'no'}",
                     f"{tb:.2f}", "", "", f"{ref['status']}/{'yes' if ref['verified'] else 'no'}", f"{tb / ta:.1f}x"])
    return header, rows


STATUS_LEFT = (0, 1, 2, 12)      # the left-aligned columns of status_rows: case, variant, objective, reason


def _num(x, p: int) -> str:
    return "-" if x is None else f"{x:.{p}f}"


def status_rows(report: dict) -> tuple[list[str], list[list[str]]]:
    """One row per case, variant and objective: the last run's status, rtplan's dense verdict, the
    independent verifier's (for an ok plan, where it ran), the median planning seconds beside what
    the plan drives (driving time, distance, cumulative steering change, cusps, the peak
    acceleration) and why a run was not ok.  Left-align STATUS_LEFT."""
    header = ["case", "variant", "objective", "status", "verified", "independent", "planning [s]", "driving [s]",
              "distance [m]", "steer change [rad]", "cusps", "max accel [m/s2]", "reason"]
    rows = []
    for c in report["cases"]:
        ind = c.get("independent_verifier")
        ind_s = "-" if ind is None else ("accepted" if ind["executable"] else "REJECTED")
        reason = c.get("message") or ""
        if ind is not None and not ind["executable"]:
            reason = "; ".join(ind["problems"]) or "rejected"
        d = c.get("plan") or {}
        objective = c.get("objective") or "-"
        if d.get("objective") and d["objective"] != c.get("objective"):
            objective += f" (plan: {d['objective']})"          # the fallback to "paper" came back
        rows.append([c["name"], c["variant"], objective, c["status"], "yes" if c["verified"] else "no", ind_s,
                     f"{c['total_seconds']['median']:.2f}", _num(d.get("driving_time_s"), 1),
                     _num(d.get("distance_m"), 1), _num(d.get("cumulative_steer_change_rad"), 2),
                     _num(d.get("cusps"), 0), _num(d.get("max_accel_mps2"), 2), reason or "-"])
    return header, rows


def _median(xs: list) -> float | None:
    xs = [x for x in xs if x is not None]
    return float(statistics.median(xs)) if xs else None


def objective_summary(cases: list[dict]) -> dict:
    """Per objective, over the cases of variant "full": how many plan ok, how many ok plans the
    independent verifier checked and accepted, the median planning seconds (all cases), and the
    median driving time, distance, steering change and cusps of the ok plans, both over each
    objective's own ok plans and over the cases ok under every objective (`*_common`, the
    like-for-like comparison)."""
    full = [c for c in cases if c["variant"] == "full"]
    objs = list(dict.fromkeys(c.get("objective") for c in full))
    ok_all = {c["name"] for c in full if c["status"] == "ok"}
    for o in objs:
        ok_all &= {c["name"] for c in full if c.get("objective") == o and c["status"] == "ok"}
    out = {}
    for o in objs:
        sub = [c for c in full if c.get("objective") == o]
        ok = [c for c in sub if c["status"] == "ok"]
        checked = [c for c in ok if c.get("independent_verifier") is not None]
        common = [c for c in ok if c["name"] in ok_all]
        fig = {"cases": len(sub), "ok": len(ok), "ok_share": len(ok) / len(sub) if sub else None,
               "independent_checked": len(checked),
               "independent_accepted": sum(bool(c["independent_verifier"]["executable"]) for c in checked),
               "median_planning_s": _median([c["total_seconds"]["median"] for c in sub]),
               "common_cases": len(common)}
        for key in ("driving_time_s", "distance_m", "cumulative_steer_change_rad", "cusps"):
            fig[f"median_{key}"] = _median([(c.get("plan") or {}).get(key) for c in ok])
            fig[f"median_{key}_common"] = _median([(c.get("plan") or {}).get(key) for c in common])
        fig["median_planning_s_common"] = _median([c["total_seconds"]["median"] for c in common])
        out[str(o)] = fig
    return out


def objective_rows(report: dict) -> tuple[list[str], list[list[str]]]:
    """The objectives side by side (a run with --objective A B): per case and variant one row per
    objective with its status, independent verdict, planning and driving figures, and the ratios
    of its planning and driving time to those of the reference objective ("paper" where planned,
    else the first); then one summary row per objective over all cases (objective_summary)."""
    objs = list(dict.fromkeys(c.get("objective") for c in report["cases"]))
    base = "paper" if "paper" in objs else objs[0] if objs else None
    header = ["case", "variant", "objective", "status", "independent", "planning [s]", "driving [s]", "distance [m]",
              "steer change [rad]", "cusps", f"planning / {base}", f"driving / {base}"]
    ratio = lambda a, b: f"{a / b:.2f}" if (a is not None and b) else "-"
    rows = []
    for c in report["cases"]:
        ref = _case(report, c["name"], c["variant"], base)
        d, r = c.get("plan") or {}, (ref or {}).get("plan") or {}
        ind = c.get("independent_verifier")
        both_ok = ref is not None and c["status"] == ref["status"] == "ok"
        rows.append([c["name"], c["variant"], str(c.get("objective")), c["status"],
                     "-" if ind is None else ("accepted" if ind["executable"] else "REJECTED"),
                     f"{c['total_seconds']['median']:.2f}", _num(d.get("driving_time_s"), 1),
                     _num(d.get("distance_m"), 1), _num(d.get("cumulative_steer_change_rad"), 2),
                     _num(d.get("cusps"), 0),
                     ratio(c["total_seconds"]["median"], ref["total_seconds"]["median"]) if ref else "-",
                     ratio(d.get("driving_time_s"), r.get("driving_time_s")) if both_ok else "-"])
    summary = report.get("by_objective") or objective_summary(report["cases"])
    b = summary.get(str(base), {})
    for o, f in summary.items():
        rows.append([f"all ({f['cases']} cases)", "full", o, f"{f['ok']}/{f['cases']} ok",
                     f"{f['independent_accepted']}/{f['independent_checked']} accepted",
                     _num(f["median_planning_s"], 2), _num(f["median_driving_time_s"], 1),
                     _num(f["median_distance_m"], 1), _num(f["median_cumulative_steer_change_rad"], 2),
                     _num(f["median_cusps"], 1),
                     ratio(f["median_planning_s_common"], b.get("median_planning_s_common")),
                     ratio(f["median_driving_time_s_common"], b.get("median_driving_time_s_common"))])
    return header, rows


def replan_rows(report: dict) -> tuple[list[str], list[list[str]]]:
    """The replans of a --replan report side by side with their full plans: per case the full
    plan's status, planning and driving time, the replan's point (at, offset), status,
    warm_started, planning time and their ratio, the independent verdict on the replan against
    the moving scenario, and why a replan was not ok."""
    header = ["case", "objective", "full", "full [s]", "full drives [s]", "at [s]", "replan", "warm", "replan [s]",
              "replan / full", "replan drives [s]", "independent", "reason"]
    rows = []
    for r in report.get("replans", []):
        f, p = r["full"], r["replan"]
        ind = p.get("independent_verifier")
        rows.append([r["name"], str(r.get("objective")), f["status"], _num((f.get("total_seconds") or {}).get("median"), 3),
                     _num((f.get("plan") or {}).get("driving_time_s"), 1), _num(r.get("at_s"), 2), p["status"],
                     "-" if p.get("warm_started") is None else ("yes" if p["warm_started"] else "no"),
                     _num((p.get("total_seconds") or {}).get("median"), 3), _num(r.get("ratio"), 3),
                     _num((p.get("plan") or {}).get("driving_time_s"), 1),
                     "-" if ind is None else ("accepted" if ind["executable"] else "REJECTED"),
                     (p.get("message") or "-") if ind is None or ind["executable"]
                     else "; ".join(ind["problems"]) or "rejected"])
    return header, rows


def mismatches(reports: list[dict], case: str = "paper_like") -> list[str]:
    """Why the columns of a comparison may not be comparable: reports from different commits, or
    whose case was a different scenario file (by its SHA-256)."""
    notes = []
    commits = {(r["machine"].get("rtplan") or {}).get("commit") for r in reports}
    if len(commits) > 1:
        notes.append("reports come from different commits: " + ", ".join(sorted(str(c)[:10] for c in commits)))
    hashes = {c.get("scenario_sha256") for c in (_case(r, case) for r in reports) if c}
    if len(hashes) > 1:
        notes.append(f"the scenario of {case} differs between reports (or is not recorded in older ones)")
    return notes


def render(header: list[str], rows: list[list[str]], markdown: bool = False, left: tuple[int, ...] = (0,)) -> str:
    """A plain table (the columns in `left` left-aligned, the others right-aligned) or a Markdown one."""
    if markdown:
        cell = lambda x: str(x).replace("|", "\\|")
        lines = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(cell(x) for x in r) + " |" for r in rows]
        return "\n".join(lines)
    widths = [max(len(str(x[i])) for x in [header] + rows) for i in range(len(header))]
    line = lambda r: "  ".join(str(x).ljust(w) if i in left else str(x).rjust(w)
                               for i, (x, w) in enumerate(zip(r, widths))).rstrip()
    return "\n".join([line(header), "  ".join("-" * w for w in widths)] + [line(r) for r in rows])
