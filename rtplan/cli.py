"""Command line: `rtplan plan`, `rtplan verify`, `rtplan serve`, `rtplan request`.

Exit codes: 0 ok, 1 infeasible or failed (or a plan the verifier rejects), 2 bad input.
Bad input is one line on stderr naming the key; never a traceback (RTPLAN_DEBUG=1 shows one).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import warnings
from pathlib import Path

from .scenario import ScenarioError, builtin_scenario_path, load_scenario


def _say(msg: str) -> None:
    print(f"rtplan: {msg}", file=sys.stderr, flush=True)


def _load(path: str | None):
    p = path or str(builtin_scenario_path())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sc = load_scenario(p)
    for w in caught:
        _say(f"warning: {w.message}")
    return sc


def _settings(sc):
    from .phases import settings_from
    return settings_from(sc.planner)      # validated when the scenario loaded


def format_progress(rec: dict) -> str:
    if rec.get("name") == "dense check":
        return f"phase 6 dense check: {'passed' if rec['passed'] else 'rejected'}"
    s = f"phase {rec['phase']} ({rec['name']}): {rec['seconds']:.2f} s"
    if "objective" in rec:
        viol = max(rec["eq_residual"], rec["ineq_violation"])
        s += (f", objective {rec['objective']:.3f}, violation {viol:.1e}, {rec['evaluations']} evaluations,"
              f" {rec['iterations']} iterations, {rec['nodes']} nodes")
        if not rec["converged"]:
            s += f" [{rec['solver_message']}]"
    elif "length_m" in rec:
        s += f", path {rec['length_m']:.2f} m, {rec['grid_nodes']} grid nodes"
    return s


def cmd_plan(args) -> int:
    from .runner import plan, plan_document
    sc = _load(args.scenario)
    settings = _settings(sc)
    res = plan(sc, settings, budget_s=args.budget_s, progress=lambda r: _say(format_progress(r)),
               skip_phases=tuple(args.skip_phase or ()))
    doc = plan_document(res)
    out = Path(args.output)
    out.write_text(json.dumps(doc, indent=1))
    line = f"status {res.status} in {res.seconds:.2f} s -> {out}"
    if res.message:
        line += f": {res.message}"
    _say(line)
    if args.plot and res.trajectory is not None:
        from .plot import plot_plan
        plot_plan(sc, doc, args.plot, res.verdict.dense_states if res.verdict is not None else None)
        _say(f"plot -> {args.plot}")
    return 0 if res.status == "ok" else 1


def cmd_verify(args) -> int:
    import numpy as np
    from .verify import dense_check
    sc = _load(args.scenario)
    try:
        doc = json.loads(Path(args.plan).read_text())
        tr = doc["trajectory"]
        n = sc.vehicle.n_trailers
        X = np.column_stack([tr["x"], tr["y"], tr["steer"], tr["heading"]] + [tr["articulation"][i] for i in range(n)])
        t, u1, u2 = (np.asarray(tr[k], float) for k in ("t", "speed", "steer_command"))
    except (OSError, ValueError, KeyError, IndexError, TypeError) as e:
        raise ScenarioError(args.plan, f"not a readable rtplan.plan/1 file ({type(e).__name__}: {e})") from None
    if doc.get("status") != "ok":
        print(json.dumps({"passed": False, "problems": [f"plan status is {doc.get('status')!r}, not 'ok'"]}))
        return 1
    v = dense_check(sc, t, X, u1, u2, dt=args.dt, max_drift=args.max_drift)
    print(json.dumps(v.as_dict()))
    return 0 if v.passed else 1


def cmd_serve(args) -> int:
    from .service import Limits, serve
    limits = Limits(**{k: getattr(args, k) for k in Limits.option_names()})
    return serve(args.socket, args.queue, limits)


def cmd_request(args) -> int:
    from .scenario import read_document
    from .service import DEFAULT_SOCKET, request
    doc = read_document(args.scenario)
    sock = args.socket or DEFAULT_SOCKET
    try:
        ans = request(doc, sock, args.budget_s, lambda p: _say(f"phase {p['phase']}: {p['seconds']:.2f} s"))
    except OSError as e:
        _say(f"error: cannot reach the service at {sock}: {e.strerror or e}")
        return 1
    if "error" in ans:
        _say(f"error: {ans['error']}")
        return 1
    plan = ans["plan"]
    Path(args.output).write_text(json.dumps(plan, indent=1))
    _say(f"status {plan['status']} -> {args.output}" + (f": {plan['message']}" if plan.get("message") else ""))
    return 0 if plan["status"] == "ok" else 1


_LIMIT_HELP = {
    "max_clients": "connections at once; one more is answered with an error and closed",
    "idle_timeout_s": "close a connection that sends nothing for this long with nothing pending [s]",
    "max_line_bytes": "longest request line; a longer one is discarded and answered with an error",
    "max_output_bytes": "unread answers buffered for one client before it is disconnected",
    "max_scenario_bytes": "largest scenario (as compact JSON)",
    "max_obstacles": "most obstacles in a scenario",
    "max_nodes": "most NLP nodes (planner.nodes and each planner.refine_nodes)",
    "max_grid_nodes": "largest Phase 1 grid (workspace area x planner.kg^2)",
    "max_dense_samples": "most dense-check samples (plan duration / 0.01 s)",
    "max_dense_tests": "most dense-check polygon tests (samples x bodies x obstacles)",
    "max_budget_s": "largest budget_s a request may ask for [s]",
    "stall_s": "a planner silent this long counts as stuck: watchdog pings stop [s]",
}


def _positive(kind):
    """argparse type: a finite number above zero (an int where `kind` is int)."""
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a positive {'integer' if kind is int else 'number'}, got {text!r}")
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
        return v
    return parse


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="rtplan", description="Parking planner for a truck with 0-3 trailers.")
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("plan", help="plan a parking manoeuvre (default: the built-in paper-like case)")
    p.add_argument("scenario", nargs="?", help="scenario file (TOML or JSON)")
    p.add_argument("-o", "--output", default="plan.json", help="plan file to write (default plan.json)")
    p.add_argument("--plot", metavar="PNG", help="also draw the plan")
    p.add_argument("--budget-s", type=float, default=None, help="wall-clock budget of the whole run [s]")
    p.add_argument("--skip-phase", type=int, action="append", choices=[4], help="leave out a phase (ablation)")
    p.set_defaults(func=cmd_plan)
    v = sub.add_parser("verify", help="dense check of a plan against its scenario")
    v.add_argument("scenario")
    v.add_argument("plan")
    v.add_argument("--dt", type=float, default=0.01)
    v.add_argument("--max-drift", type=float, default=0.3)
    v.set_defaults(func=cmd_verify)
    sv = sub.add_parser("serve", help="run the planning service on a UNIX socket (systemd-aware)")
    sv.add_argument("--socket", help="socket path (default /run/rtplan/rtplan.sock; ignored when socket-activated)")
    sv.add_argument("--queue", type=_positive(int), default=4, help="requests that may wait (default 4)")
    from .service import Limits
    for f in dataclasses.fields(Limits):
        sv.add_argument("--" + f.name.replace("_", "-"), dest=f.name, type=_positive(type(f.default)),
                        default=f.default, metavar="N", help=f"{_LIMIT_HELP[f.name]} (default {f.default})")
    sv.set_defaults(func=cmd_serve)
    rq = sub.add_parser("request", help="ask a running service for a plan")
    rq.add_argument("scenario")
    rq.add_argument("--socket", help="service socket (default /run/rtplan/rtplan.sock)")
    rq.add_argument("-o", "--output", default="plan.json")
    rq.add_argument("--budget-s", type=float, default=None)
    rq.set_defaults(func=cmd_request)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if getattr(args, "budget_s", None) is not None and not (math.isfinite(args.budget_s) and args.budget_s > 0):
        _say("error: --budget-s must be a positive finite number")
        return 2
    try:
        return args.func(args)
    except ScenarioError as e:
        _say(f"error: {e}")
        return 2
    except KeyboardInterrupt:
        _say("interrupted")
        return 130
    except Exception as e:  # never a traceback for a user; RTPLAN_DEBUG=1 to see one
        if os.environ.get("RTPLAN_DEBUG"):
            raise
        _say(f"internal error: {type(e).__name__}: {e}")
        return 1


if __name__ == "__main__":
    sys.exit(main())
