"""What a finished study table says: three PNG plots beside it and a short text summary.

    <table stem>-ok-rate.png   share of `ok` plans for each value of each varied key (the trailer
                               count when nothing is varied), with the number of plans per bar
    <table stem>-times.png     planning-time histogram by status, and seconds per phase
    <table stem>-metrics.png   distributions of the ok plans' metrics
    <table stem>-summary.txt   the summary `summary_text` prints
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

STATUS_COLOURS = {"ok": "tab:green", "failed": "tab:red", "infeasible": "tab:orange", "invalid": "tab:purple",
                  "error": "black", "timeout": "tab:gray"}
METRICS = [("distance_m", "distance [m]"), ("driving_time_s", "driving time [s]"),
           ("min_clearance_m", "min clearance [m]"), ("cumulative_steer_change_rad", "steer change [rad]"),
           ("max_articulation_rad", "max articulation [rad]"), ("cost", "final cost")]


def _var_keys(df) -> list[str]:
    keys = [c for c in df.columns if c.startswith("var.")]
    return keys or (["trailers"] if "trailers" in df.columns else [])


def _label(v) -> str:
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def ok_rates(df) -> dict[str, list[tuple[str, int, int]]]:
    """{key: [(value label, ok count, plans), ...]} for every varied key."""
    out = {}
    for k in _var_keys(df):
        rows = []
        for val, grp in df.groupby(k, dropna=False, sort=True):
            rows.append((_label(val), int((grp["status"] == "ok").sum()), int(len(grp))))
        out[k.removeprefix("var.")] = rows
    return out


def _pct(a: int, b: int) -> str:
    """"a/b (p %)", with a decimal where rounding would read 100 % for a failure (199/200) or
    0 % for a success."""
    if not b:
        return "0/0"
    p = 100.0 * a / b
    text = f"{p:.0f}"
    if (text == "100" and a < b) or (text == "0" and a > 0):
        text = f"{p:.1f}"
    return f"{a}/{b} ({text} %)"


def summary_text(df, name: str = "", outcome=None) -> str:
    """A few lines: outcomes, times, throughput of this run, memory per worker, ok rate by variation."""
    n = len(df)
    counts = df["status"].value_counts().to_dict()
    lines = [f"study {name!r}: {n} plans - " + ", ".join(f"{counts[s]} {s}" for s in STATUS_COLOURS if s in counts)]
    ok = df[df["status"] == "ok"]
    lines.append(f"ok: {_pct(len(ok), n)}; dense check passed: {int(df['verified'].fillna(False).astype(bool).sum())}")
    iv = df["independent_verified"].dropna() if "independent_verified" in df else []
    if len(iv):
        lines.append(f"independent verifier accepted {_pct(int(iv.astype(bool).sum()), len(iv))} of the ok plans it checked")
    secs = df["total_seconds"].dropna()
    if len(secs):
        lines.append(f"planning time: median {secs.median():.2f} s, 90th percentile {secs.quantile(0.9):.2f} s, "
                     f"worst {secs.max():.2f} s (all rows with a planner result)")
    if outcome is not None:
        tpm = outcome.tasks_per_minute
        nw = outcome.workers
        lines.append(f"this run: {outcome.new_rows} plans in {outcome.wall_s:.1f} s on {nw} worker{'s' if nw != 1 else ''}"
                     + (f" = {tpm:.1f} plans/minute" if tpm else "")
                     + f"; {outcome.skipped} already done (--resume), {outcome.resubmitted} attempts repeated")
    if "peak_rss_mib" in df and df["peak_rss_mib"].notna().any():
        per = df.groupby(["hostname", "worker_pid"])["peak_rss_mib"].max()
        lines.append(f"peak memory per worker process: max {per.max():.0f} MiB, median {per.median():.0f} MiB "
                     f"({len(per)} processes)")
    for k, rows in ok_rates(df).items():
        lines.append(f"ok by {k}: " + ", ".join(f"{v}: {_pct(a, b)}" for v, a, b in rows))
    bad = df[df["status"].isin(["error", "timeout"])]
    for _, r in bad.head(3).iterrows():
        lines.append(f"{r['status']} ({r['base']}): {str(r['message'])[:160]}")
    return "\n".join(lines)


def plot_ok_rates(df, path: Path) -> None:
    import matplotlib.pyplot as plt
    rates = ok_rates(df)
    keys = list(rates) or ["(none)"]
    fig, axes = plt.subplots(1, len(keys), figsize=(max(4.5, 3.6 * len(keys)), 3.6), squeeze=False,
                             constrained_layout=True)
    for ax, k in zip(axes[0], keys):
        rows = rates.get(k, [])
        x = np.arange(len(rows))
        share = [a / b if b else 0 for _, a, b in rows]
        ax.bar(x, share, color="tab:green")
        for xi, (_, a, b) in zip(x, rows):
            ax.text(xi, min(a / b if b else 0, 0.92) + 0.03, f"{a}/{b}", ha="center", fontsize=8)
        ax.set_xticks(x, [v for v, _, _ in rows], rotation=30 if len(rows) > 4 else 0, fontsize=8)
        ax.set_ylim(0, 1.08)
        ax.set_xlabel(k)
        ax.set_ylabel("share ok")
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle("ok rate by variation", fontsize=10)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_times(df, path: Path) -> None:
    import matplotlib.pyplot as plt
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    secs = df["total_seconds"]
    if secs.notna().any():
        bins = np.histogram_bin_edges(secs.dropna(), bins=min(30, max(5, int(secs.notna().sum() ** 0.5) * 2)))
        data, labels, cols = [], [], []
        for s, c in STATUS_COLOURS.items():
            v = secs[(df["status"] == s) & secs.notna()]
            if len(v):
                data.append(v.to_numpy())
                labels.append(f"{s} ({len(v)})")
                cols.append(c)
        a1.hist(data, bins=bins, stacked=True, color=cols, label=labels)
        a1.legend(fontsize=8)
    a1.set_xlabel("planning time [s]")
    a1.set_ylabel("plans")
    a1.set_title("planning time", fontsize=10)
    phases = [f"phase{i}_s" for i in range(1, 7)]
    data = [df[p].dropna().to_numpy() for p in phases]
    keep = [i for i, d in enumerate(data) if len(d)]
    if keep:
        a2.boxplot([data[i] for i in keep], tick_labels=[str(i + 1) for i in keep])
    a2.set_xlabel("phase")
    a2.set_ylabel("seconds")
    a2.set_title("seconds per phase (all refinement rounds of phase 6)", fontsize=10)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_metrics(df, path: Path) -> None:
    import matplotlib.pyplot as plt
    ok = df[df["status"] == "ok"]
    fig, axes = plt.subplots(2, 3, figsize=(10, 5.5), constrained_layout=True)
    for ax, (col, label) in zip(axes.ravel(), METRICS):
        v = ok[col].dropna() if col in ok else []
        if len(v):
            ax.hist(v, bins=min(20, max(4, len(v) // 2)), color="tab:blue")
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    fig.suptitle(f"metrics of the {len(ok)} ok plans", fontsize=10)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_report(table: Path, name: str = "", outcome=None) -> tuple[str, list[Path]]:
    """Plots and summary beside `table`; returns (summary text, files written)."""
    import matplotlib
    matplotlib.use("Agg")
    import pandas as pd
    table = Path(table)
    df = pd.read_parquet(table)
    stem = table.with_suffix("")
    files = [Path(f"{stem}-ok-rate.png"), Path(f"{stem}-times.png"), Path(f"{stem}-metrics.png")]
    plot_ok_rates(df, files[0])
    plot_times(df, files[1])
    plot_metrics(df, files[2])
    text = summary_text(df, name, outcome)
    files.append(Path(f"{stem}-summary.txt"))
    files[-1].write_text(text + "\n")
    return text, files

