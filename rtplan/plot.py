"""Plot a plan as the paper's Figures 5 and 7 do: the yard with every body's trajectory and
footprints at intervals (left), speed and steering against time (right).

What we added: stretches driven in reverse are dashed, forward ones solid, and every cusp (a
stop where the direction changes) is marked."""
from __future__ import annotations

import numpy as np

from . import kernels as K
from .scenario import Scenario
from .verify import cusp_nodes

COLOURS = ["tab:blue", "tab:orange", "tab:green", "tab:purple"]


def plot_plan(scenario: Scenario, doc: dict, path: str, dense_states: np.ndarray | None = None,
              footprints_every: int = 4, dense_t: np.ndarray | None = None) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    tr = doc["trajectory"]
    v = scenario.vehicle
    X = np.column_stack([tr["x"], tr["y"], tr["steer"], tr["heading"]] + [np.asarray(a) for a in tr["articulation"]])
    t = np.asarray(tr["t"])
    fig = plt.figure(figsize=(13, 6.5), constrained_layout=True)
    gs = fig.add_gridspec(2, 2, width_ratios=[1.7, 1])
    ax = fig.add_subplot(gs[:, 0])
    draw_yard(ax, scenario)
    S, tS = (dense_states, dense_t) if dense_states is not None and dense_t is not None else (X, t)
    axles = np.stack([axle_points(s, v) for s in S])          # (m, n_bodies, 2)
    names = ["truck"] + [f"trailer {i + 1}" for i in range(v.n_trailers)]
    speed = np.asarray(tr["speed"], float)
    cusps = cusp_nodes(speed)
    # direction of every piece between samples: the sign of the speed at its middle
    mid = np.interp(0.5 * (tS[1:] + tS[:-1]), t, speed)
    reverse = mid < 0
    cuts = np.flatnonzero(np.diff(reverse.astype(int))) + 1          # where the direction changes
    runs = list(zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [len(reverse)]])))
    for b in range(axles.shape[1]):
        labelled = set()
        for lo, hi in runs:                    # one polyline per run of one direction (samples lo..hi)
            back = bool(reverse[lo])
            label = f"trajectory of {names[b]}" + (" (reverse)" if back else "")
            ax.plot(axles[lo:hi + 1, b, 0], axles[lo:hi + 1, b, 1], "--" if back else "-", color=COLOURS[b], lw=1.5,
                    label=None if label in labelled else label)
            labelled.add(label)
    if cusps.size:
        ax.plot(X[cusps, 0], X[cusps, 1], "D", color="black", ms=7, mfc="yellow", label=f"cusps ({cusps.size})")
    for k in list(range(0, len(X), footprints_every)) + [len(X) - 1]:
        rects = K.footprints(X[k], v.a, v.d, v.back, v.front, v.width)
        for b, r in enumerate(rects):
            ax.add_patch(Polygon(r, closed=True, fill=False, ec=COLOURS[b], lw=0.8, alpha=0.8))
    ax.plot(*scenario.start[:2], "kx", ms=10, mew=2)
    ax.set_aspect("equal")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_title(f"{scenario.name}\nstatus: {doc['status']}", fontsize=10)
    ax.legend(loc="lower right", fontsize=8)
    a1 = fig.add_subplot(gs[0, 1])
    a1.plot(t, tr["speed"], "o-", ms=3)
    if cusps.size:
        a1.plot(t[cusps], speed[cusps], "D", color="black", mfc="yellow", ms=6)
    a1.axhline(0.0, color="0.5", lw=0.8)
    a1.set_ylabel("u1 [m/s]  (< 0: reverse)")
    a1.grid(alpha=0.3)
    a2 = fig.add_subplot(gs[1, 1], sharex=a1)
    a2.plot(t, tr["steer"], "o-", ms=3, label="steering x3")
    a2.plot(t, tr["steer_command"], "--", lw=1, label="command u2")
    a2.set_xlabel("t [s]")
    a2.set_ylabel("[rad]")
    a2.legend(fontsize=8)
    a2.grid(alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def draw_yard(ax, scenario: Scenario, face: str = "0.55", edge: str = "0.2", goal_lw: float = 2.0) -> None:
    """The obstacles, the goal area and the workspace border of `scenario` on the axes `ax`."""
    from matplotlib.patches import Polygon
    for o in scenario.obstacles:
        ax.add_patch(Polygon(o, closed=True, fc=face, ec=edge))
    ax.add_patch(Polygon(scenario.goal.polygon(), closed=True, fill=False, ec="red", lw=goal_lw, label="goal area"))
    if scenario.workspace is not None:
        x0, x1, y0, y1 = scenario.workspace
        ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], "k-", lw=1)


def axle_points(s: np.ndarray, v) -> np.ndarray:
    """Axle points R_0..R_N of one state (the points whose trajectories the paper plots)."""
    pts = [s[:2].copy()]
    th = s[3]
    for i in range(v.n_trailers):
        q = pts[-1] - v.a[i] * np.array([np.cos(th), np.sin(th)])
        th = th - s[4 + i]
        pts.append(q - v.d[i] * np.array([np.cos(th), np.sin(th)]))
    return np.array(pts)
