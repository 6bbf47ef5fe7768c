"""`rtplan serve` as a real subprocess on a temporary socket with a fake NOTIFY_SOCKET."""
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import pytest

from conftest import EXAMPLES, REPO, VERIFIER

TINY = tomllib.loads((REPO / "rtplan" / "data" / "tiny.toml").read_text())
TINY["planner"] = {"nodes": 10, "refine_nodes": [14], "kg": 2}
LONG = tomllib.loads((EXAMPLES / "paper_like.toml").read_text())


class Notify:
    """A datagram socket standing in for systemd's $NOTIFY_SOCKET."""

    def __init__(self, path):
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(path)
        self.messages = []

    def wait_for(self, text, timeout=120):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.sock.settimeout(max(0.01, end - time.monotonic()))
            try:
                msg = self.sock.recv(4096).decode()
            except socket.timeout:
                break
            self.messages.append(msg)
            if text in msg:
                return msg
        raise AssertionError(f"no {text!r} in {self.messages}")


class Service:
    def __init__(self, *args, activate=False):
        self.dir = tempfile.mkdtemp(prefix="rtp", dir="/tmp")
        self.sock_path = os.path.join(self.dir, "s.sock")
        self.notify = Notify(os.path.join(self.dir, "n.sock"))
        env = dict(os.environ, NOTIFY_SOCKET=self.notify.path, WATCHDOG_USEC="400000")
        cmd = [sys.executable, "-m", "rtplan", "serve", "--socket", self.sock_path, *args]
        if activate:
            cmd = ["systemd-socket-activate", "-l", self.sock_path, "--setenv=NOTIFY_SOCKET", "--setenv=WATCHDOG_USEC"] + cmd
        self.proc = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True)
        # systemd-socket-activate starts the service on the first connection, as systemd does
        self.ready = None if activate else self.notify.wait_for("READY=1")

    def connect(self):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        for _ in range(100):
            try:
                s.connect(self.sock_path)
                break
            except (FileNotFoundError, ConnectionRefusedError):
                time.sleep(0.05)
        s.settimeout(300)
        return s, s.makefile("rb")

    def close(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(60)
        self.notify.sock.close()
        shutil.rmtree(self.dir, ignore_errors=True)


def send(sock, obj):
    sock.sendall((obj if isinstance(obj, str) else json.dumps(obj)).encode() + b"\n")


def answer(f, rid):
    """Progress lines until the one final answer for `rid`."""
    progress = []
    for line in f:
        msg = json.loads(line)
        assert msg.get("id") == rid, msg
        if "plan" in msg or "error" in msg:
            return msg, progress
        progress.append(msg)
    raise AssertionError("connection closed")


@pytest.fixture(scope="module")
def svc():
    s = Service("--queue", "1")
    yield s
    s.close()


def test_ready_only_after_warm_up(svc):
    assert any(m.startswith("STATUS=compiling") for m in svc.notify.messages[:-1])
    assert "READY=1" in svc.ready
    assert svc.notify.wait_for("WATCHDOG=1", timeout=5)


def test_plan_request_is_answered_with_a_verified_plan(svc, tmp_path):
    s, f = svc.connect()
    send(s, {"id": "a", "scenario": TINY, "budget_s": 120})
    ans, progress = answer(f, "a")
    plan = ans["plan"]
    assert plan["status"] == "ok" and plan["verification"]["passed"]
    assert [p["phase"] for p in progress][:6] == [1, 2, 3, 4, 5, 6] and all(p["seconds"] >= 0 for p in progress)
    if VERIFIER.exists():
        (tmp_path / "s.json").write_text(json.dumps(TINY))
        (tmp_path / "p.json").write_text(json.dumps(plan))
        r = subprocess.run([sys.executable, str(VERIFIER), str(tmp_path / "s.json"), str(tmp_path / "p.json")])
        assert r.returncode == 0


def test_bad_lines_get_errors_and_the_service_goes_on(svc):
    s, f = svc.connect()
    send(s, "{not json")
    assert "malformed JSON" in json.loads(f.readline())["error"]
    bad = json.loads(json.dumps(TINY))
    bad["vehicle"]["truck"]["width"] = -1
    send(s, {"id": 7, "scenario": bad})
    assert json.loads(f.readline()) == {"id": 7, "error": "invalid scenario: vehicle.truck.width: must be positive, got -1"}
    send(s, {"id": 8, "scenario": TINY, "budget_s": -3})
    assert "budget_s" in json.loads(f.readline())["error"]
    send(s, {"id": 9, "scenario": TINY})
    ans, _ = answer(f, 9)
    assert ans["plan"]["status"] == "ok"


def test_two_clients_full_queue_and_cancel(svc):
    (s1, f1), (s2, f2), (s3, f3) = svc.connect(), svc.connect(), svc.connect()
    send(s1, {"id": "long", "scenario": LONG, "budget_s": 600})
    msg = json.loads(f1.readline())                     # progress: it is running
    assert msg["id"] == "long" and "phase" in msg
    send(s2, {"id": "queued", "scenario": TINY})         # waits in the queue (size 1)
    time.sleep(0.3)
    send(s3, {"id": "rejected", "scenario": TINY})
    t0 = time.monotonic()
    assert json.loads(f3.readline())["error"].startswith("queue full")
    assert time.monotonic() - t0 < 2.0                   # at once, not after the running plan
    send(s3, {"cancel": "long"})
    ans, _ = answer(f1, "long")
    assert ans["error"] == "cancelled"
    ans2, _ = answer(f2, "queued")                       # the second client is served next
    assert ans2["plan"]["status"] == "ok"


def test_sigterm_during_a_plan_answers_it_and_exits_0():
    svc = Service()
    try:
        s, f = svc.connect()
        send(s, {"id": "x", "scenario": LONG, "budget_s": 600})
        assert "phase" in json.loads(f.readline())
        svc.proc.send_signal(signal.SIGTERM)
        ans, _ = answer(f, "x")
        assert ans["error"].startswith("cancelled")
        assert svc.proc.wait(60) == 0
        assert "STOPPING=1" in svc.notify.wait_for("STOPPING=1", timeout=10)
    finally:
        svc.close()


@pytest.mark.skipif(shutil.which("systemd-socket-activate") is None, reason="systemd-socket-activate not installed")
def test_socket_activation():
    svc = Service(activate=True)
    try:
        s, f = svc.connect()
        send(s, {"id": 1, "scenario": TINY})         # waits in the inherited socket during warm-up
        assert "READY=1" in svc.notify.wait_for("READY=1")
        ans, _ = answer(f, 1)
        assert ans["plan"]["status"] == "ok"
        log = "".join(svc.proc.stderr.readline() for _ in range(5))   # the activator logs 3 lines first
        assert "listening on systemd socket (fd 3)" in log
    finally:
        svc.close()


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_units_verify_and_are_hardened(tmp_path):
    """systemd-analyze checks that ExecStart exists: point it at this venv's rtplan for the check."""
    exe = Path(sys.executable).with_name("rtplan")
    svc = (REPO / "deploy" / "rtplan.service").read_text().replace("/opt/rtplan/venv/bin/rtplan", str(exe))
    (tmp_path / "rtplan.service").write_text(svc)
    shutil.copy(REPO / "deploy" / "rtplan.socket", tmp_path / "rtplan.socket")
    r = subprocess.run(["systemd-analyze", "verify", "rtplan.socket", "rtplan.service"], cwd=tmp_path,
                       capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    r = subprocess.run(["systemd-analyze", "security", "--offline=yes", "rtplan.service"], cwd=tmp_path,
                       capture_output=True, text=True)
    line = [l for l in r.stdout.splitlines() if "Overall exposure level" in l][0]
    assert float(line.split(":")[1].split()[0]) <= 2.0, line
    assert "MemoryDenyWriteExecute=yes" not in svc and "Type=notify" in svc and "DynamicUser=yes" in svc
    assert "NUMBA_CACHE_DIR=/var/cache/rtplan" in svc


def test_unusable_socket_path_is_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    r = subprocess.run([sys.executable, "-m", "rtplan", "serve", "--socket", str(blocker / "s.sock")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert r.stderr.strip().splitlines() == [f"rtplan serve: error: cannot listen on {blocker / 's.sock'}: File exists"]


def test_install_script_is_valid_sh():
    assert subprocess.run(["sh", "-n", str(REPO / "deploy" / "install.sh")]).returncode == 0
