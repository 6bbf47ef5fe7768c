"""Issue 3: fuzzed scenario input never escapes as anything but ScenarioError; planner settings
are validated; plans are bit-for-bit deterministic; random yards are well formed."""
import copy
import json
import math
import tomllib
import warnings

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from conftest import EXAMPLES
from rtplan import runner
from rtplan.phases import Settings, settings_from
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
])
def test_planner_settings_are_validated(table, message):
    doc = copy.deepcopy(DOCS[0])
    doc["planner"] = table
    with pytest.raises(ScenarioError) as e:
        parse_scenario(doc)
    assert str(e.value) == message


def test_planner_settings_apply():
    s = settings_from({"nodes": 20, "refine_nodes": [30, 44], "phase5": {"max_major_iter": 30}})
    assert s.nodes == 20 and s.refine_nodes == (30, 44)
    assert s.solver_for(5).max_major_iter == 30 and s.solver_for(4).max_major_iter == Settings().solver.max_major_iter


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
