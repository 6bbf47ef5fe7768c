"""Every shipped example plans `ok`, and the independent shared checker accepts each plan.

Each example is planned once (a module-scoped fixture); the shared-checker test skips, visibly,
when ../shared/tools/verify_plan.py is absent instead of passing without checking."""
import contextlib
import io
import json
import subprocess
import sys

import pytest

from conftest import EXAMPLES, VERIFIER, require_verifier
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
    assert main(["verify", str(scenario), str(out)]) == 0


def test_example_plan_passes_the_shared_verifier(planned):
    require_verifier()
    scenario, out, _, _, code = planned
    assert code == 0
    r = subprocess.run([sys.executable, str(VERIFIER), str(scenario), str(out)], capture_output=True, text=True)
    rep = json.loads(r.stdout)
    assert r.returncode == 0 and rep["executable"], rep["problems"]


# the manoeuvre each reversing example must show (issue 11): cusps and metres backwards at least,
# and whether it enters the goal backwards
REVERSING = {"car_parallel_park.toml": (1, 1.0, True), "three_point_turn.toml": (2, 1.0, False),
             "semi_trailer_dock.toml": (0, 15.0, True), "paper_reverse_bay.toml": (0, 10.0, True)}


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
