"""rtplan: optimisation-based parking planner for a truck with 0-3 trailers.

The Python API (see the README and `rtplan.api`): `load_scenario`, `plan`, `replan`,
`plan_document`, `read_plan`.  They are loaded on first use, so `import rtplan` stays light.
"""
import os
import sys

__version__ = "0.1.0"


def _numba_cache_dir() -> None:
    """Numba's cache goes to a user cache folder, never beside the installed sources: a cache in
    site-packages/rtplan/ outlives `pip uninstall` and turns the leftover folder into a namespace
    package that shadows the next install.  The folder is $NUMBA_CACHE_DIR (the service sets
    /var/cache/rtplan), else $XDG_CACHE_HOME/rtplan/numba, else ~/.cache/rtplan/numba, with a
    subfolder named by a hash of the sources that hold kernels (`njit`): Numba checks only the timestamp of a cached
    function's own file, so a kernel that inlines a changed kernel of another file would
    otherwise load stale code after an upgrade or an edit."""
    import hashlib
    here = os.path.dirname(os.path.abspath(__file__))
    digest = hashlib.sha1()
    for root, dirs, files in os.walk(here, followlinks=True):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for f in sorted(files):
            if f.endswith(".py"):
                with open(os.path.join(root, f), "rb") as fh:
                    src = fh.read()
                if b"njit" in src:                 # the files that hold kernels
                    digest.update(f.encode() + b"\0" + src)
    tag = "src-" + digest.hexdigest()[:12]
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "rtplan", "numba")
    if os.path.basename(os.path.normpath(base)) != tag:
        os.environ["NUMBA_CACHE_DIR"] = os.path.join(base, tag)
    if "numba" in sys.modules:          # imported before rtplan: numba read its config already
        sys.modules["numba"].config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]


_numba_cache_dir()

_API = ("load_scenario", "plan", "replan", "plan_document", "read_plan", "Scenario", "ScenarioError", "PlanData")
__all__ = list(_API)


def __getattr__(name: str):
    if name in _API:
        from . import api
        return getattr(api, name)
    raise AttributeError(f"module 'rtplan' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_API))
