"""The "reverse" family of seeded random yards: docks and parallel slots entered in reverse, each
feasible by construction from a driven witness with at least one cusp.

`reverse_yard(seed, n_trailers=None, kind=None)` builds one yard; `reverse_scenario(seed, n_trailers)`
returns its scenario document (rtplan.scenario/1, the keys of ../shared/spec/formats.md only,
motion = "any").  Like the hard family (rtplan.scenarios.hard, whose helpers this module uses) it
*drives* the manoeuvre first and builds the yard around it:

1. Kind and vehicle.  `n_trailers` is 0 or 1 (drawn when None; 0 for kind = "parallel"), or 2-3
   (drawbar trailers, step 4's second paragraph); `vehicle` may fix drawbar or semi for one.  With no trailer the vehicle is a car (wheelbase
   2.5-3.0 m) or a van (3.0-3.8 m), steering up to 35-40 deg, and the kind is "dock" or "parallel";
   with one trailer the kind is "dock" and the vehicle a small truck with a drawbar trailer (the
   hard family's vehicle, rtplan.scenarios.hard.drawbar_vehicle) or a tractor with a fifth-wheel
   semi-trailer (coupling = "fifth_wheel", kingpin 0.2-0.5 m ahead of the rear axle, trailer
   6.5-8.5 m from the kingpin to its axles, 11-14 m long, like examples/semi_trailer_forward.toml).
2. Start.  R0 anywhere, any heading, a small steering angle; a trailer within +-0.2 rad.
3. Witness, forward leg (open loop, like the hard family's program): speed ramps from rest to
   1-2 m/s, a departure straight, an optional free turn, the aisle (or road) straight past the
   dock (slot), for a dock an optional swing of 0.15-0.5 rad away from the dock's side, and the
   speed ramps to rest: the first cusp.  The vehicle stands 0.6-1.5 s (steering while at rest).
4. Witness, reverse leg (closed loop): a reference path for the *last* body's axle point (R0 of a
   car, the trailer's axle R1 with a trailer), from its pose at the cusp: a short straight, then
     * "dock": one arc (radius drawn from the vehicle's turning ability) onto the perpendicular
       of the aisle, on the dock's side, and a straight into the dock;
     * "parallel": an S (two arcs of opposite signs, each of the angle, at most 0.95 rad, that
       moves the car sideways by its width and 1.0-1.8 m more) onto the kerb lane, and a short
       straight;
   tracked by the feedback law of `_ReverseTracker` (see there): a path-following law on the
   tracked point's lateral and heading errors gives the curvature it should drive; with a trailer
   that curvature is turned into the articulation that holds it, and the truck steers so that the
   articulation follows (a proportional law strong enough to overcome the open-loop instability
   of a reversing trailer).  The speed ramps from rest to -(0.5-1.0) m/s and back to rest after
   the reference's length (as driven by R0); for a parallel slot an optional short forward
   correction (0.3-1.2 m, a second cusp) follows.  Controls are a first-order hold at 0.1 s nodes
   (the steering command at a node is the law's answer to the state one node earlier); the motion
   is integrated with RK4 at 0.02 s (rtplan.scenarios.hard.rk4_interval), the general N-trailer
   model of formats.md.  `witness_plan` makes it a plan that ../shared/tools/verify_plan.py checks.
   With 2 or 3 trailers (drawbar, `n_trailers` 2-3, docks only; `_draw_by_way_out`), the
   articulation law above does not stabilise the chain.  The reverse leg is then the LQ tracker
   of rtplan.tracker (`Reference.from_states`, `Tracker`) following a reference that is itself a
   motion of the model: a way out of the dock driven forwards (`_way_out`, shaped by `WAY_OUT`
   for the trailer count).  With 2 trailers: a straight of 0.3-0.7 straightened lengths, a quarter
   circle onto the aisle at 1.0-1.3 times the least radius with steady articulations below
   0.6 rad, a straight until every articulation is below 0.12 rad.  With 3: the dock is a
   sawtooth dock, its axis 0.42-0.55 rad off the aisle's direction, and the way out a straight
   of 0.3-0.4 straightened lengths, a turn of that angle onto the aisle, a straight until every
   articulation is below 0.06 rad.  The way out is played backwards (`_played_backwards`; the
   kinematics are driftless, the servo is inverted) and placed so that it ends where the forward
   leg, here without its swing and with an aisle straight long enough to pass the dock, has
   stopped.  The reverse is integrated with 100 RK4 steps per node, and a witness whose reverse
   amplifies a 1e-6 rad articulation error more than 1e5 times is redrawn (`_replay_problems`):
   every verifier re-simulates a plan from its start, and such a reverse jackknifes in any
   re-simulation.  Measured: the 3-trailer reverses into square docks amplify it 3e6-6e6 times
   (2e7-2e8 with a 1e-10 rad kick), and the shared verifier rejects them; into the sawtooth
   docks (25 yards), 4.6e4-9.9e4 times, and it accepts all 25.
5. Checks on the witness: steering, commands and speed within their bounds, articulation 0.05 rad
   inside its bound, no two bodies closer than 0.05 m at any node (a fifth-wheel trailer and its
   tractor excepted), speed 0 at the start, at every cusp and at the end, at least one cusp, the
   goal reached in reverse (R0 first enters the goal rectangle while reversing), the final heading
   within 0.15 rad of the dock's (slot's) axis and, with a trailer, a final articulation below
   0.15 rad.  A failed check redraws steps 1-4 (up to 20 attempts).
6. Goal.  A rectangle along the dock's axis (perpendicular to the aisle; for a parallel slot along
   the road) around the witness's final footprint: its extent along and across the axis plus
   0.2-0.6 m behind, 0.3-1.2 m ahead and 0.2-0.5 m on each side (every body inside with 0.1 m to
   spare, and at least 0.6 m longer and 0.4 m wider than the straightened vehicle); heading
   tolerance 0.25-0.5 rad.
7. Corridor.  The union of every body's footprint over the witness (every node), buffered by
   c_narrow (0.4-0.7 m): no obstacle may touch it, nor the goal rectangle grown by 0.1 m.
8. Obstacles, all convex, each pushed away from the corridor (the least offset that clears it) and
   dropped when that takes too far; the pieces of the structure may touch each other:
     * "dock", in the goal's frame: a back wall (a building face along the row of docks, or where
       that would cross the swept path the dock's own end) just behind the goal, the dock's two
       side walls, each in 2-3 pieces (so the mouth may flare where the swept path is wider),
       parked boxes in 0-2 neighbouring bays on each side, and the far side of the aisle, a kerb
       in three pieces laid on the aisle's line (where the forward leg drove along it) and pushed
       away from the docks until clear, so it always lies beyond the path;
     * "parallel": a kerb strip along the slot's outer side, one or two parked boxes ahead of the
       slot and one or two behind it (pushed along the kerb, away from the slot), and the road's
       far kerb (laid on the road lane's line, pushed away from the slot);
     * clutter: 3-9 irregular convex polygons anywhere in the yard, kept c_clutter (0.9-1.5 m)
       clear of the swept path (rtplan.scenarios.hard.scatter_clutter).
9. Workspace: the swept path's bounding box grown by 3-6 m; the yard is moved so that it starts at
   (0, 0).

A yard is feasible by construction when the checks of steps 5-6 pass: the witness is a plan of it.
After 20 failed attempts the last draw is returned with `feasible = False`; the robustness bench
counts such yards apart, never as a success or failure of the planner.  (Measured: 500 draws over
every kind, vehicle and trailer count passed at their first attempt; peak articulation 0.77 rad
against the 1.0 rad the check allows; ../shared/tools/verify_plan.py accepted all 200 witnesses
it was given, minimum clearance 0.41 m.)  The planner is told none
of this (not the corridor, not the witness, not the kind).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import shapely
import shapely.affinity

from .. import kernels as K
from ..scenario import Vehicle
from ..tracker import Reference, Tracker, Weights
from .hard import (ART_SPARE, ATTEMPTS, DT_NODE, GOAL_SPARE, SELF_GAP, body_polygons, drawbar_vehicle, rect,
                   rk4_interval, scatter_clutter, self_clear, shift_to_origin, vehicle_model, witness_corridor,
                   witness_plan, workspace_around, yard_document)

__all__ = ["KINDS", "VEHICLES", "ReverseYard", "reverse_yard", "reverse_scenario", "reverse_scenarios", "witness_plan"]

KINDS = ("dock", "parallel")
VEHICLES = ("car", "van", "drawbar", "semi")
TRAILERS = (0, 1, 2, 3)         # trailer counts a yard may have (the "reverse" family draws 0 or 1)
HEADING_SPARE = 0.15            # the witness's final heading may differ this much from the goal's axis [rad]
FINAL_ART = 0.15                # and its final articulation is below this [rad]


@dataclass
class ReverseYard:
    doc: dict                       # the scenario document (rtplan.scenario/1, motion = "any")
    kind: str                       # one of KINDS
    vehicle: str                    # one of VEHICLES
    feasible: bool                  # the witness passed its checks (else: count the yard apart)
    attempts: int
    witness: dict                   # t, X (nodes, 4 + N states), U (nodes, 2 controls)
    cusps: list[int]                # node indices where the witness stops and changes direction
    corridor: shapely.Geometry      # the swept footprint of the witness, buffered by c_narrow
    swept: shapely.Geometry = field(repr=False, default=None)
    problems: list[str] = field(default_factory=list)   # why the last draw's witness failed


# ---------------------------------------------------------------------------------------------
# 1. vehicles

def _r(x: float) -> float:
    return round(float(x), 3)


def _car(rng: np.random.Generator, van: bool) -> dict:
    wb = rng.uniform(3.0, 3.8) if van else rng.uniform(2.5, 3.0)
    truck = {"wheelbase": _r(wb), "hitch_offset": 0.0,
             "front_overhang": _r(rng.uniform(0.8, 1.1)),
             "rear_overhang": _r(rng.uniform(1.0, 1.6) if van else rng.uniform(0.8, 1.1)),
             "width": _r(rng.uniform(1.9, 2.1) if van else rng.uniform(1.7, 1.9))}
    truck["hitch_offset"] = _r(truck["rear_overhang"] - 0.2)          # a tow ball, unused without a trailer
    return {"steer_time_constant": _r(rng.uniform(0.2, 0.5)), "max_steer": _r(rng.uniform(0.61, 0.7)),
            "max_speed": _r(rng.uniform(2.0, 3.0)), "max_articulation": 1.0471975511965976,
            "truck": truck, "trailers": []}


def _semi(rng: np.random.Generator) -> dict:
    d = _r(rng.uniform(6.5, 8.5))
    truck = {"wheelbase": _r(rng.uniform(3.4, 4.0)), "hitch_offset": _r(-rng.uniform(0.2, 0.5)),
             "front_overhang": _r(rng.uniform(0.8, 1.3)), "rear_overhang": _r(rng.uniform(0.6, 1.0)),
             "width": _r(rng.uniform(2.45, 2.55))}
    trailer = {"length": d, "hitch_offset": 0.0, "front_overhang": _r(d + rng.uniform(1.2, 1.6)),
               "rear_overhang": _r(rng.uniform(2.5, 4.5)), "width": _r(rng.uniform(2.5, 2.6)),
               "coupling": "fifth_wheel"}
    return {"steer_time_constant": _r(rng.uniform(0.3, 0.6)), "max_steer": _r(rng.uniform(0.61, 0.75)),
            "max_speed": _r(rng.uniform(2.0, 2.5)), "max_articulation": 1.0471975511965976,
            "truck": truck, "trailers": [trailer]}


def _vehicle(rng: np.random.Generator, kind_of_vehicle: str) -> dict:
    if kind_of_vehicle in ("car", "van"):
        return _car(rng, kind_of_vehicle == "van")
    if kind_of_vehicle == "semi":
        return _semi(rng)
    return drawbar_vehicle(rng, 1)


# ---------------------------------------------------------------------------------------------
# 3-4. the witness

def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _tracked_pose(p: Vehicle, s: np.ndarray) -> tuple[np.ndarray, float]:
    """The last body's axle point and heading (R0 and theta0 without a trailer)."""
    pt, th = np.array(s[:2], float), float(s[3])
    for i, d in enumerate(p.d):
        e = np.array([math.cos(th), math.sin(th)])
        hitch = pt - p.a[i] * e
        th -= float(s[4 + i])
        pt = hitch - d * np.array([math.cos(th), math.sin(th)])
    return pt, th


class _Reference:
    """A path of straights and arcs from a pose, sampled every DS metres: points, heading psi
    (the direction of travel) and curvature (d psi / ds, positive to the left)."""

    DS = 0.02

    def __init__(self, start: np.ndarray, psi0: float, pieces: list[tuple[float, float]]):
        xs, ys, ps, ks = [float(start[0])], [float(start[1])], [psi0], [pieces[0][1]]
        x, y, psi = float(start[0]), float(start[1]), psi0
        for length, kappa in pieces:
            n = max(1, int(round(length / self.DS)))
            h = length / n
            for _ in range(n):
                mid = psi + kappa * h / 2
                x, y, psi = x + h * math.cos(mid), y + h * math.sin(mid), psi + kappa * h
                xs.append(x), ys.append(y), ps.append(psi), ks.append(kappa)
        self.xy = np.column_stack([xs, ys])
        self.psi = np.array(ps)
        self.kappa = np.array(ks)
        self.length = sum(length for length, _ in pieces)

    def nearest(self, pt: np.ndarray, i0: int) -> int:
        """Index of the sample nearest `pt`, searched forward from i0 (progress is monotone)."""
        lo, hi = max(0, i0 - 25), min(len(self.psi), i0 + 400)
        d = np.sum((self.xy[lo:hi] - pt) ** 2, axis=1)
        return lo + int(np.argmin(d))


class _ReverseTracker:
    """The stabilising feedback law of the reverse leg.

    Path following (per metre driven): the tracked point (the last axle) should drive the
    curvature kappa = kappa_ref(ahead) - e_y / L^2 - 2 sin(e_psi) / L, with e_y its lateral error
    (left of the reference positive), e_psi its heading error in the direction of travel, L the
    tracking length (critically damped in the small-error linearisation) and kappa_ref read
    `preview` metres ahead to make up for the servo's and the articulation loop's lag.

    Without a trailer R0 is the tracked point: going backwards at heading theta0 + pi, its
    curvature is -tan(steer) / d0, so steer = atan(-d0 kappa).

    With a trailer (d = its length, a = the truck's hitch offset) the trailer moves at heading
    theta1 + pi and drives curvature -kappa1, kappa1 = w1 / v1.  At rest articulation phi the
    pair turns steadily with kappa1 = sin(phi) / (d cos(phi) + a), so the articulation that holds
    kappa1 is phi_d = atan(kappa1 d) + asin(kappa1 a / sqrt(1 + (kappa1 d)^2)), and the truck's
    steady steering there is tan(delta_ff) = d0 sin(phi_d) / (d + a cos(phi_d)).  Reversing
    (u1 < 0), phi' ~ u1 [tan(delta) (1 + a cos(phi) / d) / d0 - sin(phi) / d]: with delta fixed
    phi grows at |u1| / d per second (the jackknife), and delta = delta_ff + K (phi - phi_d) with
    K = d0 (lam + 1 / d) / (1 + a cos(phi) / d) makes it decay at lam per metre instead.  phi_d is
    clipped well inside the articulation bound and delta inside the steering bound."""

    def __init__(self, p: Vehicle, ref: _Reference, track_len: float, lam: float, preview: float,
                 phi_max: float):
        self.p, self.ref, self.L, self.lam, self.preview, self.phi_max = p, ref, track_len, lam, preview, phi_max
        self.i = 0
        self.steer_max = p.max_steer - 0.03

    def errors(self, s: np.ndarray) -> tuple[float, float, int]:
        pt, th = _tracked_pose(self.p, s)
        self.i = i = self.ref.nearest(pt, self.i)
        psi_ref = self.ref.psi[i]
        nrm = np.array([-math.sin(psi_ref), math.cos(psi_ref)])
        return float((pt - self.ref.xy[i]) @ nrm), _wrap(th + math.pi - psi_ref), i

    def __call__(self, s: np.ndarray) -> float:
        p = self.p
        e_y, e_psi, i = self.errors(s)
        ahead = min(len(self.ref.kappa) - 1, i + int(self.preview / self.ref.DS))
        kappa = self.ref.kappa[ahead] - e_y / self.L ** 2 - 2 * math.sin(e_psi) / self.L
        if not p.n_trailers:
            kappa = float(np.clip(kappa, -math.tan(self.steer_max) / p.d0, math.tan(self.steer_max) / p.d0))
            return float(math.atan(-p.d0 * kappa))
        d, a, phi = p.d[0], p.a[0], float(s[4])
        k1 = -kappa
        phi_d = math.atan(k1 * d) + math.asin(float(np.clip(k1 * a / math.hypot(1.0, k1 * d), -1.0, 1.0)))
        phi_d = float(np.clip(phi_d, -self.phi_max, self.phi_max))
        delta_ff = math.atan(p.d0 * math.sin(phi_d) / (d + a * math.cos(phi_d)))
        gain = p.d0 * (self.lam + 1.0 / d) / (1.0 + a * math.cos(phi) / d)
        return float(np.clip(delta_ff + gain * (phi - phi_d), -self.steer_max, self.steer_max))


@dataclass
class _Leg:
    """One stretch of one direction: speed knots (t from the leg's start, signed speed), and the
    steering: knots (t, command) or a feedback law of the state."""
    speed: list
    steer: list | None = None
    law: _ReverseTracker | None = None

    @property
    def duration(self) -> float:
        return self.speed[-1][0]

    @property
    def sign(self) -> float:
        return float(np.sign(max((v for _, v in self.speed), key=abs)))


def _trapezoid(dist: float, v: float, ramp: float, t0: float = 0.0) -> list:
    """Speed knots from rest to v and back to rest, driving `dist` metres, after t0 s at rest."""
    cruise = max(0.0, abs(dist) / abs(v) - ramp)
    knots = [(0.0, 0.0), (t0 + ramp, v), (t0 + ramp + cruise, v), (t0 + 2 * ramp + cruise, 0.0)]
    return knots[:1] + ([(t0, 0.0)] if t0 > 0 else []) + knots[1:]


def _start_witness(s0: np.ndarray) -> dict:
    return {"t": [0.0], "X": [np.array(s0, float)], "U": [np.array([0.0, float(s0[2])])], "cusps": [], "sign": 0.0}


def _begin_leg(w: dict, sign: float) -> None:
    """Start a leg of direction `sign` in the witness `w`: where the direction changes, the last
    node is a cusp."""
    if w["sign"] and sign != w["sign"]:
        w["cusps"].append(len(w["t"]) - 1)
    w["sign"] = sign


def _drive(p: Vehicle, w: dict, leg: _Leg) -> None:
    """Append one leg to the witness `w` (first-order hold at DT_NODE nodes, RK4 in between); the
    node where the direction changes is recorded as a cusp.  The leg lasts a whole number of
    nodes (its duration rounded up: the speed knots have brought it to rest by then)."""
    _begin_leg(w, leg.sign)
    sv = np.array(leg.speed)
    st = np.array(leg.steer) if leg.steer is not None else None
    n = max(1, math.ceil(leg.duration / DT_NODE - 1e-9))
    h, k0 = DT_NODE, len(w["t"]) - 1
    for k in range(1, n + 1):
        speed = float(np.interp(k * h, sv[:, 0], sv[:, 1])) if k < n else 0.0
        steer = float(np.interp(k * h, st[:, 0], st[:, 1])) if st is not None else leg.law(w["X"][-1])
        u = np.array([speed, float(np.clip(steer, -p.max_steer, p.max_steer))])
        w["X"].append(rk4_interval(p, w["X"][-1], w["U"][-1], u, h))
        w["U"].append(u)
        w["t"].append((k0 + k) * DT_NODE)


def _turn_radius(p: Vehicle, rng: np.random.Generator) -> float:
    """Radius of the tracked point's arcs: within the vehicle's ability, with room for the law."""
    if not p.n_trailers:
        r_min = p.d0 / math.tan(p.max_steer - 0.12)
        return float(rng.uniform(1.15, 1.6) * r_min)
    d, a = p.d[0], p.a[0]
    phi = float(rng.uniform(0.35, 0.6))
    return float((d * math.cos(phi) + a) / math.sin(phi))


def _tracker_for(p: Vehicle, ref: _Reference, v: float) -> _ReverseTracker:
    if not p.n_trailers:
        return _ReverseTracker(p, ref, track_len=2.0, lam=0.0, preview=abs(v) * (p.tau + 0.2), phi_max=0.0)
    d = p.d[0]
    lam = 1.0 / max(1.0, 0.2 * d)
    return _ReverseTracker(p, ref, track_len=2.5 + 0.6 * d, lam=lam, preview=1.0 / lam + abs(v) * p.tau,
                           phi_max=p.max_articulation - 0.3)


def _forward_leg(rng: np.random.Generator, p: Vehicle, kind: str, length: float, side: float,
                 aisle_m: float | None = None) -> tuple[_Leg, float]:
    """The open-loop forward leg (departure, optional free turn, the aisle past the dock or slot,
    for a dock an optional swing away from its side, to rest); and the time the aisle begins.
    With `aisle_m` (the witness with 2-3 trailers, `_draw_by_way_out`) the aisle's straight is
    that long and there is no swing: the leg ends on the aisle's line, where the way out does."""
    v = float(rng.uniform(1.0, 2.0))
    ramp = float(rng.uniform(1.5, 2.5))
    r_lo = 5.0 if not p.n_trailers else (9.0 if p.d[0] < 6 else 14.0)
    knots = [(0.0, float(rng.uniform(-0.1, 0.1)))]
    t = 2.0 + float(rng.uniform(1.0, 3.0)) / v

    def straight(dist: float):
        nonlocal t
        t += dist / v
        knots.append((t, 0.0))

    def turn(angle: float, radius: float):
        nonlocal t
        delta = math.atan(p.d0 / radius) * (1 if angle > 0 else -1)
        hold = max(0.0, abs(angle) * p.d0 / (v * abs(math.tan(delta))) - ramp)
        knots.append((t + ramp, delta))
        knots.append((t + ramp + hold, delta))
        t += 2 * ramp + hold
        knots.append((t, 0.0))

    knots.append((t, 0.0))
    if rng.random() < (0.5 if kind == "dock" else 0.3):
        turn(float(rng.choice([-1, 1]) * rng.uniform(0.3, 1.2)), float(rng.uniform(r_lo, r_lo + 6.0)))
        straight(float(rng.uniform(2.0, 5.0)))
    t_aisle = t
    # along the aisle past the dock; along the road past the slot and the cars parked behind it
    if aisle_m is None:
        straight((1.0 if kind == "dock" else 2.0) * length + float(rng.uniform(2.0, 6.0)))
    else:
        straight(aisle_m)
    if kind == "dock" and aisle_m is None and rng.random() < 0.6:
        turn(-side * float(rng.uniform(0.15, 0.5)), float(rng.uniform(r_lo, r_lo + 4.0)))
    straight(float(rng.uniform(0.5, 2.0)) + v * 1.0)           # the speed ramps to rest in it
    speed = [(0.0, 0.0), (2.0, v), (t - 2.0, v), (t, 0.0)]
    return _Leg(speed, knots), t_aisle


def _reverse_reference(rng: np.random.Generator, p: Vehicle, kind: str, s: np.ndarray, side: float, aisle: float,
                       length: float) -> tuple[_Reference, float]:
    """The reference of the tracked point from its pose at the cusp; and the distance R0 drives
    along it (about: arcs at R0's radius)."""
    pt, th = _tracked_pose(p, s)
    psi0 = th + math.pi
    radius = _turn_radius(p, rng)
    l0 = float(rng.uniform(0.0, 1.0))
    if p.n_trailers:     # R0 turns on a wider circle than the trailer's axle
        r0 = math.sqrt(max(radius ** 2 + p.d[0] ** 2 - p.a[0] ** 2, 1.0))
    else:
        r0 = radius
    if kind == "dock":
        target = aisle + side * math.pi / 2              # into the dock, on its side of the aisle
        turn = _wrap(target - psi0)
        settle = length + float(rng.uniform(0.5, 3.0))    # the tracked point's straight: the whole vehicle in line
        pieces = [(l0, 0.0), (abs(turn) * radius, math.copysign(1.0 / radius, turn)), (settle + 40.0, 0.0)]
        drive = l0 + abs(turn) * r0 + settle
    else:       # the S moves the car sideways by its width and 1.0-1.8 m more
        shift = p.width[0] + float(rng.uniform(1.0, 1.8))
        mid = float(rng.uniform(0.0, 0.6))
        beta = math.acos(max(-1.0, 1.0 - shift / (2 * radius)))
        beta = min(beta, 0.95)
        tail = float(rng.uniform(0.3, 1.2))
        k = -side / radius                               # backwards along the road, toward the kerb first
        pieces = [(l0, 0.0), (beta * radius, k), (mid, 0.0), (beta * radius, -k), (tail + 40.0, 0.0)]
        drive = l0 + 2 * beta * radius + mid + tail
    return _Reference(pt, psi0, pieces), drive


# ---------------------------------------------------------------------------------------------
# 3-4 with 2-3 trailers: the way out of the dock, played backwards, followed by the LQ tracker

REPLAY_KICK = 1e-6      # articulation error at the cusp ... [rad]
REPLAY_TOL = 0.1        # ... may grow to at most this over the reverse [rad] (`_replay_problems`)
EXIT_MAX_ART = 0.6      # the steady articulations of the way out's turn stay below this [rad]


class WayOutShape(NamedTuple):
    """How the witness's way out of the dock is drawn, by trailer count (`WAY_OUT`)."""

    turn: tuple[float, float]      # the turn from the dock's axis onto the aisle [rad], drawn in this range
    settle: tuple[float, float]    # the straight out of the dock, a share of the straightened length
    exit_art: float                # then a straight until every articulation is below this [rad]
    weights: Weights               # the witness's tracker along it, played backwards


# With 2 trailers, a dock square to the aisle.  With 3, a reverse as long amplifies an
# articulation error 2e7-2e8 times (a 1e-10 rad kick; the witness's 100 RK4 steps per node and
# DOP853 at 1e-9 then part by whole radians), so the dock is a sawtooth dock, its axis 0.42-0.55
# rad (24-32 deg) off the aisle's direction, and the way out is short: the reverse is 23-32 m and
# amplifies an error 4.6e4-9.9e4 times (a 1e-6 rad kick, over the 25 yards).  Road trains with
# three drawbar trailers are not backed into square docks, for the same reason.  The way out then ends straighter (0.06 rad against 0.12:
# the tracker starts closer to its reference), and its tracker is softer (0.3 m, 0.3 rad; with
# the default weights a 0.1 rad articulation left at the cusp drove the steering to full lock
# while at rest, and the chain jackknifed within 5 s).
WAY_OUT = {
    2: WayOutShape((math.pi / 2, math.pi / 2), (0.3, 0.7), 0.12, Weights()),
    3: WayOutShape((0.42, 0.55), (0.3, 0.4), 0.06,
                   Weights(lateral=1.0 / 0.3 ** 2, heading=1.0 / 0.3 ** 2, articulation=1.0 / 0.3 ** 2)),
}


def _steady_articulations(p: Vehicle, radius: float) -> np.ndarray | None:
    """Articulations of the steady turn with R0 on a circle of `radius`, or None where a trailer's
    axle would have no circle left.  Body i's hitch, a_i behind its axle, turns on
    sqrt(r_i^2 + a_i^2); trailer i + 1's axle on r_{i+1} = sqrt(r_i^2 + a_i^2 - d_{i+1}^2); the
    articulation is atan(a_i / r_i) + atan(d_{i+1} / r_{i+1})."""
    r, out = radius, []
    for a, d in zip(p.a, p.d):
        r2 = r * r + a * a - d * d
        if r2 <= 1.0:
            return None
        r_next = math.sqrt(r2)
        out.append(math.atan2(a, r) + math.atan2(d, r_next))
        r = r_next
    return np.array(out)


def _exit_radius(p: Vehicle, rng: np.random.Generator) -> float:
    """R0's radius in the way out's turn: 1.0-1.3 times the least radius that the steering allows
    (0.12 rad inside its bound) and at which every steady articulation stays below EXIT_MAX_ART."""
    r = p.d0 / math.tan(p.max_steer - 0.12)
    while True:
        phi = _steady_articulations(p, r)
        if phi is not None and np.max(np.abs(phi)) <= EXIT_MAX_ART:
            break
        r += 0.25
    return float(r * rng.uniform(1.0, 1.3))


def _way_out(rng: np.random.Generator, p: Vehicle, side: float, v: float, length: float, how: WayOutShape) -> dict:
    """A way out of the dock, driven forwards (stable: the trailers follow), in the frame where
    the aisle runs along +x and the dock lies on `side` of it: from the straightened vehicle at
    the origin facing out of the dock (heading -side turn, with the turn drawn from `how.turn`:
    pi/2 for a dock square to the aisle), a straight until the whole vehicle is out (`how.settle`
    of its straightened length), a turn onto the aisle (`_exit_radius`), and a straight until
    every articulation is below `how.exit_art` (found by a first drive; at most 1.5 straightened
    lengths), then to rest.  The witness dict of `_drive`.  Short, because a reverse with 2-3
    trailers is only as long as its re-simulation from the start stays faithful
    (`_replay_problems`)."""
    lo, hi = how.turn
    turn = lo if lo == hi else float(rng.uniform(lo, hi))    # a fixed turn draws nothing (2 trailers)
    s0 = np.array([0.0, 0.0, 0.0, -side * turn] + [0.0] * len(p.d))
    settle = length * float(rng.uniform(*how.settle))
    radius = _exit_radius(p, rng)
    ramp, s_ramp = float(rng.uniform(1.2, 2.0)), float(rng.uniform(1.0, 2.0))
    delta = math.copysign(math.atan(p.d0 / radius), side)
    hold = max(0.0, turn * p.d0 / (v * abs(math.tan(delta))) - s_ramp)
    t_turn = ramp / 2 + settle / v
    t_out = t_turn + 2 * s_ramp + hold                       # the turn ends
    steer = [(0.0, 0.0), (t_turn, 0.0), (t_turn + s_ramp, delta), (t_turn + s_ramp + hold, delta),
             (t_out, 0.0), (t_out + 1.0, 0.0)]

    def drive(tail: float) -> dict:
        t_stop = t_out + tail / v + ramp / 2
        w = _start_witness(s0)
        _drive(p, w, _Leg(_trapezoid(v * (t_stop - ramp), v, ramp), steer))
        return {k: np.array(w[k]) for k in ("t", "X", "U")}

    first = drive(1.5 * length)
    after = first["t"] >= t_out
    straight = after & (np.max(np.abs(first["X"][:, 4:]), axis=1) < how.exit_art)
    k = int(np.argmax(straight)) if straight.any() else len(first["t"]) - 1
    return drive(max(v * (first["t"][k] - t_out), 0.25 * length) + float(rng.uniform(0.3, 1.0)))


def _placed(way: dict, at: np.ndarray) -> dict:
    """The way out turned and moved so that its last pose (R0 and heading) is the pose of `at`."""
    X = way["X"].copy()
    rot = float(at[3] - X[-1, 3])
    c, s_ = math.cos(rot), math.sin(rot)
    rel = X[:, :2] - X[-1, :2]
    X[:, 0] = at[0] + c * rel[:, 0] - s_ * rel[:, 1]
    X[:, 1] = at[1] + s_ * rel[:, 0] + c * rel[:, 1]
    X[:, 3] += rot
    return {"t": way["t"], "X": X, "U": way["U"]}


def _played_backwards(p: Vehicle, way: dict, stand: float) -> tuple[np.ndarray, ...]:
    """The way out in reverse time, as a plan (t, X, u1, u2) that starts after `stand` s at rest:
    the kinematics are driftless (x' = u1 g(x, steer)), so the same states driven at -u1 in
    reverse order are a motion of the model; the servo (steer' = (u2 - steer) / tau) is not
    time-reversible, and the command that retraces the steering backwards is
    u2 = 2 steer - u2_out (clipped to the bound)."""
    t, X, U = way["t"], way["X"][::-1], way["U"][::-1]
    T = float(t[-1])
    m = max(1, round(stand / DT_NODE))                       # whole nodes at rest: t stays an even grid
    tr = np.concatenate([np.arange(m) * DT_NODE, T - t[::-1] + m * DT_NODE])
    u1 = np.concatenate([np.zeros(m), -U[:, 0]])
    u2 = np.concatenate([np.full(m, X[0, 2]), np.clip(2.0 * X[:, 2] - U[:, 1], -p.max_steer, p.max_steer)])
    return tr, np.vstack([np.repeat(X[:1], m, axis=0), X]), u1, u2


# RK4 steps per node of a reverse leg with 2-3 trailers.  Reversing, the articulations are
# open-loop unstable: a verifier that re-simulates the witness's controls from its start
# (../shared/tools/verify_plan.py, DOP853 at 1e-9) meets the integration error of every node grown
# by the instability over the rest of the reverse, so the witness is integrated to near machine
# precision (the step's error falls as its fourth power).
FINE_SUBSTEPS = 100


def _follow(p: Vehicle, w: dict, tracker, limit_s: float) -> None:
    """Append the reverse leg to the witness `w`: the LQ tracker (rtplan.tracker) following its
    reference, one command per node (first-order hold, as `_drive`), until it has stopped at
    the reference's end or `limit_s` has passed; the leg ends at rest."""
    _begin_leg(w, -1.0)
    k0 = len(w["t"]) - 1
    n = int(math.ceil(limit_s / DT_NODE))
    for k in range(1, n + 1):
        u1, u2 = tracker.control(w["X"][-1])
        last = tracker.done or k == n
        # a reverse leg never creeps forwards (the law's along-track term at rest): one cusp
        u = np.array([0.0 if last else min(float(u1), 0.0), float(np.clip(u2, -p.max_steer, p.max_steer))])
        w["X"].append(rk4_interval(p, w["X"][-1], w["U"][-1], u, DT_NODE, FINE_SUBSTEPS))
        w["U"].append(u)
        w["t"].append((k0 + k) * DT_NODE)
        if last:
            break
    while len(w["t"]) - k0 > 2 and w["U"][-1][0] == 0.0 and w["U"][-2][0] == 0.0:
        for key in ("t", "X", "U"):          # the leg ends where it stops (no standing nodes after)
            w[key].pop()


def _draw_by_way_out(rng: np.random.Generator, n: int, kind: str):
    """One attempt with 2-3 drawbar trailers (`_draw`'s result).  Reversing 2-3 trailers needs a
    law that stabilises every articulation; the reverse leg is the LQ tracker of rtplan.tracker
    following a reference that is itself a motion of the model: a way out of the dock, driven
    forwards (`_way_out`) and played backwards (`_played_backwards`).  The forward leg is drawn
    as with one trailer, but its aisle straight is long enough to pass the dock and it ends on
    the aisle's line without a swing; the way out is placed so that it ends where the forward
    leg does (`_placed`): the dock is where it begins."""
    v = drawbar_vehicle(rng, n)
    p, length, s0, side = _rig_and_start(rng, v, n)
    v_r = float(rng.uniform(0.5, 1.0))
    how = WAY_OUT[n]
    way = _way_out(rng, p, side, v_r, length, how)
    along = float(way["X"][-1, 0])                           # the way out's reach along the aisle
    fwd, t_aisle = _forward_leg(rng, p, kind, length, side, aisle_m=along + length + float(rng.uniform(2.0, 6.0)))
    w = _start_witness(s0)
    _drive(p, w, fwd)
    aisle_node = int(round(t_aisle / DT_NODE))
    cusp = w["X"][-1]
    aisle = float(cusp[3])
    placed = _placed(way, cusp)
    ref = Reference.from_states(p, *_played_backwards(p, placed, float(rng.uniform(0.6, 1.5))), weights=how.weights)
    _follow(p, w, Tracker.for_vehicle(ref, p, blend=1.0), ref.duration + 20.0)
    axis = float(placed["X"][0, 3])                          # the goal's heading: the way out's start
    wit, goal, gpoly, problems = _witness_and_goal(rng, p, v, w, aisle_node, kind, axis, _replay_problems)
    return v, p, "drawbar", wit, goal, gpoly, side, aisle, problems


def _replay_problems(p: Vehicle, wit: dict) -> list[str]:
    """Whether a verifier can re-simulate the witness.  ../shared/tools/verify_plan.py and
    rtplan.verify re-simulate a plan's controls from its start; reversing, 2-3 trailers are
    open-loop unstable, so an integrator's error at any node grows over the rest of the reverse,
    and past some length every re-simulation jackknifes, however exactly the witness itself was
    integrated.  Measured here as the growth of a REPLAY_KICK (rad) in each articulation at the
    last cusp, through the witness's own controls (`kernels.simulate_at`): the largest
    articulation change it causes must stay below REPLAY_TOL, a growth of at most
    REPLAY_TOL / REPLAY_KICK.  Such a witness (none other) is a plan anyone can check."""
    t, X, U = wit["t"], wit["X"], wit["U"]
    c = wit["cusps"][-1]
    tc, Uc = np.ascontiguousarray(t[c:] - t[c]), np.ascontiguousarray(U[c:])
    base = K.simulate_at(np.ascontiguousarray(X[c]), tc, Uc, tc, 0.005, p.d0, p.tau, p.a, p.d)
    dev = 0.0
    for j in range(4, X.shape[1]):
        s0 = X[c].copy()
        s0[j] += REPLAY_KICK
        S = K.simulate_at(s0, tc, Uc, tc, 0.005, p.d0, p.tau, p.a, p.d)
        dev = max(dev, float(np.max(np.abs(S[:, 4:] - base[:, 4:]))))
    if dev <= REPLAY_TOL:
        return []
    return [f"the reverse amplifies a {REPLAY_KICK:g} rad articulation error {dev / REPLAY_KICK:.3g} times: "
            f"no verifier can re-simulate it"]


# ---------------------------------------------------------------------------------------------
# 5. checks

def _witness_problems(p: Vehicle, max_speed: float, w: dict, kind: str, axis: float, goal_poly) -> list[str]:
    X, U, out = w["X"], w["U"], []
    if np.max(np.abs(X[:, 2])) > p.max_steer or np.max(np.abs(U[:, 1])) > p.max_steer:
        out.append("steering beyond its bound")
    if np.max(np.abs(U[:, 0])) > max_speed:
        out.append("speed beyond its bound")
    if X.shape[1] > 4 and np.max(np.abs(X[:, 4:])) > p.max_articulation - ART_SPARE:
        out.append(f"articulation {np.max(np.abs(X[:, 4:])):.3f} rad beyond {p.max_articulation - ART_SPARE:.3f}")
    if X.shape[1] > 4 and not all(self_clear(body_polygons(p, s), SELF_GAP, p.fifth_wheel) for s in X):
        out.append("two bodies come closer than the self-collision gap")
    if not w["cusps"] or U[0, 0] != 0.0 or U[-1, 0] != 0.0 or any(U[c, 0] != 0.0 for c in w["cusps"]):
        out.append("no cusp, or a non-zero speed at the start, a cusp or the end")
    herr = abs(_wrap(float(X[-1, 3]) - axis))
    if herr > HEADING_SPARE:
        out.append(f"final heading {herr:.3f} rad off the {kind}'s axis")
    if X.shape[1] > 4 and np.max(np.abs(X[-1, 4:])) > FINAL_ART:
        out.append(f"final articulation {np.max(np.abs(X[-1, 4:])):.3f} rad: the trailer did not straighten")
    inside = shapely.contains_xy(goal_poly, X[:, 0], X[:, 1])
    first = int(np.argmax(inside))
    if not inside.any() or first == 0 or U[first - 1, 0] + U[first, 0] >= 0.0:
        out.append("the witness does not enter the goal in reverse (R0 first inside it while reversing)")
    return out


# ---------------------------------------------------------------------------------------------
# 8. obstacles

def _frame(goal: dict):
    g = np.array([goal["x"], goal["y"]])
    e = np.array([math.cos(goal["heading"]), math.sin(goal["heading"])])
    return g, e, np.array([-e[1], e[0]]), goal["length"] / 2, goal["width"] / 2


def _dock_obstacles(rng, goal: dict, aisle_dir: np.ndarray, aisle_point: np.ndarray, vehicle_width: float) -> list:
    """(polygon, push directions, limit) of a dock's surroundings; e points out of the dock, the
    aisle runs through `aisle_point` along `aisle_dir`."""
    g, e, n, hl, hw = _frame(goal)
    out = []
    t_wall = float(rng.uniform(0.3, 0.5))
    pitch = goal["width"] + 2 * t_wall + float(rng.uniform(0.3, 0.8))
    nb = [int(rng.integers(0, 3)), int(rng.integers(0, 3))]
    span = goal["width"] + 2 * pitch * max(nb) + 4.0
    depth = goal["length"]
    # the building face along the row of docks, or where that would cross the swept path (a
    # sawtooth dock, reverse.WAY_OUT: the aisle passes close behind the row), the dock's own end
    back = [rect(g - e * (hl + 0.15 + 0.6), n, w, 1.2) for w in (span, goal["width"] + 2 * t_wall + 0.3)]
    out.append((tuple(back), (-e,), 3.0))
    pieces = int(rng.integers(2, 4))
    run = depth - float(rng.uniform(0.0, 1.0))
    for sgn in (1, -1):
        for k in range(pieces):
            lo = -hl + k * run / pieces
            seg = run / pieces - 0.35
            c = g + e * (lo + seg / 2) + sgn * n * (hw + 0.15 + t_wall / 2)
            out.append((rect(c, e, seg, t_wall), (sgn * n,), 4.0))
    for sgn, count in zip((1, -1), nb):              # parked boxes in the neighbouring bays
        for k in range(1, count + 1):
            bl = depth - float(rng.uniform(0.5, 2.5))
            bw = float(rng.uniform(vehicle_width - 0.2, vehicle_width + 0.3))
            c = g + sgn * n * k * pitch + e * (-hl + 0.3 + bl / 2)
            out.append((rect(c, e, bl, bw), (sgn * n, -e), 3.0))
    u = np.asarray(aisle_dir, float)
    foot = aisle_point + u * float((g - aisle_point) @ u)      # the dock's foot on the aisle's line
    seg = float(rng.uniform(8.0, 14.0))
    for k in (-1, 0, 1):    # the far side of the aisle: from its line, away from the docks
        out.append((rect(foot + e * 0.75 + u * k * (seg + 0.4), u, seg, 1.5), (e,), 40.0))
    return out


def _parallel_obstacles(rng, goal: dict, side: float, road_point: np.ndarray, vehicle_width: float) -> list:
    """(polygon, push directions, limit) of a kerb slot's surroundings; side: the kerb's side of e;
    the road's lane runs through `road_point` along e."""
    g, e, n, hl, hw = _frame(goal)
    out = [(rect(g + side * n * (hw + 0.15 + 0.75), e, goal["length"] * 4.0, 1.5), (side * n,), 2.0)]
    for sgn in (1, -1):                              # parked vehicles ahead of and behind the slot
        at = hl + float(rng.uniform(0.2, 0.6))
        for _ in range(int(rng.integers(1, 3))):
            lp = float(rng.uniform(3.8, 5.2))
            bw = float(rng.uniform(1.7, min(2.1, goal["width"] - 0.2)))
            c = g + sgn * e * (at + lp / 2) + side * n * (hw - bw / 2)
            out.append((rect(c, e, lp, bw), (sgn * e,), 12.0))
            at += lp + float(rng.uniform(0.6, 1.5))
    foot = road_point + e * float((g - road_point) @ e)
    out.append((rect(foot - side * n * 0.75, e, goal["length"] * 5.0, 1.5), (-side * n,), 20.0))   # the far kerb
    return out


def _push_first_clear(poly: shapely.Polygon, direction, keep: shapely.Geometry, limit: float,
                      step: float = 0.25) -> shapely.Polygon | None:
    """`poly` moved along `direction` by the least offset in [0, limit] that clears `keep`, found
    by a scan in `step`s refined by bisection, plus 1 cm (rounding the vertices to the millimetre
    must not bring it back); None when no offset does.  Unlike hard._push_clear the far end need
    not be clear: the clear offsets may be an interval in the middle (a box between two stretches
    of the swept path)."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    at = lambda o: shapely.affinity.translate(poly, float(d[0] * o), float(d[1] * o))
    blocked, o = None, 0.0
    while o <= limit + 1e-9:
        if not keep.intersects(at(o)):
            if blocked is not None:
                lo, hi = blocked, o
                for _ in range(10):
                    mid = (lo + hi) / 2
                    lo, hi = (lo, mid) if not keep.intersects(at(mid)) else (mid, hi)
                o = hi
            q = at(o + 0.01)
            if not keep.intersects(q):
                return q
        blocked = o
        o += step
    return None


def _place(candidates: list, keep: shapely.Geometry) -> list:
    """Each candidate pushed along the first of its directions that clears `keep` within its
    limit (`_push_first_clear`); dropped if none does.  A candidate may be a tuple of polygons,
    alternatives in turn (the first that can be placed is).  Pieces of the structure may touch
    each other (a dock's walls join)."""
    shapely.prepare(keep)

    def pushed(poly, directions, limit):
        for d in directions:
            q = _push_first_clear(poly, d, keep, limit)
            if q is not None:
                return q
        return None
    placed = []
    for polys, directions, limit in candidates:
        for poly in polys if isinstance(polys, tuple) else (polys,):
            q = pushed(poly, directions, limit)
            if q is not None:
                placed.append(q)
                break
    return placed


# ---------------------------------------------------------------------------------------------
# the family

def _goal_around(rng: np.random.Generator, p: Vehicle, fin: np.ndarray, heading: float) -> tuple[dict, shapely.Polygon]:
    """The goal rectangle along `heading` around the final footprint (module docstring, step 6)."""
    e = np.array([math.cos(heading), math.sin(heading)])
    n = np.array([-e[1], e[0]])
    pts = np.concatenate([np.asarray(b.exterior.coords) for b in body_polygons(p, fin)]) - fin[:2]
    along, across = pts @ e, pts @ n
    m_rear, m_front = float(rng.uniform(0.2, 0.6)), float(rng.uniform(0.3, 1.2))
    m_side = float(rng.uniform(0.2, 0.5))
    rear, front = p.straight_extent()
    lo, hi = along.min() - m_rear, along.max() + m_front
    hi = max(hi, lo + rear + front + 0.6)
    width = max(across.max() - across.min() + 2 * m_side, float(np.max(p.width)) + 0.4)
    c = fin[:2] + e * (lo + hi) / 2 + n * (across.max() + across.min()) / 2
    goal = {"x": float(c[0]), "y": float(c[1]), "heading": float(_wrap(heading)), "length": _r(hi - lo),
            "width": _r(width), "heading_tolerance": _r(rng.uniform(0.25, 0.5))}
    return goal, rect(c, e, goal["length"], goal["width"])


def _rig_and_start(rng: np.random.Generator, v: dict, n: int) -> tuple[Vehicle, float, np.ndarray, float]:
    """Steps 1-2 after the [vehicle] table `v`: its model, straightened length, the start (R0 at
    the origin, any heading, a small steering angle, articulations within 0.2 rad unless that
    makes two bodies touch) and the dock's (kerb's) side of the aisle (+1 left)."""
    p = vehicle_model(v)
    rear, front = p.straight_extent()
    s0 = np.array([0.0, 0.0, float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-math.pi, math.pi))]
                  + [float(rng.uniform(-0.2, 0.2)) for _ in range(n)])
    if not self_clear(body_polygons(p, s0), SELF_GAP, p.fifth_wheel):
        s0[4:] = 0.0
    return p, rear + front, s0, float(rng.choice([-1, 1]))


def _draw(rng: np.random.Generator, n: int, kind: str, vehicle: str | None = None):
    """One attempt: vehicle, start, witness and goal, and the witness's problems.  `vehicle`
    ("drawbar" or "semi" with one trailer) replaces the drawn kind of vehicle, the draw itself
    kept, so that the rest of the yard is drawn as without it."""
    if n >= 2:
        return _draw_by_way_out(rng, n, kind)
    which = ("semi" if rng.random() < 0.5 else "drawbar") if n else ("van" if rng.random() < 0.35 else "car")
    which = vehicle or which
    v = _vehicle(rng, which)
    p, length, s0, side = _rig_and_start(rng, v, n)
    fwd, t_aisle = _forward_leg(rng, p, kind, length, side)
    w = _start_witness(s0)
    _drive(p, w, fwd)
    aisle_node = len(w["X"]) - 1 if kind == "parallel" else int(round(t_aisle / DT_NODE))
    aisle = float(w["X"][aisle_node][3])
    v_r = -float(rng.uniform(0.5, 1.0))
    ref, dist = _reverse_reference(rng, p, kind, w["X"][-1], side, aisle, length)
    _drive(p, w, _Leg(_trapezoid(dist, v_r, float(rng.uniform(1.2, 2.0)), float(rng.uniform(0.6, 1.5))),
                      law=_tracker_for(p, ref, v_r)))
    if kind == "parallel" and rng.random() < 0.4:    # a short forward correction: a second cusp
        fdist, fv = float(rng.uniform(0.3, 1.2)), float(rng.uniform(0.4, 0.6))
        _drive(p, w, _Leg(_trapezoid(fdist, fv, 1.0, float(rng.uniform(0.5, 1.0))), steer=[(0.0, 0.0), (1.0, 0.0)]))
    axis = aisle if kind == "parallel" else aisle - side * math.pi / 2      # the goal's heading (the front's)
    wit, goal, gpoly, problems = _witness_and_goal(rng, p, v, w, aisle_node, kind, axis)
    return v, p, which, wit, goal, gpoly, side, aisle, problems


def _witness_and_goal(rng: np.random.Generator, p: Vehicle, v: dict, w: dict, aisle_node: int, kind: str,
                      axis: float, more_checks=None):
    """Steps 5-6 of one attempt: the driven witness `w` as arrays, the goal round its final
    footprint along `axis`, and its problems (`_witness_problems`, then `more_checks(p, wit)`
    where given, then the final footprint inside the goal)."""
    wit = {"t": np.array(w["t"]), "X": np.array(w["X"]), "U": np.array(w["U"]), "cusps": list(w["cusps"]),
           "aisle_node": aisle_node}
    goal, gpoly = _goal_around(rng, p, wit["X"][-1], axis)
    problems = _witness_problems(p, v["max_speed"], wit, kind, axis, gpoly)
    if more_checks is not None:
        problems += more_checks(p, wit)
    if not all(gpoly.buffer(-GOAL_SPARE).contains(b) for b in body_polygons(p, wit["X"][-1])):
        problems.append("the witness's final footprint is not inside the goal")
    return wit, goal, gpoly, problems


def _check_args(n_trailers, kind, vehicle=None) -> None:
    if n_trailers is not None and (isinstance(n_trailers, bool) or n_trailers not in TRAILERS):
        raise ValueError(f"n_trailers must be 0, 1, 2 or 3 for a reverse yard, got {n_trailers!r}")
    if kind is not None and kind not in KINDS:
        raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
    if kind == "parallel" and n_trailers:
        raise ValueError("kind parallel takes no trailer (n_trailers = 0)")
    if vehicle is not None and (vehicle not in ("drawbar", "semi") or n_trailers != 1):
        raise ValueError(f"vehicle may be drawbar or semi, with one trailer; got {vehicle!r} with {n_trailers!r}")


def reverse_yard(seed: int, n_trailers: int | None = None, kind: str | None = None,
                 vehicle: str | None = None) -> ReverseYard:
    """One yard of the reverse family (the module docstring says how it is built); `vehicle`
    chooses drawbar or semi with one trailer."""
    _check_args(n_trailers, kind, vehicle)
    rng = np.random.default_rng([int(seed), 0x5E7E])
    n = int(rng.integers(0, 2)) if n_trailers is None else int(n_trailers)
    if kind == "parallel":
        n = 0                   # a parallel slot takes a car or a van
    if kind is None:
        kind = "dock" if n else str(rng.choice(KINDS))
    _check_args(n, kind)
    for attempt in range(1, ATTEMPTS + 1):
        v, p, which, w, goal, gpoly, side, aisle, problems = _draw(rng, n, kind, vehicle)
        if not problems:
            break
    X = w["X"]
    # 7. the corridor
    swept, c_narrow, c_clutter, corridor, keep = witness_corridor(rng, p, X, gpoly, (0.4, 0.7))
    # 8. obstacles
    u = np.array([math.cos(aisle), math.sin(aisle)])
    line = X[w["aisle_node"], :2]          # a point of the aisle (road) the forward leg drove along
    width = float(np.max(p.width))
    cands = (_dock_obstacles(rng, goal, u, line, width) if kind == "dock"
             else _parallel_obstacles(rng, goal, side, line, width))
    obstacles = [q for q in _place(cands, keep) if not q.intersects(keep)]
    ws = workspace_around(rng, swept)
    scatter_clutter(rng, ws, keep.union(swept.buffer(c_clutter)), obstacles, int(rng.integers(3, 10)))
    # 9. the workspace starts at (0, 0)
    obs, X, goal, dx, dy = shift_to_origin(ws, obstacles, keep, X, goal)
    label = {"car": "car", "van": "van", "drawbar": "truck + drawbar trailer", "semi": "tractor + semi-trailer"}[which]
    doc = yard_document(f"reverse yard {seed} ({label}, {kind})", "any", v, X, goal, ws, obs)
    return ReverseYard(doc, kind, which, not problems, attempt, {"t": w["t"], "X": X, "U": w["U"]}, w["cusps"],
                       shapely.affinity.translate(corridor, dx, dy), shapely.affinity.translate(swept, dx, dy),
                       problems)


def reverse_scenario(seed: int, n_trailers: int | None = None) -> dict:
    """The scenario document of `reverse_yard(seed, n_trailers)`."""
    return reverse_yard(seed, n_trailers).doc


def reverse_scenarios(count: int, seed: int = 0) -> list[dict]:
    """`count` scenarios, trailers cycling 0, 1 (the robustness bench's seeds)."""
    return [reverse_scenario(seed * 100_000 + i, i % 2) for i in range(count)]
