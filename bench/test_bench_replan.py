"""pytest-benchmark: a replan of the paper-like plan (`pytest bench --benchmark-only`).

Issue 21: 40 % into the paper-like plan, displaced by (0.3 m, -0.2 m, 0.05 rad) and moving, the
replan (rtplan.replanning.replan, warm-started from the plan's remainder) must plan `ok` and warm
(not through the cold fallback); its target, at most 20 % of a full plan's time (goal: 0.1 s at
CPU score 1000), is measured, not asserted (no wall-clock assertions).  The full plan is made
once, in this process, from the plan file's contents (as `rtplan replan` reads it); its planning
time and the replan's (both metrics.total_seconds, the kernels' compile excluded) and their ratio
go to extra_info.  A warm-up round is not timed; every round must plan ok and warm, with the same
trajectory (the planner is deterministic).
"""
import json
from pathlib import Path

import numpy as np
import pytest

from rtplan import runner
from rtplan.bench.replanning import OFFSET, REPLAN_AT
from rtplan.planfile import plan_data
from rtplan.replanning import replan
from rtplan.scenario import load_scenario

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
WARMUP_ROUNDS = 1
ROUNDS = 3


@pytest.fixture(scope="module")
def full_plan():
    sc = load_scenario(EXAMPLES / "paper_like.toml")
    res = runner.plan(sc)
    assert res.status == "ok", res.message
    return sc, res, plan_data(json.loads(json.dumps(runner.plan_document(res))))


def test_replan(benchmark, full_plan):
    sc, full, plan = full_plan
    at = REPLAN_AT * float(plan.t[-1])
    results = []

    def run():
        results.append(replan(sc, plan, at, offset=OFFSET))
        return results[-1]

    res = benchmark.pedantic(run, rounds=ROUNDS, iterations=1, warmup_rounds=WARMUP_ROUNDS)
    # --benchmark-disable runs the target once, without a warm-up
    assert len(results) == (1 if benchmark.disabled else WARMUP_ROUNDS + ROUNDS)
    for r in results:
        assert r.status == "ok", r.message
        assert r.warm_started is True, r.message          # the warm plan passed; no cold fallback
        assert np.array_equal(r.trajectory.X, res.trajectory.X) and np.array_equal(r.trajectory.U, res.trajectory.U)
    m = runner.metrics(res)
    benchmark.extra_info.update({
        "at_s": at, "offset": list(OFFSET), "full_plan_s": round(full.seconds, 4),
        "replan_s": m["total_seconds"], "replan_over_full": round(res.seconds / full.seconds, 4),
        "replan_evaluations": sum(p.get("evaluations", 0) for p in res.phases),
        "full_evaluations": sum(p.get("evaluations", 0) for p in full.phases),
        "replan_driving_time_s": m.get("driving_time_s"), "start_speed_mps": float(res.scenario.start_speed)})
