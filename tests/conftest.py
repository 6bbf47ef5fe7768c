import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
REPO = HERE.parent
EXAMPLES = REPO / "examples"
# the independent checker lives in the shared folder beside the checkout (CI copies it there too)
VERIFIER = REPO.parent / "shared" / "tools" / "verify_plan.py"


@pytest.fixture(scope="session")
def paper_like():
    from rtplan.scenario import load_scenario
    return load_scenario(EXAMPLES / "paper_like.toml")


def require_verifier():
    """Skip the calling test (visibly, with -ra) when the shared independent checker is absent."""
    if not VERIFIER.exists():
        pytest.skip(f"shared verifier {VERIFIER} is absent: this check needs it")
