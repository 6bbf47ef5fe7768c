"""pytest-benchmark: the whole paper-like pipeline (`pytest bench --benchmark-only`).

Goal: at most 60 s on a 2-core x86 machine (the paper: 363.8 s in MATLAB/fmincon).  The first
(warm-up) round pays the Numba cache load; the timed round is one full plan.
"""
from pathlib import Path

import pytest

from rtplan import runner
from rtplan.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.mark.parametrize("name", ["paper_like"])
def test_pipeline(benchmark, name):
    sc = load_scenario(EXAMPLES / f"{name}.toml")
    res = benchmark.pedantic(runner.plan, args=(sc,), rounds=1, iterations=1, warmup_rounds=0)
    assert res.status == "ok"
    benchmark.extra_info.update({f"phase {p['phase']} s": p["seconds"] for p in res.phases})
    benchmark.extra_info["evaluations"] = sum(p.get("evaluations", 0) for p in res.phases)
