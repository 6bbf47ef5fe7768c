"""Study specifications (rtplan.study/1): which scenarios to plan, with which variations.

A study is a set of base scenarios times a set of variations::

    schema = "rtplan.study/1"
    name = "dock 4, three wheelbases, two margins"

    [base]                      # exactly one of:
    scenario = "yard.toml"      #   one scenario file (relative to this file)
    # folder = "yards/"         #   every *.toml and *.json scenario in a folder
    # random = {count = 200, seed = 0, trailers = [0, 1, 2, 3]}   # rtplan.scenarios.random yards
    #   (family = "hard" or "reverse": rtplan.scenarios.hard's or .reverse's yards instead; "all":
    #   all three, count yards each; rtplan.scenarios.families.  `trailers` defaults to the
    #   family's counts in turn, 0-3, or 0-1 for reverse, which takes no other)

    [planner]                   # optional: merged into every scenario's [planner] table
    nodes = 20

    [grid]                      # optional: the cartesian product of these values
    "vehicle.truck.wheelbase" = {values = [0.9, 1.0, 1.1], scale = true}   # x the base value
    "planner.margins" = [[0.15, 0.25], [0.25, 0.35]]                         # set as given
    trailers = [1, 2]           # trailer count (special key, see below)

    [sample]                    # optional: `count` random draws (seeded), combined with the grid
    count = 20
    seed = 1
    "vehicle.steer_time_constant" = {uniform = [0.2, 0.6]}
    "goal.width" = {uniform = [0.95, 1.05], scale = true}
    "planner.nodes" = {choice = [20, 26]}
    "vehicle.trailers[0].length" = {int = [2, 4]}

    [run]                       # optional
    timeout_s = 600             # per task; the planner is cancelled and the row says "timeout"
    retries = 2                 # extra attempts after an error (an exception or a lost worker)
    retry_timeouts = false      # also retry a task that timed out
    repeat = 1                  # plan every task this many times (timing spread)
    verify = true               # also run the independent verifier (../shared/tools) on ok plans

A variation key is a dotted path into the scenario document (`a.b[2].c`); its first part must be
one of the scenario format's top-level keys.  `trailers = N` sets the trailer count: a random
yard is generated for that count; a file's trailer list is cut, or its last trailer repeated (a
default 2.6 m drawbar trailer when it has none), and `start.articulation` follows.  A variant that
breaks the scenario format (a goal too short for a longer vehicle, say) becomes a row with status
"invalid", not a failed study.

`build_tasks` turns a spec into `Task`s.  A task's id is a hash of its scenario document (with
the planner table merged) and its repeat index, so `--resume` recognises a finished task even
when the spec's other parts changed.  A task of a generated yard also carries the generator's
`fields` (family; slot, or kind and vehicle; feasible: see rtplan.scenarios.families); a yard
whose feasibility the generator could not establish is planned like any other.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..scenario import ScenarioError, read_document
from ..scenarios.families import FAMILIES, LABEL, TRAILERS, families_of, seed_of, trailers_of, yard

SCHEMA = "rtplan.study/1"
SCENARIO_KEYS = ("name", "motion", "vehicle", "start", "goal", "workspace", "obstacles", "planner")
DEFAULT_TRAILER = {"length": 2.6, "hitch_offset": 0.0, "front_overhang": 1.8, "rear_overhang": 0.5, "width": 1.6}


class SpecError(ScenarioError):
    """A study specification that breaks a rule; str() is one line naming the key."""


@dataclass(frozen=True)
class Base:
    """One base scenario: a document, or a random yard's seed (generated per trailer count)."""

    label: str                          # file name, or "<LABEL[family]>:<seed>" ("random:<seed>", "hard:<seed>", ...)
    doc: dict | None = None
    seed: int | None = None
    trailers: int | None = None         # random yards: the family's trailer count for this seed
    family: str = "kind"                # random yards: one of rtplan.scenarios.families.FAMILIES


@dataclass(frozen=True)
class RunOptions:
    timeout_s: float = 600.0
    retries: int = 2
    retry_timeouts: bool = False
    repeat: int = 1
    verify: bool = True


@dataclass
class Task:
    """One plan to make: the full scenario document and what it varies."""

    task_id: str
    index: int                          # position in the study (rows are sorted by it)
    base: str
    seed: int | None
    repeat: int
    variation: dict[str, Any]
    scenario: dict[str, Any] | None     # None when the variation could not be applied
    problem: str = ""                   # why not (becomes an "invalid" row)
    fields: dict[str, Any] = field(default_factory=dict)   # a generated yard's: families.yard's row fields


@dataclass
class Study:
    name: str
    bases: list[Base]
    grid: dict[str, "Variation"] = field(default_factory=dict)
    sample: dict[str, "Variation"] = field(default_factory=dict)
    sample_count: int = 0
    sample_seed: int = 0
    planner: dict[str, Any] = field(default_factory=dict)
    run: RunOptions = RunOptions()


@dataclass(frozen=True)
class Variation:
    """How one key varies: grid `values`, or a distribution `kind` with `args` for a sample."""

    key: str
    kind: str                    # "values" | "uniform" | "int" | "choice"
    args: tuple
    scale: bool = False


# ---------------------------------------------------------------------------------------------
# reading the spec

def _expect(cond: bool, key: str, rule: str) -> None:
    if not cond:
        raise SpecError(key, rule)


def is_number(x, finite: bool = True) -> bool:
    """A real number (an int or float, not a bool), and a finite one unless finite=False."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and (not finite or bool(np.isfinite(x)))


_PATH_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\[\d+\])*$")


def split_path(key: str, where: str) -> list[str | int]:
    """'vehicle.trailers[0].length' -> ['vehicle', 'trailers', 0, 'length']."""
    parts: list[str | int] = []
    for piece in key.split("."):
        _expect(bool(_PATH_RE.match(piece)), f"{where}.{key}", "must be a dotted path like vehicle.trailers[0].length")
        name, *idx = piece.split("[")
        parts.append(name)
        parts += [int(i.rstrip("]")) for i in idx]
    _expect(parts[0] in SCENARIO_KEYS, f"{where}.{key}",
            f"must start with one of {', '.join(SCENARIO_KEYS)} (or be 'trailers')")
    return parts


def _variation(key: str, raw, where: str) -> Variation:
    k = f"{where}.{key}"
    if key != "trailers":
        split_path(key, where)
    if where == "grid":
        if isinstance(raw, list):
            raw = {"values": raw}
        _expect(isinstance(raw, dict) and "values" in raw, k, "must be a list of values or {values = [...]}")
        vals = raw["values"]
        _expect(isinstance(vals, list) and len(vals) > 0, f"{k}.values", "must be a non-empty list")
        kind, args = "values", tuple(vals)
    else:
        _expect(isinstance(raw, dict), k, "must be a table such as {uniform = [lo, hi]}, {int = [lo, hi]} "
                                          "or {choice = [...]}")
        kinds = [x for x in ("uniform", "int", "choice") if x in raw]
        _expect(len(kinds) == 1, k, "needs exactly one of uniform, int, choice")
        kind = kinds[0]
        args = raw[kind]
        _expect(isinstance(args, list) and len(args) > 0, f"{k}.{kind}", "must be a non-empty list")
        if kind in ("uniform", "int"):
            _expect(len(args) == 2 and all(is_number(a) for a in args) and args[0] <= args[1], f"{k}.{kind}",
                    "must be [low, high] with low <= high")
            if kind == "int":
                _expect(all(float(a).is_integer() for a in args), f"{k}.int", "bounds must be whole numbers")
        args = tuple(args)
    unknown = set(raw) - {"values", "uniform", "int", "choice", "scale"}
    _expect(not unknown, f"{k}.{sorted(unknown)[0] if unknown else ''}", "unknown key")
    scale = raw.get("scale", False)
    _expect(isinstance(scale, bool), f"{k}.scale", "must be true or false")
    if scale:
        _expect(key != "trailers", f"{k}.scale", "a trailer count cannot be scaled")
        _expect(all(is_number(v) for v in args), k, "scale = true needs numeric factors")
    if key == "trailers":
        vals = args if kind in ("values", "choice") else range(int(args[0]), int(args[1]) + 1)
        _expect(kind != "uniform", k, "trailers must be whole numbers (use int or choice)")
        _expect(all(is_number(v) and float(v).is_integer() and 0 <= v <= 3 for v in vals), k,
                "trailer counts must be whole numbers 0-3")
    return Variation(key, kind, args, bool(scale))


def _bases(base: dict, folder: Path) -> list[Base]:
    given = [k for k in ("scenario", "folder", "random") if k in base]
    _expect(len(given) == 1, "base", "needs exactly one of scenario, folder, random")
    unknown = set(base) - {"scenario", "folder", "random"}
    _expect(not unknown, f"base.{sorted(unknown)[0] if unknown else ''}", "unknown key")
    kind = given[0]
    if kind == "random":
        r = base["random"]
        _expect(isinstance(r, dict), "base.random", "must be a table {count = N, seed = S, trailers = [...]}")
        unknown = set(r) - {"count", "seed", "trailers", "family"}
        _expect(not unknown, f"base.random.{sorted(unknown)[0] if unknown else ''}", "unknown key")
        count, seed = r.get("count"), r.get("seed", 0)
        _expect(isinstance(count, int) and not isinstance(count, bool) and count > 0, "base.random.count",
                "must be a positive whole number")
        _expect(isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0, "base.random.seed",
                "must be a non-negative whole number")
        fam = r.get("family", "kind")
        _expect(fam in FAMILIES + ("all",), "base.random.family",
                f"must be one of {', '.join(FAMILIES)}, all, got {fam!r}")
        fams = families_of(fam)
        cyc = r.get("trailers")
        if cyc is not None:
            _expect(isinstance(cyc, list) and cyc and all(isinstance(n, int) and not isinstance(n, bool)
                                                          and 0 <= n <= 3 for n in cyc), "base.random.trailers",
                    "must be a non-empty list of trailer counts 0-3")
            for f in fams:
                _expect(all(n in TRAILERS[f] for n in cyc), "base.random.trailers",
                        f"the {f} family takes {' or '.join(map(str, TRAILERS[f]))} trailers, got {cyc}")
        # the robustness bench's seeds and trailer counts in turn
        return [Base(f"{LABEL[f]}:{seed_of(seed, i)}", None, seed_of(seed, i),
                     cyc[i % len(cyc)] if cyc else trailers_of(f, i), f) for f in fams for i in range(count)]
    val = base[kind]
    _expect(isinstance(val, str) and val != "", f"base.{kind}", "must be a path")
    p = Path(val) if Path(val).is_absolute() else folder / val
    if kind == "scenario":
        _expect(p.is_file(), "base.scenario", f"no such file: {p}")
        return [Base(p.name, read_document(p))]
    _expect(p.is_dir(), "base.folder", f"no such folder: {p}")
    files = sorted(list(p.glob("*.toml")) + list(p.glob("*.json")))
    _expect(bool(files), "base.folder", f"holds no *.toml or *.json scenario: {p}")
    return [Base(f.name, read_document(f)) for f in files]


def parse_spec(doc: dict[str, Any], folder: Path = Path(".")) -> Study:
    """Validate a study document; relative paths are taken from `folder` (the spec's own)."""
    _expect(isinstance(doc, dict), "<document>", "must be a table")
    _expect(doc.get("schema") == SCHEMA, "schema", f"must be {SCHEMA!r}, got {doc.get('schema')!r}")
    unknown = set(doc) - {"schema", "name", "base", "planner", "grid", "sample", "run"}
    _expect(not unknown, sorted(unknown)[0] if unknown else "", "unknown key")
    name = doc.get("name", "")
    _expect(isinstance(name, str), "name", "must be a string")
    for t in ("base", "planner", "grid", "sample", "run"):
        _expect(isinstance(doc.get(t, {}), dict), t, "must be a table")
    _expect("base" in doc, "base", "missing required table")
    bases = _bases(doc["base"], folder)
    grid = {k: _variation(k, v, "grid") for k, v in doc.get("grid", {}).items()}
    sample_doc = dict(doc.get("sample", {}))
    count = sample_doc.pop("count", 0 if not sample_doc else None)
    seed = sample_doc.pop("seed", 0)
    if sample_doc:
        _expect(isinstance(count, int) and not isinstance(count, bool) and count > 0, "sample.count",
                "must be a positive whole number")
    _expect(isinstance(seed, int) and not isinstance(seed, bool), "sample.seed", "must be a whole number")
    sample = {k: _variation(k, v, "sample") for k, v in sample_doc.items()}
    both = set(grid) & set(sample)
    _expect(not both, f"sample.{sorted(both)[0] if both else ''}", "is already varied in [grid]")
    run = doc.get("run", {})
    unknown = set(run) - set(RunOptions.__dataclass_fields__)
    _expect(not unknown, f"run.{sorted(unknown)[0] if unknown else ''}", "unknown key")
    kw = {}
    for k, v in run.items():
        like = getattr(RunOptions(), k)
        if isinstance(like, bool):
            _expect(isinstance(v, bool), f"run.{k}", "must be true or false")
        elif isinstance(like, int):
            _expect(isinstance(v, int) and not isinstance(v, bool) and v >= (1 if k == "repeat" else 0), f"run.{k}",
                    f"must be a whole number >= {1 if k == 'repeat' else 0}")
        else:
            _expect(is_number(v) and v > 0, f"run.{k}", "must be a positive number")
        kw[k] = type(like)(v)
    planner = dict(doc.get("planner", {}))
    _check_planner(planner)
    return Study(name, bases, grid, sample, int(count or 0), int(seed), planner, RunOptions(**kw))


def _check_planner(planner: dict[str, Any]) -> None:
    """Reject a bad [planner] table now, not as one invalid row per task: it is validated the
    way every scenario validates it, on the built-in tiny case."""
    if not planner:
        return
    import warnings
    from ..scenario import parse_scenario
    doc = read_document(Path(__file__).resolve().parent.parent / "data" / "tiny.toml")
    doc["planner"] = copy.deepcopy(planner)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            parse_scenario(doc)
        except ScenarioError as e:
            if e.key.startswith("planner"):
                raise SpecError(e.key, e.rule) from None


def load_spec(path: str | Path) -> Study:
    """Read and validate a SPEC.toml (or .json)."""
    p = Path(path)
    return parse_spec(read_document(p), p.resolve().parent)


# ---------------------------------------------------------------------------------------------
# variations -> tasks

def variations(study: Study) -> list[dict[str, Any]]:
    """Every combination of the grid, times the sample's draws (one empty variation if neither)."""
    grid_rows = [dict(zip(study.grid, combo)) for combo in itertools.product(*(v.args for v in study.grid.values()))]
    if not study.sample:
        return grid_rows
    rng = np.random.default_rng(study.sample_seed)
    draws = []
    for _ in range(study.sample_count):
        d = {}
        for k, v in study.sample.items():
            if v.kind == "uniform":
                d[k] = float(rng.uniform(v.args[0], v.args[1]))
            elif v.kind == "int":
                d[k] = int(rng.integers(int(v.args[0]), int(v.args[1]) + 1))
            else:
                d[k] = copy.deepcopy(v.args[int(rng.integers(0, len(v.args)))])
        draws.append(d)
    return [dict(g, **d) for g in grid_rows for d in draws]


def _set(doc: dict, parts: list[str | int], value, scale: bool) -> None:
    node = doc
    for i, p in enumerate(parts[:-1]):
        nxt = parts[i + 1]
        if isinstance(p, int):
            if not isinstance(node, list) or p >= len(node):
                raise KeyError(f"{p} is out of range")
            node = node[p]
            continue
        if not isinstance(node, dict):
            raise KeyError(f"{p!r} is not inside a table")
        if p not in node:
            if scale:
                raise KeyError(f"{p!r} is missing (nothing to scale)")
            node[p] = [] if isinstance(nxt, int) else {}
        node = node[p]
    last = parts[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise KeyError(f"{last} is out of range")
    elif not isinstance(node, dict):
        raise KeyError(f"{last!r} is not inside a table")
    if scale:
        old = node[last] if isinstance(last, int) else node.get(last)
        if not is_number(old):
            raise KeyError("has no number to scale")
        value = float(old) * float(value)
    node[last] = copy.deepcopy(value)


def set_trailers(doc: dict, n: int) -> None:
    """Give a scenario document exactly n trailers (cut the list or repeat its last trailer)."""
    veh = doc.setdefault("vehicle", {})
    trs = list(veh.get("trailers", []))
    while len(trs) < n:
        trs.append(copy.deepcopy(trs[-1] if trs else DEFAULT_TRAILER))
    veh["trailers"] = trs[:n]
    start = doc.setdefault("start", {})
    art = list(start.get("articulation", []))
    start["articulation"] = (art + [0.0] * n)[:n]


def scenario_for(base: Base, variation: dict[str, Any], planner: dict[str, Any],
                 scaled: frozenset[str] = frozenset()) -> tuple[dict[str, Any], dict[str, Any]]:
    """The scenario document of one base under one variation (keys in `scaled` multiply the
    base value), and a generated yard's row fields ({} for a file); KeyError says why the
    variation does not apply, and so does a ValueError of the generator (a trailer count the
    family does not take)."""
    n = variation.get("trailers")
    fields: dict[str, Any] = {}
    if base.doc is None:
        doc, fields = yard(base.family, base.seed, int(n) if n is not None else base.trailers)
    else:
        doc = copy.deepcopy(base.doc)
        if n is not None:
            set_trailers(doc, int(n))
    if planner:
        tab = doc.get("planner", {})
        doc["planner"] = dict(tab if isinstance(tab, dict) else {}, **copy.deepcopy(planner))
    for key, value in variation.items():
        if key == "trailers":
            continue
        try:
            _set(doc, split_path(key, "variation"), value, key in scaled)
        except KeyError as e:
            raise KeyError(f"{key}: {e.args[0]}") from None
    return doc, fields


def task_id(scenario: dict | None, repeat: int, fallback: str) -> str:
    """Stable id of a task: a hash of its scenario document and repeat index."""
    blob = json.dumps({"scenario": scenario, "repeat": repeat, "fallback": fallback if scenario is None else ""},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def build_tasks(study: Study) -> list[Task]:
    """Every (base, variation, repeat) of the study as a Task, in a fixed order."""
    scaled = frozenset(k for k, v in {**study.grid, **study.sample}.items() if v.scale)
    tasks: list[Task] = []
    seen: set[str] = set()
    for base in study.bases:
        for var in variations(study):
            try:
                (doc, fields), problem = scenario_for(base, var, study.planner, scaled), ""
            except (KeyError, ValueError, TypeError) as e:
                doc, fields, problem = None, {}, f"variation does not apply: {e.args[0] if e.args else e}"
            for r in range(study.run.repeat):
                tid = task_id(doc, r, f"{base.label}|{json.dumps(var, sort_keys=True)}")
                if tid in seen:           # two variations that give the same document: plan it once
                    continue
                seen.add(tid)
                tasks.append(Task(tid, len(tasks), base.label, base.seed, r, dict(var), doc, problem, dict(fields)))
    return tasks
