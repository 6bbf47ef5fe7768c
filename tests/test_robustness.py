"""Issue 3: fuzzed scenario input never escapes as anything but ScenarioError; planner settings
are validated; plans are bit-for-bit deterministic; random yards are well formed."""
import copy
from dataclasses import replace
import json
import math
import tomllib
import warnings

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from conftest import EXAMPLES
from rtplan import runner
from rtplan.settings import Settings, parse_settings
from rtplan.scenario import ScenarioError, parse_scenario, read_document
from rtplan.scenarios.random import random_scenario

DOCS = [tomllib.loads(p.read_text()) for p in sorted(EXAMPLES.glob("*.toml"))]
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
    max_leaves=8)


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


def _loads_or_rejects(doc):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            parse_scenario(doc)
        except ScenarioError as e:
            assert str(e) and "\n" not in str(e)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(which=st.integers(0, len(DOCS) - 1), pick=st.integers(0, 10**6), value=json_values,
       action=st.sampled_from(["replace", "delete", "add"]))
def test_mutated_documents_load_or_raise_the_validation_error(which, pick, value, action):
    doc = copy.deepcopy(DOCS[which])
    paths = [p for p in _paths(doc) if p]
    path = paths[pick % len(paths)]
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    if action == "replace":
        parent[path[-1]] = value
    elif action == "delete":
        del parent[path[-1]]
    elif isinstance(parent, dict):
        parent["zz_new"] = value
    else:
        parent.append(value)
    _loads_or_rejects(doc)


@settings(max_examples=200, deadline=None)
@given(which=st.integers(0, len(DOCS) - 1), pos=st.integers(0, 10**6), junk=st.binary(min_size=1, max_size=6))
def test_corrupted_toml_text_loads_or_raises(tmp_path_factory, which, pos, junk):
    text = sorted(EXAMPLES.glob("*.toml"))[which].read_bytes()
    i = pos % len(text)
    p = tmp_path_factory.mktemp("fz") / "s.toml"
    p.write_bytes(text[:i] + junk + text[i + len(junk):])
    try:
        doc = read_document(p)
    except ScenarioError:
        return
    _loads_or_rejects(doc)


@pytest.mark.parametrize("table,message", [
    ({"nodes": 2}, "planner.nodes: must lie in [4, 200], got 2"),
    ({"nodes": 10.5}, "planner.nodes: must be a whole number, got 10.5"),
    ({"kg": "fine"}, "planner.kg: must be a number, got str"),
    ({"refine_nodes": []}, "planner.refine_nodes: must be a non-empty list of numbers"),
    ({"margins": [0.1, -1]}, "planner.margins[1]: must lie in [0, 3], got -1.0"),
    ({"solver": {"max_major_iter": 0}}, "planner.solver.max_major_iter: must lie in [1, 10000], got 0"),
    ({"phase5": {"tolerence": 1e-4}}, "planner.phase5.tolerence: unknown planner setting"),
    ({"budget_s": math.nan}, "planner.budget_s: must be finite, got nan"),
    ({"nodes": math.nan}, "planner.nodes: must be finite, got nan"),
    ({"refine_nodes": [40, math.inf]}, "planner.refine_nodes[1]: must be finite, got inf"),
    ({"phase4": {"max_minor_iter": -math.inf}}, "planner.phase4.max_minor_iter: must be finite, got -inf"),
    ({"solver": "ipopt"}, "planner.solver: must be one of solnp, pysolnp, got 'ipopt'"),
    ({"solver": {"backend": 3}}, "planner.solver.backend: must be one of solnp, pysolnp, got 3"),
    ({"solver": 1.5}, "planner.solver: must be a table or a backend name"),
])
def test_planner_settings_are_validated(table, message):
    doc = copy.deepcopy(DOCS[0])
    doc["planner"] = table
    with pytest.raises(ScenarioError) as e:
        parse_scenario(doc)
    assert str(e.value) == message


def test_planner_settings_apply():
    s = parse_settings({"nodes": 20, "refine_nodes": [30, 44], "phase5": {"max_major_iter": 30}})
    assert s.nodes == 20 and s.refine_nodes == (30, 44)
    assert s.solver_for(5).max_major_iter == 30 and s.solver_for(4).caps() == Settings().solver.caps() == (30, 10)
    assert parse_settings({"solver": "pysolnp"}).solver_for(4).caps() == (10, 10)


def test_phase_tables_start_from_the_solver_table_whatever_the_key_order():
    s = parse_settings({"phase3": {"delta": 1e-6}, "solver": {"backend": "pysolnp", "tolerance": 1e-5}})
    assert s.solver_for(3) == replace(s.solver, delta=1e-6)
    assert s.solver_for(3).backend == "pysolnp" and s.solver_for(3).tolerance == 1e-5
    assert parse_settings({"solver": "pysolnp"}).solver_for(6).backend == "pysolnp"


def test_the_scenario_carries_its_parsed_settings():
    doc = copy.deepcopy(DOCS[0])
    doc["planner"] = {"nodes": 14, "solver": "pysolnp"}
    sc = parse_scenario(doc)
    assert sc.settings == parse_settings(doc["planner"]) and sc.settings.nodes == 14


def test_same_scenario_same_plan_bit_for_bit():
    sc = parse_scenario(tomllib.loads((EXAMPLES.parent / "rtplan" / "data" / "tiny.toml").read_text()))
    st_ = Settings(nodes=10, refine_nodes=(14,), kg=2)
    a, b = (runner.plan_document(runner.plan(sc, st_)) for _ in range(2))
    assert a["status"] == "ok"
    assert a["trajectory"] == b["trajectory"]
    strip = lambda doc: [{k: v for k, v in p.items() if k != "seconds"} for p in doc["phases"]]
    assert strip(a) == strip(b)


@pytest.mark.parametrize("seed", range(8))
def test_random_yards_are_valid_and_start_clear(seed):
    doc = random_scenario(seed, seed % 4)
    sc = parse_scenario(json.loads(json.dumps(doc)))
    assert runner.precheck(sc) is None, runner.precheck(sc)
    assert sc.vehicle.n_trailers == seed % 4 and len(sc.obstacles) >= 2
    assert random_scenario(seed, seed % 4) == doc          # seeded: the same yard every time


def test_the_summary_compares_objectives_on_the_yards_ok_under_both():
    """Issue 20: per objective the ok count, the verified count and the median driving time,
    also over the yards ok under every objective only (like for like)."""
    from rtplan.bench import robustness as rob
    row = lambda seed, obj, status, drive, secs, **kw: dict(
        {"seed": seed, "trailers": 0, "status": status, "message": "", "seconds": secs, "objective": obj,
         "driving_time_s": drive, "distance_m": 10.0 + seed, "cumulative_steer_change_rad": 0.5, "cusps": seed},
        **dict({"verified": True} if status == "ok" else {}, **kw))
    rows = [row(0, "time", "ok", 20.0, 1.0), row(0, "paper", "ok", 50.0, 2.0),
            row(1, "time", "failed", None, 9.0), row(1, "paper", "ok", 40.0, 3.0),
            row(2, "time", "ok", 10.0, 1.5), row(2, "paper", "ok", 30.0, 1.0, verified=False)]
    rep = rob.summarise(rows, len(rows), 0, True, family="kind", objectives=["time", "paper"])
    t, p = rep["by_objective"]["time"], rep["by_objective"]["paper"]
    assert (t["ok"], t["count"], t["verified"], t["rejected"]) == (2, 3, 2, 0)
    assert (p["ok"], p["count"], p["verified"], p["rejected"]) == (3, 3, 2, 1)
    assert t["median_driving_time_s"] == 15.0 and p["median_driving_time_s"] == 40.0
    assert t["common_yards"] == p["common_yards"] == 2                       # seeds 0 and 2
    assert t["median_driving_time_s_common"] == 15.0 and p["median_driving_time_s_common"] == 40.0
    assert p["median_distance_m_common"] == 11.0 and p["median_cusps_common"] == 1.0
    assert t["median_seconds"] == 1.5 and t["median_seconds_common"] == 1.25
    assert t["by_family"]["kind"]["ok"] == 2
    lines = rob.summary_lines(rep)
    assert any(ln.startswith("robustness kind [objective time]: 2/3 ok (67%), 2/2 of ok verified")
               and "median driving time 15.0 s" in ln for ln in lines)
    assert any(ln.startswith("  [objective paper] on the 2 yards ok under every objective") and "driving time 40.0 s"
               in ln for ln in lines)
    assert "by_objective" not in rob.summarise([{k: v for k, v in r.items() if k != "objective"} for r in rows],
                                               len(rows), 0, True)


def test_quick_robustness_plans_each_yard_under_each_objective(tmp_path):
    """`--robustness --objective time paper` on one kind yard (--quick): a row per objective, in
    turn, each planned under it (the minimum-time plan drives faster), with its driving figures."""
    from rtplan.bench.__main__ import main as bench
    out = tmp_path / "rob.json"
    assert bench(["--robustness", "--quick", "--count", "1", "--objective", "time", "paper", "--out", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["objectives"] == ["time", "paper"]
    assert [(r["seed"], r["objective"]) for r in rep["runs"]] == [(0, "time"), (0, "paper")]
    by = {r["objective"]: r for r in rep["runs"]}
    assert all(r["status"] == "ok" for r in rep["runs"]), [r["message"] for r in rep["runs"]]
    assert by["paper"]["plan_objective"] == "paper"
    assert by["time"]["driving_time_s"] < 0.8 * by["paper"]["driving_time_s"]
    for r in rep["runs"]:
        assert {"distance_m", "cumulative_steer_change_rad", "cusps", "max_accel_mps2"} <= set(r)
    assert rep["by_objective"]["time"]["ok"] == rep["by_objective"]["paper"]["ok"] == 1
