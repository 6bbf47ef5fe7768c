"""Issue 10: the hard random family (rtplan.scenarios.hard) and the robustness bench's report by
family.  Geometry is checked with shapely and tests/reference.py's footprints (formats.md), not
with rtplan's own geometry code; the witness of forward feasibility is checked by the shared
independent verifier."""
import json
import math
import subprocess
import sys
import warnings

import numpy as np
import pytest
import shapely

from conftest import VERIFIER, require_verifier
from reference import footprints
from rtplan import runner
from rtplan.bench import robustness as rob
from rtplan.scenario import parse_scenario
from rtplan.scenarios import hard
from rtplan.scenarios.hard import SLOTS, hard_scenario, hard_scenarios, hard_yard, witness_plan
from rtplan.study.spec import SpecError, build_tasks, parse_spec

SEEDS = range(12)
SCENARIO_KEYS = {"schema", "name", "motion", "vehicle", "start", "goal", "workspace", "obstacles"}
VEHICLE_KEYS = {"steer_time_constant", "max_steer", "max_speed", "max_articulation", "truck", "trailers"}
TRUCK_KEYS = {"wheelbase", "hitch_offset", "front_overhang", "rear_overhang", "width"}
TRAILER_KEYS = {"length", "hitch_offset", "front_overhang", "rear_overhang", "width", "coupling"}


def _bodies(doc, state):
    """The body rectangles of `state` from formats.md's geometry (tests/reference.py)."""
    v = doc["vehicle"]
    t, trs = v["truck"], v["trailers"]
    a = [t["hitch_offset"]] + [x["hitch_offset"] for x in trs]
    back = [-t["rear_overhang"]] + [-x["rear_overhang"] for x in trs]
    front = [t["wheelbase"] + t["front_overhang"]] + [x["front_overhang"] for x in trs]
    width = [t["width"]] + [x["width"] for x in trs]
    return [shapely.Polygon(p) for p in footprints(state, a, [x["length"] for x in trs], back, front, width)]


def _start_state(doc):
    s = doc["start"]
    return np.array([s["x"], s["y"], s.get("steer", 0.0), s["heading"]] + list(s["articulation"]))


@pytest.mark.parametrize("seed", SEEDS)
def test_hard_yards_are_valid_scenarios_with_the_format_keys_only(seed):
    doc = hard_scenario(seed, seed % 4)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                  # an unknown key would warn
        sc = parse_scenario(json.loads(json.dumps(doc)))
    assert set(doc) == SCENARIO_KEYS and set(doc["vehicle"]) == VEHICLE_KEYS
    assert set(doc["vehicle"]["truck"]) == TRUCK_KEYS
    assert all(set(t) == TRAILER_KEYS and t["coupling"] == "drawbar" for t in doc["vehicle"]["trailers"])
    assert sc.vehicle.n_trailers == seed % 4 and sc.motion == "forward"
    assert runner.precheck(sc) is None, runner.precheck(sc)


@pytest.mark.parametrize("seed", SEEDS)
def test_obstacles_are_convex_and_clear_of_the_corridor_and_start(seed):
    y = hard_yard(seed, seed % 4)
    doc = y.doc
    assert y.forward_feasible
    obstacles = [shapely.Polygon(o["vertices"]) for o in doc["obstacles"]]
    assert len(obstacles) >= 5
    for o, raw in zip(obstacles, doc["obstacles"]):
        assert 3 <= len(raw["vertices"]) <= 8
        assert o.is_valid and o.area > 0.5
        assert abs(o.convex_hull.area - o.area) < 1e-6 * max(1.0, o.area)            # convex
        assert len(o.convex_hull.exterior.coords) - 1 == len(raw["vertices"])       # no reflex or repeated vertex
    # the corridor: every body over the witness (formats.md geometry), grown by the narrowest gap
    swept = shapely.union_all([b for s in y.witness["X"] for b in _bodies(doc, s)])
    corridor = swept.buffer(0.5 - 1e-3)
    start = _bodies(doc, _start_state(doc))
    ws = shapely.box(doc["workspace"]["x"][0], doc["workspace"]["y"][0], doc["workspace"]["x"][1], doc["workspace"]["y"][1])
    assert ws.contains(swept)
    for o in obstacles:
        assert not o.intersects(corridor)
        assert all(o.distance(b) >= 0.5 for b in start)
    g = doc["goal"]
    e = np.array([math.cos(g["heading"]), math.sin(g["heading"])])
    n = np.array([-e[1], e[0]])
    c = np.array([g["x"], g["y"]])
    goal = shapely.Polygon([c + sl * g["length"] / 2 * e + sw * g["width"] / 2 * n
                            for sl, sw in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    assert not any(o.intersects(goal) for o in obstacles)
    assert all(goal.contains(b) for b in _bodies(doc, y.witness["X"][-1]))       # the witness ends in the goal
    # the start: articulated within the documented +-0.35 rad, bodies apart
    art = doc["start"]["articulation"]
    assert all(abs(p) <= 0.35 <= doc["vehicle"]["max_articulation"] for p in art)
    assert all(start[i].intersection(start[j]).area == 0 for i in range(len(start)) for j in range(i + 1, len(start)))


@pytest.mark.parametrize("seed", range(6))
def test_the_witness_is_a_plan_the_independent_verifier_accepts(tmp_path, seed):
    require_verifier()
    y = hard_yard(seed, seed % 4)
    sp, pp = tmp_path / "s.json", tmp_path / "p.json"
    sp.write_text(json.dumps(y.doc))
    pp.write_text(json.dumps(witness_plan(y)))
    r = subprocess.run([sys.executable, str(VERIFIER), str(sp), str(pp), "--dt", "0.05"], capture_output=True, text=True)
    rep = json.loads(r.stdout)
    assert rep["executable"], rep["problems"]
    assert rep["min_clearance_m"] >= 0.45


def test_hard_yards_are_reproducible_by_seed():
    assert hard_scenario(7, 2) == hard_scenario(7, 2)
    assert hard_scenario(7, 2) != hard_scenario(8, 2)
    assert hard_scenarios(3, seed=1) == [hard_scenario(100_000 + i, i % 4) for i in range(3)]


def test_the_family_covers_its_slots_trailers_hitches_and_headings():
    ys = [hard_yard(s) for s in range(40)]
    assert {y.slot for y in ys} == set(SLOTS)
    assert {len(y.doc["vehicle"]["trailers"]) for y in ys} == {0, 1, 2, 3}
    # off-axle hitches (a trailer that tows another with hitch_offset != 0) and on-axle ones
    towing = [t for y in ys for t in y.doc["vehicle"]["trailers"][:-1]]
    assert any(t["hitch_offset"] != 0 for t in towing) and any(t["hitch_offset"] == 0 for t in towing)
    heads = [y.doc["goal"]["heading"] for y in ys]
    assert min(heads) < -math.pi / 2 and max(heads) > math.pi / 2 and any(abs(h) < math.pi / 4 for h in heads)
    assert sum(any(abs(p) > 0.1 for p in y.doc["start"]["articulation"]) for y in ys) >= 5
    assert all(y.forward_feasible for y in ys)


def test_bad_arguments_are_refused_in_one_line():
    for kw, msg in (({"n_trailers": 4}, "n_trailers must be 0, 1, 2 or 3, got 4"),
                    ({"slot": "diagonal"}, "slot must be one of perpendicular, angled, parallel, got 'diagonal'")):
        with pytest.raises(ValueError) as e:
            hard_yard(0, **kw)
        assert str(e.value) == msg


def test_a_yard_whose_witness_fails_is_marked_and_not_planned(monkeypatch):
    monkeypatch.setattr(hard, "_witness_problems", lambda p, w: ["articulation beyond its bound"])
    y = hard_yard(3, 1)
    assert not y.forward_feasible and y.attempts == hard.ATTEMPTS and y.problems == ["articulation beyond its bound"]
    row = rob.run_one(3, 1, None, 10.0, family="hard")
    assert row["status"] == "unknown" and row["feasible"] is False and "forward feasibility" in row["message"]


def test_the_summary_counts_by_family_and_keeps_unknown_yards_apart():
    rows = [{"seed": 0, "trailers": 0, "status": "ok", "message": "", "seconds": 2.0, "verified": True},
            {"seed": 1, "trailers": 1, "status": "failed", "message": "m", "seconds": 8.0},
            {"seed": 0, "trailers": 0, "status": "ok", "message": "", "seconds": 1.0, "verified": True,
             "family": "hard", "slot": "angled", "feasible": True},
            {"seed": 1, "trailers": 1, "status": "ok", "message": "", "seconds": 3.0, "verified": False,
             "family": "hard", "slot": "parallel", "feasible": True},
            {"seed": 2, "trailers": 2, "status": "failed", "message": "m", "seconds": 5.0,
             "family": "hard", "slot": "parallel", "feasible": True},
            {"seed": 3, "trailers": 3, "status": "unknown", "message": "m", "seconds": 0.0,
             "family": "hard", "slot": "angled", "feasible": False}]
    rep = rob.summarise(rows, len(rows), 0, True, family="all")
    assert rep["ok_share"] == 3 / 5 and rep["unknown_feasibility"] == 1
    assert rep["verified_share_of_ok"] == 2 / 3 and rep["median_seconds"] == 3.0 and rep["worst_seconds"] == 8.0
    assert rep["by_trailers"]["3"] == {"ok": 0, "count": 0}
    k, h = rep["by_family"]["kind"], rep["by_family"]["hard"]
    assert (k["ok"], k["count"], k["median_seconds"], k["worst_seconds"]) == (1, 2, 5.0, 8.0)
    assert (h["ok"], h["count"], h["unknown_feasibility"], h["verified"], h["rejected"]) == (2, 3, 1, 1, 1)
    assert (h["median_seconds"], h["worst_seconds"]) == (3.0, 5.0)
    assert h["by_trailers"]["1"] == {"ok": 1, "count": 1, "ok_share": 1.0, "unknown_feasibility": 0}
    assert h["by_slot"]["parallel"]["ok"] == 1 and h["by_slot"]["parallel"]["count"] == 2
    assert h["by_slot"]["angled"] == {"ok": 1, "count": 1, "ok_share": 1.0, "unknown_feasibility": 1}
    lines = rob.summary_lines(rep)
    assert lines[2].startswith("robustness hard: 2/3 ok (67%), 1/2 of ok verified") and "counted apart" in lines[2]


def test_the_study_spec_takes_the_family():
    s = parse_spec({"schema": "rtplan.study/1", "base": {"random": {"count": 3, "seed": 1, "family": "hard"}}})
    tasks = build_tasks(s)
    assert [t.scenario for t in tasks] == hard_scenarios(3, seed=1)
    assert [t.base for t in tasks] == [f"hard:{100_000 + i}" for i in range(3)]
    both = build_tasks(parse_spec({"schema": "rtplan.study/1", "base": {"random": {"count": 2, "family": "all"}}}))
    assert [t.base for t in both] == ["random:0", "random:1", "hard:0", "hard:1", "reverse:0", "reverse:1"]
    with pytest.raises(SpecError) as e:
        parse_spec({"schema": "rtplan.study/1", "base": {"random": {"count": 2, "family": "wild"}}})
    assert str(e.value) == "base.random.family: must be one of kind, hard, reverse, trailer-docks, all, got 'wild'"


# what the first three hard yards give with the --quick settings (seed 0: angled slot, no
# trailer; 1: parallel, one trailer; 2: parallel, two trailers): all plan ok, in 0.6-4 s
EXPECTED_QUICK = ["ok", "ok", "ok"]


def test_a_few_hard_yards_plan_as_expected_and_the_shared_verifier_accepts_them(tmp_path):
    """Smoke: three hard yards with the --quick settings, through the bench's command line; each
    ends with the status expected of it, and every ok plan is accepted by the shared verifier
    (the test skips, saying so, where the verifier is absent)."""
    from rtplan.bench.__main__ import main as bench
    out = tmp_path / "rob.json"
    assert bench(["--robustness", "--family", "hard", "--count", "3", "--quick", "--out", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["family"] == "hard" and rep["count"] == 3 and set(rep["by_family"]) == {"hard"}
    assert [(r["seed"], r["trailers"], r["family"]) for r in rep["runs"]] == [(0, 0, "hard"), (1, 1, "hard"), (2, 2, "hard")]
    assert [r["status"] for r in rep["runs"]] == EXPECTED_QUICK, [(r["status"], r["message"]) for r in rep["runs"]]
    assert rep["by_family"]["hard"]["ok"] == EXPECTED_QUICK.count("ok")
    require_verifier()
    for r in rep["runs"]:
        if r["status"] == "ok":
            assert r["verified"] is True, (r["seed"], r.get("verifier_problems"))
    assert rep["verified_share_of_ok"] == 1.0


@pytest.mark.parametrize("seed,n_trailers", [(141, 1), (190, 2)])
def test_rounded_obstacles_stay_convex(seed, n_trailers):
    """Rounding vertices to the millimetre once made an obstacle reflex at a vertex (these two of
    the bench's 200 yards): every yard must load."""
    from rtplan.bench.robustness import yard
    from rtplan.scenario import parse_scenario
    parse_scenario(yard("hard", seed, n_trailers)[0])


def test_a_scenario_error_crosses_a_process_boundary():
    """A worker's ScenarioError must unpickle in the parent (it broke the whole process pool)."""
    import pickle
    from rtplan.scenario import ScenarioError
    e = pickle.loads(pickle.dumps(ScenarioError("obstacles[5].vertices", "must be convex")))
    assert isinstance(e, ScenarioError) and str(e) == "obstacles[5].vertices: must be convex"
