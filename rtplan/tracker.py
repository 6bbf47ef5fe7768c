"""A feedback law that follows a plan: time-varying discrete LQR on the model linearised along it.

The plan gives states and controls at its nodes (u1 speed and u2 steering command, both first-order
hold between nodes).  `Reference.from_plan` turns it into a reference on a fixed grid of
`dt` seconds (the control period, 0.05 s by default):

    x_ref(t_k)   the plan's controls re-simulated from its first node (the planner's model,
                 `kernels.simulate_at`), so the reference is a motion of the model;
    u1_ref(t_k), u2_ref(t_k) the plan's controls at the grid times.

Linearisation.  One control period is the step map x_{k+1} = F_k(x_k, v) of the model (state
[x, y, steer, heading, articulation_1..N], `kernels.model`) under the reference speed (linear over
the period) and a steering command v held constant over it (the controller's zero-order hold),
integrated by RK4 (4 sub-steps).  A_k = dF_k/dx and B_k = dF_k/dv are central finite differences
of F_k at (x_ref(t_k), u2_ref(t_k)), computed for all k at once by a NumPy twin of the model
(`rhs_batch`).

Gains.  The error e = x - x_ref is weighted in the reference's own frame: with the rotation T_k that
maps (dx, dy) to (along-track, lateral) at heading theta_ref(t_k),
    Q_k = T_k' diag(q_along, q_lat, q_steer, q_heading, q_art, ..., q_art) T_k,   R = r,
q_along ~ 0 (the steering cannot, and need not, correct the along-track error: the speed does).
The backward Riccati recursion over the grid, once per plan,
    P_m = Q_m,   S_k = R + B_k' P_{k+1} B_k,   K_k = S_k^-1 B_k' P_{k+1} A_k,
    P_k = Q_k + A_k' P_{k+1} (A_k - B_k K_k),
gives the steering law  u2 = u2_ref + K_k (x_ref - x)  (clipped to max_steer).  Reversing with
trailers is open-loop unstable (the articulations diverge); the recursion sees that in A_k and the
gains on the articulation errors stabilise it (`tests/test_tracker.py`: a straight reverse with two
trailers, whose articulation offset decays in closed loop and grows in open loop).

Scheduling.  The lateral law is scheduled by the path parameter, not the clock: the reference point
is the nearest point of the reference R0 path to the measured R0 (projection onto the polyline,
interpolated between grid points), searched within the current motion segment (between cusps)
and within `window_s` seconds of the plan time, so that a speed error does not turn into a
lateral one.  The speed follows the plan's u1 at the plan's time with a correction on the
along-track error to the reference point at that time,
    u1 = u1_ref(t) - k_s e_along(t),     e_along = (p - p_ref(t)) . (cos theta_ref, sin theta_ref),
(the same sign rule forward and in reverse), so speed errors do not accumulate either; after the
plan's end the reference holds its last point and the vehicle stops once |e_along| < stop_tol.

What we changed from the textbook law: the weights are in path coordinates (no weight on the
along-track error, which the speed loop handles), the gains are interpolated at the projected path
parameter, and at a cusp (speed zero) the linearisation has B_k ~ 0 for the path states, so the
law only holds the steering there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import kernels as K

DT = 0.05        # control period [s] (20 Hz)


@dataclass(frozen=True)
class Weights:
    """LQR weights in path coordinates (Bryson's rule: 1 / acceptable error^2)."""

    along: float = 1e-4
    lateral: float = 1.0 / 0.05 ** 2       # every axle point's lateral error
    steer: float = 1.0 / 0.5 ** 2
    heading: float = 1.0 / 0.2 ** 2
    articulation: float = 1.0 / 0.2 ** 2
    command: float = 1.0 / 0.1 ** 2


def rhs_batch(S: np.ndarray, u1: np.ndarray, u2: np.ndarray, d0: float, tau: float, a: np.ndarray,
              d: np.ndarray) -> np.ndarray:
    """NumPy twin of `kernels.rhs` over a batch: S (m, ns), u1, u2 (m,) -> dS/dt (m, ns)."""
    out = np.empty_like(S)
    th = S[:, 3]
    out[:, 0] = u1 * np.cos(th)
    out[:, 1] = u1 * np.sin(th)
    out[:, 2] = (u2 - S[:, 2]) / tau
    w = u1 * np.tan(S[:, 2]) / d0
    out[:, 3] = w
    v = u1
    for i in range(d.shape[0]):
        phi = S[:, 4 + i]
        c, s = np.cos(phi), np.sin(phi)
        wi = (v * s - a[i] * w * c) / d[i]
        vi = v * c + a[i] * w * s
        out[:, 4 + i] = w - wi
        w, v = wi, vi
    return out


def step_batch(S, u1a, u1b, v, h, d0, tau, a, d, nsub: int = 4):
    """The step map F: RK4 over h (nsub sub-steps) with the speed linear from u1a to u1b and the
    steering command v held; all arrays batched over the first axis."""
    x = S.copy()
    hs = h / nsub
    for j in range(nsub):
        s0, sm, s1 = j / nsub, (j + 0.5) / nsub, (j + 1.0) / nsub
        ua, um, ub = u1a + s0 * (u1b - u1a), u1a + sm * (u1b - u1a), u1a + s1 * (u1b - u1a)
        hh = hs[:, None] if np.ndim(hs) else hs
        k1 = rhs_batch(x, ua, v, d0, tau, a, d)
        k2 = rhs_batch(x + 0.5 * hh * k1, um, v, d0, tau, a, d)
        k3 = rhs_batch(x + 0.5 * hh * k2, um, v, d0, tau, a, d)
        k4 = rhs_batch(x + hh * k3, ub, v, d0, tau, a, d)
        x = x + hh / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def linearise(X, u1, u2, h, d0, tau, a, d, eps: float = 1e-6):
    """A (m-1, ns, ns), B (m-1, ns) of the step maps between consecutive grid points."""
    m, ns = X.shape
    n = m - 1
    Xk, u1a, u1b, vk = X[:-1], u1[:-1], u1[1:], u2[:-1]
    A = np.empty((n, ns, ns))
    for j in range(ns):
        dX = np.zeros(ns)
        dX[j] = eps
        A[:, :, j] = (step_batch(Xk + dX, u1a, u1b, vk, h, d0, tau, a, d)
                      - step_batch(Xk - dX, u1a, u1b, vk, h, d0, tau, a, d)) / (2 * eps)
    B = (step_batch(Xk, u1a, u1b, vk + eps, h, d0, tau, a, d)
         - step_batch(Xk, u1a, u1b, vk - eps, h, d0, tau, a, d)) / (2 * eps)
    return A, B


def path_weights(X: np.ndarray, a: np.ndarray, d: np.ndarray, w: Weights, eps: float = 1e-6) -> np.ndarray:
    """Q_k (m, ns, ns): w.lateral times the squared lateral error of every axle point R_i (across
    its reference body's heading), w.along times R0's along-track error, and the steering,
    heading and articulation errors, all linearised at the reference states X (m, ns)."""
    m, ns = X.shape
    nb = d.shape[0] + 1
    J = np.empty((m, nb, 2, ns))            # dR_i / dx
    for j in range(ns):
        dX = np.zeros(ns)
        dX[j] = eps
        J[..., j] = (axle_points(X + dX, a, d) - axle_points(X - dX, a, d)) / (2 * eps)
    th = X[:, 3:4] - np.concatenate([np.zeros((m, 1)), np.cumsum(X[:, 4:], axis=1)], axis=1)   # (m, nb)
    nrm = np.stack([-np.sin(th), np.cos(th)], axis=-1)                                         # (m, nb, 2)
    L = np.einsum("kbc,kbcj->kbj", nrm, J)                                                     # (m, nb, ns)
    Q = w.lateral * np.einsum("kbi,kbj->kij", L, L)
    tan = np.stack([np.cos(th[:, 0]), np.sin(th[:, 0])], axis=-1)
    Al = np.einsum("kc,kcj->kj", tan, J[:, 0])
    Q += w.along * np.einsum("ki,kj->kij", Al, Al)
    Q += np.diag([0.0, 0.0, w.steer, w.heading] + [w.articulation] * (ns - 4))
    return Q


def riccati_gains(A: np.ndarray, B: np.ndarray, Q: np.ndarray, r: float) -> np.ndarray:
    """Gains K_k (m, ns) of the finite-horizon discrete LQR (backward recursion; K_m = K_{m-1})."""
    n, ns = B.shape
    P = Q[-1].copy()
    G = np.empty((n + 1, ns))
    for k in range(n - 1, -1, -1):
        Ak, Bk = A[k], B[k]
        PB = P @ Bk
        S = r + Bk @ PB
        Kk = (PB @ Ak) / S
        P = Q[k] + Ak.T @ P @ (Ak - np.outer(Bk, Kk))
        P = 0.5 * (P + P.T)
        G[k] = Kk
    G[n] = G[n - 1]
    return G


def segments(u1: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Motion segment id of every grid point: the id grows by one at every change of the sign of
    the speed (a cusp); points of zero speed belong to the segment before them."""
    sg = np.sign(np.where(np.abs(u1) < tol, 0.0, u1))
    seg = np.zeros(len(u1), int)
    cur, last = 0, 0.0
    for k, s in enumerate(sg):
        if s != 0.0 and last != 0.0 and s != last:
            cur += 1
        if s != 0.0:
            last = s
        seg[k] = cur
    return seg


def axle_points(S: np.ndarray, a: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(m, N + 1, 2) axle points R_0..R_N of the states S (m, ns) (formats.md geometry)."""
    S = np.atleast_2d(S)
    m, n = S.shape[0], d.shape[0]
    out = np.empty((m, n + 1, 2))
    out[:, 0] = S[:, :2]
    th = S[:, 3].copy()
    for i in range(n):
        q = out[:, i] - a[i] * np.column_stack([np.cos(th), np.sin(th)])
        th = th - S[:, 4 + i]
        out[:, i + 1] = q - d[i] * np.column_stack([np.cos(th), np.sin(th)])
    return out


def wrap(x):
    return (x + np.pi) % (2 * np.pi) - np.pi


@dataclass
class Reference:
    """A plan on the control grid with its LQR gains (see the module docstring)."""

    t: np.ndarray          # (m,) grid times from 0 to the plan's duration
    X: np.ndarray          # (m, ns) reference states
    u1: np.ndarray
    u2: np.ndarray
    gains: np.ndarray      # (m, ns)
    seg: np.ndarray        # (m,) motion segment ids
    max_steer: float
    max_speed: float
    max_reverse_speed: float
    weights: Weights = field(default_factory=Weights)

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    @classmethod
    def from_plan(cls, vehicle, t, X, u1, u2, dt: float = DT, weights: Weights | None = None) -> "Reference":
        """The reference of a plan given by node times t, node states X, controls u1, u2."""
        w = weights or Weights()
        t, X, u1, u2 = (np.asarray(z, float) for z in (t, X, u1, u2))
        grid = np.arange(0.0, t[-1], dt)
        grid = np.append(grid, t[-1]) if t[-1] - grid[-1] > 1e-9 else grid
        U = np.ascontiguousarray(np.column_stack([u1, u2]))
        v = vehicle
        Xr = K.simulate_at(np.ascontiguousarray(X[0]), t, U, grid, 0.005, v.d0, v.tau, v.a, v.d)
        ur1, ur2 = np.interp(grid, t, u1), np.interp(grid, t, u2)
        h = np.diff(grid)
        A, B = linearise(Xr, ur1, ur2, h, v.d0, v.tau, v.a, v.d)
        Q = path_weights(Xr, v.a, v.d, w)
        G = riccati_gains(A, B, Q, w.command)
        rev = getattr(v, "max_reverse_speed", None) or v.max_speed
        return cls(grid, Xr, ur1, ur2, G, segments(ur1), v.max_steer, v.max_speed, rev, w)

    def at(self, lam: float):
        """State, steering command and gain at the fractional grid index lam."""
        k = min(int(lam), len(self.t) - 2)
        f = lam - k
        return ((1 - f) * self.X[k] + f * self.X[k + 1], (1 - f) * self.u2[k] + f * self.u2[k + 1],
                (1 - f) * self.gains[k] + f * self.gains[k + 1])

    def index_at(self, tau: float) -> float:
        """Fractional grid index of plan time tau (clipped to the plan)."""
        return float(np.interp(min(max(tau, 0.0), self.duration), self.t, np.arange(len(self.t))))

    def project(self, p: np.ndarray, tau: float, window_s: float = 3.0) -> float:
        """Fractional index of the nearest point of the reference R0 path to p, within the motion
        segment of plan time tau and within window_s of it (ties: nearest to tau)."""
        kt = self.index_at(tau)
        k0 = int(round(kt))
        seg = self.seg[k0]
        span = int(math.ceil(window_s / max(self.t[1] - self.t[0], 1e-9)))
        lo, hi = max(k0 - span, 0), min(k0 + span, len(self.t) - 1)
        while lo < k0 and self.seg[lo] != seg:
            lo += 1
        while hi > k0 and self.seg[hi] != seg:
            hi -= 1
        if hi <= lo:
            return kt
        P = self.X[lo:hi + 1, :2]
        a, b = P[:-1], P[1:]
        ab = b - a
        L2 = np.einsum("ij,ij->i", ab, ab)
        f = np.where(L2 > 1e-12, np.einsum("ij,ij->i", p - a, ab) / np.maximum(L2, 1e-12), 0.0)
        f = np.clip(f, 0.0, 1.0)
        q = a + f[:, None] * ab
        dist = np.hypot(*(q - p).T)
        lam = lo + np.arange(len(f)) + f
        j = int(np.argmin(dist + 1e-6 * np.abs(lam - kt)))
        return float(lam[j])


@dataclass
class Tracker:
    """The feedback law on a `Reference`; `control(state, tau)` -> (u1, u2) at plan time tau, called
    once per control period `ref.t[1] - ref.t[0]` (see the module docstring)."""

    ref: Reference
    d0: float                 # the vehicle's model: wheelbase,
    a: np.ndarray             # hitch offsets and trailer lengths,
    d: np.ndarray
    tau_model: float          # the model's servo time constant [s]
    k_s: float = 2.0          # along-track gain [1/s]
    k_adapt: float = 1.0      # adaptation rate of speed_gain [1/(m s)]
    speed_gain: float = 1.0   # estimated true speed / commanded speed
    creep: float = 0.05       # least speed after the plan's end, until the end point is passed [m/s]
    overshoot: float = 0.0    # how far past the plan's end point (along its last direction) to stop [m]
    goal_margin: Callable[[np.ndarray], float] | None = None   # state -> how far inside the goal [m]
    goal_min: float = 0.03    # stop once goal_margin(estimate) >= this ...
    goal_window: float = 0.5  # ... in the plan's last goal_window seconds or after its end
    max_overshoot: float = 0.0
    k_p: float = 1.0          # steering servo model-following: proportional gain
    k_i: float = 1.0          # and integral gain [1/s]
    slow_lag: float = 0.05    # the speed is scaled by 1 / (1 + lag^2 + over^2), lag = (|model servo -
    slow_lag_scale: float = 0.1   # steer| - slow_lag)+ / slow_lag_scale, over = (error - slow_from)+ / slow_error,
    slow_demand: float = 0.2      # demand = (|u2 - steer| - slow_demand)+ / slow_demand_scale
    slow_demand_scale: float = 0.2
    slow_from: float = 100.0
    slow_error: float = 0.3
    min_scale: float = 0.3    # but not below min_scale
    scale_rate: float = 0.5   # and rises at most this fast [1/s]
    window_s: float = 3.0
    blend: float = 0.3        # observer: weight of the measurement against the model's prediction
    tau: float = 0.0          # plan time: advances by scale * period per call
    done: bool = False
    scale: float = 1.0
    error: float = 0.0        # the worst axle point's distance from its reference (last call) [m]
    _xhat: np.ndarray | None = None
    _u: tuple[float, float] = (0.0, 0.0)
    _servo: float | None = None     # the model servo's angle under the commands so far
    _integral: float = 0.0
    _last: float = 0.0
    _dir: float = 0.0

    def control(self, x: np.ndarray) -> tuple[float, float]:
        """(u1, u2) for the measured state x; advances the plan time `tau` by one period."""
        r = self.ref
        h = float(r.t[1] - r.t[0])
        tau = self.tau
        x = self.observe(x) if self.blend < 1.0 else np.asarray(x, float)
        # steering: LQR at the projected path parameter
        lam = r.project(x[:2], tau, self.window_s)
        xr, u2r, g = r.at(lam)
        e = xr - x
        e[3:] = wrap(e[3:])
        self.error = body_error(x, xr, self.a, self.d)
        want = float(np.clip(u2r + g @ e, -r.max_steer, r.max_steer))
        # slow down while the true servo lags far behind the model's (the servo's lag is a
        # distance: shorter when slower) or the error is large
        # the model's servo under the commands so far, which the true servo is driven to follow
        if self._servo is None:
            self._servo = float(x[2])
        else:
            self._servo = self._last + (self._servo - self._last) * math.exp(-h / self.tau_model)
        err = self._servo - float(x[2])
        lag = max(abs(err) - self.slow_lag, 0.0) / self.slow_lag_scale
        demand = max(abs(want - float(x[2])) - self.slow_demand, 0.0) / self.slow_demand_scale
        over = max(self.error - self.slow_from, 0.0) / self.slow_error
        want_scale = max(self.min_scale, 1.0 / (1.0 + lag ** 2 + demand ** 2 + over ** 2))
        self.scale = min(want_scale, self.scale + self.scale_rate * h)
        # speed: the plan's, scaled, with the along-track correction at the plan time
        xt, _, _ = r.at(r.index_at(tau))
        e_along = float((x[0] - xt[0]) * math.cos(xt[3]) + (x[1] - xt[1]) * math.sin(xt[3]))
        u1r = float(np.interp(tau, r.t, r.u1, right=0.0))
        if abs(u1r) > 1e-3:
            self._dir = math.copysign(1.0, u1r)
        if abs(u1r) > 0.1 and not self.done:
            # the speed the vehicle makes per speed commanded, adapted on the along-track error
            self.speed_gain = float(np.clip(self.speed_gain + self.k_adapt * self._dir * e_along * h, 0.7, 1.3))
        u1 = self.scale * u1r / self.speed_gain - self.k_s * e_along
        in_goal = (self.goal_margin is not None and tau >= r.duration - self.goal_window
                   and self.goal_margin(x) >= self.goal_min)
        if in_goal:
            self.done = True                      # the plan's last moments: stop once inside the goal
        elif tau >= r.duration:
            # after the plan's end: on to the end point (past it by `overshoot`, or with a goal test
            # by up to `max_overshoot` while the vehicle is not inside the goal) at least at creep
            # speed, then stop
            togo = -self._dir * e_along + (self.overshoot if self.goal_margin is None else self.max_overshoot)
            if togo <= 0.0 or self._dir == 0.0:
                self.done = True
            else:
                u1 = self._dir * max(self.k_s * togo, self.creep)
        if self.done:
            u1 = 0.0
        u1 = float(np.clip(u1, -r.max_reverse_speed, r.max_speed))
        # model following: a PI on the servo's error against the model's servo
        u2 = want + self.k_p * err + self.k_i * self._integral
        if abs(u2) < r.max_steer:
            self._integral += err * h            # no wind-up while the command saturates
        u2 = float(np.clip(u2, -r.max_steer, r.max_steer))
        self._last = want
        self.tau = tau + self.scale * h
        self._u = (u1, u2)
        return u1, u2

    @classmethod
    def for_vehicle(cls, ref: Reference, vehicle, **kw) -> "Tracker":
        return cls(ref, vehicle.d0, vehicle.a, vehicle.d, vehicle.tau, **kw)

    def observe(self, y: np.ndarray) -> np.ndarray:
        """The state estimate: the model's one-period prediction from the last estimate under the
        last command, corrected towards the measurement y by `blend`."""
        y = np.asarray(y, float)
        if self._xhat is None:
            self._xhat = y.copy()
            return self._xhat
        h = float(self.ref.t[1] - self.ref.t[0])
        u1, u2 = self._u
        pred = step_batch(self._xhat[None], np.array([u1]), np.array([u1]), np.array([u2]), h, self.d0,
                          self.tau_model, self.a, self.d)[0]
        innov = y - pred
        innov[2:] = wrap(innov[2:])
        self._xhat = pred + self.blend * innov
        return self._xhat


def body_error(x: np.ndarray, xr: np.ndarray, a: np.ndarray, d: np.ndarray) -> float:
    """The largest distance between an axle point of state x and the same axle point of xr."""
    P = axle_points(np.stack([x, xr]), a, d)
    return float(np.max(np.hypot(*(P[0] - P[1]).T)))
