"""The independent verifier (../shared/tools/verify_plan.py beside the checkout), run as a
separate process on a scenario and a plan: the one home of that call for the benchmarks
(harness, robustness) and the study tasks (rtplan.study.task).  Imports nothing else of rtplan.
"""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path


def default_verifier() -> Path | None:
    """../shared/tools/verify_plan.py beside the checkout, if it is there."""
    here = Path(__file__).resolve()
    for up in here.parents:
        cand = up.parent / "shared" / "tools" / "verify_plan.py"
        if cand.exists():
            return cand
    return None


def verify_independently(scenario_doc: dict, plan_doc: dict, verifier: str) -> tuple[bool, list[str]]:
    """Run the independent verifier script on a scenario and plan: (executable, first problems)."""
    with tempfile.TemporaryDirectory() as d:
        sp, pp = Path(d) / "s.json", Path(d) / "p.json"
        sp.write_text(json.dumps(scenario_doc))
        pp.write_text(json.dumps(plan_doc))
        r = subprocess.run([sys.executable, verifier, str(sp), str(pp)], capture_output=True, text=True)
        try:
            rep = json.loads(r.stdout)
        except json.JSONDecodeError:
            rep = {"executable": False, "problems": [r.stderr.strip()[-200:]]}
    return bool(rep.get("executable")), list(rep.get("problems", []))[:3]
