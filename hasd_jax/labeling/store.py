"""Durable label storage: one SQLite row per answer, committed before the server replies.

Undo does not delete: it stamps `undone_at` on the annotator's last live answer, so the table is an
audit log and an undo survives a crash like any answer. The effective label of (annotator, query) is
its latest live answer. WAL + synchronous=FULL: an answer acknowledged to the browser is on disk.
"""
from __future__ import annotations

import re
import sqlite3
import threading
import time
from typing import Iterable

CHOICES = ("left", "right", "equal", "skip")
LABEL_OF = {"left": 0.0, "right": 1.0, "equal": 0.5}  # P[right preferred]; skip has no label
ANNOTATOR_RE = re.compile(r"^[A-Za-z0-9_.@ -]{1,64}$")
DB_FILE = "labels.sqlite"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS answers (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    qid INTEGER NOT NULL,
    choice TEXT NOT NULL CHECK (choice IN ('left', 'right', 'equal', 'skip')),
    time REAL NOT NULL,
    annotator TEXT NOT NULL,
    undone_at REAL
);
CREATE INDEX IF NOT EXISTS answers_by_annotator ON answers (annotator, id);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""


def valid_annotator(name: object) -> bool:
    return isinstance(name, str) and bool(ANNOTATOR_RE.match(name)) and name.strip() == name


class LabelStore:
    """Thread-safe wrapper over one SQLite connection (the server is threaded)."""

    def __init__(self, path: str, n_queries: int):
        self.path = path
        self.n_queries = int(n_queries)
        self._lock = threading.Lock()
        try:
            self._db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.executescript(_SCHEMA)
            self._check_size()
        except sqlite3.DatabaseError as e:
            raise ValueError(f"cannot open label database {path}: {e}") from None

    def _check_size(self) -> None:
        """A database made for another query set must not be silently mixed with this one."""
        row = self._db.execute("SELECT value FROM meta WHERE key='n_queries'").fetchone()
        if row is None:
            self._db.execute("INSERT INTO meta VALUES ('n_queries', ?)", (str(self.n_queries),))
        elif int(row[0]) != self.n_queries:
            raise ValueError(f"label database {self.path} belongs to a query set of {row[0]} queries, not {self.n_queries}")

    def close(self) -> None:
        with self._lock:
            self._db.close()

    # -----------------------------------------------------------------------------------------
    def answer(self, annotator: str, qid: int, choice: str) -> int:
        """Store one answer (inputs already validated); returns its row id."""
        assert choice in CHOICES and 0 <= qid < self.n_queries and valid_annotator(annotator)
        with self._lock:
            cur = self._db.execute("INSERT INTO answers (qid, choice, time, annotator) VALUES (?, ?, ?, ?)",
                                   (int(qid), choice, time.time(), annotator))
            return int(cur.lastrowid)

    def undo(self, annotator: str) -> int | None:
        """Retract the annotator's last live answer; returns its qid (None: nothing to undo)."""
        with self._lock:
            row = self._db.execute("SELECT id, qid FROM answers WHERE annotator=? AND undone_at IS NULL "
                                   "ORDER BY id DESC LIMIT 1", (annotator,)).fetchone()
            if row is None:
                return None
            self._db.execute("UPDATE answers SET undone_at=? WHERE id=?", (time.time(), row[0]))
            return int(row[1])

    # -----------------------------------------------------------------------------------------
    def answered(self, annotator: str) -> set[int]:
        with self._lock:
            rows = self._db.execute("SELECT DISTINCT qid FROM answers WHERE annotator=? AND undone_at IS NULL",
                                    (annotator,)).fetchall()
        return {int(r[0]) for r in rows}

    def next_query(self, annotator: str) -> int | None:
        """The first query this annotator has not answered (None: all done)."""
        done = self.answered(annotator)
        return next((q for q in range(self.n_queries) if q not in done), None)

    def count(self, annotator: str | None = None) -> int:
        """Live answers so far (skips included), of one annotator or of everyone."""
        sql, args = "SELECT COUNT(*) FROM answers WHERE undone_at IS NULL", ()
        if annotator is not None:
            sql, args = sql + " AND annotator=?", (annotator,)
        with self._lock:
            return int(self._db.execute(sql, args).fetchone()[0])

    def last_answer(self, annotator: str) -> tuple[int, str] | None:
        with self._lock:
            row = self._db.execute("SELECT qid, choice FROM answers WHERE annotator=? AND undone_at IS NULL "
                                   "ORDER BY id DESC LIMIT 1", (annotator,)).fetchone()
        return None if row is None else (int(row[0]), str(row[1]))

    def effective(self) -> list[dict]:
        """Latest live answer per (annotator, qid), in answer order: what a reward model trains on."""
        with self._lock:
            rows = self._db.execute(
                "SELECT a.qid, a.choice, a.time, a.annotator FROM answers a WHERE a.undone_at IS NULL AND a.id = "
                "(SELECT MAX(b.id) FROM answers b WHERE b.annotator=a.annotator AND b.qid=a.qid AND b.undone_at IS NULL) "
                "ORDER BY a.id").fetchall()
        return [{"qid": int(q), "choice": c, "time": float(t), "annotator": a} for q, c, t, a in rows]


def open_store(path: str, n_queries: int) -> LabelStore:
    return LabelStore(path, n_queries)


def read_effective(path: str) -> list[dict]:
    """Effective labels of an existing database without knowing its query-set size."""
    import os

    if not os.path.isfile(path):
        raise ValueError(f"no label database at {path}")
    try:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        row = db.execute("SELECT value FROM meta WHERE key='n_queries'").fetchone()
        db.close()
    except sqlite3.DatabaseError as e:
        raise ValueError(f"corrupt label database {path}: {e}") from None
    if row is None:
        raise ValueError(f"corrupt label database {path}: no query-set size")
    store = LabelStore(path, int(row[0]))
    try:
        return store.effective()
    finally:
        store.close()


def choices_to_labels(rows: Iterable[dict]) -> list[tuple[int, float]]:
    """(qid, P[right preferred]) of every non-skip answer."""
    return [(int(r["qid"]), LABEL_OF[r["choice"]]) for r in rows if r["choice"] in LABEL_OF]
