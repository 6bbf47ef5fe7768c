"""A feedback law that follows a plan: time-varying discrete LQR on the model linearised along it.

Reference.  The plan gives states and controls at its nodes (u1 speed and u2 steering command, both
first-order hold between nodes).  `Reference.from_plan` puts it on a grid of `dt` seconds (the
control period, 0.05 s): x_ref(t_k) is the plan's controls re-simulated from its first node by the
planner's model (`kernels.simulate_at`), so the reference is a motion of the model, and
u1_ref(t_k), u2_ref(t_k) are the plan's controls there.  `segments` numbers the motion segments
between cusps (sign changes of the speed).

Linearisation.  One control period is the step map x_{k+1} = F_k(x_k, v) of the model (state
[x, y, steer, heading, articulation_1..N], `kernels.model`, here its NumPy twin `rhs_batch`) under
the reference speed (linear over the period) and a steering command v held over it (the
controller's zero-order hold), integrated by RK4 with 4 sub-steps.  A_k = dF_k/dx and
B_k = dF_k/dv are central differences at (x_ref(t_k), u2_ref(t_k)), all k at once.

Gains.  The cost weights the lateral error of every axle point R_i (across its reference body's
heading; L_ik = n_ik' dR_i/dx), R0's along-track error lightly (the speed loop handles it), and the
steering, heading and articulation errors:
    Q_k = w_lat sum_i L_ik' L_ik + w_along T_k' T_k + diag(0, 0, w_steer, w_heading, w_art, ...),
    R = w_command  (`Weights`, Bryson's rule).
The backward Riccati recursion over the grid, once per plan,
    P_m = Q_m,   S_k = R + B_k' P_{k+1} B_k,   K_k = S_k^-1 B_k' P_{k+1} A_k,
    P_k = Q_k + A_k' P_{k+1} (A_k - B_k K_k),
gives the steering law  u2 = u2_ref + K_k (x_ref - x), clipped to max_steer.  Reversing with
trailers is open-loop unstable (the one-period map's articulation block has an eigenvalue
outside the unit circle); the gains make A_k - B_k K_k stable, and on a straight reverse with two
trailers an articulation offset decays under the law and grows without it (tests/test_tracker.py).

Scheduling.  The steering law is scheduled by the path parameter: the reference point is the
nearest point of the reference R0 path to the estimated R0 (projection onto the polyline,
interpolated between grid points), searched within the motion segment of the plan time and
within `window_s` of it, so that a speed error does not become a lateral one.  The plan time tau
is the tracker's own: it advances by scale * dt per period (below).  The speed follows the plan's
u1 at tau with a correction on the along-track error to the reference point at tau,
    u1 = scale u1_ref(tau) / g - k_s e_along,   e_along = (p - p_ref(tau)) . (cos th_ref, sin th_ref)
(the same sign rule forward and in reverse), where g, the vehicle's speed per speed commanded, is
adapted as g' = k_adapt dir e_along while the plan moves (so a 10 % slow vehicle does not lag
20 cm); after the plan's end the vehicle creeps on to the plan's end point and stops there.

What we added to the textbook law, each because a measured drive failed without it:
  - an observer: the estimate is the model's one-period prediction under the last command, moved
    towards the measurement by `blend` (0.3): on the noisy measurement itself the command jumped
    by several tenths of a radian from one period to the next (paper_reverse_bay);
  - servo model following: the command adds a PI on (model servo angle - measured steering), the
    model servo being driven by the law's commands: it removes a steering bias and makes a servo
    30 % slower than the model's behave like it;
  - a speed scale (the plan time runs at `scale` <= 1): 1 / (1 + lag^2 + demand^2), with lag the
    servo's error against the model servo and demand the distance from the steering angle to the
    steering wanted, each past a dead band, rising at most `scale_rate` per second: a servo's lag
    is a distance, shorter when slower (the semi-trailer reversing at 2.5 m/s diverged without it;
    scaling on the tracking error instead slowed the reversing two-trailer truck so much that it
    ran out of time);
  - with a goal test (`goal_margin`), the vehicle stops in the plan's last `goal_window` seconds
    as soon as its estimate is `goal_min` inside the goal: the plans end a few centimetres inside.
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
        return cls._on_grid(v, grid, Xr, np.interp(grid, t, u1), np.interp(grid, t, u2), w)

    @classmethod
    def from_states(cls, vehicle, t, X, u1, u2, weights: Weights | None = None) -> "Reference":
        """The reference of a motion given by its own states X at times t (the control grid, evenly
        spaced), not re-simulated: for a reversing motion with trailers that was built some other
        way (rtplan.scenarios.reverse plays a forward one backwards), where re-simulating its
        controls from the first state would jackknife (the open-loop instability of the
        articulations; R0's path alone does not drift)."""
        t, X, u1, u2 = (np.asarray(z, float) for z in (t, X, u1, u2))
        return cls._on_grid(vehicle, t, X, u1, u2, weights or Weights())

    @classmethod
    def _on_grid(cls, v, grid, Xr, ur1, ur2, w: Weights) -> "Reference":
        """Gains along the reference states Xr with controls ur1, ur2 at the grid times."""
        h = np.diff(grid)
        A, B = linearise(Xr, ur1, ur2, h, v.d0, v.tau, v.a, v.d)
        Q = path_weights(Xr, v.a, v.d, w)
        G = riccati_gains(A, B, Q, w.command)
        rev = v.max_reverse_speed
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
    """The feedback law on a `Reference` (the module docstring): `control(measured_state)` ->
    (u1, u2), called once per control period `ref.t[1] - ref.t[0]`; it keeps its own plan time
    `tau`, its state estimate and its servo model between calls."""

    ref: Reference
    d0: float                 # the vehicle's model: wheelbase,
    a: np.ndarray             # hitch offsets and trailer lengths,
    d: np.ndarray
    tau_model: float          # and servo time constant [s]
    blend: float = 0.3        # observer: weight of the measurement against the model's prediction
    k_s: float = 2.0          # along-track gain [1/s]
    k_adapt: float = 1.0      # adaptation rate of speed_gain [1/(m s)]
    speed_gain: float = 1.0   # estimated true speed per commanded speed
    k_p: float = 1.0          # servo model following: proportional gain
    k_i: float = 1.0          # and integral gain [1/s]
    slow_lag: float = 0.05    # speed scale 1 / (1 + lag^2 + demand^2): lag = (|servo model - steer|
    slow_lag_scale: float = 0.1        # - slow_lag)+ / slow_lag_scale,
    slow_demand: float = 0.2           # demand = (|u2 wanted - steer| - slow_demand)+ / slow_demand_scale
    slow_demand_scale: float = 0.2
    min_scale: float = 0.3    # the scale's floor
    scale_rate: float = 0.5   # and how fast it may rise [1/s]
    creep: float = 0.05       # least speed after the plan's end, until the end point is reached [m/s]
    overshoot: float = 0.0    # how far past the plan's end point (along its last direction) to stop [m]
    goal_margin: Callable[[np.ndarray], float] | None = None   # state -> how far inside the goal [m]
    goal_min: float = 0.03    # stop once goal_margin(estimate) >= goal_min ...
    goal_window: float = 0.5  # ... in the plan's last goal_window seconds or after its end
    window_s: float = 3.0     # the projection's search window [s of plan time]
    tau: float = 0.0          # plan time: advances by scale * period per call
    done: bool = False        # stopped at the end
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
        # steering: the LQR at the projected path parameter
        lam = r.project(x[:2], tau, self.window_s)
        xr, u2r, g = r.at(lam)
        e = xr - x
        e[3:] = wrap(e[3:])
        self.error = body_error(x, xr, self.a, self.d)
        want = float(np.clip(u2r + g @ e, -r.max_steer, r.max_steer))
        # the model's servo under the commands so far, which the true servo is driven to follow
        if self._servo is None:
            self._servo = float(x[2])
        else:
            self._servo = self._last + (self._servo - self._last) * math.exp(-h / self.tau_model)
        err = self._servo - float(x[2])
        # slow down while the true servo lags the model's or the steering wanted is far from the
        # steering angle (a servo's lag is a distance: shorter when slower)
        lag = max(abs(err) - self.slow_lag, 0.0) / self.slow_lag_scale
        demand = max(abs(want - float(x[2])) - self.slow_demand, 0.0) / self.slow_demand_scale
        want_scale = max(self.min_scale, 1.0 / (1.0 + lag ** 2 + demand ** 2))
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
        if (self.goal_margin is not None and tau >= r.duration - self.goal_window
                and self.goal_margin(x) >= self.goal_min):
            self.done = True                      # the plan's last moments: stop once inside the goal
        elif tau >= r.duration:
            # after the plan's end: on to its end point (and `overshoot` past it) at least at creep
            # speed, then stop
            togo = -self._dir * e_along + self.overshoot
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
