"""Is a plan the same whatever the machine's load?  Plans each scenario in a fresh process, once
as it is and once beside CPU hogs (busy processes, one per core by default), and compares the
plan files bit for bit: status, message, every trajectory array and the phases' figures but
their seconds.

    python bench/reproducible.py [SCENARIO ...] [--hogs 2] [--pad]

Without scenarios: every example.  `--pad` also changes the environment's size in the second
run, which moves the process's heap and so the alignment of numpy's buffers (BLAS kernels may
round differently on other alignments).  Exit 0 when every pair is identical.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _hog(stop) -> None:
    x = 0
    while not stop.is_set():
        for _ in range(100_000):
            x += 1


def _plan(scenario: Path, out: Path, env: dict) -> dict:
    cmd = [sys.executable, "-m", "rtplan", "plan", str(scenario), "-o", str(out)]
    out.unlink(missing_ok=True)
    r = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, check=False)
    if not out.exists():
        raise SystemExit(f"{scenario.name}: no plan file (exit {r.returncode}): {r.stderr.strip()[-300:]}")
    return json.loads(out.read_text())


def comparable(doc: dict) -> dict:
    """The plan without what may differ between identical runs (wall-clock seconds)."""
    doc = json.loads(json.dumps(doc))
    doc.get("metrics", {}).pop("total_seconds", None)
    doc.get("metrics", {}).pop("phase_seconds", None)
    doc.get("metrics", {}).pop("compile_seconds", None)
    for p in doc.get("phases", []):
        p.pop("seconds", None)
    return doc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", type=Path)
    ap.add_argument("--hogs", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--pad", action="store_true")
    args = ap.parse_args(argv)
    scenarios = args.scenarios or sorted((REPO / "examples").glob("*.toml"))
    bad = 0
    with tempfile.TemporaryDirectory() as tmp:
        print(f"{'scenario':32s} {'status':8s} {'idle s':>7s} {'loaded s':>8s}  identical")
        for sc in scenarios:
            env = dict(os.environ)
            t0 = time.perf_counter()
            a = _plan(sc, Path(tmp) / "a.json", env)
            t_idle = time.perf_counter() - t0
            stop = mp.Event()
            hogs = [mp.Process(target=_hog, args=(stop,), daemon=True) for _ in range(args.hogs)]
            for h in hogs:
                h.start()
            env2 = dict(env, RTPLAN_PAD="x" * 4099) if args.pad else env
            try:
                t0 = time.perf_counter()
                b = _plan(sc, Path(tmp) / "b.json", env2)
                t_hog = time.perf_counter() - t0
            finally:
                stop.set()
                for h in hogs:
                    h.join()
            same = comparable(a) == comparable(b)
            bad += not same
            print(f"{sc.name:32s} {a['status']:8s} {t_idle:7.1f} {t_hog:8.1f}  {'yes' if same else 'NO'}", flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
