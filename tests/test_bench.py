"""rtplan.bench: machine facts from sample /proc trees, the report schema, the compare table."""
import copy
import json
import re

import pytest

from conftest import HERE, REPO, require_verifier
from rtplan.bench import report
from rtplan.bench.__main__ import main as bench_main
from rtplan.bench.machine import cpu_facts, memory_gib, os_name

MACHINES = HERE / "data" / "machines"


def test_raspberry_pi_4_facts():
    f = cpu_facts(MACHINES / "pi4")
    assert f["board"] == "Raspberry Pi 4 Model B Rev 1.4"          # NUL stripped
    assert f["core"] == "Cortex-A72" and f["cpu_part"] == "0xd08"
    assert f["model"] == "Raspberry Pi 4 Model B Rev 1.4 (Cortex-A72)"   # no "model name" line on a Pi
    assert f["cores"] == 4
    assert f["frequency_mhz"] == {"cur_mhz": 1800.0, "max_mhz": 1800.0} and f["governor"] == "ondemand"
    assert memory_gib(MACHINES / "pi4") == pytest.approx(7.63, abs=0.01)
    assert os_name(MACHINES / "pi4") == "Debian GNU/Linux 12 (bookworm)"


def test_raspberry_pi_5_facts():
    f = cpu_facts(MACHINES / "pi5")
    assert f["board"] == "Raspberry Pi 5 Model B Rev 1.0" and f["core"] == "Cortex-A76" and f["cores"] == 4
    assert f["frequency_mhz"]["max_mhz"] == 2400.0


def test_x86_facts():
    f = cpu_facts(MACHINES / "x86")
    assert f["model"] == "11th Gen Intel(R) Core(TM) i7-11390H @ 3.40GHz"
    assert f["board"] is None and f["core"] is None and f["cores"] == 8
    assert f["frequency_mhz"] == {"max_mhz": 5000.0, "cur_mhz": 2918.4} and f["governor"] == "powersave"


def _sample(label, score, phases, total, skip_total=None):
    case = {"name": "paper_like", "file": "examples/paper_like.toml", "variant": "full", "status": "ok",
            "verified": True, "total_seconds": {"min": total, "median": total, "max": total},
            "phases": [{"phase": p, "name": f"p{p}", "seconds": {"min": s, "median": s, "max": s}, "evaluations": 10,
                        "iterations": 2, "nodes": 26, "converged": True} for p, s in phases]}
    cases = [case]
    if skip_total:
        c2 = copy.deepcopy(case)
        c2["variant"] = "skip-phase-4"
        c2["total_seconds"] = {"min": skip_total, "median": skip_total, "max": skip_total}
        cases.append(c2)
    return {"schema": "rtplan.bench/1", "created": "2026-12-13T21:00:00+00:00", "label": label,
            "machine": {"architecture": "x86_64"}, "cpu_score": {"score": score}, "geekbench6": None,
            "jit": {"compile_s": 20.0, "cache_load_s": 1.0}, "settings": {"repeat": 3, "quick": False},
            "cases": cases}


def test_schema_rejects_what_it_should():
    good = _sample("a", 1000, [(1, 0.2)], 10.0)
    assert report.validate(good) is good
    for mutate, msg in [(lambda d: d.pop("cpu_score"), "cpu_score: missing"),
                        (lambda d: d.__setitem__("schema", "x"), "schema: must be 'rtplan.bench/1'"),
                        (lambda d: d["cases"][0]["total_seconds"].pop("median"), "cases[0].total_seconds.median"),
                        (lambda d: d["cpu_score"].__setitem__("score", -1), "cpu_score.score")]:
        d = copy.deepcopy(good)
        mutate(d)
        with pytest.raises(report.ReportError, match=msg.replace("[", r"\[").replace("]", r"\]")):
            report.validate(d)


def test_compare_table(tmp_path, capsys):
    a = _sample("x86-1thread", 1000.0, [(1, 0.2), (2, 2.0), (6, 3.0), (6, 1.0)], 20.0, skip_total=80.0)
    b = _sample("pi5", 400.0, [(1, 0.6), (2, 5.0), (6, 8.0)], 50.0)
    pa, pb = tmp_path / "a.json", tmp_path / "b.json"
    pa.write_text(json.dumps(a))
    pb.write_text(json.dumps(b))
    assert bench_main(["compare", str(pa), str(pb), "--estimate", "Raspberry Pi 4=200"]) == 0
    out = capsys.readouterr().out
    rows = {line.split("  ")[0]: line.split() for line in out.splitlines()}
    assert "x86-1thread" in out and "pi5" in out and "Raspberry Pi 4 (estimate)" in out and "paper" in out
    assert rows["phase 6 median [s]"][-4:] == ["4.00", "8.00", "-", "-"]          # rounds add up
    assert rows["total median [s]"][-4:] == ["20.00", "50.00", "100.00", "363.8"]  # estimate: 20 * 1000/200
    assert rows["time / first column"][-4:] == ["1.00", "2.50", "5.00", "18.19"]
    assert rows["total without phase 4 [s]"][-4:-2] == ["80.00", "-"]
    assert rows["total x score/1000 [s]"][-4:-2] == ["20.00", "20.00"]
    assert bench_main(["compare", str(pa), "--markdown"]) == 0
    md = capsys.readouterr().out.splitlines()
    assert md[0].startswith("| paper_like | x86-1thread |") and md[1].startswith("|---|")


def test_compare_rejects_a_bad_report(tmp_path, capsys):
    p = tmp_path / "bad.json"
    p.write_text("{}")
    assert bench_main(["compare", str(p)]) == 2
    assert "schema: missing" in capsys.readouterr().err


def test_quick_bench_writes_a_valid_report(tmp_path):
    """The harness end to end on the smallest settings (the CI smoke check)."""
    from conftest import EXAMPLES
    out = tmp_path / "r.json"
    assert bench_main(["--quick", "--cases", str(EXAMPLES / "zero_trailers.toml"), "--out", str(out)]) == 0
    doc = report.load(out)
    c = doc["cases"][0]
    assert c["name"] == "zero_trailers" and [p["phase"] for p in c["phases"]][:5] == [1, 2, 3, 4, 5]
    assert doc["cpu_score"]["score"] > 0 and doc["machine"]["cpu"]["cores"]


def test_compare_flags_reports_from_different_commits_or_scenarios(tmp_path, capsys):
    a = _sample("a", 1000.0, [(1, 0.2)], 10.0)
    b = copy.deepcopy(a)
    b["label"] = "b"
    a["machine"]["rtplan"] = {"commit": "1111111111aaaa"}
    b["machine"]["rtplan"] = {"commit": "2222222222bbbb"}
    a["cases"][0]["scenario_sha256"], b["cases"][0]["scenario_sha256"] = "0" * 64, "f" * 64
    pa, pb = tmp_path / "a.json", tmp_path / "b.json"
    pa.write_text(json.dumps(a))
    pb.write_text(json.dumps(b))
    assert bench_main(["compare", str(pa), str(pb)]) == 0
    err = capsys.readouterr().err
    assert "different commits: 1111111111, 2222222222" in err and "scenario of paper_like differs" in err
    assert report.mismatches([a, a]) == []


def test_quick_bench_runs_both_backends_side_by_side(tmp_path):
    """`--solver solnp pysolnp`: one case per backend, with what a cross-platform comparison needs."""
    from conftest import EXAMPLES
    out = tmp_path / "r.json"
    assert bench_main(["--quick", "--cases", str(EXAMPLES / "zero_trailers.toml"), "--out", str(out),
                       "--solver", "solnp", "pysolnp"]) == 0
    doc = report.load(out)
    by = {c["variant"]: c for c in doc["cases"]}
    assert set(by) == {"full", "full-pysolnp"}
    assert by["full"]["solver"] == "solnp" and by["full-pysolnp"]["solver"] == "pysolnp"
    import hashlib
    sha = hashlib.sha256((EXAMPLES / "zero_trailers.toml").read_bytes()).hexdigest()
    assert by["full"]["scenario_sha256"] == sha == by["full-pysolnp"]["scenario_sha256"]
    assert by["full-pysolnp"]["planner_settings"]["solver"]["backend"] == "pysolnp"
    p2 = next(p for p in by["full"]["phases"] if p["phase"] == 2)
    assert p2["evaluations"] > 0 and p2["objective"] is not None and p2["violation"] is not None
    m = doc["machine"]
    assert len(m["load_average"]) == 3 and "throttled" in m and m["cpu_flags"]
    header, rows = report.backend_rows(doc)
    total = next(r for r in rows if r[1] == "total")
    ours, ref = by["full"]["total_seconds"]["median"], by["full-pysolnp"]["total_seconds"]["median"]
    assert total[2] == f"{ours:.2f}" and total[6] == f"{ref:.2f}" and total[-1] == f"{ref / ours:.1f}x"
    assert [r[1] for r in rows][:5] == ["1", "2", "3", "4", "5"]


# --- issue 20: driving figures beside planning time, objectives side by side; issue 21: --replan
TINY = REPO / "rtplan" / "data" / "tiny.toml"
QUICK_SETTINGS = dict(nodes=12, refine_nodes=(16,), kg=2)          # what --quick plans with


def test_quick_bench_plans_each_objective_side_by_side_with_what_each_plan_drives(tmp_path, capsys):
    """`--objective time paper` on the tiny case: one record per objective, the runs alternating,
    each record's plan figures those of the same plan made directly (the planner is
    deterministic), the minimum-time plan driving faster, and the comparison in the tables."""
    from rtplan import runner
    from rtplan.scenario import load_scenario
    from rtplan.settings import Settings
    out = tmp_path / "r.json"
    assert bench_main(["--quick", "--cases", str(TINY), "--objective", "time", "paper", "--out", str(out)]) == 0
    cap = capsys.readouterr()
    doc = report.load(out)
    assert doc["settings"]["objectives"] == ["time", "paper"]
    by = {c["objective"]: c for c in doc["cases"]}
    assert [c["objective"] for c in doc["cases"]] == ["time", "paper"]
    order = [m.groups() for m in re.finditer(r"^bench tiny \[\w+, (\w+)\] ([^:]+):", cap.err, re.M)]
    assert order == [("time", "warm-up"), ("paper", "warm-up"), ("time", "run 1/1"), ("paper", "run 1/1")]
    sc = load_scenario(TINY)
    for obj, c in by.items():
        assert c["planner_settings"]["objective"] == obj and c["status"] == "ok"
        assert set(c["plan"]) == set(report.DRIVING_KEYS)
        ref = runner.plan(sc, Settings(**QUICK_SETTINGS, objective=obj))
        m = runner.metrics(ref)
        assert c["plan"]["driving_time_s"] == pytest.approx(float(ref.trajectory.t[-1]))
        for k in ("distance_m", "cumulative_steer_change_rad", "cusps", "max_accel_mps2"):
            assert c["plan"][k] == pytest.approx(m[k]), k
        assert c["plan"]["objective"] == obj
    assert by["time"]["plan"]["driving_time_s"] < 0.8 * by["paper"]["plan"]["driving_time_s"]
    s = doc["by_objective"]
    for obj in ("time", "paper"):
        assert (s[obj]["cases"], s[obj]["ok"], s[obj]["common_cases"]) == (1, 1, 1)
        assert s[obj]["median_driving_time_s"] == by[obj]["plan"]["driving_time_s"]
        assert s[obj]["median_planning_s"] == by[obj]["total_seconds"]["median"]
    header, rows = report.status_rows(doc)
    col = {h: i for i, h in enumerate(header)}
    for r in rows:
        c = by[r[col["objective"]]]
        assert r[col["planning [s]"]] == f"{c['total_seconds']['median']:.2f}"
        assert r[col["driving [s]"]] == f"{c['plan']['driving_time_s']:.1f}"
        assert r[col["distance [m]"]] == f"{c['plan']['distance_m']:.1f}"
        assert r[col["cusps"]] == f"{c['plan']['cusps']}"
    header, rows = report.objective_rows(doc)
    assert header[-2:] == ["planning / paper", "driving / paper"]
    t_row = next(r for r in rows if r[0] == "tiny" and r[2] == "time")
    tp, pp = by["time"]["total_seconds"]["median"], by["paper"]["total_seconds"]["median"]
    assert t_row[-2] == f"{tp / pp:.2f}"
    assert t_row[-1] == f"{by['time']['plan']['driving_time_s'] / by['paper']['plan']['driving_time_s']:.2f}"
    assert [r[2] for r in rows if r[0].startswith("all")] == ["time", "paper"]
    assert "planning / paper" in cap.out and "driving [s]" in cap.out          # both tables printed
    assert bench_main(["compare", str(out), "--objectives"]) == 0
    assert "planning / paper" in capsys.readouterr().out.splitlines()[0]
    for obj in ("time", "paper"):
        assert bench_main(["compare", str(out), "--case", "tiny", "--objective", obj]) == 0
        rows = {ln.split("  ")[0]: ln.split() for ln in capsys.readouterr().out.splitlines()}
        assert rows["objective"][1] == obj
        assert rows["driving time [s]"][3] == f"{by[obj]['plan']['driving_time_s']:.1f}"
        assert rows["total median [s]"][3] == f"{by[obj]['total_seconds']['median']:.2f}"


@pytest.mark.parametrize("argv,message", [
    (["--objective", "fast"], "--objective: must be one of 'time', 'paper', got 'fast'"),
    (["--objective", "time", "time"], "--objective: names an objective twice"),
    (["--replan", "--at", "1.5"], "--at must be a share of the plan's duration in [0, 1)"),
    (["--at", "0.5"], "--at and --offset go with --replan"),
    (["--replan", "--offset", "0", "nan", "0"], "--offset must be three finite numbers"),
    (["--replan", "--skip-phase", "4"], "--replan takes no --robustness, --skip-phase or --solver"),
])
def test_bad_bench_options_are_one_line_errors(argv, message, capsys):
    assert bench_main(argv + ["--cases", str(TINY)]) == 2
    err = capsys.readouterr().err
    assert err.strip() == f"rtplan.bench: error: {message}"


def test_quick_replan_bench_times_the_replan_beside_the_full_plan(tmp_path, capsys):
    """`--replan` on the tiny case and on a copy named paper_reverse_bay: each is planned, then
    replanned from 40 % (the reverse bay: 50 %) of its duration; the report has both planning
    times, their ratio, warm_started, and the shared verifier's verdict on the replan."""
    bay = tmp_path / "paper_reverse_bay.toml"
    bay.write_text(TINY.read_text())
    out = tmp_path / "r.json"
    assert bench_main(["--quick", "--replan", "--cases", str(TINY), str(bay), "--out", str(out)]) == 0
    cap = capsys.readouterr()
    doc = report.load(out)
    assert doc["cases"] == [] and doc["settings"]["replan"] is True
    reps = {r["name"]: r for r in doc["replans"]}
    assert set(reps) == {"tiny", "paper_reverse_bay"}
    for name, share in (("tiny", 0.4), ("paper_reverse_bay", 0.5)):
        r = reps[name]
        f, p = r["full"], r["replan"]
        assert r["at_share"] == share and r["offset"] == [0.3, -0.2, 0.05]
        assert f["status"] == "ok" and p["status"] == "ok", (f["message"], p["message"])
        assert r["at_s"] == pytest.approx(share * f["plan"]["driving_time_s"])
        assert isinstance(p["warm_started"], bool) and p["start_speed_mps"] > 0.1     # replanned moving
        assert r["ratio"] == pytest.approx(p["total_seconds"]["median"] / f["total_seconds"]["median"], abs=1e-4)
        assert set(p["plan"]) == set(report.DRIVING_KEYS) and p["evaluations"] > 0
    header, rows = report.replan_rows(doc)
    row = next(x for x in rows if x[0] == "tiny")
    assert row[header.index("replan / full")] == f"{reps['tiny']['ratio']:.3f}"
    assert row[header.index("replan [s]")] == f"{reps['tiny']['replan']['total_seconds']['median']:.3f}"
    assert "replan / full" in cap.out
    assert bench_main(["compare", str(out), "--replans"]) == 0
    assert capsys.readouterr().out.splitlines()[2].split()[:3] == ["tiny", "time", "ok"]
    require_verifier()
    for r in reps.values():
        assert r["replan"]["independent_verifier"]["executable"], r["replan"]["independent_verifier"]
