"""Direct transcription of one phase's optimal-control problem into an NLP (Section 2.2, Eqs. 3-11).

Decision vector z = [X_1..X_{n-1} (states of the free nodes), u2_0..u2_{n-1}, u1 (free nodes),
T_1..T_S (segment durations, where free)].  Node 0 is the start (its speed the scenario's start
speed: 0 but for a replan) and the end speeds of Phases 3-6 are zero: those boundary equalities
(Eqs. 13, 19-20, 23) are imposed by elimination - they are not decision variables - which is
exact and gives SOLNP fewer variables and constraints.
The remaining equalities are the RK4 defects of Eq. (10) over the whole horizon; the step is
h = T / (n - 1), with T a decision variable in Phase 2 (the time scaling of Eq. 12, written
with one T instead of a state x_T with x_T' = 0), fixed afterwards under the paper's objective
and free again under the minimum-time one (`phases`).

What we added: a manoeuvre with cusps is a sequence of `Segments`, each driven in one direction
over its own intervals with its own step T_s / m_s.  The speed at a cusp is zero (eliminated
like the end speeds), the speed of every other node keeps its segment's sign, and the states
(the steering servo included) are continuous across a cusp.  A phase with a free horizon frees
every segment's duration.

Cost terms (each phase picks its weights; see `phases`):
    track   sum_n |R0_n - C_n|                       (Eqs. 15, 21: distance to the Phase-1 path)
    time    u1_ref * T                               (Eq. 15; see `Weights.time`)
    du1/du2 (1/N)(1/2 (u_1-u_2)^2 + sum (u_n-u_{n+1})^2 + 1/2 (u_{N-1}-u_N)^2)   (Eqs. 21, 25, 32)
    length  sum_n |R0_{n+1} - R0_n|                  (Eqs. 25, 32)
    q       proximity barrier of every sampled body/obstacle pair   (Algorithm 3; Eqs. 25, 32)
    ref     (1/N) sum_n |R0_n - R0ref_n|^2            (Eq. 32's z_w-weighted difference to the warm start)
    art_reverse (1/N) sum over reverse intervals of |phi_{k+1} - phi_k|^2 (ours: reversing trailers)
    steer   sum_k sqrt((phi0_{k+1} - phi0_k)^2 + eps^2) - eps   (ours: the cumulative steering change)
Inequalities: the goal-area containment of Eq. (14) (R0 in its box), Eq. (24) (truck vertices)
or Eqs. (28)-(29) (every vertex of every body), plus the final-heading window; and ours, where
the vehicle has an acceleration bound, (u1_{k+1} - u1_k) / h_k in [-max_accel, max_accel] for
every interval (u1 is first-order hold, so that is its rate on the whole interval).  The
acceleration rows are the last inequalities; they depend on two speeds and the segment's
duration only, and are evaluated in NumPy beside the kernels (`accel_rows`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from . import kernels as K
from .scenario import ObstacleArrays, Vehicle
from .solver import Problem


CACHE_SLOTS = 8     # points of the per-interval cache ring every OCP preallocates (`OCP._rows_at`)


@dataclass(frozen=True)
class Weights:
    """Cost weights of one phase.  `time` multiplies u1_ref * T: Eq. (15)'s time term read as the
    trapezoidal integral of x_T over the unit horizon, times the fixed speed to give metres like
    the tracking term (the dimensionally consistent reading)."""

    track: float = 0.0
    time: float = 0.0
    du1: float = 0.0
    du2: float = 0.0
    length: float = 0.0
    ref: float = 0.0
    art_reverse: float = 0.0     # articulation changes on reverse segments (our addition, for trailers)
    steer: float = 0.0           # smooth L1 norm of the steering's changes (ours; kernels.objective)


@dataclass(frozen=True)
class Barrier:
    W1: float = 0.001
    W2: float = 10.0
    q_inf: float = 100.0
    margin: float = 0.1
    self_margin: float = 0.1     # clearance kept between the vehicle's own bodies [m]
    art_fraction: float = 0.97   # articulation beyond this fraction of its bound is penalised


@dataclass(frozen=True)
class Segments:
    """The horizon as stretches of one direction of motion, split at cusps: the number of
    intervals, the sign of motion (+1 forward, -1 reverse) and the share of the horizon of each
    segment.  Neighbouring segments have opposite signs; the node between them is a cusp."""

    intervals: tuple[int, ...]
    signs: tuple[float, ...]
    fractions: tuple[float, ...]

    @staticmethod
    def single(n_nodes: int, sign: float) -> "Segments":
        return Segments((n_nodes - 1,), (float(sign),), (1.0,))

    def __post_init__(self):
        if not (len(self.intervals) == len(self.signs) == len(self.fractions)) or min(self.intervals) < 1:
            raise ValueError(f"inconsistent segments {self}")
        if any(a == b for a, b in zip(self.signs, self.signs[1:])):
            raise ValueError(f"neighbouring segments must change direction: {self.signs}")

    @property
    def count(self) -> int:
        return len(self.intervals)

    @property
    def nodes(self) -> int:
        return sum(self.intervals) + 1

    def cusps(self) -> np.ndarray:
        """Node indices of the cusps (where one segment ends and the next begins)."""
        return np.cumsum(self.intervals)[:-1]

    def of_interval(self) -> np.ndarray:
        """The segment of every interval."""
        return np.repeat(np.arange(self.count), self.intervals)

    def interval_signs(self) -> np.ndarray:
        return np.asarray(self.signs)[self.of_interval()]

    def node_signs(self) -> np.ndarray:
        """Sign of the speed at every node: its segment's, 0 at a cusp (the ends take their
        segment's sign; whether their speed is zero is the phase's choice)."""
        s = np.concatenate([self.interval_signs(), [self.signs[-1]]])
        s[self.cusps()] = 0.0
        return s

    def durations(self, T: float) -> np.ndarray:
        return T * np.asarray(self.fractions)

    def steps(self, T: float) -> np.ndarray:
        """Step h of every interval for a horizon of T seconds."""
        return (self.durations(T) / np.asarray(self.intervals))[self.of_interval()]

    def times(self, T: float) -> np.ndarray:
        """Time of every node."""
        return np.concatenate([[0.0], np.cumsum(self.steps(T))])

    def with_durations(self, durations) -> "Segments":
        d = np.asarray(durations, float)
        return Segments(self.intervals, self.signs, tuple((d / d.sum()).tolist()))


@dataclass
class OCP:
    """Everything one phase's NLP needs: data in, `problem()` out."""

    vehicle: Vehicle              # full vehicle or truck_only()
    start: np.ndarray             # state at node 0
    nodes: int
    T: float                      # horizon (initial value when free_time)
    nsub: int                     # RK4 sub-steps per interval
    weights: Weights
    speed_bounds: tuple[float, float]
    xy_bounds: tuple[float, float, float, float]
    free_time: bool = False                  # every segment's duration a decision variable (Phase 2)
    fixed_speed: float | None = None         # speed of every node (Phase 2); with `segments`, its magnitude
    zero_end_speed: bool = False
    track: np.ndarray | None = None          # (n, 2) path points C_n
    ref_xy: np.ndarray | None = None         # (n, 2) warm-start R0 positions (Eq. 32)
    obstacles: ObstacleArrays | None = None  # None: no collision cost
    barrier: Barrier = Barrier()
    goal_mode: str = "r0_box"                # "r0_box" | "bodies"
    goal_frame: tuple[float, float, float] = (0.0, 0.0, 0.0)   # cx, cy, heading
    goal_box: np.ndarray | None = None       # (n_points, 2, 2): [along lo, hi], [across lo, hi] per checked point
    heading_window: tuple[float, float] | None = None
    T_bounds: tuple[float, float] = (1.0, 1e3)   # on the whole horizon; a segment's are its share of them
    segments: Segments | None = None         # None: one segment, the speed's sign left to speed_bounds
    max_accel: float | None = None           # bound on |du1/dt| [m/s^2]: one inequality per interval
    start_speed: float = 0.0                 # u1 at node 0 (eliminated): a replan starts moving

    # ---- layout -------------------------------------------------------------------------------
    def __post_init__(self):
        n, ns = self.nodes, self.vehicle.n_states
        self.ns = ns
        self.nx = (n - 1) * ns
        signed = self.segments is not None
        seg = self.segments if signed else Segments.single(n, 1.0)
        if seg.nodes != n:
            raise ValueError(f"segments cover {seg.nodes} nodes, the OCP has {n}")
        self._seg = seg
        self._node_sign = seg.node_signs() if signed else np.ones(n)
        free_u1 = (self._node_sign != 0.0) if signed else np.ones(n, bool)
        if self.zero_end_speed:
            free_u1[[0, -1]] = False
        self.u1_nodes = np.arange(0) if self.fixed_speed is not None else np.flatnonzero(free_u1)
        self.i_u2 = self.nx
        self.i_u1 = self.nx + n
        self.i_T = self.i_u1 + len(self.u1_nodes)
        self.n_T = seg.count if self.free_time else 0
        self.size = self.i_T + self.n_T
        self._X = np.empty((n, ns))
        self._X[0] = self.start
        self._U = np.zeros((n, 2))
        if self.fixed_speed is not None:
            self._U[:, 0] = abs(self.fixed_speed) * self._node_sign if signed else self.fixed_speed
        self._h = seg.steps(self.T)
        self._of_interval = seg.of_interval()
        self._seg_intervals = np.asarray(seg.intervals, float)   # divisors of the steps, every evaluation (Phase 2)
        self._h_fixed = self._h.copy()
        self._layout = np.array([ns, self.nx, self.i_u2, self.i_u1, self.i_T, int(self.free_time)], np.int64)
        # Per-interval results (RK4 end states E, collision cost q) of the last few fully
        # evaluated points; a point near one of them (a finite-difference probe) recomputes only
        # the intervals whose start state or inputs differ.
        self._ref_z = np.empty((CACHE_SLOTS, self.size))
        self._ref_E = np.empty((CACHE_SLOTS, n - 1, ns))
        self._ref_q = np.zeros((CACHE_SLOTS, n - 1))
        # and for a probe's first-order collision cost (`probes`): each point's sub-step states, and
        # once a probe asks for it, the body-obstacle barrier and its gradient in the body poses
        self._ref_S = np.empty((CACHE_SLOTS, n - 1, self.nsub, ns))
        nb, nobs = self.vehicle.n_trailers + 1, (0 if self.obstacles is None else len(self.obstacles.offs) - 1)
        self._ref_grad = np.empty((CACHE_SLOTS, n - 1, self.nsub, ns)) if nobs else None
        self._ref_near = np.zeros((CACHE_SLOTS, n - 1, self.nsub), bool) if nobs else None
        self._ref_q_obs = np.empty((CACHE_SLOTS, n - 1, self.nsub)) if nobs else None
        self._ref_feat = np.zeros((CACHE_SLOTS, n - 1, self.nsub, nb, nobs), np.int64) if nobs else None
        self._hint = np.zeros((0, self.nsub, nb, nobs), np.int64)      # none until a probe linearises a point
        self._ref_linearised = np.zeros(CACHE_SLOTS, bool)
        self._no_lin = (np.empty((0, self.nsub, ns)), np.empty((0, self.nsub)), np.zeros((0, self.nsub), bool))
        self._ring = np.zeros(2, np.int64)                 # [filled, next slot]
        self._counts = np.zeros(2, np.int64)               # full and partial evaluations
        self._obstacle_arrays = ((self.obstacles.V, self.obstacles.offs, self.obstacles.edges, self.obstacles.centres,
                                  self.obstacles.radii, self.obstacles.frames) if self.obstacles is not None else
                                 (np.zeros((0, 2)), np.zeros(1, np.int64), np.zeros((0, 5)), np.zeros((0, 2)),
                                  np.zeros(0), np.zeros((0, 6))))
        self._S = np.empty((n - 1, self.nsub, ns))
        # the node each variable belongs to (-1: T), and the intervals it moves: a node's state
        # starts interval k = node (the defect of k - 1 sees it only as X[k] - E[k-1]); its inputs
        # enter intervals node - 1 and node; T enters all
        node = np.concatenate([np.repeat(np.arange(1, n), ns), np.arange(n), self.u1_nodes,
                               np.full(self.n_T, -1)])
        self._node = node
        is_state = np.arange(self.size) < self.nx
        self._k_lo = np.where(is_state, node, np.maximum(node - 1, 0))
        self._k_hi = np.minimum(node, n - 2)
        last = is_state & (node > n - 2)                  # the last node's state starts no interval:
        self._k_lo[last] = self._k_hi[last] = n - 1       # slot n - 1 means "none"
        ends = np.cumsum(seg.intervals)                   # a segment's duration moves its intervals
        self._k_lo[self.i_T:] = (ends - np.asarray(seg.intervals))[:self.n_T]
        self._k_hi[self.i_T:] = (ends - 1)[:self.n_T]
        w = self.weights
        self._w = np.array([w.track, w.time * abs(self.fixed_speed or 1.0), w.du1, w.du2, w.length, w.ref, w.steer])
        reverse = (seg.interval_signs() < 0) if signed else np.zeros(n - 1, bool)
        self._w_art = (w.art_reverse * reverse).astype(float) if (w.art_reverse and ns > 4 and reverse.any()) \
            else np.zeros(0)
        self._track = self.track if self.track is not None else np.zeros((n, 2))
        self._ref_xy = self.ref_xy if self.ref_xy is not None else np.zeros((n, 2))
        if self.fixed_speed is None:
            self._U[0, 0] = self.start_speed
        self._u1_fixed = self._U[:, 0].copy()      # u1 of the nodes without a speed variable
        self._n_accel = (n - 1) if (self.max_accel is not None and self.fixed_speed is None) else 0
        self._n_ineq = len(self.ineq_bounds()[0])
        self._goal = np.array([*self.goal_frame, float(self.goal_mode == "bodies"), float(self.heading_window is not None)])
        self._n_rows = n + (n - 1) * ns + self._n_ineq

    def pack(self, X: np.ndarray, U: np.ndarray, T: float) -> np.ndarray:
        z = np.empty(self.size)
        z[:self.nx] = X[1:].ravel()
        z[self.i_u2:self.i_u1] = U[:, 1]
        z[self.i_u1:self.i_T] = U[self.u1_nodes, 0]
        z[self.i_T:] = self._seg.durations(T)[:self.n_T]
        return z

    def unpack(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """(X, U, T) views of z; X and U are work arrays overwritten by the next call.  The
        intervals' steps go to `self._h` (with free durations, from z's T_1..T_S)."""
        T = K.unpack_into(z, self._layout, self.u1_nodes, self._seg_intervals, self._of_interval, self.T, self._X,
                          self._U, self._h)
        return self._X, self._U, T

    def segments_at(self, z: np.ndarray) -> Segments:
        """The segments with the durations z holds (Phase 2) or the OCP's own."""
        return self._seg.with_durations(z[self.i_T:]) if self.free_time else self._seg

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        v = self.vehicle
        big_th = 4 * math.pi
        x0, x1, y0, y1 = self.xy_bounds
        lo_s = np.array([x0, y0, -v.max_steer, self.start[3] - big_th] + [-0.99 * v.max_articulation] * v.n_trailers)
        hi_s = np.array([x1, y1, v.max_steer, self.start[3] + big_th] + [0.99 * v.max_articulation] * v.n_trailers)
        lb = np.empty(self.size)
        ub = np.empty(self.size)
        lb[:self.nx] = np.tile(lo_s, self.nodes - 1)
        ub[:self.nx] = np.tile(hi_s, self.nodes - 1)
        lb[self.i_u2:self.i_u1], ub[self.i_u2:self.i_u1] = -v.max_steer, v.max_steer
        lo, hi = self.speed_bounds
        sgn = self._node_sign[self.u1_nodes] if self.segments is not None else np.zeros(len(self.u1_nodes))
        lb[self.i_u1:self.i_T] = np.where(sgn > 0, max(lo, 0.0), lo)
        ub[self.i_u1:self.i_T] = np.where(sgn < 0, min(hi, 0.0), hi)
        if self.free_time:
            share = np.asarray(self._seg.fractions)
            lb[self.i_T:], ub[self.i_T:] = self.T_bounds[0] * share, self.T_bounds[1] * share
        return lb, ub

    # ---- evaluation ---------------------------------------------------------------------------

    def _rows_at(self, z: np.ndarray, full: bool = False) -> np.ndarray:
        """The rows [elements; defects; inequalities] at z, exact, integrated only where z differs
        from the nearest cached point in an interval's start state, inputs or duration
        (`kernels.evaluate_rows`); a full evaluation (every interval moved, or `full`) becomes a
        cached point."""
        v, o, b = self.vehicle, self._obstacle_arrays, self.barrier
        F = np.empty(self._n_rows)
        K.evaluate_rows(z, full, self._layout, self.u1_nodes, self._seg_intervals, self._of_interval, self.T, self._h,
                        self._k_lo, self._k_hi, self._X, self._U, self._ref_z, self._ref_E, self._ref_q, self._ref_S,
                        self._ref_linearised, self._ring, self._counts, self._S, self.nsub, v.d0, v.tau, v.a, v.d,
                        v.back, v.front, v.width, self.obstacles is not None, *o, b.margin, b.W1, b.W2, b.q_inf,
                        b.art_fraction * v.max_articulation, b.self_margin, v.self_exempt, self._hint, self._track,
                        self._ref_xy, self._w, self._w_art, self._goal, F)
        if self._n_accel:
            F[-self._n_accel:] = np.diff(self._U[:, 0]) / self._h
        return F

    def accel_rows(self, Z: np.ndarray) -> np.ndarray:
        """(p, n - 1) rates (u1_{k+1} - u1_k) / h_k of the points Z (p, size)."""
        U1 = np.repeat(self._u1_fixed[None, :], Z.shape[0], axis=0)
        U1[:, self.u1_nodes] = Z[:, self.i_u1:self.i_T]
        if self.free_time:
            h = (Z[:, self.i_T:] / self._seg_intervals)[:, self._of_interval]
        else:
            h = self._h_fixed[None, :]
        return np.diff(U1, axis=1) / h

    @property
    def full_evaluations(self) -> int:
        return int(self._counts[0])

    @property
    def partial_evaluations(self) -> int:
        return int(self._counts[1])

    def evaluate(self, z: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """Objective, defects (Eq. 10) and containment inequalities at z.

        Incremental but exact: a point that differs from a recently evaluated one in a few nodes (a
        forward-difference probe, single or grouped) re-integrates only the intervals those nodes
        start or drive; every total is summed from the same per-interval arrays, so the result is
        bit-identical to a full evaluation.
        """
        e, D, ineq = self.elements(z)
        return float(np.sum(e)), D, ineq

    def elements(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The objective as n elements (one per interval k, then the time term), the defects and
        the containment inequalities.

        Element k holds every term that depends on nodes k and k+1 only: the collision cost of
        interval k, its smoothness and length terms and the node terms (tracking, Eq. 32's
        reference) of node k+1; node 0 is fixed.  That is the partial separability a grouped
        finite difference needs (`pattern`).
        """
        F = self._rows_at(z)
        n, nd = self.nodes, (self.nodes - 1) * self.ns
        return F[:n], F[n:n + nd], F[n + nd:]

    def probes(self, base: np.ndarray, ZP: np.ndarray) -> np.ndarray:
        """The rows of `elements` (concatenated) at each finite-difference probe ZP[p] of `base`
        (a point `elements` was called at), all in one call into the kernels (`probe_rows`).

        The intervals a probe moves are re-integrated exactly; their collision cost is the
        body-obstacle barrier to first order in the sub-step states about base's
        (`kernels.collision_probe`, with its gradient from each pair's nearest features taken
        through the bodies' poses to the state) plus the exact articulation terms and the
        body-body terms (exactly zero where base's pairs are clear of each other).  For a step of
        1e-5 that leaves an error of O(1e-10) in the cost, below the forward difference's own
        truncation error, and a probe costs a dot product per sample instead of every
        body-obstacle distance."""
        r = self._ref_of(base)
        v, b = self.vehicle, self.barrier
        if self.obstacles is not None and not self._ref_linearised[r]:
            o = self.obstacles
            K.collision_linearisation(self._ref_S[r], v.a, v.d, v.back, v.front, v.width, o.V, o.offs, o.edges,
                                      o.centres, o.radii, o.frames, b.margin, b.W1, b.W2, b.q_inf, b.self_margin,
                                      v.self_exempt, self._ref_grad[r], self._ref_q_obs[r], self._ref_near[r],
                                      self._ref_feat[r])
            self._ref_linearised[r] = True
        if self.obstacles is not None:
            # the next points (a line search from base) try base's nearest features first
            self._hint = self._ref_feat[r]
        grad, q_obs, near = ((self._ref_grad[r], self._ref_q_obs[r], self._ref_near[r]) if self.obstacles is not None
                             else self._no_lin)
        FP = np.empty((ZP.shape[0], self._n_rows))
        K.probe_rows(base, ZP, self._layout, self.u1_nodes, self._seg_intervals, self._of_interval, self.T,
                     self._h_fixed, self._k_lo, self._k_hi, self._X, self._U, self._ref_E[r], self._ref_q[r],
                     self._ref_S[r], grad, q_obs, near, self.nsub, v.d0, v.tau, v.a, v.d, v.back, v.front, v.width, b.q_inf,
                     b.art_fraction * v.max_articulation, b.self_margin, v.self_exempt, self._track, self._ref_xy,
                     self._w, self._w_art, self._goal, FP)
        if self._n_accel:
            FP[:, -self._n_accel:] = self.accel_rows(ZP)
        return FP

    def _ref_of(self, base: np.ndarray) -> int:
        """The cache slot that holds exactly `base` (evaluating it first if it was overwritten)."""
        r = K.find_point(self._ref_z, self._ring[0], base)
        if r >= 0:
            return r
        self._rows_at(base, full=True)
        return (int(self._ring[1]) - 1) % CACHE_SLOTS

    def pattern(self) -> sp.csr_matrix:
        """Which variables each row of `elements` depends on: element and defect k on nodes k and
        k+1 (and on its segment's duration when that is free), the time element on every
        duration, the inequalities on the last state."""
        n, ns = self.nodes, self.ns
        node = self._node
        n_in = len(self.ineq_bounds()[0])
        rows, cols = [], []
        for k in range(n - 1):
            c = np.flatnonzero((node == k) | (node == k + 1))
            if self.free_time:
                c = np.append(c, self.i_T + self._of_interval[k])
            for r in [k] + [n + k * ns + i for i in range(ns)]:
                rows.append(np.full(c.size, r))
                cols.append(c)
        if self.free_time:
            rows.append(np.full(self.n_T, n - 1))
            cols.append(np.arange(self.i_T, self.size))
        last = np.arange((n - 2) * ns, (n - 1) * ns)
        for i in range(n_in - self._n_accel):
            rows.append(np.full(ns, n + (n - 1) * ns + i))
            cols.append(last)
        first_accel = n + (n - 1) * ns + n_in - self._n_accel
        for k in range(self._n_accel):               # u1 of nodes k and k + 1, the segment's duration
            c = np.flatnonzero((node[self.i_u1:self.i_T] == k) | (node[self.i_u1:self.i_T] == k + 1)) + self.i_u1
            if self.free_time:
                c = np.append(c, self.i_T + self._of_interval[k])
            rows.append(np.full(c.size, first_accel + k))
            cols.append(c)
        r, c = np.concatenate(rows), np.concatenate(cols)
        return sp.csr_matrix((np.ones(r.size, bool), (r, c)), shape=(n + (n - 1) * ns + n_in, self.size))

    def problem(self, X0: np.ndarray, U0: np.ndarray, T0: float) -> Problem:
        lb, ub = self.bounds()
        ilo, ihi = self.ineq_bounds()
        return Problem(self.evaluate, self.pack(X0, U0, T0), lb, ub, ilo, ihi, (self.nodes - 1) * self.ns,
                       elements=self.elements, pattern=self.pattern(), hessian0=self.hessian0(), probes=self.probes,
                       basic=np.arange(self.nx), rows=self._rows_at)

    def hessian0(self) -> np.ndarray:
        """I plus the exact Hessian of the objective's quadratic terms: the smoothness terms of
        Eqs. (21), (25), (32) (w 2/N times a path Laplacian, halved on its end edges) and Eq. (32)'s
        reference term (w 2/N on each free node's x and y).  A start for SOLNP's BFGS matrix that
        already knows the curvature the weights put on the inputs."""
        n, w = self.nodes, self.weights
        H = np.eye(self.size)
        edge = np.full(n - 1, 2.0 / n)
        edge[[0, -1]] *= 0.5
        Lap = np.zeros((n, n))
        k = np.arange(n - 1)
        np.add.at(Lap, (k, k), edge)
        np.add.at(Lap, (k + 1, k + 1), edge)
        np.add.at(Lap, (k, k + 1), -edge)
        np.add.at(Lap, (k + 1, k), -edge)
        i2 = np.arange(self.i_u2, self.i_u1)
        H[np.ix_(i2, i2)] += w.du2 * Lap
        if w.du1 and self.u1_nodes.size:
            i1 = np.arange(self.i_u1, self.i_T)
            H[np.ix_(i1, i1)] += w.du1 * Lap[np.ix_(self.u1_nodes, self.u1_nodes)]
        if w.ref:
            xy = (np.arange(1, n)[:, None] - 1) * self.ns + np.array([0, 1])
            H[xy.ravel(), xy.ravel()] += w.ref * 2.0 / n
        for k in np.flatnonzero(self._w_art):          # node k's state sits at (k - 1) ns; node 0 is fixed
            c = self._w_art[k] * 2.0 / n
            for i in range(4, self.ns):
                a, b = (k - 1) * self.ns + i, k * self.ns + i
                H[b, b] += c
                if k > 0:
                    H[a, a] += c
                    H[a, b] -= c
                    H[b, a] -= c
        return H

    def ineq_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        box = self.goal_box
        lo = box[:, :, 0].ravel()
        hi = box[:, :, 1].ravel()
        if self.heading_window is not None:
            lo = np.append(lo, self.heading_window[0])
            hi = np.append(hi, self.heading_window[1])
        if self._n_accel:
            lo = np.append(lo, np.full(self._n_accel, -self.max_accel))
            hi = np.append(hi, np.full(self._n_accel, self.max_accel))
        return lo, hi


def substeps(h: float, tau: float) -> int:
    """RK4 sub-steps per interval: sub-steps of at most min(0.4 s, 0.75 tau) keep the stiff servo
    mode at |lambda h| <= 0.75, where RK4's per-step error is below 0.2 % (see kernels.rk4)."""
    return max(1, int(math.ceil(h / min(0.4, 0.75 * tau) - 1e-9)))
