"""Every shipped example plans `ok`, and the independent shared checker accepts each plan and
measures the same motion as the dense check.

Each example is planned once (a module-scoped fixture); the shared-checker test skips, visibly,
when ../shared/tools/verify_plan.py is absent instead of passing without checking."""
import contextlib
import io
import json

import pytest

from conftest import EXAMPLES, shared_verdict
from rtplan.cli import main

CASES = sorted(p.name for p in EXAMPLES.glob("*.toml"))


@pytest.fixture(scope="module", params=CASES)
def planned(request, tmp_path_factory):
    """(scenario path, plan path, plot path, stderr, exit code) of `rtplan plan` on one example."""
    tmp = tmp_path_factory.mktemp(request.param.removesuffix(".toml"))
    scenario, out, png = EXAMPLES / request.param, tmp / "plan.json", tmp / "plan.png"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["plan", str(scenario), "-o", str(out), "--plot", str(png)])
    return scenario, out, png, err.getvalue(), code


def test_example_plans_ok(planned):
    scenario, out, png, err, code = planned
    assert code == 0 and "status ok" in err, err
    for phase in range(1, 7):
        assert f"phase {phase} (" in err                  # one progress line per phase
    doc = json.loads(out.read_text())
    assert doc["status"] == "ok" and doc["verification"]["passed"]
    m = doc["metrics"]
    for key in ("cost", "driving_time_s", "points", "distance_m", "cumulative_steer_change_rad",
                "min_clearance_m", "max_articulation_rad"):
        assert m[key] is not None
    assert png.stat().st_size > 10_000


def test_the_shared_verifier_accepts_the_plan_and_measures_what_the_dense_check_does(planned, tmp_path, capsys):
    """The shared checker (its own integrator, DOP853, and its own geometry) accepts the plan file,
    and `rtplan verify` on the same files (the dense check from the plan file alone) gives the same
    verdict and the same steering, articulation, clearance and final pose: the two re-simulate the
    same controls independently.  They agree to 1e-6 on every example but in the articulation and
    clearance of paper_reverse_bay (1.1e-3 rad, 5e-5 m): the shared checker's dense output spans
    up to 50 ms steps across the controls' kinks at the nodes (with 2 ms steps it agrees to 4e-6
    rad), hence 2e-3 rad and 1e-4 m."""
    scenario, out, _, _, code = planned
    assert code == 0
    rep = shared_verdict(scenario, out, tmp_path)
    assert rep["executable"], rep["problems"]
    capsys.readouterr()
    assert main(["verify", str(scenario), str(out)]) == 0
    ours = json.loads(capsys.readouterr().out)
    assert ours["passed"] and ours["problems"] == []
    for key, tol in (("max_steer", 2e-3), ("max_articulation", 2e-3), ("min_clearance_m", 1e-4),
                     ("final_heading_error", 2e-3)):
        assert ours[key] == pytest.approx(rep[key], abs=tol), key
    for key in ("x", "y", "heading"):
        assert ours["final_pose"][key] == pytest.approx(rep["final_pose"][key], abs=1e-4), key
    assert ours["samples"] >= rep["driving_time"] / 0.01        # no coarser than the shared 10 ms
    assert 0.0 <= ours["swept_margin_m"] < 1e-3                   # the swept hulls' growth stays sub-millimetre


# the manoeuvre each reversing example must show (issue 11): cusps and metres backwards at least,
# and whether it enters the goal backwards
REVERSING = {"car_parallel_park.toml": (1, 1.0, True), "three_point_turn.toml": (2, 1.0, False),
             "semi_trailer_dock.toml": (0, 15.0, True), "paper_reverse_bay.toml": (0, 10.0, True),
             "semi_trailer_alley_dock.toml": (1, 15.0, True), "three_trailers_reverse.toml": (0, 20.0, True)}


def test_reversing_examples_show_their_manoeuvre(planned):
    scenario, out, _, _, code = planned
    doc = json.loads(out.read_text())
    m = doc["metrics"]
    assert m["cusps"] is not None and m["reverse_distance_m"] is not None
    if scenario.name not in REVERSING:
        assert m["cusps"] == 0 and m["reverse_distance_m"] == 0.0      # the forward examples stay forward
        return
    cusps, backwards, enters_backwards = REVERSING[scenario.name]
    assert code == 0 and m["cusps"] >= cusps and m["reverse_distance_m"] >= backwards, m
    moving = [v for v in doc["trajectory"]["speed"] if abs(v) > 1e-6]
    assert (moving[-1] < 0) == enters_backwards
