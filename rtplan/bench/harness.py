"""`python -m rtplan.bench`: time the planner per case and per phase on this machine.

Each case is planned once as a warm-up and then K times; JIT compilation is measured on its own
(a fresh process with an empty Numba cache, and one with the cache warm).  Per case and phase
the report keeps wall seconds (min, median, max), evaluations, iterations, nodes, the final
status and the dense verdict.  `--skip-phase 4` adds the ablation of the paper's Table 3.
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
from .report import SCHEMA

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


def bench_case(path: Path, repeat: int, quick: bool, skip: tuple[int, ...], progress,
               solver: str | None = None, budget_s: float | None = None, verifier: str | None = None) -> dict:
    """Plan one case (a warm-up, then `repeat` runs), each run within `budget_s` (default: the
    scenario's); an `ok` last run is also checked by the independent `verifier` script, if given."""
    from rtplan import runner
    from rtplan.settings import parse_settings
    sc, sha, doc = load_case(path)
    table = dict(sc.planner, **QUICK) if quick else sc.planner
    settings = parse_settings(table)
    if solver:
        settings = settings.with_backend(solver)
    runs = []
    for k in range(repeat + 1):
        t0 = time.perf_counter()
        res = runner.plan(sc, settings, budget_s=budget_s, skip_phases=skip)
        sec = time.perf_counter() - t0
        label = "warm-up" if k == 0 else f"run {k}/{repeat}"
        progress(f"bench {path.stem}{' (skip phase 4)' if skip else ''} [{settings.solver.backend}] {label}: "
                 f"{res.status} in {sec:.2f} s")
        if k > 0:
            runs.append((sec, res))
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
            progress(f"bench {path.stem}: the independent verifier rejects the ok plan: {'; '.join(problems)}")
    backend = settings.solver.backend
    variant = ("skip-phase-4" if 4 in skip else "full") + ("" if solver in (None, "solnp") else f"-{backend}")
    return {
        "name": path.stem, "file": str(path), "variant": variant, "solver": backend,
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
              budget_s: float | None = None, verifier: str | None = None) -> dict:
    """Plan every case with each backend in `solvers` (default: the scenarios' own) side by side,
    each run within `budget_s` (default: the scenario's); `verifier` checks the ok plans."""
    progress("bench: warming up the JIT cache")
    warm_up()
    jit_fig = jit_seconds() if jit else {"compile_s": None, "cache_load_s": None}
    progress(f"bench: JIT {jit_fig}")
    score = cpu_score(batch_s=0.05 if quick else 0.15)
    progress(f"bench: CPU score {score['score']}")
    results = []
    for c in cases:
        for solver in solvers or [None]:
            results.append(bench_case(c, repeat, quick, (), progress, solver, budget_s, verifier))
            if skip_phase:
                results.append(bench_case(c, repeat, quick, (skip_phase,), progress, solver, budget_s, verifier))
    facts = machine_facts()
    return {
        "schema": SCHEMA,
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "label": label or _slug(facts),
        "machine": facts,
        "cpu_score": score,
        "geekbench6": geekbench,
        "jit": jit_fig,
        "settings": {"repeat": repeat, "quick": quick, "skip_phase": skip_phase, "solvers": solvers,
                     "budget_s": budget_s, "verifier": verifier},
        "cases": results,
    }


def _slug(facts: dict) -> str:
    cpu = facts["cpu"]
    name = cpu.get("board") or cpu.get("model") or facts["architecture"]
    return "".join(c if c.isalnum() else "-" for c in f"{facts['architecture']}-{name}").strip("-").lower()[:60]
