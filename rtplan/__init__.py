"""rtplan: optimisation-based parking planner for a truck with 0-3 trailers.

The Python API (see the README and `rtplan.api`): `load_scenario`, `plan`, `plan_document`,
`read_plan`.  They are loaded on first use, so `import rtplan` stays light.
"""
import os
import sys

__version__ = "0.1.0"


def _numba_cache_dir() -> None:
    """Numba's cache goes to a user cache folder, never beside the installed sources: a cache in
    site-packages/rtplan/ outlives `pip uninstall` and turns the leftover folder into a namespace
    package that shadows the next install.  $NUMBA_CACHE_DIR wins (the service sets
    /var/cache/rtplan); else $XDG_CACHE_HOME/rtplan/numba, else ~/.cache/rtplan/numba."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    os.environ["NUMBA_CACHE_DIR"] = os.path.join(base, "rtplan", "numba")
    if "numba" in sys.modules:          # imported before rtplan: numba read its config already
        sys.modules["numba"].config.CACHE_DIR = os.environ["NUMBA_CACHE_DIR"]


_numba_cache_dir()

_API = ("load_scenario", "plan", "plan_document", "read_plan", "Scenario", "ScenarioError", "PlanData")
__all__ = list(_API)


def __getattr__(name: str):
    if name in _API:
        from . import api
        return getattr(api, name)
    raise AttributeError(f"module 'rtplan' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_API))
