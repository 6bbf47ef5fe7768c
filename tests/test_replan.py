"""Replanning from a moving, displaced state (issue 21): the start state against the shared
verifier's own re-simulation, the offset's meaning, and a warm replan that is verified and
cheaper than planning from scratch."""
import importlib.util
import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from conftest import EXAMPLES, VERIFIER, require_verifier, shared_verdict
from rtplan import replanning as R
from rtplan import runner
from rtplan.planfile import plan_data
from rtplan.scenario import load_scenario

OFFSET = (0.3, -0.2, 0.05)


def _planned(example: str):
    """(scenario, PlanData) of an example's plan, through its JSON document as a client has it."""
    sc = load_scenario(EXAMPLES / example)
    res = runner.plan(sc)
    assert res.status == "ok", res.message
    return sc, plan_data(json.loads(json.dumps(runner.plan_document(res))))


@pytest.fixture(scope="module")
def paper_plan():
    return _planned("paper_like.toml")


def _evaluations(res) -> int:
    return sum(p.get("evaluations", 0) for p in res.phases)


def test_the_start_state_is_the_verifiers_resimulation(paper_plan):
    """state_at re-simulates the plan's controls; the shared verifier's own model (its rhs,
    integrated here by DOP853) gives the same state 40 % into the plan."""
    require_verifier()
    spec = importlib.util.spec_from_file_location("verify_plan", VERIFIER)
    vp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(vp)
    sc, plan = paper_plan
    at = 0.4 * float(plan.t[-1])
    p = vp.vehicle_params(sc.source)

    def f(tt, s):
        return vp.rhs(p, s, np.interp(tt, plan.t, plan.speed), np.interp(tt, plan.t, plan.steer_command))
    ref = solve_ivp(f, (0.0, at), sc.start.astype(float), method="DOP853", rtol=1e-10, atol=1e-10).y[:, -1]
    state, speed = R.state_at(sc, plan, at)
    np.testing.assert_allclose(state, ref, atol=2e-3)
    assert speed == pytest.approx(np.interp(at, plan.t, plan.speed))
    assert abs(speed) > 0.1                                   # the vehicle is moving there


def test_the_offset_moves_r0_and_turns_the_vehicle_about_it():
    s = np.array([1.0, 2.0, 0.1, 0.5, 0.2, -0.1])
    d = R.displace(s, (0.3, -0.2, 0.05))
    np.testing.assert_allclose(d, [1.3, 1.8, 0.1, 0.55, 0.2, -0.1])
    with pytest.raises(ValueError, match="outside the plan"):
        R.state_at(None, type("P", (), {"t": np.array([0.0, 10.0])})(), 11.0)


def test_a_warm_replan_is_verified_and_cheaper_than_a_cold_plan(paper_plan, tmp_path):
    """40 % into the paper-like plan, displaced by (0.3 m, -0.2 m, 0.05 rad) and moving: the warm
    replan is ok, starts at that state and speed, passes the shared verifier against the moving
    scenario, and costs fewer evaluations than a cold plan of the same scenario."""
    sc, plan = paper_plan
    at = 0.4 * float(plan.t[-1])
    res = R.replan(sc, plan, at, offset=OFFSET)
    assert res.status == "ok" and res.warm_started, res.message
    state, speed = R.state_at(sc, plan, at)
    moved = res.scenario
    np.testing.assert_allclose(moved.start, R.displace(state, OFFSET))
    assert moved.start_speed == pytest.approx(speed)
    doc = runner.plan_document(res)
    assert doc["trajectory"]["speed"][0] == pytest.approx(speed, abs=1e-9)
    assert doc["metrics"]["warm_started"] is True
    rep = shared_verdict(moved.source, doc, tmp_path)
    assert rep["executable"], rep["problems"]
    cold = runner.plan(moved)
    assert cold.status == "ok", cold.message
    assert _evaluations(res) < 0.5 * _evaluations(cold), (_evaluations(res), _evaluations(cold))


def test_a_rejected_warm_replan_falls_back_to_a_cold_plan(paper_plan, monkeypatch):
    """When the dense check rejects the warm plan, the replan plans from scratch (and says so)."""
    sc, plan = paper_plan
    calls = []
    real = runner._candidate

    def reject_first(*a, **k):
        calls.append(1)
        return None if len(calls) == 1 else real(*a, **k)
    monkeypatch.setattr(runner, "_candidate", reject_first)
    res = R.replan(sc, plan, 0.4 * float(plan.t[-1]), offset=OFFSET)
    assert res.warm_started is False
    assert res.phases[0]["name"] == "refinement (warm, from the remainder)"
    assert [p["phase"] for p in res.phases[1:3]] == [1, 2]        # then Phases 1, 2, ... from scratch
    assert res.status == "ok", res.message


@pytest.fixture(scope="module")
def reverse_bay_plan():
    return _planned("paper_reverse_bay.toml")


def test_the_pull_forward_path_stops_pulls_forward_along_the_way_driven_and_reverses_again(reverse_bay_plan):
    """Halfway into the reverse bay, displaced: the path first reverses (the stop), then drives
    forward over the old plan's R0 track by the straightened length, then reverses along the
    old plan to its end."""
    sc, plan = reverse_bay_plan
    at = 0.5 * float(plan.t[-1])
    state, speed = R.state_at(sc, plan, at)
    assert speed < 0
    path = R.pull_forward_path(sc, plan, at, R.displace(state, OFFSET), speed)
    runs = path.segments(1.0)
    assert [sg for _, _, sg in runs] == [-1.0, 1.0, -1.0]
    (_, e0, _), (b1, e1, _), _ = runs
    fwd = path.points[b1:e1 + 1]
    rear, front = sc.vehicle.straight_extent()
    assert np.sum(np.hypot(*np.diff(fwd, axis=0).T)) == pytest.approx(rear + front, abs=0.5)
    np.testing.assert_allclose(path.states[0], R.displace(state, OFFSET))
    np.testing.assert_allclose(path.points[-1], plan.X[-1, :2], atol=1e-6)
    # at the start nothing has been driven yet: no way to pull forward along
    assert R.pull_forward_path(sc, plan, 0.0, plan.X[0], 0.0) is None


def test_the_remainder_path_starts_at_the_state_and_fades_onto_the_old_plan(reverse_bay_plan):
    """The remainder as a Phase-1 path (the fallback for a new obstacle): it starts at the
    displaced state, its offset fades out linearly along it, so it ends on the old plan's last
    state, and every piece reverses as the bay's plan does."""
    from rtplan.verify import resimulate
    sc, plan = reverse_bay_plan
    at = 0.4 * float(plan.t[-1])
    state, _ = R.state_at(sc, plan, at)
    moved = R.displace(state, OFFSET)
    path = R.remainder_path(sc, plan, at, moved)
    np.testing.assert_allclose(path.states[0], moved)
    np.testing.assert_allclose(path.states[-1], plan.X[-1], atol=1e-6)
    assert np.all(path.direction == -1.0)
    # halfway along (in time) the offset is half gone: against the verifier-style re-simulation
    ts = np.unique(np.concatenate([np.arange(at, float(plan.t[-1]), R.PULL_STEP_S), [float(plan.t[-1])]]))
    S = resimulate(sc, plan.t, plan.speed, plan.steer_command, ts)
    k = len(ts) // 2
    share = 1.0 - k / (len(ts) - 1)
    np.testing.assert_allclose(path.states[k], S[k] + share * (moved - state), atol=1e-9)


def test_a_displaced_reversing_trailer_replans_by_pulling_forward(reverse_bay_plan, tmp_path):
    """The warm replan cannot take out the last trailer's lateral error before the bay (the
    remainder is reverse only); the replan pulls forward and reverses again: ok, verified by
    the shared verifier against the moving scenario (motion "any"), with cusps."""
    sc, plan = reverse_bay_plan
    res = R.replan(sc, plan, 0.5 * float(plan.t[-1]), offset=OFFSET)
    assert res.status == "ok", res.message
    assert res.warm_started is False and res.scenario.motion == "any"
    assert any(p["name"] == "pull forward along the way driven" for p in res.phases)
    doc = runner.plan_document(res)
    assert doc["metrics"]["cusps"] >= 2
    rep = shared_verdict(res.scenario.source, doc, tmp_path)
    assert rep["executable"], rep["problems"]


def test_a_reversing_trailer_blocked_by_a_new_obstacle_pulls_forward_and_searches_again(reverse_bay_plan, tmp_path):
    """30 % into the reverse bay a box appears on the remaining path (where the drive puts one:
    `drive.place_obstacle`).  The remainder runs through it and the old plan cannot be rejoined
    past it.  The pull forward along the way driven with a new search from there: the joined
    path reverses (the stop), drives forward at least PULL_MIN_M and at most the straightened
    length, then goes on to the goal with every body clear of the box (shapely).  The replan's
    fallbacks run in their order until one is ok; that plan, and the plan from the pull with a
    new search on its own, are ok and the shared verifier accepts both against the moving
    scenario, box included."""
    import shapely
    from rtplan import drive as D
    from rtplan.tracker import Reference
    from rtplan.verify import body_polygons
    sc, plan = reverse_bay_plan
    at = 0.3 * float(plan.t[-1])
    state, speed = R.state_at(sc, plan, at)
    ref = Reference.from_plan(sc.vehicle, plan.t, plan.X, plan.speed, plan.steer_command)
    opts = D.Options()
    box = D.place_obstacle(sc, ref, at, state, D.sighting_distance(sc.vehicle, speed, opts), opts.obstacle_width,
                           D.stopping_distance(sc.vehicle, speed, opts))
    assert box is not None and speed < 0
    poly = shapely.Polygon(box)
    assert any(poly.intersects(p) for p in body_polygons(sc, plan.X[plan.t >= at]).ravel())   # it blocks the plan
    assert R.pull_forward_path(sc, plan, at, state, speed) is not None      # (a pull that rejoins the old plan exists)
    moved = R.moving_scenario(sc, state, speed, [box.tolist()], motion="any")
    find = R.pull_forward_and_search(sc, plan, at, state, speed, moved)
    assert find is not None                                                  # a pull along the way driven exists
    path = find(None)                                                        # NoPath, saying why, if none
    runs = path.segments(1.0)
    assert [sg for _, _, sg in runs[:2]] == [-1.0, 1.0]
    b1, e1, _ = runs[1]
    pulled = float(np.sum(np.hypot(*np.diff(path.points[b1:e1 + 1], axis=0).T)))
    rear, front = sc.vehicle.straight_extent()
    assert R.PULL_MIN_M <= pulled <= rear + front + 0.5
    np.testing.assert_allclose(path.states[0], state)
    assert not any(poly.intersects(p) for p in body_polygons(sc, path.states).ravel())
    assert D.in_goal(sc, path.states[-1])

    res = R.replan(sc, plan, at, obstacles=[box.tolist()])
    assert res.status == "ok", res.message
    assert res.warm_started is False and res.scenario.motion == "any"
    # the fallbacks in their order, up to the first that is ok: the remainder round the box, the
    # pull along the way driven (ok here since a rejected reverse is re-shot, rtplan.reshoot),
    # the pull and a new search
    names = [p["name"] for p in res.phases if p["phase"] == 1]
    order = ["the remainder, round the new obstacles", "pull forward along the way driven",
             "pull forward and search again"]
    assert len(names) >= 2 and names == order[:len(names)], names
    # and the pull with a new search plans ok on its own
    again = runner.plan_from_path(moved, find, "pull forward and search again")
    assert again.status == "ok", again.message
    for r in (res, again):
        doc = runner.plan_document(r)
        u = np.array(doc["trajectory"]["speed"])
        assert u[0] == pytest.approx(speed) and u.max() > 0.1            # it does drive forward
        rep = shared_verdict(r.scenario.source, doc, tmp_path)
        assert rep["executable"], rep["problems"]


def test_the_drive_hook_follows_its_answers_within_a_run_and_starts_again_at_the_next(monkeypatch):
    """Within a run the hook replans from the plan it returned last; a call of the next run, even
    at the same drive time as the last call (an obstacle appearing at 10 s in both), replans from
    the original plan again, not from the previous run's answer."""
    from types import SimpleNamespace
    from rtplan import planfile
    sc = load_scenario(EXAMPLES / "paper_like.toml")
    original = SimpleNamespace(t=np.array([0.0, 20.0]), name="original")
    seen, answers = [], []

    def fake_replan(scenario, plan, at, **_):
        seen.append(plan)
        return SimpleNamespace(status="ok", scenario=sc)

    def fake_plan_data(doc, *_):
        answers.append(SimpleNamespace(t=np.array([0.0, 15.0]), name=f"answer {len(answers)}"))
        return answers[-1]
    monkeypatch.setattr(R, "replan", fake_replan)
    monkeypatch.setattr(runner, "plan_document", lambda res: {})
    monkeypatch.setattr(planfile, "plan_data", fake_plan_data)
    hook = R.drive_hook(sc, original)
    state = sc.start.astype(float)
    assert hook(state, 10.0, [], speed=-1.0, plan_time=8.0, run=0) is answers[0]
    hook(state, 12.0, [], speed=0.0, plan_time=9.0, run=0)
    hook(state, 10.0, [], speed=-1.0, plan_time=8.0, run=1)
    hook(state, 12.0, [], speed=0.0, plan_time=9.0, run=2)
    assert [p.name for p in seen] == ["original", "answer 0", "original", "original"]
