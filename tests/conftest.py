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


def require_tpcap():
    """Skip the calling test (visibly, with -ra) when the shared TPCAP scenes are absent."""
    if not TPCAP.is_dir() or not any(TPCAP.glob("Case*.csv")):
        pytest.skip(f"shared TPCAP scenes {TPCAP} are absent: this check needs them")
