"""Re-shooting a reversing plan closed-loop: controls whose open-loop re-simulation is the plan.

Reversing, a vehicle's trailers are open-loop unstable: an error in an articulation grows along
the reverse.  Phase 6's plan is a motion of its RK4 transcription (`kernels.rk4`, a few
sub-steps per interval), which differs from the exact model by 1e-4 to 1e-2 per interval on a
long reverse with trailers; the dense check and the shared verifier re-simulate the plan's
controls from the start, and the reverse amplifies those differences into a jackknife.  Measured
on trailer-docks yard 21 (two drawbar trailers, a 30 m reverse): node defects against the exact
model of 1e-4, the re-simulated articulation 0.4-3 rad away from the plan's, every attempt
rejected although every node is feasible.

`reshoot(scenario, traj)` drives the model along the plan with the feedback law of
`rtplan.tracker`, which stabilises the articulations, and returns what it drove as the plan:

1. The reference: the plan on the tracker's grid (`DT`), each node interval simulated from its
   own node (`kernels.simulate_at`), so that the reference follows the plan's nodes and does not
   jackknife (`tracker.Reference.from_states`).
2. The drive: from the start, one steering command per period, the end point of a first-order
   hold over it (the plan format's own interpolation, formats.md); the speed is the plan's own
   at the grid's times, so the plan's duration, its stops and cusps, its speed and acceleration
   bounds are kept (with the tracker's speed law instead, its corrections met a max_accel it
   does not know of and overshot the plan's end by 0.6 m); each period integrated by RK4 with
   steps of at most `H_MAX` (the dense check's integrator, `verify.resimulate`).
3. The new plan: the driven states and the commands at every period.  Its controls re-simulated
   from the start give its states to the integrator's precision (the feedback is in the
   commands, not in the re-simulation), so the dense check sees the motion the tracker drove.

The caller dense-checks the result like any plan (`runner._refine`): a re-shot plan that
touches an obstacle or ends outside the goal is rejected as any other would be.
"""
from __future__ import annotations

import math

import numpy as np

from . import kernels as K
from .phases import Trajectory
from .scenario import Scenario
from .tracker import DT, Reference, Tracker

H_MAX = 0.005       # RK4 step of the drive [s]: that of the dense check's re-simulation


def reverses_with_trailers(scenario: Scenario, traj: Trajectory) -> bool:
    """Does the plan move a vehicle with trailers backwards (where re-shooting is needed)?"""
    return bool(scenario.vehicle.n_trailers) and bool(np.any(traj.U[:, 0] < -1e-6))


def reference_of(scenario: Scenario, traj: Trajectory, dt: float = DT) -> Reference:
    """Step 1: the plan on an even grid of about `dt` (T / ceil(T / dt)), each node interval
    simulated from its own node."""
    v = scenario.vehicle
    t, X, U = traj.t, np.ascontiguousarray(traj.X, float), np.ascontiguousarray(traj.U, float)
    grid = np.linspace(0.0, t[-1], max(2, math.ceil(t[-1] / dt - 1e-9)) + 1)
    Xr = np.empty((len(grid), X.shape[1]))
    k_of = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 2)
    for k in np.unique(k_of):
        at = np.flatnonzero(k_of == k)
        local = np.ascontiguousarray(grid[at] - t[k])
        Xr[at] = K.simulate_at(X[k].copy(), np.ascontiguousarray(t[k:k + 2] - t[k]), U[k:k + 2], local, H_MAX,
                               v.d0, v.tau, v.a, v.d)
    return Reference.from_states(v, grid, Xr, np.interp(grid, t, U[:, 0]), np.interp(grid, t, U[:, 1]))


def reshoot(scenario: Scenario, traj: Trajectory, dt: float = DT) -> Trajectory:
    """Steps 2-3 of the module docstring: the plan driven closed-loop, a plan on the reference's grid."""
    v = scenario.vehicle
    ref = reference_of(scenario, traj, dt)
    h = float(ref.t[1] - ref.t[0])
    # the plan's own speed: the law steers; its plan time runs with the clock (no slowing down)
    tracker = Tracker.for_vehicle(ref, v, blend=1.0, min_scale=1.0)
    nsub = max(1, math.ceil(h / H_MAX - 1e-9))
    x = scenario.start.astype(float)
    X = np.empty((len(ref.t), len(x)))
    U = np.column_stack([ref.u1, np.zeros(len(ref.t))])
    X[0], U[0, 1] = x, float(np.clip(traj.U[0, 1], -v.max_steer, v.max_steer))
    subs = np.empty((nsub, len(x)))
    for k in range(len(ref.t) - 1):
        U[k + 1, 1] = tracker.control(X[k])[1]
        K.rk4_interval(X[k], U[k], U[k + 1], h, nsub, v.d0, v.tau, v.a, v.d, X[k + 1], subs)
    return Trajectory(X, U, float(ref.t[-1]), None)
