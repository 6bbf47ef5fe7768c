"""pytest-benchmark: each phase's NLP from a stored warm start (`pytest bench --benchmark-only`),
on both SOLNP backends side by side (rtplan's own "solnp" and the reference "pysolnp"), with
evaluations, iterations, objective and violation in extra_info.

The warm starts (the trajectories that enter Phases 3-6 on the paper-like case) are stored in
bench/data/paper_like_warm.npz; delete the file to regenerate it after a planner change.
"""
from pathlib import Path

import numpy as np
import pytest

from rtplan import phases as P
from rtplan.path import shortest_path
from rtplan.scenario import load_scenario

HERE = Path(__file__).resolve().parent
STORE = HERE / "data" / "paper_like_warm.npz"


@pytest.fixture(scope="module", params=["solnp", "pysolnp"])
def ctx(request):
    sc = load_scenario(HERE.parent / "examples" / "paper_like.toml")
    st = sc.settings.with_backend(request.param)
    return P.make_context(sc, st, shortest_path(sc, st.kg, st.path_margin), None)


@pytest.fixture(scope="module")
def warm(ctx):
    if not STORE.exists():
        t2, _ = P.phase2_total_time(ctx)
        t3, _ = P.phase3_velocity(ctx, t2)
        t4, _ = P.phase4_truck(ctx, t3)
        t5, _ = P.phase5_vehicle(ctx, t4)
        STORE.parent.mkdir(exist_ok=True)
        np.savez(STORE, **{f"{k}_{n}": getattr(t, k) for n, t in zip((2, 3, 4, 5), (t2, t3, t4, t5)) for k in ("X", "U")},
                 **{f"T_{n}": t.T for n, t in zip((2, 3, 4, 5), (t2, t3, t4, t5))})
    z = np.load(STORE)
    return {n: P.Trajectory(z[f"X_{n}"], z[f"U_{n}"], float(z[f"T_{n}"])) for n in (2, 3, 4, 5)}


def _bench(benchmark, fn, *args):
    traj, sol = benchmark.pedantic(fn, args=args, rounds=3, iterations=1, warmup_rounds=1)
    benchmark.group = fn.__name__
    benchmark.extra_info.update(backend=args[0].settings.solver.backend, evaluations=sol.nfev, iterations=sol.nit,
                                converged=sol.success, objective=sol.fun, nodes=len(traj.X),
                                violation=max(sol.eq_residual, sol.ineq_violation))
    return traj


def test_phase1_path(benchmark, ctx):
    if ctx.settings.solver.backend != "solnp":
        pytest.skip("Phase 1 uses no solver")
    benchmark(shortest_path, ctx.scenario, 5.0, 0.3)


def test_phase2(benchmark, ctx):
    _bench(benchmark, P.phase2_total_time, ctx)


def test_phase3(benchmark, ctx, warm):
    _bench(benchmark, P.phase3_velocity, ctx, warm[2])


def test_phase4(benchmark, ctx, warm):
    _bench(benchmark, P.phase4_truck, ctx, warm[3])


def test_phase5(benchmark, ctx, warm):
    _bench(benchmark, P.phase5_vehicle, ctx, warm[4])


def test_phase6(benchmark, ctx, warm):
    _bench(benchmark, P.phase6_refine, ctx, warm[5], 40, 0.25)
