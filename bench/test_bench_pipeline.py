"""pytest-benchmark: the whole paper-like pipeline (`pytest bench --benchmark-only`).

Goal: at most 60 s on a 2-core x86 machine (the paper: 363.8 s in MATLAB/fmincon).  The first
(warm-up) round pays the Numba cache load and is not timed; the timed round is one full plan.
Both rounds must plan `ok` with the same trajectory (the planner is deterministic); the test
counts the rounds and checks that the timed one compiled nothing, so a benchmark without its
warm-up fails.
"""
from pathlib import Path

import numpy as np
import pytest

from rtplan import runner
from rtplan.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
WARMUP_ROUNDS = 1


@pytest.mark.parametrize("name", ["paper_like"])
def test_pipeline(benchmark, name):
    sc = load_scenario(EXAMPLES / f"{name}.toml")
    results = []

    def plan():
        results.append(runner.plan(sc))
        return results[-1]

    res = benchmark.pedantic(plan, rounds=1, iterations=1, warmup_rounds=WARMUP_ROUNDS)
    # --benchmark-disable runs the target once, without a warm-up
    assert len(results) == (1 if benchmark.disabled else WARMUP_ROUNDS + 1)
    assert res is results[-1]
    if not benchmark.disabled:
        assert res.compile_seconds == 0.0          # the warm-up paid for compiling or loading the kernels
    assert all(r.status == "ok" for r in results), [r.message for r in results]
    for r in results[:-1]:
        assert np.array_equal(r.trajectory.X, res.trajectory.X) and np.array_equal(r.trajectory.U, res.trajectory.U)
    benchmark.extra_info.update({f"phase {p['phase']} s": p["seconds"] for p in res.phases})
    benchmark.extra_info["evaluations"] = sum(p.get("evaluations", 0) for p in res.phases)
