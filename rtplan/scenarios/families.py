"""The families of generated yards, by name: the one home of what the robustness bench
(rtplan.bench.robustness) and the study specification (rtplan.study.spec) both need.

    "kind"      rtplan.scenarios.random   walled slot at heading 0, rectangles round a corridor
    "hard"      rtplan.scenarios.hard     forward-solvable by construction from a driven witness
    "reverse"   rtplan.scenarios.reverse  docks and kerb slots entered in reverse (motion "any")
    "trailer-docks"  the same generator's docks for trailers only: yard i is a truck with 1, 2
                or 3 drawbar trailers or a tractor with a semi-trailer, by i mod 4 (`vehicle_of`)

Yard i of a run with seed S has the seed S * 100000 + i (`seed_of`) and the trailer count
TRAILERS[family][i % len(TRAILERS[family])].  `yard(family, seed, n)` returns the scenario
document and the row fields the bench reports (the family and, for hard and reverse yards,
their slot or kind and vehicle, and whether the generator established feasibility).
"""
from __future__ import annotations

FAMILIES = ("kind", "hard", "reverse", "trailer-docks")
ALL = ("kind", "hard", "reverse")        # "all": trailer-docks is a selection of reverse's generator
REVERSE_GENERATED = ("reverse", "trailer-docks")   # the families of rtplan.scenarios.reverse (kind, vehicle)
TRAILERS = {"kind": (0, 1, 2, 3), "hard": (0, 1, 2, 3), "reverse": (0, 1),   # the trailer counts, in turn
            "trailer-docks": (1, 2, 3, 1)}
TRAILER_DOCK_VEHICLES = ("drawbar", "drawbar", "drawbar", "semi")           # trailer-docks: with TRAILERS
LABEL = {"kind": "random", "hard": "hard", "reverse": "reverse", "trailer-docks": "trailer-docks"}   # study labels
UNKNOWN_MESSAGE = {"hard": "not planned: the generator could not establish forward feasibility",
                   "reverse": "not planned: the generator could not establish feasibility (its witness failed its checks)"}
UNKNOWN_MESSAGE["trailer-docks"] = UNKNOWN_MESSAGE["reverse"]


def families_of(family: str) -> tuple[str, ...]:
    """The families a name stands for: one of FAMILIES, or "all"."""
    if family == "all":
        return ALL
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


def vehicle_of(seed: int) -> str:
    """The vehicle of a trailer-docks yard: by its index i = seed mod 100000 (`seed_of`), the
    i-th of TRAILER_DOCK_VEHICLES in turn."""
    return TRAILER_DOCK_VEHICLES[(seed % 100_000) % len(TRAILER_DOCK_VEHICLES)]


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
    if family in REVERSE_GENERATED:
        from .reverse import reverse_yard
        if family == "reverse":
            if n_trailers not in TRAILERS["reverse"]:
                raise ValueError(f"n_trailers must be 0 or 1 for the reverse family, got {n_trailers!r}")
            y = reverse_yard(seed, n_trailers)
        else:
            which = vehicle_of(seed) if n_trailers == 1 else None
            y = reverse_yard(seed, n_trailers, kind="dock", vehicle=which)
        return y.doc, {"family": family, "kind": y.kind, "vehicle": y.vehicle, "feasible": y.feasible}
    if family != "kind":
        raise ValueError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
    from .random import random_scenario
    return random_scenario(seed, n_trailers), {"family": "kind"}

