"""`rtplan request` and `rtplan plan` exit codes, `--timeout`, warnings on stderr and Ctrl-C.

The service side is a fake UNIX-socket server in a thread that answers as it is told (each exit
code from one answer type), so these run in well under a second each; Ctrl-C is a real
`rtplan plan` subprocess interrupted in the middle of its run."""
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import tomllib

import pytest

from conftest import EXAMPLES, REPO
from rtplan.cli import EXIT_CODES, build_parser, main

QUICK = tomllib.loads((REPO / "rtplan" / "data" / "tiny.toml").read_text())
QUICK["planner"] = {"nodes": 6, "refine_nodes": [8], "kg": 2, "solver": {"max_major_iter": 2, "max_minor_iter": 3}}


class FakeService:
    """Accepts one connection, reads one line and replies with `reply(request)` (a list of
    messages; None: say nothing and hold the connection; "close": close it at once)."""

    def __init__(self, reply):
        self.dir = tempfile.mkdtemp(prefix="rtq", dir="/tmp")
        self.path = os.path.join(self.dir, "s.sock")
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.bind(self.path)
        self.sock.listen(4)
        self.sock.settimeout(20)
        self.reply = reply
        self.held = []
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        try:
            conn, _ = self.sock.accept()
        except OSError:
            return
        conn.settimeout(20)
        f = conn.makefile("rb")
        req = json.loads(f.readline())
        out = self.reply(req)
        if out == "close":
            conn.close()
            return
        if out is None:
            self.held.append(conn)
            return
        for msg in out:
            conn.sendall((json.dumps(msg) + "\n").encode())
        conn.close()

    def close(self):
        self.sock.close()
        for c in self.held:
            c.close()
        self.thread.join(5)


@pytest.fixture
def scenario_file(tmp_path):
    p = tmp_path / "s.json"
    p.write_text(json.dumps(QUICK))
    return p


def _plan(status, message=""):
    return {"schema": "rtplan.plan/1", "status": status, "message": message, "scenario": "x"}


@pytest.mark.parametrize("answer,code", [
    (lambda r: [{"id": r["id"], "phase": 1, "seconds": 0.1}, {"id": r["id"], "plan": _plan("ok"), "warnings": []}], 0),
    (lambda r: [{"id": r["id"], "plan": _plan("failed", "time budget of 1 s exhausted in phase 3"), "warnings": []}], 1),
    (lambda r: [{"id": r["id"], "plan": _plan("infeasible", "start footprint"), "warnings": []}], 1),
    (lambda r: [{"id": r["id"], "error": "invalid scenario: goal.x: missing", "kind": "bad_request"}], 2),
    (lambda r: [{"id": r["id"], "error": "refused: obstacles: ...", "kind": "refused"}], 2),
    (lambda r: [{"id": r["id"], "error": "internal error: KeyError: 'x'", "kind": "internal"}], 3),
    (lambda r: [{"id": None, "error": "too many connections (16, --max-clients)", "kind": "busy"}], 5),
    (lambda r: [{"id": r["id"], "error": "queue full", "kind": "busy"}], 5),
    (lambda r: "close", 5),
])
def test_request_exit_code_per_answer(scenario_file, tmp_path, capsys, answer, code):
    srv = FakeService(answer)
    try:
        assert main(["request", str(scenario_file), "--socket", srv.path, "-o", str(tmp_path / "p.json")]) == code
    finally:
        srv.close()
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert (tmp_path / "p.json").exists() == (code in (0, 1))   # a plan answer, and only that, writes the file


def test_request_timeout_expires_with_exit_4(scenario_file, tmp_path, capsys):
    srv = FakeService(lambda r: None)                            # accepts, reads, never answers
    try:
        assert main(["request", str(scenario_file), "--socket", srv.path, "--timeout", "0.5",
                     "-o", str(tmp_path / "p.json")]) == 4
    finally:
        srv.close()
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"rtplan: error: no answer from the service at {srv.path} within --timeout 0.5 s (the request is cancelled)")


def test_request_timeout_does_not_cut_a_request_that_answers(scenario_file, tmp_path):
    srv = FakeService(lambda r: [{"id": r["id"], "plan": _plan("ok"), "warnings": []}])
    try:
        assert main(["request", str(scenario_file), "--socket", srv.path, "--timeout", "30",
                     "-o", str(tmp_path / "p.json")]) == 0
    finally:
        srv.close()


def test_request_to_no_service_is_exit_5(scenario_file, tmp_path, capsys):
    missing = tmp_path / "none.sock"
    assert main(["request", str(scenario_file), "--socket", str(missing), "-o", str(tmp_path / "p.json")]) == 5
    assert capsys.readouterr().err.strip().startswith(f"rtplan: error: cannot reach the service at {missing}: ")


def test_request_prints_the_answers_warnings(scenario_file, tmp_path, capsys):
    w = "vehicle.max_articulaton: unknown key, ignored"
    srv = FakeService(lambda r: [{"id": r["id"], "plan": _plan("ok"), "warnings": [w]}])
    try:
        assert main(["request", str(scenario_file), "--socket", srv.path, "-o", str(tmp_path / "p.json")]) == 0
    finally:
        srv.close()
    assert f"rtplan: warning: {w}" in capsys.readouterr().err.splitlines()


def test_plan_prints_the_scenarios_warnings(tmp_path, capsys):
    doc = json.loads(json.dumps(QUICK))
    doc["vehicle"]["max_articulaton"] = 0.2
    p = tmp_path / "s.json"
    p.write_text(json.dumps(doc))
    main(["plan", str(p), "-o", str(tmp_path / "p.json")])
    assert capsys.readouterr().err.splitlines().count("rtplan: warning: vehicle.max_articulaton: unknown key, ignored") == 1


def test_plan_internal_error_is_exit_3(scenario_file, tmp_path, capsys, monkeypatch):
    from rtplan import runner

    def broken(*a, **k):
        raise RuntimeError("a bug")
    monkeypatch.setattr(runner, "plan", broken)
    assert main(["plan", str(scenario_file), "-o", str(tmp_path / "p.json")]) == 3
    assert capsys.readouterr().err.strip().splitlines()[-1] == "rtplan: internal error: RuntimeError: a bug"


def test_plan_above_its_memory_limit_is_exit_2(scenario_file, tmp_path, capsys):
    assert main(["plan", str(scenario_file), "--max-memory-mb", "1", "-o", str(tmp_path / "p.json")]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith("rtplan: error: ") and "more than --max-memory-mb 1" in line, line
    assert not (tmp_path / "p.json").exists()


def test_help_lists_every_exit_code():
    epilog = build_parser().epilog
    for code in (0, 1, 2, 3, 4, 5, 130):
        assert f"{code} {EXIT_CODES[code]}" in epilog


def test_ctrl_c_in_plan_writes_the_best_attempt_and_exits_130(tmp_path):
    """A real `rtplan plan` (paper-like case on the slow pysolnp reference, ~40 s) interrupted
    once Phase 3 is done: the run is cancelled, its best attempt written, exit 130."""
    doc = tomllib.loads((EXAMPLES / "paper_like.toml").read_text())
    doc["planner"] = dict(doc.get("planner", {}), solver="pysolnp")
    p = tmp_path / "s.json"
    p.write_text(json.dumps(doc))
    out = tmp_path / "p.json"
    # SIGINT at its default in the child: a shell without job control starts a background job
    # (`bash .ci/run &`) with SIGINT ignored, the child would inherit that, and Python then
    # installs no KeyboardInterrupt handler (the plan simply finishes, exit 0)
    proc = subprocess.Popen([sys.executable, "-m", "rtplan", "plan", str(p), "-o", str(out)],
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines = []
    try:
        for _ in range(200):                                     # bounded: progress lines until phase 3
            line = proc.stderr.readline()
            if not line:
                break
            lines.append(line)
            if line.startswith("rtplan: phase 3 "):
                break
        assert lines and lines[-1].startswith("rtplan: phase 3 "), lines
        proc.send_signal(signal.SIGINT)
        _, rest = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 130, lines + [rest]
    plan = json.loads(out.read_text())
    assert plan["status"] == "failed" and "cancelled" in plan["message"], plan["message"]
    assert "trajectory" in plan                                  # Phase 3's result at least
    assert "Traceback" not in rest
