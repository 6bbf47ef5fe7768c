"""The families of generated yards, by name: the one home of what the robustness bench
(rtplan.bench.robustness) and the study specification (rtplan.study.spec) both need.

    "kind"      rtplan.scenarios.random   walled slot at heading 0, rectangles round a corridor
    "hard"      rtplan.scenarios.hard     forward-solvable by construction from a driven witness
    "reverse"   rtplan.scenarios.reverse  docks and kerb slots entered in reverse (motion "any")

Yard i of a run with seed S has the seed S * 100000 + i (`seed_of`) and the trailer count
TRAILERS[family][i % len(TRAILERS[family])].  `yard(family, seed, n)` returns the scenario
document and the row fields the bench reports (the family and, for hard and reverse yards,
their slot or kind and vehicle, and whether the generator established feasibility).
"""
from __future__ import annotations

FAMILIES = ("kind", "hard", "reverse")
TRAILERS = {"kind": (0, 1, 2, 3), "hard": (0, 1, 2, 3), "reverse": (0, 1)}   # the trailer counts, in turn
LABEL = {"kind": "random", "hard": "hard", "reverse": "reverse"}            # a study base's label prefix
UNKNOWN_MESSAGE = {"hard": "not planned: the generator could not establish forward feasibility",
                   "reverse": "not planned: the generator could not establish feasibility (its witness failed its checks)"}


def families_of(family: str) -> tuple[str, ...]:
    """The families a name stands for: one of FAMILIES, or "all"."""
    if family == "all":
        return FAMILIES
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {', '.join(FAMILIES)}, all, got {family!r}")
    return (family,)


def seed_of(seed: int, i: int) -> int:
    """The seed of yard i of a run seeded `seed`."""
    return seed * 100_000 + i


def trailers_of(family: str, i: int) -> int:
    """The trailer count of yard i of a family."""
    cycle = TRAILERS[family]
    return cycle[i % len(cycle)]


def family_of_label(label: str) -> str | None:
    """The family of a study base labelled "<prefix>:<seed>", or None for any other label."""
    prefix = label.split(":", 1)[0] if ":" in label else None
    return next((f for f, p in LABEL.items() if p == prefix), None)


def yard(family: str, seed: int, n_trailers: int) -> tuple[dict, dict]:
    """(scenario document, row fields) of one yard of a family."""
    if family == "hard":
        from .hard import hard_yard
        y = hard_yard(seed, n_trailers)
        return y.doc, {"family": "hard", "slot": y.slot, "feasible": y.forward_feasible}
    if family == "reverse":
        from .reverse import reverse_yard
        y = reverse_yard(seed, n_trailers)
        return y.doc, {"family": "reverse", "kind": y.kind, "vehicle": y.vehicle, "feasible": y.feasible}
    if family != "kind":
        raise ValueError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
    from .random import random_scenario
    return random_scenario(seed, n_trailers), {"family": "kind"}

