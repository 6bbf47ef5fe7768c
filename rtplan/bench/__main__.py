"""python -m rtplan.bench [--cases DIR|FILE|tpcap ...] [--repeat K] [--budget-s S] [--out REPORT.json] [--quick]
                         [--skip-phase 4]
   python -m rtplan.bench compare REPORT ... [--markdown] [--case NAME] [--estimate NAME=SCORE] [--statuses]
   python -m rtplan.bench --robustness [--count 50] [--seed 0] [--jobs 1 | --scheduler tcp://HOST:PORT] [--quick]
                          [--family kind|hard|reverse|all] [--out FILE]
   python -m rtplan.bench score
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from ..scenarios.families import FAMILIES
from ..settings import BACKENDS


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _cases(items: list[str] | None) -> list[Path]:
    """Case files: scenario files (.toml, .json), folders of .toml files, TPCAP scenes (.csv), and
    `tpcap`, the TPCAP scenes of ../shared/data/tpcap (skipped, saying so, where that is absent)."""
    from .harness import default_cases, tpcap_cases, tpcap_dir
    if not items:
        return default_cases()
    out: list[Path] = []
    for it in items:
        p = Path(it)
        if it == "tpcap" and not p.exists():
            folder = tpcap_dir()
            if folder is None:
                _say("rtplan.bench: tpcap: skipped, the TPCAP scenes are not here (../shared/data/tpcap beside "
                     "the checkout or the working folder)")
                continue
            out += tpcap_cases(folder)
        elif p.is_dir():
            out += sorted(p.glob("*.toml"))
        elif p.exists():
            out.append(p)
        else:
            raise SystemExit(f"rtplan.bench: error: {it}: no such case file or folder")
    return out


def main_bench(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m rtplan.bench", description="Benchmark the planner on this machine.")
    ap.add_argument("--cases", nargs="+", help="case files or folders (default: examples/); TPCAP scenes (.csv) "
                                               "are converted on the fly, `tpcap` names those of ../shared/data/tpcap")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", help="report file (default bench/reports/<label>-<time>.json)")
    ap.add_argument("--quick", action="store_true", help="smallest settings, one repeat: a smoke check "
                                                         "(--robustness: the warm-up's planner settings)")
    ap.add_argument("--skip-phase", type=int, choices=[4], help="also run without this phase (Table 3 ablation)")
    ap.add_argument("--label", help="column name of this machine/configuration in `compare`")
    ap.add_argument("--geekbench-single", type=int)
    ap.add_argument("--geekbench-multi", type=int)
    ap.add_argument("--no-jit", action="store_true", help="skip the cold-cache compile measurement")
    ap.add_argument("--robustness", action="store_true", help="plan random yards instead (see --count)")
    ap.add_argument("--count", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--solver", nargs="+", choices=BACKENDS,
                    help="SOLNP backend(s) of every phase, benchmarked side by side (default: each scenario's "
                         "[planner] solver, else solnp); --robustness takes one")
    ap.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                    help="--robustness on this Dask cluster (the study machinery; rows also to OUT.parquet)")
    ap.add_argument("--budget-s", type=float, default=None,
                    help="planner budget per run [s] (default: each scenario's own; --robustness: 180 per yard)")
    ap.add_argument("--family", choices=FAMILIES + ("all",), default="kind",
                    help="--robustness: which random yards (rtplan.scenarios.random, .hard, .reverse, or all "
                         "three: --count each)")
    a = ap.parse_args(argv)
    if a.budget_s is not None and not (math.isfinite(a.budget_s) and a.budget_s > 0):
        _say("rtplan.bench: error: --budget-s must be a positive finite number")
        return 2
    if a.robustness:
        from .robustness import SMOKE, robustness, robustness_on_dask, summary_lines
        if a.count < 1 or a.jobs < 1:
            _say("rtplan.bench: error: --count and --jobs must be at least 1")
            return 2
        budget_s = 180.0 if a.budget_s is None else a.budget_s
        if a.solver and len(a.solver) > 1:
            _say("rtplan.bench: error: --robustness takes one --solver")
            return 2
        solver = a.solver[0] if a.solver else None
        planner = dict(SMOKE if a.quick else {}, **({"solver": solver} if solver else {})) or None
        fam = "" if a.family == "kind" else f"-{a.family}"
        out = Path(a.out or f"bench/reports/robustness{fam}-seed{a.seed}-n{a.count}{'-' + solver if solver else ''}.json")
        out.parent.mkdir(parents=True, exist_ok=True)
        if a.scheduler:
            try:
                rep = robustness_on_dask(a.scheduler, out.with_suffix(".parquet"), count=a.count, seed=a.seed,
                                         budget_s=budget_s, planner=planner, progress=sys.stderr.isatty(),
                                         family=a.family)
            except ImportError as e:
                _say(f"rtplan.bench: error: --scheduler needs the study extra (pip install \"rtplan[study]\"): {e}")
                return 2
            except (OSError, TimeoutError) as e:
                _say(f"rtplan.bench: error: cannot reach the Dask scheduler at {a.scheduler}: {e}")
                return 1
        else:
            rep = robustness(count=a.count, seed=a.seed, jobs=a.jobs, budget_s=budget_s, planner=planner,
                             family=a.family)
        out.write_text(json.dumps(rep, indent=1))
        s = {k: v for k, v in rep.items() if k != "runs"}
        if s["ok_share"] is None:
            _say(f"robustness: no yard of known feasibility -> {out}")
        else:
            _say(f"robustness: {s['ok_share']:.0%} ok, {s['verified_share_of_ok']:.0%} of ok verified, median "
                 f"{s['median_seconds']:.1f} s, worst {s['worst_seconds']:.1f} s -> {out}"
                 if s["verified_share_of_ok"] is not None else f"robustness: {s['ok_share']:.0%} ok -> {out}")
        for line in summary_lines(rep):
            _say(line)
        return 0
    from .harness import load_case, run_bench
    from .report import render, status_rows
    from .verifier import default_verifier
    from rtplan.scenario import ScenarioError
    gb = None
    if a.geekbench_single or a.geekbench_multi:
        gb = {"single": a.geekbench_single, "multi": a.geekbench_multi}
    if a.repeat < 1:
        _say("rtplan.bench: error: --repeat must be at least 1")
        return 2
    cases = _cases(a.cases)
    if not cases:
        _say("rtplan.bench: no cases to plan")
        return 0
    try:
        for c in cases:                 # a bad case file is reported before the warm-up, not after it
            load_case(c)
    except ScenarioError as e:
        _say(f"rtplan.bench: error: {e}")
        return 2
    found = default_verifier()
    rep = run_bench(cases, repeat=1 if a.quick else a.repeat, quick=a.quick, skip_phase=a.skip_phase,
                    label=a.label, geekbench=gb, jit=not (a.no_jit or a.quick), solvers=a.solver,
                    budget_s=a.budget_s, verifier=str(found) if found else None)
    out = Path(a.out) if a.out else Path("bench/reports") / f"{rep['label']}-{rep['created'][:19].replace(':', '')}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rep, indent=1))
    print(render(*status_rows(rep), left=(0, 6)))
    _say(f"bench: report -> {out}")
    return 0


def main_compare(argv: list[str]) -> int:
    from .report import ReportError, backend_rows, compare_rows, load, mismatches, render, status_rows
    ap = argparse.ArgumentParser(prog="python -m rtplan.bench compare", description="Compare bench reports.")
    ap.add_argument("reports", nargs="+")
    ap.add_argument("--case", default="paper_like")
    ap.add_argument("--markdown", action="store_true")
    ap.add_argument("--statuses", action="store_true",
                    help="per case of each report: status, verdicts, median seconds and the reason of a non-ok status")
    ap.add_argument("--backends", action="store_true",
                    help="per case and phase, rtplan's SOLNP beside pysolnp (reports made with --solver solnp pysolnp)")
    ap.add_argument("--estimate", action="append", default=[], metavar="NAME=SCORE",
                    help="project a machine with no report from its rtplan CPU score (labelled an estimate)")
    a = ap.parse_args(argv)
    try:
        reps = [load(p) for p in a.reports]
        est = {}
        for e in a.estimate:
            name, _, val = e.rpartition("=")
            est[name] = float(val)
    except (ReportError, ValueError) as e:
        _say(f"rtplan.bench: error: {e}")
        return 2
    if a.statuses:
        for r in reps:
            print(render(*status_rows(r), markdown=a.markdown, left=(0, 6)))
        return 0
    if a.backends:
        for r in reps:
            print(render(*backend_rows(r), markdown=a.markdown))
        return 0
    print(render(*compare_rows(reps, a.case, est), markdown=a.markdown))
    for note in mismatches(reps, a.case):
        _say(f"note: {note}")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["compare"]:
        return main_compare(argv[1:])
    if argv[:1] == ["score"]:
        from .cpuscore import cpu_score
        print(json.dumps(cpu_score(), indent=1))
        return 0
    return main_bench(argv)


if __name__ == "__main__":
    sys.exit(main())
