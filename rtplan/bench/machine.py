"""What machine a benchmark ran on: CPU, memory, OS and the numeric stack.

Everything is read from files under `root` (default "/") so the tests can hand it sample /proc
and /sys trees of a Raspberry Pi 4, a Pi 5 and an x86 box.  On a Raspberry Pi, /proc/cpuinfo
has no "model name": the board comes from /proc/device-tree/model (NUL-terminated) and the core
from the ARM "CPU part" number.
"""
from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

# ARM Ltd. (implementer 0x41) part numbers -> core names
ARM_PARTS = {
    "0xd03": "Cortex-A53", "0xd04": "Cortex-A35", "0xd05": "Cortex-A55", "0xd07": "Cortex-A57",
    "0xd08": "Cortex-A72", "0xd09": "Cortex-A73", "0xd0a": "Cortex-A75", "0xd0b": "Cortex-A76",
    "0xd0c": "Neoverse-N1", "0xd0d": "Cortex-A77", "0xd40": "Neoverse-V1", "0xd41": "Cortex-A78",
    "0xd44": "Cortex-X1", "0xd46": "Cortex-A510", "0xd47": "Cortex-A710", "0xd48": "Cortex-X2",
    "0xd49": "Neoverse-N2", "0xd4f": "Neoverse-V2",
}


def _read(root: Path, rel: str) -> str | None:
    try:
        return (root / rel.lstrip("/")).read_bytes().decode("utf-8", "replace")
    except OSError:
        return None


def parse_cpuinfo(text: str) -> dict:
    """Fields of the first processor block plus the board-wide lines, and the processor count."""
    info: dict = {}
    count = 0
    for line in text.splitlines():
        if ":" not in line:
            continue
        k, _, v = line.partition(":")
        k, v = k.strip(), v.strip()
        if k == "processor":
            count += 1
            continue
        info.setdefault(k, v)
    info["_processors"] = count
    return info


def cpu_facts(root: str | Path = "/") -> dict:
    root = Path(root)
    info = parse_cpuinfo(_read(root, "/proc/cpuinfo") or "")
    board = _read(root, "/proc/device-tree/model")
    board = board.rstrip("\x00\n ") if board else info.get("Model")
    model = info.get("model name") or info.get("Processor")
    part = info.get("CPU part")
    core = ARM_PARTS.get(part.lower()) if part and info.get("CPU implementer", "").lower() == "0x41" else None
    if not model:
        model = " ".join(x for x in (board, f"({core})" if core else None) if x) or None
    freq = {}
    for key, rel in (("cur_mhz", "scaling_cur_freq"), ("max_mhz", "cpuinfo_max_freq")):
        v = _read(root, f"/sys/devices/system/cpu/cpu0/cpufreq/{rel}")
        if v and v.strip().isdigit():
            freq[key] = int(v.strip()) / 1000.0
    if "cur_mhz" not in freq and info.get("cpu MHz"):
        try:
            freq["cur_mhz"] = float(info["cpu MHz"])
        except ValueError:
            pass
    gov = _read(root, "/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor")
    return {
        "model": model, "board": board, "core": core, "cpu_part": part,
        "cores": info["_processors"] or None, "frequency_mhz": freq or None,
        "governor": gov.strip() if gov else None,
    }


def memory_gib(root: str | Path = "/") -> float | None:
    text = _read(Path(root), "/proc/meminfo") or ""
    for line in text.splitlines():
        if line.startswith("MemTotal:"):
            return round(int(line.split()[1]) / 1024 ** 2, 2)
    return None


def os_name(root: str | Path = "/") -> str | None:
    text = _read(Path(root), "/etc/os-release") or ""
    for line in text.splitlines():
        if line.startswith("PRETTY_NAME="):
            return line.split("=", 1)[1].strip().strip('"')
    return None


def _version(mod: str) -> str | None:
    try:
        from importlib.metadata import version
        return version(mod)
    except Exception:
        return None


def blas() -> str | None:
    """The BLAS numpy uses (threadpoolctl when present, else numpy's build config)."""
    try:
        from threadpoolctl import threadpool_info
        libs = [f"{i.get('internal_api')} {i.get('version')} ({i.get('threading_layer', '?')}, {i.get('num_threads')} threads)"
                for i in threadpool_info() if i.get("user_api") == "blas"]
        if libs:
            return "; ".join(libs)
    except Exception:
        pass
    try:
        import numpy as np
        cfg = np.show_config(mode="dicts")
        b = cfg.get("Build Dependencies", {}).get("blas", {})
        return f"{b.get('name')} {b.get('version')}".strip() or None
    except Exception:
        return None


def git_commit() -> str | None:
    here = Path(__file__).resolve().parent
    try:
        r = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        return r.stdout.strip() or None if r.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def cpu_flags(root: str | Path = "/") -> list[str] | None:
    """The first processor's feature flags (x86 `flags`, ARM `Features`), sorted."""
    info = parse_cpuinfo(_read(Path(root), "/proc/cpuinfo") or "")
    text = info.get("flags") or info.get("Features")
    return sorted(text.split()) if text else None


def load_average(root: str | Path = "/") -> list[float] | None:
    """1, 5 and 15 minute load averages: a busy machine times slower than its score says."""
    text = _read(Path(root), "/proc/loadavg")
    try:
        return [float(x) for x in text.split()[:3]] if text else None
    except ValueError:
        return None


def throttled() -> str | None:
    """A Raspberry Pi's `vcgencmd get_throttled` (e.g. "throttled=0x0"; non-zero bits mean
    under-voltage or thermal throttling happened), or None where vcgencmd is absent."""
    try:
        r = subprocess.run(["vcgencmd", "get_throttled"], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() or None if r.returncode == 0 else None


def machine_facts(root: str | Path = "/") -> dict:
    import rtplan
    return {
        "architecture": platform.machine(),
        "cpu": cpu_facts(root),
        "memory_gib": memory_gib(root),
        "os": os_name(root) or platform.platform(),
        "kernel": platform.release(),
        "python": sys.version.split()[0],
        "versions": {m: _version(m) for m in ("numpy", "numba", "llvmlite", "pysolnp", "scipy", "shapely", "threadpoolctl")},
        "blas": blas(),
        "threads": {k: os.environ.get(k) for k in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")},
        "rtplan": {"version": rtplan.__version__, "commit": git_commit()},
        "cpu_flags": cpu_flags(root),
        "load_average": load_average(root),
        "throttled": throttled(),
    }
