"""Animate a plan: every body moving over the yard with its trail, cursors on speed and steering.

Frames are taken at the sampled instants ``0, dt, 2 dt, ...`` and the plan's last time, where
``dt = speed / fps`` seconds of the plan per frame (`sample_times`).  The vehicle's state at an
instant is the motion the plan's controls produce from the scenario's start (the dense check's
re-simulation, `verify.resimulate`); at the nodes of an `ok` plan that is the plan file's own
states.  Left: obstacles, workspace, goal area, each body as a filled rectangle and the trail of
its axle point so far.  Right: speed and steering against time with a cursor at the frame's time.
Frames are drawn with matplotlib blitting (the still parts once, the moving artists per frame);
GIF through Pillow; MP4 by piping the frames to ffmpeg when it is installed.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from . import kernels as K
from .planfile import PlanData
from .plot import COLOURS, axle_points, draw_yard
from .scenario import Scenario


def sample_times(t_end: float, fps: float = 10.0, speed: float = 1.0) -> np.ndarray:
    """Instants of the frames: every speed/fps seconds from 0, and t_end itself."""
    dt = speed / fps
    ts = np.arange(0.0, t_end, dt)
    if t_end - ts[-1] > 1e-9 * max(1.0, t_end):
        ts = np.append(ts, t_end)
    else:
        ts[-1] = t_end
    return ts


def states_at(scenario: Scenario, plan: PlanData, times: np.ndarray) -> np.ndarray:
    """(m, ns) states at `times`: the plan's controls re-simulated from the scenario's start."""
    from .verify import resimulate
    try:
        return resimulate(scenario, plan.t, plan.speed, plan.steer_command, np.asarray(times, float))
    except RuntimeError:        # cannot integrate: show the nodes, linearly interpolated
        return np.column_stack([np.interp(times, plan.t, plan.X[:, j]) for j in range(plan.X.shape[1])])


class Animator:
    """The figure of one animation; `draw(k)` shows frame k."""

    def __init__(self, scenario: Scenario, plan: PlanData, times: np.ndarray, dpi: float = 80.0):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.patches import Polygon

        self.scenario, self.plan, self.times = scenario, plan, np.asarray(times, float)
        v = scenario.vehicle
        self.states = states_at(scenario, plan, self.times)
        self.rects = np.stack([K.footprints(s, v.a, v.d, v.back, v.front, v.width) for s in self.states])
        self.axles = np.stack([axle_points(s, v) for s in self.states])           # (m, n_bodies, 2)
        nb = self.rects.shape[1]

        fig = plt.figure(figsize=(12, 5.4), dpi=dpi)
        self.fig = fig
        ax = fig.add_axes([0.05, 0.09, 0.55, 0.82])
        self.ax = ax
        draw_yard(ax, scenario, face="0.6", edge="0.25", goal_lw=1.8)
        pts = self.rects.reshape(-1, 2)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        if scenario.workspace is not None:
            lo = np.minimum(lo, [scenario.workspace[0], scenario.workspace[2]])
            hi = np.maximum(hi, [scenario.workspace[1], scenario.workspace[3]])
        pad = 0.02 * float(np.max(hi - lo))
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("X [m]")
        ax.set_ylabel("Y [m]")
        names = ["truck"] + [f"trailer {i + 1}" for i in range(v.n_trailers)]
        self.trails = [ax.plot([], [], "-", color=COLOURS[b], lw=1.4, label=f"{names[b]} (trail of its axle)")[0]
                       for b in range(nb)]
        self.bodies = [ax.add_patch(Polygon(self.rects[0, b], closed=True, fc=COLOURS[b], alpha=0.5, ec=COLOURS[b],
                                            lw=1.5)) for b in range(nb)]
        ax.plot(*scenario.start[:2], "kx", ms=8, mew=2)
        ax.legend(loc="best", fontsize=7, framealpha=0.85)
        self.title = ax.set_title("", fontsize=10)

        t = plan.t
        a1 = fig.add_axes([0.68, 0.56, 0.30, 0.35])
        a1.plot(t, plan.speed, "-", color="tab:blue", lw=1.3)
        a1.set_ylabel("speed u1 [m/s]")
        a1.grid(alpha=0.3)
        a2 = fig.add_axes([0.68, 0.09, 0.30, 0.35], sharex=a1)
        a2.plot(t, plan.X[:, 2], "-", color="tab:green", lw=1.3, label="steering phi0")
        a2.plot(t, plan.steer_command, "--", color="tab:olive", lw=1.0, label="command u2")
        a2.set_xlabel("t [s]")
        a2.set_ylabel("[rad]")
        a2.legend(fontsize=7, loc="best")
        a2.grid(alpha=0.3)
        self.cursors = [a.axvline(0.0, color="k", lw=1.0) for a in (a1, a2)]
        self.dots = [a1.plot([], [], "o", color="tab:blue", ms=5)[0], a2.plot([], [], "o", color="tab:green", ms=5)[0]]
        self.moving = self.bodies + self.trails + self.cursors + self.dots + [self.title]
        for art in self.moving:
            art.set_animated(True)
        # draw everything that stays once (this also fixes the equal-aspect box, so pixel positions
        # are final); a frame restores it and draws only the moving artists on top
        self.fig.canvas.draw()
        self.background = self.fig.canvas.copy_from_bbox(self.fig.bbox)

    def draw(self, k: int) -> list:
        """Move every artist to frame k; the artists changed."""
        tk = float(self.times[k])
        for b, (body, trail) in enumerate(zip(self.bodies, self.trails)):
            body.set_xy(self.rects[k, b])
            trail.set_data(self.axles[: k + 1, b, 0], self.axles[: k + 1, b, 1])
        for c in self.cursors:
            c.set_xdata([tk, tk])
        self.dots[0].set_data([tk], [np.interp(tk, self.plan.t, self.plan.speed)])
        self.dots[1].set_data([tk], [self.states[k, 2]])
        status = self.plan.status
        self.title.set_text(f"{self.scenario.name}   t = {tk:5.1f} s of {self.times[-1]:.1f} s"
                            + ("" if status == "ok" else f"   (plan status: {status})"))
        return self.moving

    def frame(self, k: int) -> np.ndarray:
        """Frame k as an RGB image (rows, columns, 3), uint8."""
        canvas = self.fig.canvas
        canvas.restore_region(self.background)
        for art in self.draw(k):
            self.fig.draw_artist(art)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def pixel(self, xy) -> np.ndarray:
        """Image (column, row) of yard points (x, y), row 0 at the top."""
        p = self.ax.transData.transform(np.atleast_2d(xy))
        h = self.fig.canvas.get_width_height()[1]
        return np.column_stack([p[:, 0], h - p[:, 1]])

    def close(self) -> None:
        import matplotlib.pyplot as plt
        plt.close(self.fig)


def write_frames(frames, out: Path, fps: float, size: tuple[int, int]) -> None:
    """Encode RGB frames: a GIF with Pillow, an MP4 by piping raw frames to ffmpeg."""
    if out.suffix.lower() == ".gif":
        from PIL import Image
        # one palette for all frames (from the last, where every trail is drawn): small files, no flicker
        pal = Image.fromarray(frames[-1]).quantize(colors=96, method=Image.Quantize.MEDIANCUT)
        imgs = [Image.fromarray(f).quantize(palette=pal, dither=Image.Dither.NONE) for f in frames]
        imgs[0].save(out, save_all=True, append_images=imgs[1:], duration=round(1000.0 / fps), loop=0)
        return
    import subprocess
    w, h = size
    cmd = ["ffmpeg", "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{w}x{h}",
           "-r", f"{fps:g}", "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p", str(out)]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE)
    try:
        for f in frames:
            proc.stdin.write(f.tobytes())
    finally:
        proc.stdin.close()
        if proc.wait() != 0:
            raise RuntimeError(f"ffmpeg failed writing {out} (exit {proc.returncode})")


def animate(scenario: Scenario, plan: PlanData, out: str | Path, fps: float = 10.0, speed: float = 1.0,
            dpi: float = 80.0) -> int:
    """Write the animation to `out` (.gif, or .mp4 with ffmpeg); returns the number of frames."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"{out}: the animation must be a .gif or .mp4 file")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise RuntimeError("ffmpeg is not installed: write a .gif instead")
    times = sample_times(float(plan.t[-1]), fps, speed)
    an = Animator(scenario, plan, times, dpi)
    try:
        frames = [an.frame(k) for k in range(len(times))]
        write_frames(frames, out, fps, an.fig.canvas.get_width_height())
    finally:
        an.close()
    return len(times)


def render_frame(scenario: Scenario, plan: PlanData, at: float, out: str | Path, fps: float = 10.0,
                 speed: float = 1.0, dpi: float = 80.0) -> float:
    """One frame of the animation as a PNG: the sampled instant nearest `at` seconds; returns it."""
    from PIL import Image
    times = sample_times(float(plan.t[-1]), fps, speed)
    k = int(np.argmin(np.abs(times - at)))
    an = Animator(scenario, plan, times, dpi)
    try:
        Image.fromarray(an.frame(k)).save(out, optimize=True)
    finally:
        an.close()
    return float(times[k])
