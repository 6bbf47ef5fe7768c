"""pytest-benchmark: every kernel against its NumPy twin (`pytest bench --benchmark-only`).

Each pair is benchmarked under the group of its kernel; the Numba/NumPy speed-up is printed at
the end of the session (and kept in extra_info) so the README's kernel table can quote it.
"""
import numpy as np
import pytest

import reference as ref
from rtplan import kernels as K
from rtplan.scenario import pack_obstacles

rng = np.random.default_rng(0)
A, D = np.array([0.3, 0.0, 0.0]), np.array([2.6, 2.6])
BACK, FRONT, WIDTH = np.full(3, -0.5), np.array([2.6, 1.8, 1.6]), np.full(3, 1.6)
S = np.array([20.0, 15.0, 0.2, 0.4, 0.3, -0.2])
X = rng.normal(size=(26, 6)) * [5, 5, 0.3, 1, 0.3, 0.3]
U = np.column_stack([rng.uniform(0, 2, 26), rng.uniform(-0.5, 0.5, 26)])
OBST = [np.array([[14.0, -1.0], [18.0, -1.0], [18.0, 12.0], [14.0, 12.0]]),
        np.array([[24.0, 6.0], [30.0, 6.0], [30.0, 20.0], [24.0, 20.0]]),
        np.array([[4.0, 24.0], [9.0, 22.0], [11.0, 27.0], [6.0, 29.0]])]
O = pack_obstacles(OBST)
R1 = ref.footprints(S, A, D, BACK, FRONT, WIDTH)[0]

CASES = {
    "rhs": (lambda: K.rhs(S, 1.0, 0.2, 2.0, 0.5, A, D), lambda: ref.rhs(S, 1.0, 0.2, 2.0, 0.5, A, D)),
    "defects (26 nodes, 4 sub-steps)": (
        lambda: K.defects(X, U, 1.0, 4, 2.0, 0.5, A, D, np.empty((25, 6)), np.empty((25, 4, 6))),
        lambda: ref.rk4_defects(X, U, 1.0, 4, 2.0, 0.5, A, D)),
    "footprints": (lambda: K.footprints(S, A, D, BACK, FRONT, WIDTH), lambda: ref.footprints(S, A, D, BACK, FRONT, WIDTH)),
    "signed distance": (lambda: K.signed_distance(R1, 4, OBST[1], 4), lambda: ref.signed_distance(R1, OBST[1])),
    "collision cost (1 state, 3 bodies, 3 obstacles)": (
        lambda: K.collision_cost(S[None], A, D, BACK, FRONT, WIDTH, O.V, O.offs, O.edges, O.centres, O.radii, O.frames, 0.15, 0.001, 10.0,
                                 100.0, 1.0, 0.1, np.zeros((3, 3), bool), np.empty(1)),
        lambda: ref.collision_cost(S, A, D, BACK, FRONT, WIDTH, OBST, 0.15, 0.001, 10.0, 100.0, 1.0, 0.1)),
}
RESULTS: dict = {}


@pytest.mark.parametrize("impl", ["numba", "numpy"])
@pytest.mark.parametrize("name", list(CASES))
def test_kernel(benchmark, name, impl):
    fast, slow = CASES[name]
    fn = fast if impl == "numba" else slow
    fn()                                   # compile / warm
    benchmark.group = name
    benchmark(fn)
    if benchmark.stats is None:            # --benchmark-disable: the call ran once, nothing was timed
        return
    RESULTS.setdefault(name, {})[impl] = benchmark.stats.stats.min
    if len(RESULTS[name]) == 2:
        r = RESULTS[name]
        benchmark.extra_info["speedup_numba_over_numpy"] = r["numpy"] / r["numba"]


def teardown_module():
    if RESULTS:
        print("\nkernel speed-ups (min time, NumPy twin / Numba kernel):")
        for name, r in RESULTS.items():
            if len(r) == 2:
                print(f"  {name:48s} numba {r['numba'] * 1e6:9.2f} us   numpy {r['numpy'] * 1e6:9.2f} us   "
                      f"x{r['numpy'] / r['numba']:.0f}")


# A Jacobian probe's collision cost three ways, on 25 intervals x 4 sub-steps of a two-trailer
# train among the three obstacles: the exact kernel, the exact kernel with the base point's
# nearest features as hints (a line-search point), and the first-order expansion about the base
# point (a finite-difference probe).  The same states for all three, so the times compare.
_S4 = np.empty((25, 4, 6))
K.defects(X, U, 1.0, 4, 2.0, 0.5, A, D, np.empty((25, 6)), _S4)
_KS = np.arange(25)
_GRAD, _QOBS, _NEAR, _FEAT = (np.empty((25, 4, 6)), np.empty((25, 4)), np.empty((25, 4), bool),
                              np.empty((25, 4, 3, 3), np.int64))
K.collision_linearisation(_S4, A, D, BACK, FRONT, WIDTH, O.V, O.offs, O.edges, O.centres, O.radii, O.frames, 0.15,
                          0.001, 10.0, 100.0, 0.1, np.zeros((3, 3), bool), _GRAD, _QOBS, _NEAR, _FEAT)
_NOHINT = np.zeros((0, 4, 3, 3), np.int64)
PROBE_CASES = {
    "exact": lambda q: K.interval_collision_cost(_S4, _KS, A, D, BACK, FRONT, WIDTH, O.V, O.offs, O.edges, O.centres,
                                                 O.radii, O.frames, 0.15, 0.001, 10.0, 100.0, 1.0, 0.1, np.zeros((3, 3), bool),
                                                 q, _NOHINT),
    "hinted": lambda q: K.interval_collision_cost(_S4, _KS, A, D, BACK, FRONT, WIDTH, O.V, O.offs, O.edges, O.centres,
                                                  O.radii, O.frames, 0.15, 0.001, 10.0, 100.0, 1.0, 0.1, np.zeros((3, 3), bool),
                                                  q, _FEAT),
    "linearised probe": lambda q: K.collision_probe(_S4, _KS, A, D, BACK, FRONT, WIDTH, 100.0, 1.0, 0.1,
                                                    np.zeros((3, 3), bool), _S4, _GRAD, _QOBS, _NEAR, q),
}


@pytest.mark.parametrize("way", list(PROBE_CASES))
def test_collision_of_a_probe(benchmark, way):
    q = np.zeros(25)
    fn = lambda: PROBE_CASES[way](q)
    fn()
    benchmark.group = "collision cost of 100 sub-step states (25 intervals)"
    benchmark(fn)
    exact = np.zeros(25)
    PROBE_CASES["exact"](exact)
    np.testing.assert_allclose(q, exact, rtol=1e-12, atol=1e-12)      # at the base point all three agree
