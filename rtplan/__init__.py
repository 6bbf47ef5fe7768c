"""rtplan: optimisation-based parking planner for a truck with 0-3 trailers.

The Python API (see the README and `rtplan.api`): `load_scenario`, `plan`, `plan_document`,
`read_plan`.  They are loaded on first use, so `import rtplan` stays light.
"""
__version__ = "0.1.0"

_API = ("load_scenario", "plan", "plan_document", "read_plan", "Scenario", "ScenarioError", "PlanData")
__all__ = list(_API)


def __getattr__(name: str):
    if name in _API:
        from . import api
        return getattr(api, name)
    raise AttributeError(f"module 'rtplan' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_API))
