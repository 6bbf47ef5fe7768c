"""`rtplan serve`: the planning service a vehicle's other software asks for plans.

Protocol: line-delimited JSON over a UNIX stream socket.
    request   {"id": ..., "scenario": {...rtplan.scenario/1...}, "budget_s": 60}
    progress  {"id": ..., "phase": 2, "seconds": 1.93}              (one per phase)
    answer    {"id": ..., "plan": {...rtplan.plan/1...}}  or  {"id": ..., "error": "..."}   (exactly one)
    cancel    {"cancel": id}  -> the request `id` is answered with an error "cancelled"
Requests run one at a time from a bounded queue; a request that finds the queue full is answered
at once with an error.  Any number of clients may be connected.  Malformed JSON, an invalid
scenario or an exhausted budget is an error answer on that connection; the service goes on.

systemd: the socket comes from LISTEN_FDS when socket-activated; READY=1 is sent to
$NOTIFY_SOCKET only after every kernel is compiled (or loaded from the cache) by planning a tiny
built-in case; STATUS= lines say what it is doing; WATCHDOG=1 pings follow WATCHDOG_USEC.
SIGTERM cancels the running request, answers it and every queued one, and exits 0.
"""
from __future__ import annotations

import json
import os
import queue
import selectors
import signal
import socket
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

DEFAULT_SOCKET = "/run/rtplan/rtplan.sock"
MAX_LINE = 4 * 1024 * 1024
MAX_BUDGET_S = 3600.0


def sd_notify(message: str) -> bool:
    """Send one sd_notify datagram (READY=1, STATUS=..., WATCHDOG=1) to $NOTIFY_SOCKET, if set.

    Never blocks: a notify socket whose queue is full drops the message (the service must keep
    serving whatever its supervisor does)."""
    addr = os.environ.get("NOTIFY_SOCKET")
    if not addr:
        return False
    if addr.startswith("@"):
        addr = "\0" + addr[1:]            # abstract namespace
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as s:
            s.setblocking(False)
            s.connect(addr)
            s.send(message.encode())
        return True
    except OSError:
        return False


def listen_socket(path: str | None) -> tuple[socket.socket, str]:
    """The listening socket: inherited from systemd (LISTEN_FDS) or bound at `path`."""
    if os.environ.get("LISTEN_PID") == str(os.getpid()) and int(os.environ.get("LISTEN_FDS", "0")) >= 1:
        s = socket.socket(fileno=3)
        for k in ("LISTEN_PID", "LISTEN_FDS", "LISTEN_FDNAMES"):
            os.environ.pop(k, None)
        return s, "systemd socket (fd 3)"
    path = path or DEFAULT_SOCKET
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if p.is_socket():
        p.unlink()
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(path)
    s.listen(16)
    return s, path


class Client:
    """One connected client: buffered line reader and a locked writer (worker and loop both write)."""

    def __init__(self, sock: socket.socket):
        self.sock = sock
        self.buf = b""
        self.lock = threading.Lock()
        self.closed = False

    def send(self, obj: dict) -> None:
        data = (json.dumps(obj, separators=(",", ":")) + "\n").encode()
        with self.lock:
            if self.closed:
                return
            try:
                self.sock.setblocking(True)
                self.sock.sendall(data)
            except OSError:
                self.closed = True


@dataclass
class Request:
    id: object
    scenario: object
    budget_s: float
    client: Client
    cancel: threading.Event = field(default_factory=threading.Event)


class Service:
    def __init__(self, sock: socket.socket, queue_size: int = 4, log=None):
        self.sock = sock
        self.queue: queue.Queue[Request] = queue.Queue(maxsize=queue_size)
        self.queue_size = queue_size
        self.running: Request | None = None
        self.stopping = threading.Event()
        self.log = log or (lambda m: print(f"rtplan serve: {m}", file=sys.stderr, flush=True))
        self.sel = selectors.DefaultSelector()
        self.worker = threading.Thread(target=self._work, name="planner", daemon=True)
        wd = os.environ.get("WATCHDOG_USEC")
        self.watchdog_s = int(wd) / 2e6 if wd and wd.isdigit() and int(wd) > 0 else None

    # ---- protocol --------------------------------------------------------------------------
    def handle_line(self, client: Client, line: bytes) -> None:
        try:
            msg = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            client.send({"id": None, "error": f"malformed JSON: {e}"})
            return
        if not isinstance(msg, dict):
            client.send({"id": None, "error": "a request must be a JSON object"})
            return
        if "cancel" in msg:
            self.cancel(msg["cancel"], client)
            return
        rid = msg.get("id")
        if "scenario" not in msg:
            client.send({"id": rid, "error": "request has no 'scenario'"})
            return
        budget = msg.get("budget_s", 120.0)
        if isinstance(budget, bool) or not isinstance(budget, (int, float)) or not 0 < budget <= MAX_BUDGET_S:
            client.send({"id": rid, "error": f"budget_s must be a number in (0, {MAX_BUDGET_S:g}]"})
            return
        from .scenario import ScenarioError, parse_scenario
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sc = parse_scenario(msg["scenario"])
        except ScenarioError as e:
            client.send({"id": rid, "error": f"invalid scenario: {e}"})
            return
        if self.stopping.is_set():
            client.send({"id": rid, "error": "service stopping"})
            return
        try:
            self.queue.put_nowait(Request(rid, sc, float(budget), client))
        except queue.Full:
            client.send({"id": rid, "error": f"queue full ({self.queue_size} requests waiting), try again later"})

    def cancel(self, rid, client: Client) -> None:
        r = self.running
        if r is not None and r.id == rid:
            r.cancel.set()
            return
        with self.queue.mutex:
            for q in self.queue.queue:
                if q.id == rid:
                    q.cancel.set()
                    return
        client.send({"id": rid, "error": "no such request to cancel"})

    # ---- planner thread --------------------------------------------------------------------
    def _work(self) -> None:
        from .runner import plan, plan_document
        while True:
            req = self.queue.get()
            if req is None:
                return
            if req.cancel.is_set() or self.stopping.is_set():
                req.client.send({"id": req.id, "error": "cancelled" if req.cancel.is_set() else "service stopping"})
                continue
            self.running = req
            sd_notify(f"STATUS=planning request {req.id!r}")
            try:
                settings = req.scenario.settings
                res = plan(req.scenario, settings, budget_s=req.budget_s, cancel=req.cancel,
                           progress=lambda rec, r=req: r.client.send({"id": r.id, "phase": rec["phase"],
                                                                       "seconds": rec.get("seconds")})
                           if "seconds" in rec else None)
                if req.cancel.is_set() and res.status != "ok":
                    req.client.send({"id": req.id, "error": "cancelled" + (": service stopping" if self.stopping.is_set() else "")})
                elif res.status == "failed" and "budget" in res.message:
                    req.client.send({"id": req.id, "error": res.message})
                else:
                    req.client.send({"id": req.id, "plan": plan_document(res)})
                self.log(f"request {req.id!r}: {res.status} in {res.seconds:.2f} s {res.message}")
            except Exception as e:   # a bug must not take the service down: answer and go on
                req.client.send({"id": req.id, "error": f"internal error: {type(e).__name__}: {e}"})
                self.log(f"request {req.id!r}: internal error {type(e).__name__}: {e}")
            finally:
                self.running = None
                sd_notify("STATUS=ready")

    # ---- event loop ------------------------------------------------------------------------
    def serve_forever(self) -> int:
        self.sock.setblocking(False)
        self.sel.register(self.sock, selectors.EVENT_READ, None)
        self.worker.start()
        last_ping = 0.0
        while not self.stopping.is_set():
            timeout = 0.5 if self.watchdog_s is None else min(0.5, self.watchdog_s)
            for key, _ in self.sel.select(timeout):
                if key.data is None:
                    self._accept()
                else:
                    self._read(key.data)
            if self.watchdog_s is not None and time.monotonic() - last_ping >= self.watchdog_s:
                sd_notify("WATCHDOG=1")
                last_ping = time.monotonic()
        return self._shutdown()

    def _accept(self) -> None:
        try:
            conn, _ = self.sock.accept()
        except (BlockingIOError, InterruptedError):
            return
        conn.setblocking(False)
        self.sel.register(conn, selectors.EVENT_READ, Client(conn))

    def _read(self, c: Client) -> None:
        try:
            with c.lock:
                c.sock.setblocking(False)
                data = c.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self.sel.unregister(c.sock)
            with c.lock:
                c.closed = True
                c.sock.close()
            return
        c.buf += data
        while b"\n" in c.buf:
            line, c.buf = c.buf.split(b"\n", 1)
            if line.strip():
                self.handle_line(c, line)
        if len(c.buf) > MAX_LINE:
            c.buf = b""
            c.send({"id": None, "error": f"request line longer than {MAX_LINE} bytes"})

    def stop(self, *_):
        self.stopping.set()

    def _shutdown(self) -> int:
        sd_notify("STOPPING=1")
        r = self.running
        if r is not None:
            r.cancel.set()
        while True:
            try:
                q = self.queue.get_nowait()
            except queue.Empty:
                break
            if q is not None:
                q.client.send({"id": q.id, "error": "service stopping"})
        self.queue.put(None)
        self.worker.join(timeout=30)
        self.log("stopped")
        return 0


def serve(socket_path: str | None = None, queue_size: int = 4) -> int:
    """Listen first (clients connecting now wait in the backlog), warm up, then tell systemd READY=1."""
    log = lambda m: print(f"rtplan serve: {m}", file=sys.stderr, flush=True)
    try:
        sock, where = listen_socket(socket_path)
    except OSError as e:
        log(f"error: cannot listen on {socket_path or DEFAULT_SOCKET}: {e.strerror or e}")
        return 1
    svc = Service(sock, queue_size, log)
    signal.signal(signal.SIGTERM, svc.stop)
    signal.signal(signal.SIGINT, svc.stop)
    sd_notify("STATUS=compiling the planner (first start on a Raspberry Pi 4 takes minutes)")
    log(f"listening on {where}; warming up")
    from .runner import warm_up
    secs = warm_up()
    log(f"warm-up done in {secs:.1f} s")
    if not svc.stopping.is_set():         # a SIGTERM during warm-up: shut down without READY
        sd_notify("READY=1\nSTATUS=ready")
    return svc.serve_forever()


def request(scenario_doc: dict, socket_path: str, budget_s: float | None, on_progress, rid: str = "1") -> dict:
    """Client side: send one request and return the final answer (plan or error)."""
    msg = {"id": rid, "scenario": scenario_doc}
    if budget_s is not None:
        msg["budget_s"] = budget_s
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.connect(socket_path)
        s.sendall((json.dumps(msg) + "\n").encode())
        f = s.makefile("rb")
        for line in f:
            ans = json.loads(line)
            if ans.get("id") != rid:
                continue
            if "plan" in ans or "error" in ans:
                return ans
            on_progress(ans)
    return {"id": rid, "error": "the service closed the connection"}
