"""The warm-up compiles every kernel a plan uses, forward and reverse (issue 19, item 5): after
`runner.warm_up`, small reversing requests of each kind compile nothing new.  Checked through
the Numba dispatchers' signatures, not a timer."""
import sys
import tomllib

import pytest
from numba.core.registry import CPUDispatcher

from conftest import EXAMPLES
from rtplan import runner
from rtplan.scenario import parse_scenario


def signatures() -> dict[str, int]:
    """{kernel: number of compiled signatures} of every Numba dispatcher in rtplan's modules."""
    out = {}
    for name, mod in list(sys.modules.items()):
        if not name.startswith("rtplan") or mod is None:
            continue
        for value in list(vars(mod).values()):
            if isinstance(value, CPUDispatcher):
                out[f"{value.py_func.__module__}.{value.py_func.__name__}"] = len(value.signatures)
    return out


def _small(name: str, **planner):
    doc = tomllib.loads((EXAMPLES / name).read_text())
    doc["planner"] = {**doc.get("planner", {}), "nodes": 10, "refine_nodes": [14], **planner}
    return parse_scenario(doc)


@pytest.fixture(scope="module")
def warmed():
    runner.warm_up()
    before = signatures()
    # the reverse path's entry kernels are among those it compiled (or loaded from the cache)
    for k in ("rtplan.kernels.search.track_reverse", "rtplan.kernels.search.expand", "rtplan.kernels.search.follow",
              "rtplan.kernels.search.vehicle_clearance", "rtplan.dubins.candidates", "rtplan.reeds_shepp.candidates",
              "rtplan.kernels.transcription.evaluate_rows", "rtplan.kernels.transcription.probe_rows"):
        assert before.get(k, 0) >= 1, k
    return before


@pytest.mark.parametrize("name", ["paper_reverse_bay.toml", "semi_trailer_alley_dock.toml", "car_parallel_park.toml",
                                  "three_point_turn.toml", "paper_like.toml"])
def test_after_the_warm_up_a_request_compiles_nothing_new(warmed, name):
    runner.plan(_small(name, search_expansions=3000))
    after = signatures()
    new = {k: (warmed.get(k, 0), v) for k, v in after.items() if v != warmed.get(k, 0)}
    assert not new, f"compiled after the warm-up: {new}"
