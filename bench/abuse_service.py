"""Abuse `rtplan serve` as a hostile client would, one probe per resource, and check it survives.

    .venv/bin/python bench/abuse_service.py [--json report.json]

Starts the real service (`python -m rtplan serve`) on a UNIX socket in a temporary folder (no
network: loopback UNIX sockets only), waits for its READY=1 on a fake $NOTIFY_SOCKET, then sends,
one after another on the same service:

  servo      a 1 ms steering servo over a 330 m drive past 30 posts (RK4 sub-step caches ~GBs)
  yard       a reversing search at planner.kg = 0.5 in a 1.9 km yard (its 0.25 m maps: 58 M nodes)
  yard_mid   motion "any" in a 240 m yard (its maps pass --max-grid-nodes): planned, or refused
  expansions the same with planner.search_expansions = 2 M (the search's nodes cannot fit)
  budget_cap budget_s = 3600 (above the service's --max-budget-s)
  search_cap planner.search_budget_s = 1e5 inside a 20 s request (the request's budget must hold)
  queue6     one client queueing six 600 s requests at once (--max-pending: two are taken)
  typo       a key with a typo (vehicle.max_articulaton): must come back as a warning
  malformed  malformed JSON, a non-object, a bad id
  oversize   a 2 MiB line (over --max-line-bytes), and one sent in small pieces

Each probe must be answered with an error or a plan (never silence, never a dead service) within
its bound; then the service must serve an `ok` plan that ../shared/tools/verify_plan.py accepts
(skipped, and said so, when that verifier is absent).  A thread samples the service's VmHWM
(/proc/PID/status) every 0.1 s: it must stay under 1024 MB (the unit's MemoryMax=1G).  Every read
has a timeout and every loop a bound; the whole script ends within about 10 minutes.  Exit 0 when
every check passes, 1 otherwise; one line per probe on stdout.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
VERIFIER = REPO.parent / "shared" / "tools" / "verify_plan.py"
MEMORY_MAX_MB = 1024.0
READY_TIMEOUT_S = 600.0


def _doc(name: str) -> dict:
    return tomllib.loads((REPO / "rtplan" / "data" / name).read_text())


TINY = _doc("tiny.toml")
QUICK = json.loads(json.dumps(TINY))
QUICK["planner"] = {"nodes": 6, "refine_nodes": [8], "kg": 2, "solver": {"max_major_iter": 2, "max_minor_iter": 3}}
GOOD = json.loads(json.dumps(TINY))
GOOD["planner"] = {"nodes": 10, "refine_nodes": [14], "kg": 2}


def copy(doc):
    return json.loads(json.dumps(doc))


def servo_probe() -> dict:
    doc = copy(QUICK)
    doc["vehicle"]["steer_time_constant"] = 0.001
    doc["workspace"] = {"x": [0.0, 340.0], "y": [0.0, 10.0]}
    doc["goal"]["x"] = 330.0
    doc["obstacles"] = [{"vertices": [[20.0 + 10 * i, 9.3], [20.4 + 10 * i, 9.3], [20.4 + 10 * i, 9.7]]}
                        for i in range(30)]
    return doc


def yard_probe(size: float, motion: str = "reverse") -> dict:
    doc = _doc("tiny_reverse.toml") if (REPO / "rtplan" / "data" / "tiny_reverse.toml").exists() else copy(TINY)
    doc["motion"] = motion
    doc["workspace"] = {"x": [0.0, size], "y": [0.0, size]}
    doc["planner"] = {"kg": 0.5}
    return doc


def search_cap_probe() -> dict:
    doc = yard_probe(60.0)
    doc["goal"].update(x=50.0, y=40.0)
    doc["planner"] = {"search_budget_s": 1e5}
    return doc


def long_probe() -> dict:
    doc = tomllib.loads((REPO / "examples" / "paper_like.toml").read_text())
    doc["planner"] = dict(doc.get("planner", {}), solver="pysolnp")
    return doc


class Peak(threading.Thread):
    """Samples VmHWM of a process every 0.1 s (the kernel's own peak, so nothing is missed)."""

    def __init__(self, pid: int):
        super().__init__(daemon=True)
        self.pid, self.mb, self.done = pid, 0.0, threading.Event()

    def read(self) -> float:
        try:
            for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
                if line.startswith("VmHWM:"):
                    self.mb = max(self.mb, int(line.split()[1]) / 1024)
        except OSError:
            pass
        return self.mb

    def run(self):
        while not self.done.wait(0.1):
            self.read()


class Client:
    def __init__(self, path: str, timeout: float):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout)
        self.sock.connect(path)
        self.f = self.sock.makefile("rb")

    def send(self, obj) -> None:
        data = obj if isinstance(obj, bytes) else json.dumps(obj).encode()
        self.sock.sendall(data if data.endswith(b"\n") else data + b"\n")

    def final(self, rid=None, max_lines: int = 200) -> dict | None:
        """The next answer (not a progress line) for `rid` (any id when None); None at EOF."""
        for _ in range(max_lines):
            line = self.f.readline()
            if not line:
                return None
            msg = json.loads(line)
            if "plan" in msg or "error" in msg:
                if rid is None or msg.get("id") in (rid, None):
                    return msg
        raise AssertionError("only progress lines")

    def close(self):
        self.f.close()
        self.sock.close()


def outcome(ans) -> str:
    if ans is None:
        return "no answer (connection closed)"
    if "plan" in ans:
        p = ans["plan"]
        return f"plan {p['status']}" + (f": {p['message'][:140]}" if p.get("message") else "")
    return f"error [{ans.get('kind')}]: {ans['error'][:300]}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the report here too")
    args = ap.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="rtabuse", dir="/tmp")
    sock_path, notify_path = os.path.join(tmp, "s.sock"), os.path.join(tmp, "n.sock")
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(notify_path)
    log_path = os.path.join(tmp, "serve.log")
    log = open(log_path, "w")
    env = dict(os.environ, NOTIFY_SOCKET=notify_path)
    env.pop("WATCHDOG_USEC", None)
    proc = subprocess.Popen([sys.executable, "-m", "rtplan", "serve", "--socket", sock_path], env=env, stderr=log,
                            cwd=tmp)
    report: dict = {"probes": []}
    failures: list[str] = []
    peak = Peak(proc.pid)

    def check(name: str, ok: bool, what: str, seconds: float, **extra) -> None:
        report["probes"].append(dict(name=name, ok=ok, outcome=what, seconds=round(seconds, 2),
                                     vmhwm_mb=round(peak.read(), 1), **extra))
        print(f"{'ok  ' if ok else 'FAIL'} {name:10s} {seconds:7.2f} s  VmHWM {peak.mb:6.0f} MB  {what}", flush=True)
        if not ok:
            failures.append(name)

    try:
        t0 = time.monotonic()
        notify.settimeout(READY_TIMEOUT_S)
        for _ in range(10_000):
            if b"READY=1" in notify.recv(4096):
                break
        report["ready_s"] = round(time.monotonic() - t0, 1)
        peak.start()
        report["vmhwm_ready_mb"] = round(peak.read(), 1)
        print(f"service ready in {report['ready_s']} s, VmHWM {report['vmhwm_ready_mb']:.0f} MB", flush=True)

        def one(name, doc, budget, bound, accept):
            c = Client(sock_path, bound)
            t = time.monotonic()
            try:
                c.send({"id": name, "scenario": doc, "budget_s": budget})
                ans = c.final(name)
            except socket.timeout:
                ans = None
            finally:
                c.close()
            dt = time.monotonic() - t
            check(name, ans is not None and accept(ans) and proc.poll() is None, outcome(ans), dt)
            return ans

        one("servo", servo_probe(), 60, 120, lambda a: "plan" in a or a.get("kind") == "refused")
        one("yard", yard_probe(1900.0), 60, 180, lambda a: "plan" in a or a.get("kind") == "refused")
        one("yard_mid", yard_probe(240.0, "any"), 60, 180, lambda a: "plan" in a or a.get("kind") == "refused")
        big_search = yard_probe(240.0, "any")
        big_search["planner"]["search_expansions"] = 2_000_000
        one("expansions", big_search, 60, 180, lambda a: "plan" in a or a.get("kind") == "refused")
        one("budget_cap", QUICK, 3600, 60, lambda a: a.get("kind") == "bad_request" and a["error"].startswith("budget_s"))
        # the request's 20 s budget holds whatever the search's own cap says (+ a few s of answer)
        ans = one("search_cap", search_cap_probe(), 20, 60, lambda a: "plan" in a)
        if ans is not None and "plan" in ans:
            report["search_cap_plan_seconds"] = ans["plan"]["metrics"].get("total_seconds")

        # six long requests from one client at once: at most --max-pending (2) taken, the rest busy
        c = Client(sock_path, 30)
        t = time.monotonic()
        long_doc = long_probe()
        for k in range(6):
            c.send({"id": f"long{k}", "scenario": long_doc, "budget_s": 600})
        answers = []
        try:
            for _ in range(4):
                answers.append(c.final())
        except socket.timeout:
            pass
        busy = sum(1 for a in answers if a and a.get("kind") == "busy")
        c.close()                                      # hangs up: its two pending requests are cancelled
        check("queue6", busy == 4 and proc.poll() is None, f"{6 - busy} of 6 accepted, {busy} busy: "
              + (outcome(answers[0]) if answers else "no answer"), time.monotonic() - t, accepted=6 - busy)

        typo = copy(QUICK)
        typo["vehicle"]["max_articulaton"] = 0.2
        ans = one("typo", typo, 60, 120, lambda a: "vehicle.max_articulaton: unknown key, ignored" in a.get("warnings", []))

        c = Client(sock_path, 30)
        t = time.monotonic()
        got = []
        for line in (b"{not json", b"[1, 2]", json.dumps({"id": [1], "scenario": {}}).encode()):
            c.send(line)
            got.append(c.final())
        c.close()
        check("malformed", all(a is not None and a.get("kind") == "bad_request" for a in got) and proc.poll() is None,
              "; ".join(outcome(a) for a in got), time.monotonic() - t)

        c = Client(sock_path, 30)
        t = time.monotonic()
        c.send(b"x" * (2 << 20))
        first = c.final()
        for _ in range(300):                          # 300 x 4 KiB without a newline, then the newline
            c.sock.sendall(b"y" * 4096)
        c.sock.sendall(b"z" * (1 << 20) + b"\n")
        second = c.final()
        c.close()
        check("oversize", all(a is not None and "longer than" in a.get("error", "") for a in (first, second))
              and proc.poll() is None, outcome(first), time.monotonic() - t)

        # then a good plan from the same service, verified independently
        c = Client(sock_path, 300)
        t = time.monotonic()
        c.send({"id": "good", "scenario": GOOD, "budget_s": 200})
        ans = c.final("good")
        c.close()
        ok = ans is not None and "plan" in ans and ans["plan"]["status"] == "ok"
        verdict = "not verified"
        if ok and VERIFIER.exists():
            (Path(tmp) / "s.json").write_text(json.dumps(GOOD))
            (Path(tmp) / "p.json").write_text(json.dumps(ans["plan"]))
            r = subprocess.run([sys.executable, str(VERIFIER), str(Path(tmp) / "s.json"), str(Path(tmp) / "p.json")],
                               capture_output=True, text=True, timeout=300)
            ok = r.returncode == 0
            verdict = "verify_plan.py: " + ("passed" if ok else r.stdout.strip()[:200] + r.stderr.strip()[-200:])
        elif ok:
            verdict = f"verify_plan.py absent ({VERIFIER}): SKIPPED the independent check"
        check("good", ok, outcome(ans) + "; " + verdict, time.monotonic() - t)
    except Exception as e:                             # a probe that could not even be sent
        failures.append(f"script: {type(e).__name__}: {e}")
        print(f"FAIL script: {type(e).__name__}: {e}", flush=True)
    finally:
        peak.read()
        peak.done.set()
        report["vmhwm_mb"] = round(peak.mb, 1)
        alive = proc.poll() is None
        report["alive_at_end"] = alive
        if alive:
            proc.send_signal(signal.SIGTERM)
            try:
                report["exit_code"] = proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.kill()
                report["exit_code"] = proc.wait(10)
        else:
            report["exit_code"] = proc.returncode
            failures.append(f"service died (exit {proc.returncode})")
        log.close()
        report["log_tail"] = Path(log_path).read_text()[-3000:]
        notify.close()
        shutil.rmtree(tmp, ignore_errors=True)
    if report["vmhwm_mb"] >= MEMORY_MAX_MB:
        failures.append(f"VmHWM {report['vmhwm_mb']} MB >= {MEMORY_MAX_MB:g} MB")
    report["failures"] = failures
    print(f"service VmHWM {report['vmhwm_mb']:.0f} MB (< {MEMORY_MAX_MB:g}), exit {report['exit_code']}; "
          + ("PASS" if not failures else "FAIL: " + ", ".join(failures)), flush=True)
    if failures:
        print(report["log_tail"], file=sys.stderr)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
