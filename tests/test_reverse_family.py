"""The reverse family of random yards (rtplan.scenarios.reverse) and its place in the robustness
bench.  Geometry is checked with shapely and tests/reference.py's footprints and model (from
formats.md), not with the generator's own code; the witness is checked by the shared independent
verifier.  Nothing here needs the planner to succeed (its reverse side is still being built): the
bench tests put a stand-in in its place."""
import concurrent.futures
import contextlib
import functools
import importlib.util
import json
import math
import subprocess
import sys
import warnings

import numpy as np
import pytest
import shapely

from conftest import REPO, VERIFIER, require_verifier
from reference import footprints, rhs
from rtplan import runner
from rtplan.bench import robustness as rob
from rtplan.runner import PlanResult
from rtplan.scenario import load_scenario
from rtplan.scenarios import reverse
from rtplan.scenarios.families import ALL
from rtplan.scenarios.reverse import KINDS, reverse_scenario, reverse_scenarios, reverse_yard, witness_plan

# (seed, trailers, kind): every kind, trailer count and vehicle (asserted below), one with two cusps
CASES = [(0, 0, "dock"), (4, 0, "dock"), (0, 0, "parallel"), (4, 0, "parallel"),
         (0, 1, "dock"), (1, 1, "dock"), (4, 1, "dock"), (5, 1, "dock"), (0, 2, "dock"), (4, 2, "dock"), (1, 3, "dock")]
KEYS = {"": {"schema", "name", "motion", "vehicle", "start", "goal", "workspace", "obstacles"},
        "vehicle": {"steer_time_constant", "max_steer", "max_speed", "max_articulation", "truck", "trailers"},
        "truck": {"wheelbase", "hitch_offset", "front_overhang", "rear_overhang", "width"},
        "trailer": {"length", "hitch_offset", "front_overhang", "rear_overhang", "width", "coupling"},
        "start": {"x", "y", "heading", "steer", "articulation"},
        "goal": {"x", "y", "heading", "length", "width", "heading_tolerance"},
        "workspace": {"x", "y"}}


@functools.lru_cache(maxsize=None)
def _yard(seed, n, kind):
    return reverse_yard(seed, n, kind)


def _geometry(doc):
    v = doc["vehicle"]
    t, trs = v["truck"], v["trailers"]
    return ([t["hitch_offset"]] + [x["hitch_offset"] for x in trs], [x["length"] for x in trs],
            [-t["rear_overhang"]] + [-x["rear_overhang"] for x in trs],
            [t["wheelbase"] + t["front_overhang"]] + [x["front_overhang"] for x in trs],
            [t["width"]] + [x["width"] for x in trs])


def _bodies(doc, state):
    """The body rectangles of `state` from formats.md's geometry (tests/reference.py)."""
    return [shapely.Polygon(p) for p in footprints(state, *_geometry(doc))]


def _goal(doc):
    g = doc["goal"]
    e = np.array([math.cos(g["heading"]), math.sin(g["heading"])])
    n = np.array([-e[1], e[0]])
    c = np.array([g["x"], g["y"]])
    return shapely.Polygon([c + sl * g["length"] / 2 * e + sw * g["width"] / 2 * n
                            for sl, sw in ((-1, -1), (1, -1), (1, 1), (-1, 1))]), c, e, n


def _box(c, e, length, width):
    n = np.array([-e[1], e[0]])
    return shapely.Polygon([c + sl * length / 2 * e + sw * width / 2 * n for sl, sw in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


def _cusps(speed):
    """Nodes where the sign of the speed changes (the first zero between the two stretches)."""
    out, last, zero = [], 0.0, None
    for k, s in enumerate(np.sign(speed)):
        if s == 0:
            zero = k if zero is None else zero
            continue
        if last and s != last:
            out.append(zero if zero is not None else k)
        last, zero = s, None
    return out


# ---------------------------------------------------------------------------------------------
# the documents

@pytest.mark.parametrize("seed,n,kind", CASES)
def test_documents_have_the_format_keys_only_and_load(tmp_path, seed, n, kind):
    y = _yard(seed, n, kind)
    doc = y.doc
    assert y.feasible and y.kind == kind
    assert set(doc) == KEYS[""] and set(doc["vehicle"]) == KEYS["vehicle"] and set(doc["vehicle"]["truck"]) == KEYS["truck"]
    assert all(set(t) == KEYS["trailer"] for t in doc["vehicle"]["trailers"])
    for k in ("start", "goal", "workspace"):
        assert set(doc[k]) == KEYS[k]
    assert all(set(o) == {"vertices"} for o in doc["obstacles"])
    path = tmp_path / "yard.json"
    path.write_text(json.dumps(doc))
    with warnings.catch_warnings():
        warnings.simplefilter("error")                  # an unknown key would warn
        sc = load_scenario(path)
    assert sc.motion == "any" and sc.vehicle.n_trailers == n
    assert runner.precheck(sc) is None, runner.precheck(sc)
    assert 0.25 <= doc["goal"]["heading_tolerance"] <= 0.5


def test_the_cases_cover_every_vehicle_and_the_couplings_are_right():
    ys = [_yard(*c) for c in CASES]
    assert {y.vehicle for y in ys} == set(reverse.VEHICLES)
    assert any(len(y.cusps) >= 2 for y in ys if y.kind == "parallel")          # a forward correction
    for y in ys:
        trs = y.doc["vehicle"]["trailers"]
        assert len(trs) == (len(y.witness["X"][0]) - 4 if y.vehicle == "drawbar" else 1 if y.vehicle == "semi" else 0)
        assert all(tr["coupling"] == "drawbar" for tr in trs[1:])
        if trs:
            assert trs[0]["coupling"] == ("fifth_wheel" if y.vehicle == "semi" else "drawbar")
        if y.vehicle == "semi":     # kingpin ahead of the tractor's rear axle, the body 1.2-1.6 m ahead of it
            assert y.doc["vehicle"]["truck"]["hitch_offset"] < 0 and 1.2 <= trs[0]["front_overhang"] - trs[0]["length"] <= 1.6


def test_yards_are_reproducible_by_seed():
    a, b = reverse_yard(7, 1), reverse_yard(7, 1)
    assert a.doc == b.doc and np.array_equal(a.witness["X"], b.witness["X"]) and np.array_equal(a.witness["U"], b.witness["U"])
    assert reverse_scenario(7, 1) == a.doc and reverse_scenario(8, 1) != a.doc
    assert reverse_scenarios(3, seed=1) == [reverse_scenario(100_000 + i, i % 2) for i in range(3)]
    assert reverse_yard(3, kind="parallel").doc["vehicle"]["trailers"] == []


def test_bad_arguments_are_refused_in_one_line():
    for kw, msg in (({"n_trailers": 4}, "n_trailers must be 0, 1, 2 or 3 for a reverse yard, got 4"),
                    ({"n_trailers": True}, "n_trailers must be 0, 1, 2 or 3 for a reverse yard, got True"),
                    ({"n_trailers": 2, "vehicle": "semi"}, "vehicle may be drawbar or semi, with one trailer; got 'semi' with 2"),
                    ({"kind": "angled"}, "kind must be one of dock, parallel, got 'angled'"),
                    ({"n_trailers": 1, "kind": "parallel"}, "kind parallel takes no trailer (n_trailers = 0)")):
        with pytest.raises(ValueError) as e:
            reverse_yard(0, **kw)
        assert str(e.value) == msg


# ---------------------------------------------------------------------------------------------
# the witness

@pytest.mark.parametrize("seed,n,kind", CASES)
def test_the_witness_has_a_cusp_and_reverses_into_the_goal(seed, n, kind):
    y = _yard(seed, n, kind)
    t, X, U = y.witness["t"], y.witness["X"], y.witness["U"]
    assert np.allclose(np.diff(t), 0.1)
    cusps = _cusps(U[:, 0])
    assert cusps == y.cusps and len(cusps) >= 1
    assert U[0, 0] == 0.0 and U[-1, 0] == 0.0 and all(U[c, 0] == 0.0 for c in cusps)
    assert np.max(U[:cusps[0], 0]) > 0.5                                      # forward first...
    assert np.min(U[cusps[0]:, 0]) < -0.4                                     # ...then reverse
    goal, c, e, nrm = _goal(y.doc)
    inside = [goal.contains(shapely.Point(x[:2])) for x in X]
    first = inside.index(True)
    assert first > cusps[0] and U[first, 0] < 0                              # R0 enters the goal reversing
    assert all(goal.buffer(-0.1).contains(b) for b in _bodies(y.doc, X[-1]))   # everything in it, 0.1 m to spare
    if kind == "dock":                        # the last leg is the reverse one, turning into the dock
        assert len(cusps) == 1 and U[-2, 0] < 0
        # a dock square to the aisle, or with 3 trailers a sawtooth dock (reverse.WAY_OUT): the
        # reverse turns by the way out's turn, less the final heading's spare
        least = reverse.WAY_OUT[n].turn[0] - reverse.HEADING_SPARE if n >= 2 else 0.9
        assert abs(math.remainder(X[-1, 3] - X[cusps[0], 3], 2 * math.pi)) > least
    else:                                     # backwards along the kerb with an S: sideways by more than a width
        side = abs(float((X[-1, :2] - X[cusps[0], :2]) @ nrm))
        assert side > y.doc["vehicle"]["truck"]["width"] + 0.8
        assert abs(math.remainder(X[-1, 3] - X[cusps[0], 3], 2 * math.pi)) < 0.2


@pytest.mark.parametrize("seed,n,kind", CASES)
def test_the_independent_verifier_accepts_the_witness(seed, n, kind):
    require_verifier()
    spec = importlib.util.spec_from_file_location("shared_verify_plan", VERIFIER)
    vp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(vp)
    y = _yard(seed, n, kind)
    rep = vp.verify(json.loads(json.dumps(y.doc)), json.loads(json.dumps(witness_plan(y))), dt=0.05)
    assert rep["executable"], rep["problems"]
    assert rep["min_clearance_m"] >= 0.4 - 1e-3 and rep["max_node_drift_m"] < 1e-3
    assert rep["max_articulation"] <= y.doc["vehicle"]["max_articulation"] - 0.05 + 1e-3


def test_the_verifier_command_line_accepts_a_semi_trailer_witness(tmp_path):
    require_verifier()
    y = _yard(4, 1, "dock")
    assert y.vehicle == "semi"
    sp, pp = tmp_path / "s.json", tmp_path / "p.json"
    sp.write_text(json.dumps(y.doc))
    pp.write_text(json.dumps(witness_plan(y)))
    r = subprocess.run([sys.executable, str(VERIFIER), str(sp), str(pp), "--dt", "0.05"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert json.loads(r.stdout)["executable"]


def test_the_witness_follows_the_model_of_formats_md():
    """Re-integrate one node interval with reference.rhs (RK4, first-order hold): the witness's
    next node, for a car and a drawbar trailer."""
    for case in ((0, 0, "parallel"), (0, 1, "dock"), (0, 2, "dock")):
        y = _yard(*case)
        a, d, *_ = _geometry(y.doc)
        v = y.doc["vehicle"]
        X, U = y.witness["X"], y.witness["U"]
        for k in (5, len(X) // 2, len(X) - 3):
            s, h = X[k].copy(), 0.1 / 40
            for j in range(40):
                ua, um, ub = (U[k] + (U[k + 1] - U[k]) * f for f in (j / 40, (j + 0.5) / 40, (j + 1) / 40))
                f = lambda x, u: rhs(x, *u, v["truck"]["wheelbase"], v["steer_time_constant"], a, d)
                k1 = f(s, ua)
                k2 = f(s + h / 2 * k1, um)
                k3 = f(s + h / 2 * k2, um)
                k4 = f(s + h * k3, ub)
                s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            assert np.allclose(s, X[k + 1], atol=1e-7)


def test_a_reverse_no_verifier_can_replay_is_redrawn(monkeypatch):
    """With 3 drawbar trailers, a way out square to the aisle (the 2-trailer shape) makes a
    reverse that amplifies an articulation error far beyond what a re-simulation survives, so
    the draw is refused with that reason; and the reason is real: the shared verifier
    re-simulates its witness into a jackknife (or a collision) and rejects it.  The sawtooth
    docks that 3-trailer yards get instead pass the check, and the verifier accepts their
    witnesses (the parametrised verifier test above, case (1, 3))."""
    require_verifier()
    spec = importlib.util.spec_from_file_location("shared_verify_plan", VERIFIER)
    vp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(vp)
    monkeypatch.setitem(reverse.WAY_OUT, 3, reverse.WAY_OUT[3]._replace(turn=reverse.WAY_OUT[2].turn,
                                                                         settle=reverse.WAY_OUT[2].settle))
    monkeypatch.setattr(reverse, "ATTEMPTS", 1)
    y = reverse_yard(0, 3, "dock")
    assert not y.feasible and y.attempts == 1
    assert any("amplifies" in p for p in y.problems), y.problems
    rep = vp.verify(json.loads(json.dumps(y.doc)), json.loads(json.dumps(witness_plan(y))), dt=0.05)
    assert not rep["executable"] and rep["max_node_drift_m"] < 0.3     # R0 replays, the trailers do not
    assert any("articulation" in p or "hits" in p or "overlap" in p or "goal" in p for p in rep["problems"])


@pytest.mark.parametrize("which", ["drawbar", "semi"])
def test_the_reverse_law_stabilises_a_trailer_that_jackknifes_open_loop(which):
    """Backwards along a straight line from 0.5 m off it with 0.25 rad of articulation: with the
    feedback law the trailer comes onto the line straight; with the wheel held straight it
    jackknifes.  Integrated here with reference.rhs, the law's answer held for 0.1 s."""
    from rtplan.scenarios.hard import vehicle_model
    v = reverse._vehicle(np.random.default_rng(3), which)
    p = vehicle_model(v)
    ref = reverse._Reference(np.zeros(2), 0.0, [(120.0, 0.0)])     # the trailer backs along +x
    law = reverse._tracker_for(p, ref, -0.8)
    a, d, *_ = _geometry({"vehicle": v})
    tr = v["trailers"][0]
    # trailer axle at (0, 0.5) heading pi (its back along +x); the truck ahead of it, articulated
    th1, phi = math.pi, 0.25
    th0 = th1 + phi
    hitch = np.array([0.0, 0.5]) + tr["length"] * np.array([math.cos(th1), math.sin(th1)])
    r0 = hitch + a[0] * np.array([math.cos(th0), math.sin(th0)])
    f = lambda x, u: rhs(x, *u, v["truck"]["wheelbase"], v["steer_time_constant"], a, d)

    def run(steer_of):
        s = np.array([r0[0], r0[1], 0.0, th0, phi])
        peak = 0.0
        for _ in range(500):                               # 50 s at 0.8 m/s: 40 m
            u = np.array([-0.8, steer_of(s)])
            for _ in range(10):
                k1 = f(s, u)
                k2 = f(s + 0.005 * k1, u)
                k3 = f(s + 0.005 * k2, u)
                k4 = f(s + 0.01 * k3, u)
                s = s + 0.01 / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            peak = max(peak, abs(s[4]))
            if peak > 1.2:
                break
        return s, peak

    s, peak = run(law)
    e_y, e_psi, _ = law.errors(s)
    assert peak < v["max_articulation"] - 0.05 and abs(s[4]) < 0.02 and abs(e_y) < 0.05 and abs(e_psi) < 0.02
    assert abs(s[2]) <= v["max_steer"]
    _, peak_open = run(lambda s: 0.0)
    assert peak_open > v["max_articulation"]


# ---------------------------------------------------------------------------------------------
# the yard around it

@pytest.mark.parametrize("seed,n,kind", CASES)
def test_obstacles_are_convex_and_clear_of_the_witness_and_the_goal(seed, n, kind):
    y = _yard(seed, n, kind)
    doc = y.doc
    obstacles = [shapely.Polygon(o["vertices"]) for o in doc["obstacles"]]
    assert len(obstacles) >= 5
    for o, raw in zip(obstacles, doc["obstacles"]):
        assert 3 <= len(raw["vertices"]) <= 8 and o.is_valid and o.area > 0.1
        assert abs(o.convex_hull.area - o.area) < 1e-6 * max(1.0, o.area)             # convex
        assert len(o.convex_hull.exterior.coords) - 1 == len(raw["vertices"])        # no reflex or repeated vertex
    swept = shapely.union_all([b for s in y.witness["X"] for b in _bodies(doc, s)])
    near = shapely.union_all(obstacles)
    assert near.distance(swept) >= 0.4 - 2e-3                                       # the corridor's buffer
    goal, c, e, nrm = _goal(doc)
    assert near.distance(goal) >= 0.1 - 2e-3
    ws = doc["workspace"]
    x0, y0, x1, y1 = swept.bounds
    margins = (x0 - ws["x"][0], ws["x"][1] - x1, y0 - ws["y"][0], ws["y"][1] - y1)
    assert ws["x"][0] == 0.0 and ws["y"][0] == 0.0 and all(3.0 - 2e-3 <= m <= 6.0 + 2e-3 for m in margins), margins
    hl, hw = doc["goal"]["length"] / 2, doc["goal"]["width"] / 2
    hits = lambda probe: any(o.intersects(probe) for o in obstacles)
    if kind == "dock":        # closed at its back end, walled on both sides
        assert hits(_box(c - e * (hl + 0.75), nrm, 2 * hw, 1.5))
        assert hits(_box(c + nrm * (hw + 0.75) - e * hl / 2, e, hl, 1.5))
        assert hits(_box(c - nrm * (hw + 0.75) - e * hl / 2, e, hl, 1.5))
    else:                     # a kerb on one side, parked boxes ahead and behind
        assert hits(_box(c + nrm * (hw + 0.75), e, 2 * hl, 1.5)) or hits(_box(c - nrm * (hw + 0.75), e, 2 * hl, 1.5))
        assert hits(_box(c + e * (hl + 2.0), e, 4.0, 2 * hw)) and hits(_box(c - e * (hl + 2.0), e, 4.0, 2 * hw))


# ---------------------------------------------------------------------------------------------
# the robustness bench

def _stand_in(monkeypatch):
    """The planner replaced by an instant 'failed' and the process pool by threads (so the
    replacement holds whatever the start method)."""
    monkeypatch.setattr(runner, "plan", lambda sc, budget_s=None: PlanResult("failed", "stand-in planner", sc))
    monkeypatch.setattr(rob, "ProcessPoolExecutor", concurrent.futures.ThreadPoolExecutor)


def test_the_bench_command_line_takes_the_reverse_family(tmp_path, monkeypatch):
    from rtplan.bench.__main__ import main as bench
    _stand_in(monkeypatch)
    out = tmp_path / "rob.json"
    assert bench(["--robustness", "--family", "reverse", "--count", "4", "--out", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["family"] == "reverse" and rep["count"] == 4 and set(rep["by_family"]) == {"reverse"}
    expect = [reverse_yard(i, i % 2) for i in range(4)]
    assert [(r["seed"], r["trailers"], r["family"], r["kind"], r["vehicle"], r["feasible"]) for r in rep["runs"]] == \
        [(i, i % 2, "reverse", y.kind, y.vehicle, True) for i, y in enumerate(expect)]
    assert all(r["status"] == "failed" and r["message"] == "stand-in planner" for r in rep["runs"])
    f = rep["by_family"]["reverse"]
    assert f["count"] == 4 and f["ok"] == 0 and f["by_trailers"]["1"]["count"] == 2 and f["by_trailers"]["2"]["count"] == 0
    assert sum(b["count"] for b in f["by_kind"].values()) == 4 and set(f["by_kind"]) == set(KINDS)
    assert sum(b["count"] for b in f["by_vehicle"].values()) == 4


def test_all_families_include_the_reverse_one(tmp_path, monkeypatch):
    from rtplan.bench.__main__ import main as bench
    _stand_in(monkeypatch)
    out = tmp_path / "rob.json"
    assert bench(["--robustness", "--family", "all", "--count", "1", "--out", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert [r["family"] for r in rep["runs"]] == ["kind", "hard", "reverse"] and set(rep["by_family"]) == set(ALL)
    with pytest.raises(ValueError) as e:
        rob.families_of("wild")
    assert str(e.value) == "family must be one of kind, hard, reverse, trailer-docks, all, got 'wild'"


def test_a_yard_whose_witness_fails_is_marked_and_counted_apart(monkeypatch):
    monkeypatch.setattr(reverse, "_witness_problems", lambda *a: ["the trailer did not straighten"])
    y = reverse_yard(0, 0)                  # a parallel slot: cheap to draw 20 times
    assert not y.feasible and y.attempts == reverse.ATTEMPTS == 20 and y.problems == ["the trailer did not straighten"]
    row = rob.run_one(0, 0, None, 10.0, family="reverse")
    assert row["status"] == "unknown" and row["feasible"] is False and row["family"] == "reverse"
    assert row["kind"] == y.kind == "parallel" and "feasibility" in row["message"]
    rows = [dict(row, trailers=1, kind="dock", vehicle="semi"),
            {"seed": 1, "trailers": 0, "status": "ok", "message": "", "seconds": 2.0, "verified": True,
             "family": "reverse", "kind": "parallel", "vehicle": "car", "feasible": True},
            {"seed": 2, "trailers": 0, "status": "failed", "message": "m", "seconds": 4.0,
             "family": "reverse", "kind": "dock", "vehicle": "van", "feasible": True}]
    rep = rob.summarise(rows, len(rows), 0, True, family="reverse")
    f = rep["by_family"]["reverse"]
    assert rep["ok_share"] == 0.5 and rep["unknown_feasibility"] == 1 and (f["ok"], f["count"]) == (1, 2)
    assert f["by_kind"]["dock"] == {"ok": 0, "count": 1, "ok_share": 0.0, "unknown_feasibility": 1}
    assert f["by_vehicle"]["car"]["ok"] == 1 and f["by_vehicle"]["semi"]["unknown_feasibility"] == 1
    assert f["by_trailers"]["1"] == {"ok": 0, "count": 0, "ok_share": None, "unknown_feasibility": 1}
    lines = rob.summary_lines(rep)
    assert lines[0].startswith("robustness reverse: 1/2 ok (50%), 1/1 of ok verified") and "counted apart" in lines[0]
    assert "by kind: dock 0/1, parallel 1/1; by vehicle: car 1/1, van 0/1" in lines[1]


def test_the_dask_path_sends_every_family_through_the_study_spec(tmp_path, monkeypatch):
    """robustness_on_dask with the cluster and the study run replaced: which tasks it sends (the
    study spec's base.random yards of family "all", reverse ones included)."""
    pd = pytest.importorskip("pandas")
    import distributed
    from rtplan.study import execute
    sent = []

    class NoCluster:
        def __init__(self, *a, **k):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *a):
            return False

    def fake_run_study(tasks, table, client, options, **kw):
        sent.extend(tasks)
        pd.DataFrame([{"task_id": t.task_id, "seed": t.seed, "trailers": len(t.scenario["vehicle"]["trailers"]),
                       "status": "failed", "message": "stand-in", "total_seconds": 1.0, "task_seconds": 1.5,
                       "base": t.base, "independent_verified": None} for t in tasks]).to_parquet(table)
        return execute.Outcome(len(tasks), len(tasks), 0, 0, 1.0, 2)

    monkeypatch.setattr(distributed, "Client", NoCluster)
    monkeypatch.setattr(execute, "run_study", fake_run_study)
    rep = rob.robustness_on_dask("tcp://nowhere:1", tmp_path / "t.parquet", count=2, seed=0, budget_s=30.0,
                                 family="all")
    assert [t.base for t in sent] == ["random:0", "random:1", "hard:0", "hard:1", "reverse:0", "reverse:1"]
    y = reverse_yard(1, 1)
    assert {k: v for k, v in sent[-1].scenario.items() if k != "planner"} == y.doc
    assert sent[-1].scenario["planner"]["budget_s"] == 30.0 and len({t.task_id for t in sent}) == 6
    assert [(r["family"], r["seed"]) for r in rep["runs"]] == [("kind", 0), ("kind", 1), ("hard", 0), ("hard", 1),
                                                               ("reverse", 0), ("reverse", 1)]
    assert rep["runs"][-1]["kind"] == y.kind and rep["by_family"]["reverse"]["count"] == 2


def test_the_dask_path_with_no_reverse_yard_to_plan_sends_nothing(tmp_path, monkeypatch):
    import distributed
    monkeypatch.setattr(reverse, "_witness_problems", lambda *a: ["the trailer did not straighten"])
    monkeypatch.setattr(reverse, "ATTEMPTS", 2)
    monkeypatch.setattr(distributed, "Client", lambda *a, **k: pytest.fail("no cluster needed"))
    rep = rob.robustness_on_dask("tcp://nowhere:1", tmp_path / "t.parquet", count=2, family="reverse")
    assert [r["status"] for r in rep["runs"]] == ["unknown", "unknown"] and rep["unknown_feasibility"] == 2
    assert rep["ok_share"] is None and not (tmp_path / "t.parquet").exists()


def test_a_yard_of_unknown_feasibility_is_not_sent_to_the_cluster(tmp_path, monkeypatch):
    """Hard yards with one trailer fail their witness checks here: on the Dask path they are not
    planned (as on the local one), and their rows keep their place among the others."""
    pd = pytest.importorskip("pandas")
    import distributed
    from rtplan.scenarios import hard
    from rtplan.study import execute
    monkeypatch.setattr(hard, "_witness_problems", lambda p, w: ["beyond a bound"] if p.n_trailers == 1 else [])
    monkeypatch.setattr(hard, "ATTEMPTS", 2)
    sent = []

    def fake_run_study(tasks, table, client, options, **kw):
        sent.extend(tasks)
        pd.DataFrame([{"task_id": t.task_id, "seed": t.seed, "status": "failed", "message": "stand-in",
                       "total_seconds": 2.0, "task_seconds": 2.5, "independent_verified": None}
                      for t in tasks]).to_parquet(table)
        return execute.Outcome(len(tasks), len(tasks), 0, 0, 1.0, 1)

    monkeypatch.setattr(distributed, "Client", lambda *a, **k: contextlib.nullcontext())
    monkeypatch.setattr(execute, "run_study", fake_run_study)
    rep = rob.robustness_on_dask("tcp://nowhere:1", tmp_path / "t.parquet", count=3, family="hard")
    assert [(t.seed, len(t.scenario["vehicle"]["trailers"])) for t in sent] == [(0, 0), (2, 2)]
    assert [(r["seed"], r["trailers"], r["status"], r["seconds"]) for r in rep["runs"]] == \
        [(0, 0, "failed", 2.0), (1, 1, "unknown", 0.0), (2, 2, "failed", 2.0)]
    assert rep["runs"][1]["feasible"] is False and "forward feasibility" in rep["runs"][1]["message"]
    assert rep["unknown_feasibility"] == 1 and rep["by_family"]["hard"]["count"] == 2


def test_the_study_spec_takes_the_reverse_family():
    from rtplan.study.spec import SpecError, build_tasks, parse_spec
    spec = lambda **r: parse_spec({"schema": "rtplan.study/1", "base": {"random": dict({"count": 3, "seed": 1}, **r)}})
    tasks = build_tasks(spec(family="reverse"))
    assert [t.scenario for t in tasks] == reverse_scenarios(3, seed=1)
    assert [t.base for t in tasks] == [f"reverse:{100_000 + i}" for i in range(3)]
    ys = [reverse_yard(100_000 + i, i % 2) for i in range(3)]
    assert [t.fields for t in tasks] == [{"family": "reverse", "kind": y.kind, "vehicle": y.vehicle,
                                          "feasible": y.feasible} for y in ys]
    every = build_tasks(spec(family="all"))            # each family with its own trailer counts
    assert [(t.base.split(":")[0], len(t.scenario["vehicle"]["trailers"])) for t in every] == \
        [("random", 0), ("random", 1), ("random", 2), ("hard", 0), ("hard", 1), ("hard", 2),
         ("reverse", 0), ("reverse", 1), ("reverse", 0)]
    assert [t.scenario for t in build_tasks(spec(family="reverse", trailers=[1]))] == \
        [reverse_scenario(100_000 + i, 1) for i in range(3)]
    for fam in ("reverse", "all"):
        with pytest.raises(SpecError) as e:
            spec(family=fam, trailers=[0, 2])
        assert str(e.value) == "base.random.trailers: the reverse family takes 0 or 1 trailers, got [0, 2]"
    with pytest.raises(SpecError) as e:
        spec(family="wild")
    assert str(e.value) == "base.random.family: must be one of kind, hard, reverse, trailer-docks, all, got 'wild'"
    t = build_tasks(parse_spec({"schema": "rtplan.study/1", "base": {"random": {"count": 1, "family": "reverse"}},
                                "grid": {"trailers": [2]}}))[0]
    assert t.scenario is None and t.problem == ("variation does not apply: n_trailers must be 0 or 1 for the reverse "
                                                "family, got 2")


def test_the_example_reverse_study_plans_the_bench_yards():
    from rtplan.scenario import parse_scenario
    from rtplan.study.spec import build_tasks, load_spec
    tasks = build_tasks(load_spec(REPO / "examples" / "studies" / "reverse_8.toml"))
    assert [{k: v for k, v in t.scenario.items() if k != "planner"} for t in tasks] == reverse_scenarios(8)
    assert all(t.problem == "" and t.scenario["planner"]["budget_s"] == 180 for t in tasks)
    assert [parse_scenario(t.scenario).motion for t in tasks] == ["any"] * 8
