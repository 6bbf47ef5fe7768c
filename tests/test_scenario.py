"""Scenario validation: every bad input exits 2 with one line naming the key."""
import json
import math
import tomllib
import warnings

import numpy as np
import pytest

from conftest import EXAMPLES
from rtplan.cli import main
from rtplan.scenario import parse_scenario


@pytest.fixture
def doc():
    return tomllib.loads((EXAMPLES / "paper_like.toml").read_text())


def _run_cli(tmp_path, capsys, d):
    p = tmp_path / "s.json"
    p.write_text(json.dumps(d))
    code = main(["plan", str(p), "-o", str(tmp_path / "plan.json")])
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


CASES = [
    (lambda d: d["vehicle"]["truck"].pop("wheelbase"), "vehicle.truck.wheelbase: missing required key"),
    (lambda d: d.pop("goal"), "goal: missing required table"),
    (lambda d: d["vehicle"].__setitem__("max_speed", "fast"), "vehicle.max_speed: must be a number, got str"),
    (lambda d: d["vehicle"]["trailers"][1].__setitem__("width", -1.6), "vehicle.trailers[1].width: must be positive, got -1.6"),
    (lambda d: d["vehicle"]["truck"].__setitem__("wheelbase", 0), "vehicle.truck.wheelbase: must be positive, got 0"),
    (lambda d: d["vehicle"].__setitem__("max_steer", 1.7), "vehicle.max_steer: must lie in (0, pi/2), got 1.7"),
    (lambda d: d["vehicle"].__setitem__("max_articulation", 0.0), "vehicle.max_articulation: must lie in (0, pi/2), got 0"),
    (lambda d: d["start"].__setitem__("articulation", [0.0]), "start.articulation: needs one angle per trailer (2), got 1"),
    (lambda d: d["obstacles"][3].__setitem__("vertices", [[0, 0], [4, 0], [1, 1], [0, 4]]),
     "obstacles[3].vertices: must be a convex polygon with vertices in order (non-convex)"),
    (lambda d: d["obstacles"][0].__setitem__("vertices", [[0, 0], [4, 4], [4, 0], [0, 4]]),
     "obstacles[0].vertices: must be a convex polygon with vertices in order (self-intersecting)"),
    (lambda d: d["obstacles"][2].__setitem__("vertices", [[0, 0], [1, 1], [2, 2]]), "obstacles[2].vertices: is degenerate (zero area)"),
    (lambda d: d["obstacles"][2].__setitem__("vertices", [[0, 0], [1, 1]]),
     "obstacles[2].vertices: must be a list of at least three [x, y] vertices"),
    (lambda d: d["workspace"].__setitem__("x", [50.0, -1.0]), "workspace.x: min must be below max, got [50.0, -1.0]"),
    (lambda d: d.__setitem__("schema", "rtplan.scenario/9"), "schema: must be 'rtplan.scenario/1', got 'rtplan.scenario/9'"),
    (lambda d: d.__setitem__("motion", "sideways"), "motion: must be one of forward, reverse, any, got 'sideways'"),
    (lambda d: d["goal"].update(length=8.0), "goal.length: 8 m cannot hold the straightened vehicle (8.60 m long) "
                                             "with planner.goal_margin 0.05 m at each end"),
    (lambda d: d["goal"].update(width=1.5), "goal.width: 1.5 m cannot hold the vehicle (1.6 m wide) with "
                                            "planner.goal_margin 0.05 m at each side"),
    # within 2 x goal_margin of the vehicle: the goal boxes of Phases 2-6 would be empty or inverted
    (lambda d: d["goal"].update(length=8.68), "goal.length: 8.68 m cannot hold the straightened vehicle (8.60 m long) "
                                              "with planner.goal_margin 0.05 m at each end"),
    (lambda d: d.update(planner={"goal_margin": 0.25}) or d["goal"].update(width=2.05),
     "goal.width: 2.05 m cannot hold the vehicle (1.6 m wide) with planner.goal_margin 0.25 m at each side"),
    (lambda d: d.update(planner={"goal_margin": 0.0}) or d["goal"].update(length=8.6),
     "goal.length: 8.6 m cannot hold the straightened vehicle (8.60 m long)"),
    (lambda d: d["start"].update(x=-3.0), "start: R0 at (-3, 5) lies outside the workspace"),
    (lambda d: d["vehicle"]["trailers"][0].__setitem__("length", math.inf), "vehicle.trailers[0].length: must be finite, got inf"),
    (lambda d: d["start"].__setitem__("articulation", [0.0, "a"]), "start.articulation[1]: must be a number, got str"),
    (lambda d: d["vehicle"]["trailers"][0].__setitem__("coupling", "kingpin"),
     "vehicle.trailers[0].coupling: must be one of drawbar, fifth_wheel, got 'kingpin'"),
    (lambda d: d["vehicle"]["trailers"][1].__setitem__("coupling", 1),
     "vehicle.trailers[1].coupling: must be one of drawbar, fifth_wheel, got 1"),
]


@pytest.mark.parametrize("mutate,message", CASES, ids=[m.split(":")[0] for _, m in CASES])
def test_bad_input_exits_2_with_the_key(tmp_path, capsys, doc, mutate, message):
    mutate(doc)
    code, err = _run_cli(tmp_path, capsys, doc)
    assert code == 2
    assert err == [f"rtplan: error: {message}"]
    assert not (tmp_path / "plan.json").exists()


def test_nan_is_rejected(tmp_path, capsys, doc):
    p = tmp_path / "s.toml"
    text = (EXAMPLES / "paper_like.toml").read_text().replace("max_speed = 3.0", "max_speed = nan")
    p.write_text(text)
    assert main(["plan", str(p), "-o", str(tmp_path / "o.json")]) == 2
    assert capsys.readouterr().err.strip() == "rtplan: error: vehicle.max_speed: must be finite, got nan"


def test_unreadable_toml(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_text("schema = [")
    assert main(["plan", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"rtplan: error: {p}: not valid TOML")


def test_missing_file(tmp_path, capsys):
    assert main(["plan", str(tmp_path / "nope.toml")]) == 2
    assert "cannot read file" in capsys.readouterr().err


def test_unknown_keys_warn_but_load(doc):
    doc["colour"] = "red"
    doc["vehicle"]["truck"]["horn"] = True
    with pytest.warns(UserWarning) as rec:
        sc = parse_scenario(doc)
    assert {str(w.message) for w in rec} == {"colour: unknown key, ignored", "vehicle.truck.horn: unknown key, ignored"}
    assert sc.vehicle.n_trailers == 2


@pytest.mark.parametrize("brk", ["\n", "\r", "\u2028", "\x85"])
def test_a_line_break_in_a_key_stays_escaped_on_one_line(tmp_path, capsys, doc, brk):
    doc["schema"] = {f"a{brk}b": 1e10}                # found by test_robustness's fuzzing
    code, err = _run_cli(tmp_path, capsys, doc)
    assert code == 2 and err == [f"rtplan: error: schema.a{repr(brk)[1:-1]}b: must lie within +-1e+09"]
    doc = tomllib.loads((EXAMPLES / "paper_like.toml").read_text())
    doc["vehicle"][f"horn{brk}"] = True
    with pytest.warns(UserWarning) as rec:
        parse_scenario(doc)
    assert [str(w.message) for w in rec] == [f"vehicle.horn{repr(brk)[1:-1]}: unknown key, ignored"]


def test_unknown_planner_setting(tmp_path, capsys, doc):
    doc["planner"] = {"nodez": 3}
    code, err = _run_cli(tmp_path, capsys, doc)
    assert code == 2 and err == ["rtplan: error: planner.nodez: unknown planner setting"]


@pytest.mark.parametrize("couplings,exempt", [
    ((None, None), []),                          # no key: drawbars, every pair checked
    (("drawbar", "drawbar"), []),
    (("fifth_wheel", None), [(0, 1)]),           # the semi-trailer and the truck that tows it
    ((None, "fifth_wheel"), [(1, 2)]),           # trailer 2 rides on trailer 1, not on the truck
    (("fifth_wheel", "fifth_wheel"), [(0, 1), (1, 2)]),
])
def test_coupling_exempts_the_trailer_and_the_body_that_tows_it(doc, couplings, exempt):
    for tr, c in zip(doc["vehicle"]["trailers"], couplings):
        if c is not None:
            tr["coupling"] = c
    with warnings.catch_warnings():
        warnings.simplefilter("error")            # a known key: no "unknown key" warning
        v = parse_scenario(doc).vehicle
    assert v.self_exempt.shape == (3, 3)
    assert sorted(map(tuple, np.argwhere(np.triu(v.self_exempt)))) == exempt
    assert np.array_equal(v.self_exempt, v.self_exempt.T)
    assert list(v.fifth_wheel) == [c == "fifth_wheel" for c in couplings]
    assert v.truck_only().self_exempt.shape == (1, 1) and not v.truck_only().self_exempt.any()


def test_clockwise_obstacles_are_reoriented(doc):
    doc["obstacles"][0]["vertices"] = doc["obstacles"][0]["vertices"][::-1]
    sc = parse_scenario(doc)
    P = sc.obstacles[0]
    area2 = sum(P[i, 0] * P[(i + 1) % 4, 1] - P[(i + 1) % 4, 0] * P[i, 1] for i in range(4))
    assert area2 > 0


def test_parsed_vehicle_geometry(doc):
    sc = parse_scenario(doc)
    v = sc.vehicle
    assert v.straight_extent() == pytest.approx((6.0, 2.6))     # 0.3 + 2.6 + 2.6 + 0.5 behind, 2.0 + 0.6 ahead
    assert list(v.front) == [2.6, 1.8, 1.6] and list(v.back) == [-0.5, -0.5, -0.5]
    assert sc.goal.heading_tolerance == pytest.approx(math.pi / 2)


@pytest.mark.parametrize("text,key", [
    ("[planner]\nnodes = nan\n", "planner.nodes: must be finite, got nan"),
    ("[planner]\nkg = inf\n", "planner.kg: must be finite, got inf"),
    ("[planner.solver]\ndelta = -inf\n", "planner.solver.delta: must be finite, got -inf"),
])
def test_nan_in_the_planner_table_exits_2_naming_it(tmp_path, capsys, text, key):
    p = tmp_path / "s.toml"
    p.write_text((EXAMPLES / "paper_like.toml").read_text() + "\n" + text)
    assert main(["plan", str(p), "-o", str(tmp_path / "o.json")]) == 2
    assert capsys.readouterr().err.strip() == f"rtplan: error: {key}"


def _leaves(obj, path=()):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(obj, list) and obj and all(isinstance(x, (list, dict)) for x in obj):
        for i, v in enumerate(obj):
            yield from _leaves(v, path + (i,))
    else:
        yield path


def _key(path):
    s = ""
    for p in path:
        s += f"[{p}]" if isinstance(p, int) else (f".{p}" if s else p)
    return s


HOSTILE = [None, "x", [], {}, True, math.nan, math.inf, -math.inf, 1e308, -1, 0, 10 ** 400, [math.nan]]


def test_every_hostile_value_anywhere_is_a_scenario_error_never_a_crash(doc):
    """Each leaf of the paper-like scenario replaced by each hostile value: it either still loads
    or raises ScenarioError; a non-finite or huge number is named by its own key."""
    from rtplan.scenario import ScenarioError
    doc["planner"] = {"nodes": 20, "refine_nodes": [30], "solver": {"delta": 1e-5}}
    leaves = list(_leaves(doc))
    assert len(leaves) > 30
    for path in leaves:
        for bad in HOSTILE:
            d = json.loads(json.dumps(doc))
            node = d
            for p in path[:-1]:
                node = node[p]
            node[path[-1]] = bad
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    parse_scenario(d)
            except ScenarioError as e:
                assert "\n" not in str(e)
                if isinstance(bad, float) and not math.isfinite(bad) or bad == 10 ** 400:
                    assert str(e).startswith(_key(path) + ":"), (path, bad, str(e))



@pytest.mark.parametrize("margin", [0.0, 0.05, 0.3])
def test_a_goal_that_loads_leaves_room_for_the_goal_margin(doc, margin):
    """At the edge of the goal-fit rule: 1 mm tighter than the vehicle plus 2 x goal_margin is a
    load error naming the key; 1 mm looser loads, and then the planner's goal boxes (Eq. 14's R0
    box, the bodies' box of Phases 4-6) are not inverted.  The vehicle's straightened extent is
    worked out here from the document (R0 to the truck's front, to the last trailer's rear)."""
    from types import SimpleNamespace
    from rtplan.phases import Context
    from rtplan.scenario import ScenarioError
    t, trs = doc["vehicle"]["truck"], doc["vehicle"]["trailers"]
    long = t["wheelbase"] + t["front_overhang"] + t["hitch_offset"] + sum(x["length"] for x in trs) \
        + sum(x["hitch_offset"] for x in trs[:-1]) + trs[-1]["rear_overhang"]     # the last trailer is the rearmost
    wide = max([t["width"]] + [x["width"] for x in trs])
    doc["planner"] = {"goal_margin": margin}
    for key, size in (("length", long), ("width", wide)):
        d = json.loads(json.dumps(doc))
        d["goal"][key] = size + 2 * margin - 1e-3
        with pytest.raises(ScenarioError) as e:
            parse_scenario(d)
        assert e.value.key == f"goal.{key}" and len(str(e.value).splitlines()) == 1
        d["goal"][key] = size + 2 * margin + 1e-3
        sc = parse_scenario(d)
        ctx = SimpleNamespace(scenario=sc, settings=sc.settings)
        r0 = Context.r0_box(ctx)
        assert np.all(r0[..., 0] < r0[..., 1]), r0
        for truck_only, n in ((True, 1), (False, 3)):
            box = Context.body_box(ctx, n, truck_only)
            assert np.all(box[..., 0] < box[..., 1]), box


def test_the_scenario_keeps_every_warning_the_load_gave(doc):
    """Scenario.warnings: the same messages, in the same order, as warnings.warn gave, also when
    the caller's filters hide them (a service must not touch the process-wide filters)."""
    assert parse_scenario(json.loads(json.dumps(doc))).warnings == ()
    doc["colour"] = "red"
    doc["vehicle"]["truck"]["horn"] = True
    doc["obstacles"][2]["paint"] = "yellow"
    doc["goal"]["slope"] = 0.1
    with pytest.warns(UserWarning) as rec:
        sc = parse_scenario(doc)
    assert sc.warnings == tuple(str(w.message) for w in rec) == (
        "colour: unknown key, ignored", "vehicle.truck.horn: unknown key, ignored", "goal.slope: unknown key, ignored",
        "obstacles[2].paint: unknown key, ignored")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        again = parse_scenario(doc)
    assert again.warnings == sc.warnings                # nothing carried over from the first load
