import json
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
REPO = HERE.parent
EXAMPLES = REPO / "examples"
# the independent checker lives in the shared folder beside the checkout (CI copies it there too)
VERIFIER = REPO.parent / "shared" / "tools" / "verify_plan.py"
# public TPCAP parking scenes (CaseN.csv), in the same shared folder
TPCAP = REPO.parent / "shared" / "data" / "tpcap"


@pytest.fixture(scope="session")
def paper_like():
    from rtplan.scenario import load_scenario
    return load_scenario(EXAMPLES / "paper_like.toml")


def require_verifier():
    """Skip the calling test (visibly, with -ra) when the shared independent checker is absent."""
    if not VERIFIER.exists():
        pytest.skip(f"shared verifier {VERIFIER} is absent: this check needs it")


@pytest.fixture
def verifier() -> Path:
    """The shared independent checker's path; the test skips, with the reason, when it is absent."""
    require_verifier()
    return VERIFIER


def shared_verdict(scenario, plan, tmp_path: Path, dt: float | None = None) -> dict:
    """The shared verifier's JSON report on a scenario and a plan, each a file path or a document
    (written to tmp_path).  Skips, with the reason, when the verifier is absent."""
    require_verifier()
    paths = []
    for name, x in (("scenario.json", scenario), ("plan.json", plan)):
        if isinstance(x, dict):
            p = tmp_path / name
            p.write_text(json.dumps(x))
            x = p
        paths.append(str(x))
    r = subprocess.run([sys.executable, str(VERIFIER), *paths] + (["--dt", str(dt)] if dt else []),
                       capture_output=True, text=True)
    assert r.returncode in (0, 1), r.stderr          # 2: the verifier could not read its input
    rep = json.loads(r.stdout)
    assert rep["executable"] == (r.returncode == 0)
    return rep


def require_tpcap():
    """Skip the calling test (visibly, with -ra) when the shared TPCAP scenes are absent."""
    if not TPCAP.is_dir() or not any(TPCAP.glob("Case*.csv")):
        pytest.skip(f"shared TPCAP scenes {TPCAP} are absent: this check needs them")
