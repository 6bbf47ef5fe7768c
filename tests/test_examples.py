"""Every shipped example plans `ok`, and the independent shared checker accepts each plan."""
import json
import subprocess
import sys

import pytest

from conftest import EXAMPLES, VERIFIER
from rtplan.cli import main

CASES = sorted(p.name for p in EXAMPLES.glob("*.toml"))


@pytest.mark.parametrize("name", CASES)
def test_example_plans_ok_and_verifies(tmp_path, capsys, name):
    scenario = EXAMPLES / name
    out = tmp_path / "plan.json"
    assert main(["plan", str(scenario), "-o", str(out), "--plot", str(tmp_path / "plan.png")]) == 0
    err = capsys.readouterr().err
    assert "status ok" in err
    for phase in range(1, 7):
        assert f"phase {phase} (" in err                  # one progress line per phase
    doc = json.loads(out.read_text())
    assert doc["status"] == "ok" and doc["verification"]["passed"]
    m = doc["metrics"]
    for key in ("cost", "driving_time_s", "points", "distance_m", "cumulative_steer_change_rad",
                "min_clearance_m", "max_articulation_rad"):
        assert m[key] is not None
    assert (tmp_path / "plan.png").stat().st_size > 10_000
    assert main(["verify", str(scenario), str(out)]) == 0
    if not VERIFIER.exists():
        pytest.skip(f"the independent verifier {VERIFIER} is absent: only rtplan's own dense check ran")
    r = subprocess.run([sys.executable, str(VERIFIER), str(scenario), str(out)], capture_output=True, text=True)
    rep = json.loads(r.stdout)
    assert r.returncode == 0 and rep["executable"], rep["problems"]
