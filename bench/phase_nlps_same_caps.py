"""Each phase NLP of the paper-like case, from the stored warm starts (bench/data/paper_like_warm.npz),
on both SOLNP backends with the same iteration caps, so both converge and the times compare the same
work: seconds (CPU, best of three), evaluations, iterations, message, objective and violation.

    python bench/phase_nlps_same_caps.py [MAJOR MINOR]      (default 30 10)
"""
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from rtplan import phases as P
from rtplan.path import shortest_path
from rtplan.scenario import load_scenario

HERE = Path(__file__).resolve().parent
REPEATS = 3                 # best of: this machine's timings vary by +-25 % from run to run


def main(major: int = 30, minor: int = 10) -> None:
    sc = load_scenario(HERE.parent / "examples" / "paper_like.toml")
    z = np.load(HERE / "data" / "paper_like_warm.npz")
    warm = {n: P.Trajectory(z[f"X_{n}"], z[f"U_{n}"], float(z[f"T_{n}"])) for n in (2, 3, 4, 5)}
    for backend in ("solnp", "pysolnp"):
        st = sc.settings.with_backend(backend)
        st = replace(st, solver=replace(st.solver, max_major_iter=major, max_minor_iter=minor))
        ctx = P.make_context(sc, st, shortest_path(sc, st.kg, st.path_margin), None)
        runs = {2: lambda: P.phase2_total_time(ctx), 3: lambda: P.phase3_velocity(ctx, warm[2]),
                4: lambda: P.phase4_truck(ctx, warm[3]), 5: lambda: P.phase5_vehicle(ctx, warm[4]),
                6: lambda: P.phase6_refine(ctx, warm[5], 40, 0.25)}
        runs[2]()                                  # compile / load the kernels
        for k, fn in runs.items():
            best = float("inf")
            for _ in range(REPEATS):
                t = time.process_time()
                _, sol = fn()
                best = min(best, time.process_time() - t)
            print(f"{backend:8s} phase {k}: {best:6.3f} s  evals {sol.nfev:6d}  its {sol.nit:4d}  {sol.message[:28]:28s}"
                  f"  objective {sol.fun:.4f}  violation {max(sol.eq_residual, sol.ineq_violation):.1e}", flush=True)


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
