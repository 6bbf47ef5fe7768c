"""`python -m rtplan.bench`: time the planner per case and per phase on this machine.

Each case is planned once as a warm-up and then K times; JIT compilation is measured on its own
(a fresh process with an empty Numba cache, and one with the cache warm).  Per case and phase
the report keeps wall seconds (min, median, max), evaluations, iterations, nodes, the final
status and the dense verdict, and per case what the plan drives (`plan`: driving time, distance,
cumulative steering change, cusps, peak acceleration, the returned plan's objective).
`--skip-phase 4` adds the ablation of the paper's Table 3.

`objectives` (`--objective time paper`) plans every case under each [planner] objective, the
scenario's own overridden, side by side: the objectives' runs alternate (warm-up of each, then
run 1 of each, ...), so a drift of the machine's load falls on both alike.
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

from .cpuscore import cpu_score
from .machine import machine_facts
from .report import DRIVING_KEYS, SCHEMA, objective_summary

QUICK = {"nodes": 12, "refine_nodes": [16], "kg": 2}

_WARM = "import time; t=time.perf_counter(); from rtplan.bench.harness import warm_up; warm_up(); print(time.perf_counter()-t)"


def warm_up() -> None:
    """Compile (or load from cache) every kernel the planner and the CPU score use."""
    from rtplan.runner import warm_up as warm_planner
    from . import cpuscore
    warm_planner()
    for fn in cpuscore.workloads().values():
        fn()


def jit_seconds() -> dict:
    """Seconds to warm up in a fresh process: with an empty Numba cache, then with it filled."""
    out = {}
    with tempfile.TemporaryDirectory() as d:
        env = dict(os.environ, NUMBA_CACHE_DIR=d)
        for key in ("compile_s", "cache_load_s"):
            r = subprocess.run([sys.executable, "-c", _WARM], env=env, capture_output=True, text=True)
            out[key] = round(float(r.stdout.strip().splitlines()[-1]), 3) if r.returncode == 0 else None
    return out


def _stats(xs: list[float]) -> dict:
    return {"min": round(min(xs), 4), "median": round(statistics.median(xs), 4), "max": round(max(xs), 4)}


def load_case(path: Path):
    """(scenario, scenario_sha256, document) of a case file: an rtplan scenario, or a TPCAP scene
    (.csv) converted on the fly (the hash is then that of the converted TOML text)."""
    from rtplan.scenario import load_scenario, parse_scenario
    if path.suffix.lower() == ".csv":
        from rtplan.tpcap import convert, dumps_toml
        doc, notes = convert(path)
        return parse_scenario(doc), hashlib.sha256(dumps_toml(doc, notes).encode()).hexdigest(), doc
    sc = load_scenario(path)
    return sc, hashlib.sha256(path.read_bytes()).hexdigest(), sc.source


def driving_figures(res) -> dict:
    """The plan's driving time, distance, cumulative steering change, cusps, peak acceleration and
    the objective it was planned under (runner.metrics; None where the run has no trajectory)."""
    from rtplan import runner
    m = runner.metrics(res)
    return {k: m.get(k) for k in DRIVING_KEYS}


def case_settings(sc, quick: bool, solver: str | None = None, objective: str | None = None):
    """The planner settings of a case: the scenario's [planner] table, with the --quick settings,
    the objective and the backend overriding it where given."""
    from rtplan.settings import parse_settings
    table = dict(sc.planner, **QUICK) if quick else dict(sc.planner)
    if objective:
        table["objective"] = objective
    settings = parse_settings(table)
    return settings.with_backend(solver) if solver else settings


def bench_case(path: Path, repeat: int, quick: bool, skip: tuple[int, ...], progress,
               solver: str | None = None, budget_s: float | None = None, verifier: str | None = None,
               objectives: list[str] | None = None) -> list[dict]:
    """Plan one case (a warm-up, then `repeat` runs) under each of `objectives` (default: the
    scenario's own), the objectives alternating run by run, each run within `budget_s` (default:
    the scenario's); an `ok` last run is also checked by the independent `verifier` script, if
    given.  One record per objective: its `objective` is the one asked for, its plan's
    `plan.objective` the one the returned plan was made under (a rejected minimum-time plan is
    planned again under "paper", runner._optimise_path)."""
    from rtplan import runner
    sc, sha, doc = load_case(path)
    objs = list(objectives) if objectives else [None]
    settings = {o: case_settings(sc, quick, solver, o) for o in objs}
    runs: dict = {o: [] for o in objs}
    for k in range(repeat + 1):
        for o in objs:
            st = settings[o]
            t0 = time.perf_counter()
            res = runner.plan(sc, st, budget_s=budget_s, skip_phases=skip)
            sec = time.perf_counter() - t0
            label = "warm-up" if k == 0 else f"run {k}/{repeat}"
            drive = f", drives {res.trajectory.T:.1f} s" if res.trajectory is not None else ""
            progress(f"bench {path.stem}{' (skip phase 4)' if skip else ''} [{st.solver.backend}, {st.objective}] "
                     f"{label}: {res.status} in {sec:.2f} s{drive}")
            if k > 0:
                runs[o].append((sec, res))
    return [_case_record(path, sha, doc, settings[o], runs[o], skip, solver, verifier, progress) for o in objs]


def _case_record(path: Path, sha: str, doc: dict, settings, runs: list, skip: tuple[int, ...], solver: str | None,
                 verifier: str | None, progress) -> dict:
    from rtplan import runner
    phases: dict[tuple, list] = {}
    for _, res in runs:
        for i, p in enumerate(res.phases):
            phases.setdefault((i, p["phase"]), []).append(p)
    out_phases = []
    for (i, ph), recs in sorted(phases.items()):
        r0 = recs[0]
        out_phases.append({"phase": ph, "name": r0["name"], "seconds": _stats([r["seconds"] for r in recs]),
                           "evaluations": r0.get("evaluations"), "iterations": r0.get("iterations"),
                           "nodes": r0.get("nodes"), "converged": r0.get("converged"),
                           "objective": r0.get("objective"),
                           "violation": max(r0["eq_residual"], r0["ineq_violation"]) if "eq_residual" in r0 else None})
    last = runs[-1][1]
    independent = None
    if last.status == "ok" and verifier:
        from .verifier import verify_independently
        ok, problems = verify_independently(doc, runner.plan_document(last), verifier)
        independent = {"executable": ok, "problems": problems}
        if not ok:
            progress(f"bench {path.stem} [{settings.objective}]: the independent verifier rejects the ok plan: "
                     f"{'; '.join(problems)}")
    backend = settings.solver.backend
    variant = ("skip-phase-4" if 4 in skip else "full") + ("" if solver in (None, "solnp") else f"-{backend}")
    return {
        "name": path.stem, "file": str(path), "variant": variant, "solver": backend,
        "objective": settings.objective, "plan": driving_figures(last),
        "scenario_sha256": sha,
        "planner_settings": _jsonable(dataclasses.asdict(settings)),
        "status": last.status, "message": last.message,
        "verified": bool(last.verdict.passed) if last.verdict is not None else False,
        "independent_verifier": independent,
        "total_seconds": _stats([s for s, _ in runs]), "phases": out_phases,
        "statuses": [r.status for _, r in runs],
    }


def default_cases() -> list[Path]:
    for base in (Path.cwd() / "examples", Path(__file__).resolve().parents[2] / "examples"):
        if base.is_dir():
            return sorted(base.glob("*.toml"))
    from rtplan.scenario import builtin_scenario_path
    return [builtin_scenario_path()]


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def tpcap_dir() -> Path | None:
    """../shared/data/tpcap beside the checkout (from the working folder or from this package), if there."""
    for base in [Path.cwd()] + list(Path(__file__).resolve().parents):
        cand = base.parent / "shared" / "data" / "tpcap"
        if cand.is_dir():
            return cand
    return None


def tpcap_cases(folder: Path) -> list[Path]:
    """The TPCAP scenes of a folder (CaseN.csv) in case-number order."""
    def number(p: Path):
        digits = "".join(c for c in p.stem if c.isdigit())
        return (int(digits) if digits else 0, p.name)
    return sorted(folder.glob("*.csv"), key=number)


def run_bench(cases: list[Path], repeat: int = 3, quick: bool = False, skip_phase: int | None = None,
              label: str | None = None, geekbench: dict | None = None, jit: bool = True,
              progress=lambda s: print(s, file=sys.stderr, flush=True), solvers: list[str] | None = None,
              budget_s: float | None = None, verifier: str | None = None,
              objectives: list[str] | None = None) -> dict:
    """Plan every case with each backend in `solvers` (default: the scenarios' own) and under
    each objective in `objectives` (default: the scenarios' own) side by side, each run within
    `budget_s` (default: the scenario's); `verifier` checks the ok plans."""
    jit_fig, score = prepare(quick, jit, progress)
    results = []
    for c in cases:
        for solver in solvers or [None]:
            results += bench_case(c, repeat, quick, (), progress, solver, budget_s, verifier, objectives)
            if skip_phase:
                results += bench_case(c, repeat, quick, (skip_phase,), progress, solver, budget_s, verifier,
                                      objectives)
    return dict(report_head(label, geekbench, jit_fig, score),
                settings={"repeat": repeat, "quick": quick, "skip_phase": skip_phase, "solvers": solvers,
                          "budget_s": budget_s, "verifier": verifier, "objectives": objectives},
                cases=results, **({"by_objective": objective_summary(results)} if objectives else {}))


def prepare(quick: bool, jit: bool, progress) -> tuple[dict, dict]:
    """Before a bench's first plan: compile (or load) the kernels, measure the JIT in fresh
    processes (unless `jit` is off) and the CPU score.  Returns (jit figures, CPU score)."""
    progress("bench: warming up the JIT cache")
    warm_up()
    jit_fig = jit_seconds() if jit else {"compile_s": None, "cache_load_s": None}
    progress(f"bench: JIT {jit_fig}")
    score = cpu_score(batch_s=0.05 if quick else 0.15)
    progress(f"bench: CPU score {score['score']}")
    return jit_fig, score


def report_head(label: str | None, geekbench: dict | None, jit_fig: dict, score: dict) -> dict:
    """The fields every rtplan.bench/1 report starts with: schema, time, label, machine facts,
    CPU score, GeekBench figures and JIT seconds."""
    facts = machine_facts()
    return {"schema": SCHEMA, "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "label": label or _slug(facts), "machine": facts, "cpu_score": score, "geekbench6": geekbench,
            "jit": jit_fig}


def _slug(facts: dict) -> str:
    cpu = facts["cpu"]
    name = cpu.get("board") or cpu.get("model") or facts["architecture"]
    return "".join(c if c.isalnum() else "-" for c in f"{facts['architecture']}-{name}").strip("-").lower()[:60]
