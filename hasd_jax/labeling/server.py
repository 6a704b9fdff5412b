"""The labeling web app: standard library only (ThreadingHTTPServer + sqlite3 + json).

Routes
    GET  /                      the page (static/index.html; app.js and app.css under /static/)
    GET  /api/state?annotator=  progress, label count and the next pair for that annotator
    GET  /img/<qid>_<side>.png  a segment image, rendered on first request into <labeling>/img/
    POST /api/answer            {"annotator", "qid", "choice"[, "set"]}  choice in left/right/equal/skip
    POST /api/undo              {"annotator"}                   retracts that annotator's last answer

Every request is validated before anything is written: unknown routes 404, bad methods 405, POSTs
must be application/json with a Content-Length under MAX_BODY (411/413/415), bodies must be exact
objects (400), query ids must exist (404). Images come only from the labeling folder's img/ (a fixed
name pattern, then a realpath check). Bound to localhost, the Host header must name localhost too,
which stops DNS-rebinding pages from talking to the server.
"""
from __future__ import annotations

import json
import os
import re
import sys
import threading
from dataclasses import dataclass, field
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, urlsplit

from envs_mjx.core import RoomSpec
from hasd_jax.labeling import LabelingError
from hasd_jax.rundir import RunPaths
from hasd_jax.labeling.queries import QuerySet, open_query_set, room_for_env
from hasd_jax.labeling.render import render_segment
from hasd_jax.labeling.store import CHOICES, DB_FILE, LabelStore, valid_annotator

MAX_BODY = 4096
STATIC_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "static")
STATIC_FILES = {"index.html": "text/html; charset=utf-8", "app.js": "text/javascript; charset=utf-8",
                "app.css": "text/css; charset=utf-8"}
IMG_RE = re.compile(r"^/img/(\d{1,7})_(left|right)\.png$")
SIDES = ("left", "right")
LOOPBACK = ("127.0.0.1", "localhost", "::1")
CSP = "default-src 'self'; img-src 'self'; style-src 'self'; script-src 'self'; frame-ancestors 'none'"


_GONE = (BrokenPipeError, ConnectionResetError, ConnectionAbortedError, TimeoutError)


class RequestError(Exception):
    """Turned into a JSON error response with this status."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


@dataclass
class LabelApp:
    """Everything one labeling session serves: the query set, the store, the image folder."""

    run_dir: str
    label_dir: str
    queries: QuerySet
    store: LabelStore
    room: RoomSpec
    annotator: str = "anonymous"
    _render_locks: dict = field(default_factory=dict)
    _locks_guard: threading.Lock = field(default_factory=threading.Lock)

    @property
    def set_id(self) -> str:
        """Names the query set, so an answer meant for a replaced set (live mode) is refused."""
        return os.path.basename(os.path.normpath(self.label_dir))

    @property
    def img_dir(self) -> str:
        return os.path.join(self.label_dir, "img")

    # -----------------------------------------------------------------------------------------
    def state(self, annotator: str) -> dict:
        """What the page shows: progress, counts, the pair to label and the one after (prefetch)."""
        done = self.store.answered(annotator)
        todo = [q for q in range(self.queries.size) if q not in done]
        last = self.store.last_answer(annotator)
        return {
            "annotator": annotator,
            "total": self.queries.size,
            "answered": len(done),
            "labels": self.store.count(),
            "mine": self.store.count(annotator),
            "query": self._pair(todo[0]) if todo else None,
            "prefetch": self._pair(todo[1]) if len(todo) > 1 else None,
            "last": None if last is None else {"qid": last[0], "choice": last[1]},
            "done": not todo,
            "set": self.set_id,
            "segment": int(self.queries.meta.get("segment", 0)),
            "env": self.queries.meta.get("env", ""),
        }

    def _pair(self, qid: int) -> dict:
        return {"qid": qid, "left": f"/img/{qid}_left.png", "right": f"/img/{qid}_right.png"}

    def image(self, qid: int, side: str) -> str:
        """Path of the image, rendered once (per-file lock: concurrent requests render it once)."""
        path = os.path.join(self.img_dir, f"{qid}_{side}.png")
        real, root = os.path.realpath(path), os.path.realpath(self.img_dir)
        if os.path.commonpath([real, root]) != root:
            raise RequestError(404, "not found")
        if os.path.isfile(real):
            return real
        with self._locks_guard:
            lock = self._render_locks.setdefault((qid, side), threading.Lock())
        with lock:
            if not os.path.isfile(real):
                s = SIDES.index(side)
                render_segment(real, self.queries.seg_xy[qid, s], self.queries.start_pos[qid, s, 0], self.room, side)
        return real


# ---------------------------------------------------------------------------------------------
class Handler(BaseHTTPRequestHandler):
    server_version = "hasd-labeling/1"
    sys_version = ""
    timeout = 15  # seconds to send a request; slow or stuck clients cannot pin a thread forever
    protocol_version = "HTTP/1.1"

    @property
    def app(self) -> LabelApp:
        return self.server.app  # type: ignore[attr-defined]

    def log_message(self, fmt: str, *args) -> None:
        if getattr(self.server, "verbose", False):
            sys.stderr.write("%s - %s\n" % (self.address_string(), fmt % args))

    # -----------------------------------------------------------------------------------------
    def do_GET(self) -> None:
        self._dispatch(self._get)

    def do_HEAD(self) -> None:
        self._dispatch(self._get)

    def do_POST(self) -> None:
        self._dispatch(self._post)

    def _not_allowed(self) -> None:
        self._dispatch(self._refuse)

    def _refuse(self) -> None:
        self._drain()
        raise RequestError(405, "method not allowed")

    do_PUT = do_DELETE = do_PATCH = do_OPTIONS = _not_allowed

    def _dispatch(self, fn) -> None:
        """Any failure answers with a status; nothing escapes to kill the connection thread."""
        try:
            self._check_host()
            fn()
        except RequestError as e:
            self._reply_error(e.status, str(e))
        except _GONE:
            self.close_connection = True
        except Exception as e:  # a bug must not take the server down
            sys.stderr.write(f"labeling: internal error on {self.command} {self.path!r}: {type(e).__name__}: {e}\n")
            self._reply_error(500, "internal error")

    def _reply_error(self, status: int, message: str) -> None:
        try:
            self._json(status, {"error": message})
        except _GONE:  # the client left before reading its answer
            self.close_connection = True

    def _check_host(self) -> None:
        if not getattr(self.server, "loopback_only", True):
            return
        host = (self.headers.get("Host") or "").strip().lower()
        name = host[1:host.index("]")] if host.startswith("[") and "]" in host else host.rsplit(":", 1)[0]
        if name not in LOOPBACK:
            raise RequestError(403, "bad Host header")

    # -----------------------------------------------------------------------------------------
    def _get(self) -> None:
        url = urlsplit(self.path)
        path = url.path
        if path in ("/", "/index.html"):
            return self._static("index.html")
        if path.startswith("/static/"):
            name = path[len("/static/"):]
            if name not in STATIC_FILES:
                raise RequestError(404, "not found")
            return self._static(name)
        if path == "/api/state":
            return self._json(200, self.app.state(self._annotator_from_query(url.query)))
        if path == "/favicon.ico":
            return self._send(204, b"", "image/x-icon", cache=True)
        if path == "/api/health":
            return self._json(200, {"ok": True})
        m = IMG_RE.match(path)
        if m:
            qid = self._known_qid(int(m.group(1)))
            return self._file(self.app.image(qid, m.group(2)), "image/png", cache=True)
        raise RequestError(404, "not found")

    def _post(self) -> None:
        path = urlsplit(self.path).path
        if path not in ("/api/answer", "/api/undo"):
            self._drain()
            raise RequestError(404, "not found")
        body = self._body()
        if path == "/api/answer":
            _exact_keys(body, {"annotator", "qid", "choice"}, optional={"set"})
            annotator = _annotator(body["annotator"])
            if "set" in body and body["set"] != self.app.set_id:
                raise RequestError(409, "the query set has changed; reload the page")
            qid = body["qid"]
            if not isinstance(qid, int) or isinstance(qid, bool):
                raise RequestError(400, "qid must be an integer")
            self._known_qid(qid)
            if body["choice"] not in CHOICES:
                raise RequestError(400, f"choice must be one of {', '.join(CHOICES)}")
            self.app.store.answer(annotator, qid, body["choice"])
        else:
            _exact_keys(body, {"annotator"})
            annotator = _annotator(body["annotator"])
            self.app.store.undo(annotator)
        self._json(200, self.app.state(annotator))

    # -----------------------------------------------------------------------------------------
    def _annotator_from_query(self, query: str) -> str:
        try:
            q = parse_qs(query, keep_blank_values=True, strict_parsing=bool(query), max_num_fields=4)
        except ValueError:
            raise RequestError(400, "bad query string") from None
        names = q.get("annotator", [self.app.annotator])
        if len(names) != 1:
            raise RequestError(400, "give one annotator")
        return _annotator(names[0])

    def _known_qid(self, qid: int) -> int:
        if not 0 <= qid < self.app.queries.size:
            raise RequestError(404, f"unknown query id {qid}")
        return qid

    def _body(self) -> dict:
        """The JSON object of a POST, refused before reading when too big or of the wrong type."""
        ctype = (self.headers.get("Content-Type") or "").split(";")[0].strip().lower()
        length = self.headers.get("Content-Length")
        if self.headers.get("Transfer-Encoding"):
            self.close_connection = True
            raise RequestError(411, "chunked bodies are not accepted; send Content-Length")
        if length is None or not length.isdigit():
            self.close_connection = True
            raise RequestError(411, "Content-Length required")
        n = int(length)
        if n > MAX_BODY:
            self.close_connection = True  # the unread body must not be parsed as the next request
            raise RequestError(413, f"body over {MAX_BODY} bytes")
        raw = self.rfile.read(n)
        if ctype != "application/json":
            raise RequestError(415, "Content-Type must be application/json")
        try:
            body = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
            raise RequestError(400, "body is not valid JSON") from None
        if not isinstance(body, dict):
            raise RequestError(400, "body must be a JSON object")
        return body

    def _drain(self) -> None:
        length = self.headers.get("Content-Length")
        if length and length.isdigit() and int(length) <= MAX_BODY:
            self.rfile.read(int(length))
        else:
            self.close_connection = True

    def _static(self, name: str) -> None:
        self._file(os.path.join(STATIC_DIR, name), STATIC_FILES[name], cache=False)

    def _file(self, path: str, ctype: str, cache: bool) -> None:
        with open(path, "rb") as f:
            data = f.read()
        self._send(200, data, ctype, cache)

    def _json(self, status: int, obj: dict) -> None:
        self._send(status, json.dumps(obj).encode(), "application/json", cache=False)

    def _send(self, status: int, data: bytes, ctype: str, cache: bool) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Cache-Control", "max-age=3600" if cache else "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Content-Security-Policy", CSP)
        self.send_header("Referrer-Policy", "no-referrer")
        if self.close_connection:
            self.send_header("Connection", "close")
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(data)


def _exact_keys(body: dict, keys: set[str], optional: frozenset | set = frozenset()) -> None:
    if not keys <= set(body) <= keys | set(optional):
        raise RequestError(400, f"body must have exactly the keys {', '.join(sorted(keys))}")


def _annotator(name: object) -> str:
    if not valid_annotator(name):
        raise RequestError(400, "annotator must be 1-64 characters of letters, digits, space, _ . @ -")
    return name  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------
class LabelServer(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, app: LabelApp, host: str, port: int, verbose: bool = False):
        self.app = app
        self.verbose = verbose
        self.loopback_only = host in LOOPBACK
        if ":" in host:
            import socket

            self.address_family = socket.AF_INET6
        super().__init__((host, port), Handler)

    def handle_error(self, request, client_address) -> None:
        """Clients that vanish mid-reply are normal; anything else is logged in one line."""
        exc = sys.exc_info()[1]
        if not isinstance(exc, _GONE):
            sys.stderr.write(f"labeling: error serving {client_address[0]}: {type(exc).__name__}: {exc}\n")

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{port}/"


def make_app(run_dir: str, label_dir: str | None = None, annotator: str = "anonymous", queries: int = 200,
             segment: int = 25, seed: int = 0, selection: str = "uniform", model_path: str | None = None) -> LabelApp:
    """Open (or create) the labeling folder of a run: query set, label database, room."""
    if not valid_annotator(annotator):
        raise LabelingError("annotator must be 1-64 characters of letters, digits, space, _ . @ -")
    label_dir = label_dir or RunPaths(run_dir).labeling
    os.makedirs(label_dir, exist_ok=True)
    qs, _ = open_query_set(label_dir, run_dir, queries=queries, segment=segment, seed=seed,
                           selection=selection, model_path=model_path)
    try:
        store = LabelStore(os.path.join(label_dir, DB_FILE), qs.size)
    except ValueError as e:
        raise LabelingError(str(e)) from None
    return LabelApp(run_dir=run_dir, label_dir=label_dir, queries=qs, store=store,
                    room=room_for_env(qs.meta["env"]), annotator=annotator)


def make_server(app: LabelApp, host: str = "127.0.0.1", port: int = 0, verbose: bool = False) -> LabelServer:
    try:
        return LabelServer(app, host, port, verbose)
    except OSError as e:
        raise LabelingError(f"cannot listen on {host}:{port}: {e.strerror or e}") from None


def start_in_thread(app: LabelApp, host: str = "127.0.0.1", port: int = 0) -> tuple[LabelServer, threading.Thread]:
    """For tests and the live teacher: serve from a daemon thread; stop with server.shutdown()."""
    srv = make_server(app, host, port)
    t = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, name="labeling-server", daemon=True)
    t.start()
    return srv, t
