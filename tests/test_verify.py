"""Dense verification agrees with the shared independent checker and rejects what it should."""
import json
import subprocess
import sys

import numpy as np
import pytest
import shapely

from conftest import VERIFIER, require_verifier
from rtplan import kernels as K
from rtplan.scenario import parse_scenario
from rtplan.verify import dense_check

SIMPLE = {
    "schema": "rtplan.scenario/1", "name": "straight drive",
    "vehicle": {"steer_time_constant": 0.5, "max_steer": 1.0, "max_speed": 3.0, "max_articulation": 1.0,
                "truck": {"wheelbase": 2.0, "hitch_offset": 0.3, "front_overhang": 0.6, "rear_overhang": 0.5, "width": 1.6},
                "trailers": [{"length": 2.6, "hitch_offset": 0.0, "front_overhang": 1.8, "rear_overhang": 0.5, "width": 1.6}]},
    "start": {"x": 5.0, "y": 5.0, "heading": 0.0, "articulation": [0.0]},
    "goal": {"x": 21.0, "y": 5.0, "heading": 0.0, "length": 10.0, "width": 3.0},
    "workspace": {"x": [0.0, 30.0], "y": [0.0, 10.0]},
    "obstacles": [{"vertices": [[10.0, 7.5], [14.0, 7.5], [14.0, 10.0], [10.0, 10.0]]},
                  # a pentagon: obstacles need not share a vertex count
                  {"vertices": [[26.0, 8.0], [28.0, 7.5], [29.5, 8.5], [28.5, 10.0], [26.5, 9.8]]}],
}


def straight_plan(sc, dist=16.0, T=20.0, n=21):
    """Speed ramp 0 -> v -> 0 (triangle) covering `dist`; nodes simulated exactly."""
    t = np.linspace(0, T, n)
    u1 = np.interp(t, [0, T / 2, T], [0, 2 * dist / T, 0])
    u2 = np.zeros(n)
    X = np.tile(sc.start, (n, 1)).astype(float)
    X[:, 0] = sc.start[0] + np.concatenate([[0], np.cumsum(0.5 * (u1[1:] + u1[:-1]) * np.diff(t))])
    return t, X, u1, u2


def _plan_doc(sc, t, X, u1, u2):
    return {"schema": "rtplan.plan/1", "status": "ok", "trajectory": {
        "t": t.tolist(), "x": X[:, 0].tolist(), "y": X[:, 1].tolist(), "heading": X[:, 3].tolist(),
        "steer": X[:, 2].tolist(), "articulation": [X[:, 4 + i].tolist() for i in range(sc.vehicle.n_trailers)],
        "speed": u1.tolist(), "steer_command": u2.tolist()}}


def _shared(tmp_path, doc_s, doc_p):
    s, p = tmp_path / "s.json", tmp_path / "p.json"
    s.write_text(json.dumps(doc_s))
    p.write_text(json.dumps(doc_p))
    r = subprocess.run([sys.executable, str(VERIFIER), str(s), str(p)], capture_output=True, text=True)
    return json.loads(r.stdout)


def test_straight_drive_passes():
    sc = parse_scenario(SIMPLE)
    v = dense_check(sc, *straight_plan(sc))
    assert v.passed, v.problems
    assert v.figures["max_node_drift_m"] < 1e-6
    assert v.figures["min_clearance_m"] == pytest.approx(7.5 - 5.8, abs=1e-6)   # truck side 0.8 m below y=6


DEFECTS = [
    ("obstacle", "hits obstacle 0"), ("drift", "leaves the planned nodes"), ("end_speed", "not zero"),
    ("goal", "not inside the goal area"), ("speed", "exceeds 3.0"), ("workspace", "leaves the workspace"),
]


def _defective(defect):
    """(scenario document, parsed scenario, t, X, u1, u2) of the straight drive with one defect."""
    d = json.loads(json.dumps(SIMPLE))
    sc = parse_scenario(d)
    t, X, u1, u2 = straight_plan(sc)
    if defect == "obstacle":
        d["obstacles"][0]["vertices"] = [[12.0, 5.5], [14.0, 5.5], [14.0, 10.0], [12.0, 10.0]]
    elif defect == "drift":
        X[:, 0] += np.linspace(0, 0.5, len(t))
    elif defect == "end_speed":
        u1[-1] = 0.1
    elif defect == "goal":
        t, X, u1, u2 = straight_plan(sc, dist=8.0)
    elif defect == "speed":
        t, X, u1, u2 = straight_plan(sc, dist=16.0, T=10.0)
    elif defect == "workspace":
        d["workspace"]["x"] = [4.0, 30.0]
    return d, parse_scenario(d), t, X, u1, u2


@pytest.mark.parametrize("defect,needle", DEFECTS)
def test_rejections(defect, needle):
    _, sc, t, X, u1, u2 = _defective(defect)
    v = dense_check(sc, t, X, u1, u2)
    assert not v.passed and any(needle in p for p in v.problems), v.problems


@pytest.mark.parametrize("defect", [d for d, _ in DEFECTS])
def test_shared_verifier_rejects_the_same_defects(tmp_path, defect):
    require_verifier()
    d, sc, t, X, u1, u2 = _defective(defect)
    assert not _shared(tmp_path, d, _plan_doc(sc, t, X, u1, u2))["executable"]


def test_agrees_with_shared_verifier_on_a_turn(tmp_path):
    """A gentle S-turn in an empty yard: both checkers pass it and report the same articulation."""
    d = json.loads(json.dumps(SIMPLE))
    d["obstacles"] = []
    d["workspace"] = {"x": [0.0, 40.0], "y": [-10.0, 20.0]}
    d["goal"] = {"x": 21.0, "y": 10.0, "heading": 0.0, "length": 30.0, "width": 20.0}
    sc = parse_scenario(d)
    n, T = 31, 20.0
    t = np.linspace(0, T, n)
    u1 = np.interp(t, [0, 4, 16, 20], [0, 1.2, 1.2, 0])
    u2 = 0.3 * np.sin(2 * np.pi * t / T)
    X = K.simulate(sc.start.copy(), np.column_stack([u1, u2]), T / (n - 1), 8, 2.0, 0.5, sc.vehicle.a, sc.vehicle.d)
    v = dense_check(sc, t, X, u1, u2)
    assert v.passed, v.problems
    require_verifier()
    rep = _shared(tmp_path, d, _plan_doc(sc, t, X, u1, u2))
    assert rep["executable"], rep["problems"]
    assert rep["max_articulation"] == pytest.approx(v.figures["max_articulation"], abs=1e-6)
    assert rep["max_node_drift_m"] == pytest.approx(v.figures["max_node_drift_m"], abs=1e-6)


@pytest.mark.parametrize("defect", ["obstacle", "workspace", "clean"])
def test_chunked_polygon_tests_give_the_same_verdict(monkeypatch, defect):
    """The dense check batches its polygon tests; batches of 7 samples and one batch agree."""
    from rtplan import verify
    d = json.loads(json.dumps(SIMPLE))
    if defect == "obstacle":
        d["obstacles"][0]["vertices"] = [[12.0, 5.5], [14.0, 5.5], [14.0, 10.0], [12.0, 10.0]]
    elif defect == "workspace":
        d["workspace"]["x"] = [4.0, 30.0]
    sc = parse_scenario(d)
    plan = straight_plan(sc)
    whole = dense_check(sc, *plan)
    monkeypatch.setattr(verify, "CHUNK", 7)
    chunked = dense_check(sc, *plan)
    assert chunked.problems == whole.problems and chunked.passed == whole.passed
    assert chunked.figures == whole.figures
    assert (defect == "clean") == whole.passed


def test_should_stop_ends_the_dense_check():
    from rtplan.stopping import Stopped
    sc = parse_scenario(SIMPLE)
    calls = []

    def stop_after(n):
        def f():
            calls.append(1)
            return "time budget of 1 s exhausted" if len(calls) > n else None
        return f
    for n in (0, 1):          # before the re-simulation, and before the first chunk of polygon tests
        calls.clear()
        with pytest.raises(Stopped, match="^time budget of 1 s exhausted in the dense check$"):
            dense_check(sc, *straight_plan(sc), should_stop=stop_after(n))


def _semi(coupling):
    """SIMPLE's straight drive with a tractor and a fifth-wheel semi-trailer of real size, whose
    footprints overlap by 2.6 m x 2.5 m (kingpin 0.3 m ahead of R0, trailer front 1.5 m ahead of it)."""
    d = json.loads(json.dumps(SIMPLE))
    d["vehicle"]["truck"] = {"wheelbase": 3.8, "hitch_offset": -0.3, "front_overhang": 0.9, "rear_overhang": 0.8,
                             "width": 2.5}
    d["vehicle"]["trailers"] = [{"length": 7.7, "front_overhang": 9.2, "rear_overhang": 4.4, "width": 2.55,
                                 "coupling": coupling}]
    d["start"]["x"] = 13.0
    d["workspace"] = {"x": [0.0, 60.0], "y": [0.0, 10.0]}
    d["goal"] = {"x": 26.0, "y": 5.0, "heading": 0.0, "length": 20.0, "width": 4.0}
    d["obstacles"] = [{"vertices": [[20.0, 8.0], [24.0, 8.0], [24.0, 10.0], [20.0, 10.0]]}]
    return d


@pytest.mark.parametrize("coupling", ["fifth_wheel", "drawbar"])
def test_a_fifth_wheel_pair_may_overlap_in_the_dense_check(tmp_path, coupling):
    d = _semi(coupling)
    sc = parse_scenario(d)
    plan = straight_plan(sc, dist=16.0)
    v = dense_check(sc, *plan)
    overlap = [p for p in v.problems if "bodies 0 and 1 overlap" in p]
    if coupling == "fifth_wheel":
        assert v.passed, v.problems
    else:
        assert not v.passed and v.problems == overlap and overlap[0].startswith("t=0.00s")
    require_verifier()
    rep = _shared(tmp_path, d, _plan_doc(sc, *plan))
    assert rep["executable"] == v.passed, rep["problems"]


def test_min_clearance_is_the_brute_force_shapely_minimum(paper_like):
    """The dense check's clearance figure (the kernels find the nearest pair, shapely measures it)
    equals shapely's distance minimised over every body, obstacle and sample."""
    import shapely
    from rtplan.verify import _min_clearance, body_polygons
    rng = np.random.default_rng(5)
    sc = paper_like
    states = np.tile(sc.start, (300, 1))
    states[:, 0] = rng.uniform(2, 48, 300)
    states[:, 1] = rng.uniform(2, 38, 300)
    states[:, 3] = rng.uniform(-np.pi, np.pi, 300)
    states[:, 4:] = rng.uniform(-0.8, 0.8, (300, sc.vehicle.n_trailers))
    polys = body_polygons(sc, states).ravel()
    obst = np.array([shapely.Polygon(o) for o in sc.obstacles], dtype=object)
    brute = float(shapely.distance(polys[:, None], obst[None, :]).min())
    assert _min_clearance(sc, states) == pytest.approx(brute, abs=1e-9)
    apart = states[[int(np.argmax(shapely.distance(polys.reshape(300, -1)[:, :1], obst[None, :]).min(axis=1)))]]
    far = float(shapely.distance(body_polygons(sc, apart).ravel()[:, None], obst[None, :]).min())
    assert _min_clearance(sc, apart) == pytest.approx(far, abs=1e-9)


# ---------------------------------------------------------------------------------------------
# the motion between samples: a corner that clips a thin obstacle between two 10 ms samples

def _turning_car(tip_depth):
    """A car turning at a constant steer (a rigid rotation about a fixed centre, whatever the
    speed), and a thin spike pointing at that centre whose tip reaches `tip_depth` inside the
    circle of the car's outer front corner, at the angle the corner passes halfway between the
    samples at t = 4.00 s and 4.01 s (the speed's peak, 2 m/s: the corner moves 2.7 cm per sample).
    Returns (scenario document, t, X, u1, u2, corner(t), centre, spike polygon)."""
    d0, f, w, rear, steer = 2.0, 2.6, 1.6, 0.5, float(np.arctan(0.5))
    rho = d0 / np.tan(steer)                         # R0's radius: 4 m
    x0, y0 = 10.0, 5.0
    centre = np.array([x0, y0 + rho])
    T, dist = 8.0, 8.0                               # triangle speed ramp: peak 2 dist / T at T / 2
    acc = (2 * dist / T) / (T / 2)

    def arc(tt):                                     # R0's arc length at time tt (exact)
        tt = np.asarray(tt, float)
        return np.where(tt <= T / 2, 0.5 * acc * tt ** 2, dist - 0.5 * acc * (T - tt) ** 2)

    def bodies(tt):                                  # the car's rectangle at times tt, from the circle
        th = arc(tt) / rho
        R0 = centre + rho * np.column_stack([np.sin(th), -np.cos(th)])
        e = np.column_stack([np.cos(th), np.sin(th)])
        n = np.column_stack([-e[:, 1], e[:, 0]])
        return np.stack([R0 - rear * e - w / 2 * n, R0 + f * e - w / 2 * n, R0 + f * e + w / 2 * n,
                         R0 - rear * e + w / 2 * n], axis=1)

    corner_mid = bodies([4.005])[0, 1]               # outer front corner (front right: a left turn)
    rc = float(np.hypot(*(corner_mid - centre)))
    u = (corner_mid - centre) / rc
    side = np.array([-u[1], u[0]])
    spike = [centre + (rc - tip_depth) * u, centre + (rc + 0.3) * u - 0.002 * side,
             centre + (rc + 0.3) * u + 0.002 * side]
    doc = json.loads(json.dumps(SIMPLE))
    doc["vehicle"] = {"steer_time_constant": 0.5, "max_steer": 1.0, "max_speed": 3.0,
                      "truck": {"wheelbase": d0, "hitch_offset": 0.0, "front_overhang": f - d0, "rear_overhang": rear,
                                "width": w}}
    doc["start"] = {"x": x0, "y": y0, "heading": 0.0, "steer": steer, "articulation": []}
    doc["workspace"] = {"x": [-10.0, 30.0], "y": [-10.0, 30.0]}
    doc["goal"] = {"x": 10.0, "y": 9.0, "heading": 0.0, "length": 16.0, "width": 16.0, "heading_tolerance": np.pi}
    doc["obstacles"] = [{"vertices": [p.tolist() for p in spike]}]
    n = 41
    t = np.linspace(0.0, T, n)
    u1 = np.interp(t, [0, T / 2, T], [0, 2 * dist / T, 0])
    th = arc(t) / rho
    X = np.column_stack([centre[0] + rho * np.sin(th), centre[1] - rho * np.cos(th), np.full(n, steer), th])
    return doc, t, X, u1, np.full(n, steer), bodies, shapely.Polygon(spike)


@pytest.mark.parametrize("tip_depth,clipped", [(5e-4, True), (-5e-4, False)])
def test_a_corner_clipping_a_thin_obstacle_between_samples_is_rejected(tip_depth, clipped):
    """The spike's tip lies 0.5 mm inside (or outside) the outer corner's circle.  shapely on the
    car's exact positions decides: at the 10 ms samples the car never touches the spike, and the
    car's positions swept between the samples at t = 4.00 s and 4.01 s (200 of them) do exactly when
    the tip is inside.  The dense check must agree with the swept geometry."""
    doc, t, X, u1, u2, bodies, spike = _turning_car(tip_depth)
    sc = parse_scenario(doc)
    ts = np.arange(0.0, t[-1] + 1e-12, 0.01)
    assert not shapely.intersects(shapely.polygons(bodies(ts)), spike).any()      # never at a sample
    swept = shapely.union_all(shapely.polygons(bodies(np.linspace(4.0, 4.01, 201))))
    assert swept.intersects(spike) == clipped
    v = dense_check(sc, t, X, u1, u2)
    if clipped:
        assert not v.passed
        assert v.problems == ["t=4.00s body 0 hits obstacle 0 between samples (t=4.000-4.010s)"], v.problems
    else:
        assert v.passed, v.problems
        assert 0.0 < v.figures["swept_margin_m"] < 5e-5


def test_the_swept_margin_bounds_how_far_the_corners_stray_from_their_chords():
    """On the turning car (exact positions from its circle), every corner's distance from the
    straight interpolation of its two sampled positions, at 50 times inside every 10 ms interval, is
    within that interval's margin (`swept_margins` from the samples alone), and the margin is no
    more than 3 times that distance where the car moves (the bound is not vacuous)."""
    from rtplan.verify import swept_margins
    _, t, *_, bodies, _ = _turning_car(5e-4)
    ts = np.arange(0.0, t[-1] + 1e-12, 0.01)
    eps = swept_margins(ts, bodies(ts)[:, None])[:, 0]
    s = np.linspace(0.0, 1.0, 51)[1:-1]
    a, b = bodies(ts[:-1]), bodies(ts[1:])
    worst = np.zeros(len(ts) - 1)
    for f in s:
        true = bodies(ts[:-1] + f * np.diff(ts))
        worst = np.maximum(worst, np.hypot(*(true - ((1 - f) * a + f * b)).transpose(2, 0, 1)).max(axis=1))
    assert np.all(worst <= eps), np.max(worst - eps)
    moving = worst > 1e-7
    assert moving.sum() > 700 and np.all(eps[moving] <= 3 * worst[moving]), np.max(eps[moving] / worst[moving])
