"""Live human-in-the-loop feedback (TEACHER=human): at a feedback step's chunk boundary the training
loop hands `HumanTeacher` the states; it serves the session's segment pairs and blocks until a person
has answered them.

    session = LiveSession(root, room)            # serves the page once, for the whole run
    label, valid = ask_human(session, {"xy": xy}) # xy (Q, 2, L+1, 2) -> preference.py's labels
    runner.train_group(rd, human=HumanTeacher(session))

Each call is a new batch folder root/batch_NNN/ (its own queries.npz, labels.sqlite, img/), so
answers stay durable and a restarted run can find what was already answered. The server keeps
running between calls; the page polls while it has nothing to show, so a new batch appears by itself.
"""
from __future__ import annotations

import json
import os
import time
from typing import Any

import numpy as np

from envs_mjx.core import RoomSpec
from hasd_jax.labeling import LabelingError
from hasd_jax.labeling.queries import QUERIES_FILE, QuerySet, hazard_cost, load_query_set, save_query_set
from hasd_jax.labeling.server import LabelApp, start_in_thread
from hasd_jax.labeling.store import DB_FILE, LABEL_OF, LabelStore


class LiveSession:
    """A labeling server whose query set is replaced at every feedback session."""

    def __init__(self, root: str, room: RoomSpec, annotator: str = "anonymous", host: str = "127.0.0.1",
                 port: int = 0, env: str = ""):
        self.root, self.room, self.annotator, self.env = root, room, annotator, env
        os.makedirs(root, exist_ok=True)
        self.batch = 0
        self._apps: list[LabelApp] = []
        self.server = None
        self._host, self._port = host, port

    @property
    def url(self) -> str:
        return self.server.url if self.server else ""

    def open_batch(self, xy: np.ndarray, start_pos: np.ndarray | None = None) -> LabelApp:
        """Folder, query set and store of the next batch; the server switches to it."""
        label_dir = os.path.join(self.root, f"batch_{self.batch:03d}")
        self.batch += 1
        path = os.path.join(label_dir, QUERIES_FILE)
        qs = load_query_set(path) if os.path.isfile(path) else segments_query_set(xy, start_pos, self.room, self.env)
        if not os.path.isfile(path):
            save_query_set(path, qs)
        app = LabelApp(run_dir=self.root, label_dir=label_dir, queries=qs, room=self.room,
                       store=LabelStore(os.path.join(label_dir, DB_FILE), qs.size), annotator=self.annotator)
        self._apps.append(app)
        if self.server is None:
            self.server, _ = start_in_thread(app, self._host, self._port)
        else:
            self.server.app = app  # requests read server.app each time
        return app

    def close(self) -> None:
        if self.server is not None:
            self.server.shutdown()
            self.server.server_close()
        for app in self._apps:
            app.store.close()


def segments_query_set(xy: np.ndarray, start_pos: np.ndarray | None, room: RoomSpec, env: str = "") -> QuerySet:
    """A QuerySet from raw pairs xy (Q, 2, L+1, 2); start_pos (Q, 2, 2) defaults to each path's start."""
    xy = np.asarray(xy, np.float32)
    if xy.ndim != 4 or xy.shape[1] != 2 or xy.shape[-1] != 2 or xy.shape[2] < 2:
        raise LabelingError(f"segments xy has shape {xy.shape}, expected (Q, 2, L+1, 2)")
    pos, prev = xy[:, :, 1:], xy[:, :, :-1]
    sp = xy[:, :, 0] if start_pos is None else np.asarray(start_pos, np.float32)
    q = xy.shape[0]
    return QuerySet(seg_xy=xy, pos=pos, prev_pos=prev, start_pos=np.broadcast_to(sp[:, :, None], pos.shape).copy(),
                    cost=hazard_cost(pos, room), episode=np.full((q, 2), -1, np.int32), start=np.zeros((q, 2), np.int32),
                    meta={"env": env, "segment": int(pos.shape[2]), "selection": "live", "queries": q, "source": "live"})


def ask_human(session: LiveSession, segments: dict, timeout: float | None = None,
              poll: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Serve the pairs and block until the annotator answered all of them.

    Returns (label, valid) as hasd_jax.preference does: label = P[second segment preferred]
    (left 0, right 1, equal 0.5), valid = False for skips. TimeoutError if `timeout` passes first.
    """
    app = session.open_batch(segments["xy"], segments.get("start_pos"))
    n = app.queries.size
    deadline = None if timeout is None else time.monotonic() + timeout
    while len(app.store.answered(session.annotator)) < n:
        if deadline is not None and time.monotonic() > deadline:
            raise TimeoutError(f"{n - len(app.store.answered(session.annotator))} of {n} queries unanswered at {session.url}")
        time.sleep(poll)
    latest = {r["qid"]: r["choice"] for r in app.store.effective() if r["annotator"] == session.annotator}
    label = np.asarray([LABEL_OF.get(latest[q], 0.0) for q in range(n)], np.float32)
    valid = np.asarray([latest[q] in LABEL_OF for q in range(n)], bool)
    with open(os.path.join(app.label_dir, "answered.json"), "w") as f:
        json.dump({"n": n, "valid": int(valid.sum())}, f)
    return label, valid


class HumanTeacher:
    """TEACHER=human as the training loop's callback (`hasd_jax.loop.HumanSessions`): at a session,
    propose each run's pairs, wait for a person's answers on the labeling page, then add them and
    retrain the ensembles (one jitted call each side of the wait).

    Batch folders are numbered by (session, run), so after a crash the same proposals (same key)
    find the answers already stored and nothing is asked twice.
    """

    def __init__(self, session: LiveSession, timeout: float | None = None):
        self.session, self.timeout = session, timeout

    def __call__(self, trainer: Any, states: Any, step: int) -> Any:
        import jax
        import jax.numpy as jnp

        live = self.session
        key = jax.random.fold_in(jax.random.PRNGKey(trainer.cfg.seed), step)
        x, feats = jax.jit(trainer.propose)(states, key)
        feats = jax.device_get(feats)
        runs = int(np.asarray(states.run_alpha).shape[0])
        session = int(np.asarray(states.reward.sessions)[0])
        labels, valids = [], []
        for i in range(runs):
            pos, prev = np.asarray(feats["pos"][i]), np.asarray(feats["prev_pos"][i])
            xy = np.concatenate([prev[:, :, :1], pos], axis=2)  # (Q, 2, L + 1, 2)
            start = np.asarray(feats["start_pos"][i])[:, :, 0] if "start_pos" in feats else None
            live.batch = session * runs + i
            print(f"feedback session {session + 1}, run {i}: label {xy.shape[0]} pairs at {live.url or '(starting)'}",
                  flush=True)
            label, valid = ask_human(live, {"xy": xy, "start_pos": start}, timeout=self.timeout)
            labels.append(label)
            valids.append(valid)
        return jax.jit(trainer.apply)(states, x, jnp.asarray(np.stack(labels)), jnp.asarray(np.stack(valids)),
                                      jax.random.fold_in(key, 1))

    def close(self) -> None:
        self.session.close()
