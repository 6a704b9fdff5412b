"""Labeling app without a browser: query set, durable store, request validation, offline reward
model from a synthetic label file, the learned teacher and the CLI's error contract."""
from __future__ import annotations

import dataclasses
import http.client
import json
import os
import re
import socket

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs_mjx import teachers
from hasd_jax.labeling import LabelingError
from hasd_jax.labeling.__main__ import main
from hasd_jax.labeling.learned import load_learned_teacher, load_reward_model
from hasd_jax.labeling.queries import build_query_set, load_query_set, open_query_set
from hasd_jax.labeling.reward_model import TrainSettings, load_labels, train_reward_model
from hasd_jax.labeling.server import MAX_BODY, make_app, start_in_thread
from hasd_jax.labeling.store import LabelStore


def make_run(root, n: int = 24, T: int = 75, seed: int = 0) -> str:
    """A tiny fake run: random walks with a per-episode drift from the origin, in the unit disc."""
    rng = np.random.default_rng(seed)
    drift = rng.normal(size=(n, 1, 2)) * 0.02
    steps = rng.normal(size=(n, T, 2)) * 0.015 + drift
    xy = np.concatenate([np.zeros((n, 1, 2)), np.cumsum(steps, 1)], 1)
    r = np.linalg.norm(xy, axis=-1, keepdims=True)
    xy = (xy / np.maximum(r, 1.0)).astype(np.float32)
    run = os.path.join(str(root), "runs", "nav2d", "hasd", "t", "s0")
    os.makedirs(os.path.join(run, "eval"))
    np.savez(os.path.join(run, "eval", "rollouts.npz"), xy=xy, z=rng.normal(size=(n, 2)).astype(np.float32),
             alpha=np.zeros(n, np.float32), gt_reward=np.zeros((n, T), np.float32), cost=np.zeros((n, T), np.float32))
    with open(os.path.join(run, "config.json"), "w") as f:
        json.dump({"config": {"env": "nav2d"}}, f)
    return run


@pytest.fixture()
def run_dir(tmp_path):
    return make_run(tmp_path)


def gt_labels(qs) -> np.ndarray:
    """The Nav2D ground truth as a simulated person: P[right preferred] per pair."""
    ret = np.asarray(teachers.nav2d({k: jnp.asarray(v) for k, v in qs.features().items()})).sum(-1)
    return (ret[:, 1] > ret[:, 0]).astype(np.float32)


# ---------------------------------------------------------------------------------------------
def test_query_set_features_and_stability(run_dir):
    qs, built = open_query_set(os.path.join(run_dir, "labeling"), run_dir, queries=40, segment=10, seed=3)
    assert built and qs.size == 40
    assert qs.seg_xy.shape == (40, 2, 11, 2) and qs.pos.shape == (40, 2, 10, 2) and qs.cost.shape == (40, 2, 10)
    np.testing.assert_array_equal(qs.pos[:, :, :-1], qs.prev_pos[:, :, 1:])
    np.testing.assert_array_equal(qs.start_pos, 0.0)  # the walks start at the origin
    inside = np.any(np.linalg.norm(qs.pos[..., None, :] - np.asarray(teachers.NAV2D_HAZARDS), axis=-1) <= 0.2, -1)
    np.testing.assert_array_equal(qs.cost, inside)
    assert not np.any((qs.episode[:, 0] == qs.episode[:, 1]) & (qs.start[:, 0] == qs.start[:, 1]))
    again, built = open_query_set(os.path.join(run_dir, "labeling"), run_dir, queries=99, segment=5)
    assert not built and again.size == 40  # re-opening resumes the same query ids
    np.testing.assert_array_equal(again.seg_xy, qs.seg_xy)


def test_query_set_errors(tmp_path, run_dir):
    with pytest.raises(LabelingError, match="longer than the episodes"):
        build_query_set(run_dir, segment=500)
    with pytest.raises(LabelingError, match="run group"):
        build_query_set(os.path.dirname(run_dir))
    with pytest.raises(LabelingError, match="needs --model"):
        build_query_set(run_dir, selection="disagreement")
    bad = tmp_path / "queries.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(LabelingError, match="corrupt query set"):
        load_query_set(str(bad))


def test_store_is_durable_and_undo_is_logged(tmp_path):
    path = str(tmp_path / "labels.sqlite")
    s = LabelStore(path, 5)
    s.answer("ann", 0, "left")
    s.answer("ann", 1, "skip")
    s.answer("bob", 0, "right")
    assert s.undo("ann") == 1
    s.close()  # a crash after the reply loses nothing: reopen from disk
    s = LabelStore(path, 5)
    assert s.answered("ann") == {0} and s.next_query("ann") == 1 and s.count() == 2
    assert [(r["annotator"], r["qid"], r["choice"]) for r in s.effective()] == [("ann", 0, "left"), ("bob", 0, "right")]
    assert s.undo("nobody") is None
    s.close()
    with pytest.raises(ValueError, match="query set of 5"):
        LabelStore(path, 7)


# ---------------------------------------------------------------------------------------------
class Client:
    def __init__(self, srv):
        self.host, self.port = srv.server_address[:2]

    def request(self, method, path, body=None, headers=None, raw=None):
        c = http.client.HTTPConnection(self.host, self.port, timeout=10)
        h = {"Content-Type": "application/json"} if body is not None else {}
        h.update(headers or {})
        data = raw if raw is not None else (json.dumps(body).encode() if body is not None else None)
        c.request(method, path, body=data, headers=h)
        r = c.getresponse()
        out = r.status, r.getheader("Content-Type"), r.read()
        c.close()
        return out


@pytest.fixture()
def served(run_dir):
    app = make_app(run_dir, annotator="ann", queries=12, segment=10)
    srv, _ = start_in_thread(app)
    yield app, srv, Client(srv)
    srv.shutdown()
    srv.server_close()
    app.store.close()


def test_server_flow_and_images(served, run_dir):
    app, srv, c = served
    assert srv.server_address[0] == "127.0.0.1"
    st, _, body = c.request("GET", "/api/state")
    state = json.loads(body)
    assert st == 200 and state["total"] == 12 and state["query"]["qid"] == 0 and state["annotator"] == "ann"
    st, ctype, png = c.request("GET", state["query"]["left"])
    assert st == 200 and ctype == "image/png" and png[:8] == b"\x89PNG\r\n\x1a\n"
    assert os.path.isfile(os.path.join(run_dir, "labeling", "img", "0_left.png"))
    st, _, body = c.request("POST", "/api/answer", {"annotator": "ann", "qid": 0, "choice": "right"})
    assert st == 200 and json.loads(body)["query"]["qid"] == 1 and json.loads(body)["labels"] == 1
    st, _, body = c.request("POST", "/api/undo", {"annotator": "ann"})
    assert st == 200 and json.loads(body)["query"]["qid"] == 0 and json.loads(body)["labels"] == 0
    st, ctype, page = c.request("GET", "/")
    assert st == 200 and b"/static/app.js" in page


BAD_POSTS = [
    ({"annotator": "ann", "qid": 12, "choice": "left"}, 404),  # unknown query id
    ({"annotator": "ann", "qid": -1, "choice": "left"}, 404),
    ({"annotator": "ann", "qid": "0", "choice": "left"}, 400),
    ({"annotator": "ann", "qid": True, "choice": "left"}, 400),
    ({"annotator": "ann", "qid": 0, "choice": "LEFT"}, 400),  # wrong choice value
    ({"annotator": "ann", "qid": 0, "choice": "undo"}, 400),
    ({"annotator": "x" * 65, "qid": 0, "choice": "left"}, 400),  # annotator too long
    ({"annotator": "", "qid": 0, "choice": "left"}, 400),
    ({"annotator": "<script>", "qid": 0, "choice": "left"}, 400),
    ({"annotator": "ann", "qid": 0, "choice": "left", "extra": 1}, 400),
    ({"annotator": "ann", "qid": 0}, 400),
    ([1, 2, 3], 400),
]


@pytest.mark.parametrize("body,status", BAD_POSTS)
def test_bad_answers_write_nothing(served, body, status):
    app, _, c = served
    st, ctype, resp = c.request("POST", "/api/answer", body)
    assert st == status and ctype == "application/json" and "error" in json.loads(resp)
    assert app.store.count() == 0


def test_bad_requests_and_traversal(served):
    app, _, c = served
    cases = [
        (("POST", "/api/answer"), {"raw": b"x" * (MAX_BODY + 1), "headers": {"Content-Type": "application/json"}}, 413),
        (("POST", "/api/answer"), {"raw": b"{not json", "headers": {"Content-Type": "application/json"}}, 400),
        (("POST", "/api/answer"), {"raw": b"\xff\xfe", "headers": {"Content-Type": "application/json"}}, 400),
        (("POST", "/api/answer"), {"raw": b'{"annotator":"ann","qid":0,"choice":"left"}',
                                   "headers": {"Content-Type": "text/plain"}}, 415),
        (("POST", "/api/answer"), {"body": {"annotator": "ann", "qid": 0, "choice": "left"},
                                   "headers": {"Host": "evil.example:80"}}, 403),
        (("POST", "/api/nope"), {"body": {}}, 404),
        (("PUT", "/api/answer"), {"body": {"annotator": "ann", "qid": 0, "choice": "left"}}, 405),
        (("GET", "/api/state?annotator=" + "y" * 80), {}, 400),
        (("GET", "/api/state?annotator=a&annotator=b"), {}, 400),
        (("GET", "/img/0_middle.png"), {}, 404),
        (("GET", "/img/99_left.png"), {}, 404),
        (("GET", "/img/../labels.sqlite"), {}, 404),
        (("GET", "/img/..%2flabels.sqlite"), {}, 404),
        (("GET", "/img/%2e%2e/queries.npz"), {}, 404),
        (("GET", "/static/../server.py"), {}, 404),
        (("GET", "/static/%2e%2e/server.py"), {}, 404),
        (("GET", "//etc/passwd"), {}, 404),
        (("GET", "/labels.sqlite"), {}, 404),
    ]
    for (method, path), kw, status in cases:
        st, _, _ = c.request(method, path, **kw)
        assert st == status, (method, path, st)
    assert app.store.count() == 0


def test_missing_length_and_garbage_keep_the_server_alive(served):
    app, srv, c = served
    host, port = srv.server_address[:2]
    for raw in (b"POST /api/answer HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n\r\n",
                b"\x00\x01\x02 garbage \xff\r\n\r\n", b"GET /" + b"a" * 70000 + b" HTTP/1.1\r\n\r\n",
                b"POST /api/answer HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: -5\r\n\r\n"):
        with socket.create_connection((host, port), timeout=5) as s:
            s.sendall(raw)
            s.shutdown(socket.SHUT_WR)
            reply = s.recv(200)
        # an unparsable request line gets http.server's bare (HTTP/0.9-style) error page
        assert re.match(rb"HTTP/1\.[01] 4\d\d |<!DOCTYPE HTML>.*Error code: 4\d\d", reply, re.S), reply[:60]
    with socket.create_connection((host, port), timeout=5) as s:  # connect and say nothing, then leave
        pass
    st, _, _ = c.request("GET", "/api/health")
    assert st == 200 and app.store.count() == 0


# ---------------------------------------------------------------------------------------------
def write_synthetic_labels(qs, path, embed: bool) -> None:
    """JSON lines labelled by the Nav2D ground truth, with a few skips."""
    lab = gt_labels(qs)
    with open(path, "w") as f:
        for q in range(qs.size):
            choice = "skip" if q % 17 == 5 else ("right" if lab[q] > 0.5 else "left")
            row = {"qid": q, "choice": choice, "annotator": "synthetic"}
            if embed:
                row.update(left_xy=qs.seg_xy[q, 0].tolist(), right_xy=qs.seg_xy[q, 1].tolist())
            f.write(json.dumps(row) + "\n")


SMALL = dict(max_epochs=100, ensemble=3, hidden=(32, 32), lr=3e-3, batch_size=256, holdout=0.25, seed=0)


def test_reward_model_learns_synthetic_labels(tmp_path, run_dir):
    qs = build_query_set(run_dir, queries=240, segment=10, seed=1)
    labels = str(tmp_path / "labels.jsonl")
    write_synthetic_labels(qs, labels, embed=True)
    data = load_labels(labels)  # self-contained: no query set needed
    assert data.x.shape == (240 - data.skipped, 2, 10, 4) and data.skipped == 14
    params, report = train_reward_model(data, TrainSettings(**SMALL))
    assert report["n_heldout"] == round(0.25 * len(data.label))
    assert report["heldout_accuracy"] >= 0.78, report
    assert report["train_accuracy"] >= report["heldout_accuracy"] - 0.1


def test_train_cli_and_learned_teacher(tmp_path, run_dir, capsys):
    label_dir = os.path.join(run_dir, "labeling")
    qs, _ = open_query_set(label_dir, run_dir, queries=160, segment=10, seed=2)
    labels = os.path.join(label_dir, "labels.csv")  # CSV: segments come from queries.npz next to it
    lab = gt_labels(qs)
    with open(labels, "w") as f:
        f.write("qid,choice\n" + "".join(f"{q},{'right' if lab[q] else 'left'}\n" for q in range(qs.size)))
    out = str(tmp_path / "model" / "reward.npz")
    assert main(["train", "--labels", labels, "--out", out, "--epochs", "100", "--hidden", "32,32",
                 "--lr", "3e-3", "--batch-size", "256"]) == 0
    assert "held-out accuracy" in capsys.readouterr().out
    model = load_reward_model(out)
    assert model.header["input_keys"] == ["prev_pos", "pos"] and model.header["n_heldout"] == 32
    teacher = load_learned_teacher(out)
    feats = {k: jnp.asarray(v) for k, v in qs.features().items()}
    r = jax.jit(teacher)(feats)
    assert r.shape == (160, 2, 10) and bool(jnp.all(jnp.isfinite(r)))
    agree = np.mean((np.asarray(r.sum(-1))[:, 1] > np.asarray(r.sum(-1))[:, 0]) == (lab > 0.5))
    assert agree >= 0.78
    # the learned model drives disagreement-based query selection too
    qd = build_query_set(run_dir, queries=8, segment=10, selection="disagreement", model_path=out, candidates=5)
    assert qd.size == 8 and qd.meta["selection"] == "disagreement"


def test_export_round_trip(served, tmp_path):
    app, _, c = served
    for q, ch in enumerate(["left", "right", "equal", "skip"]):
        c.request("POST", "/api/answer", {"annotator": "ann", "qid": q, "choice": ch})
    out = str(tmp_path / "labels.jsonl")
    assert main(["export", "--run", app.run_dir, "--out", out]) == 0
    rows = [json.loads(line) for line in open(out)]
    assert [r["choice"] for r in rows] == ["left", "right", "equal", "skip"] and len(rows[0]["left_xy"]) == 11
    data = load_labels(out)
    np.testing.assert_array_equal(data.label, [0.0, 1.0, 0.5])
    assert main(["export", "--run", app.run_dir, "--out", str(tmp_path / "labels.csv")]) == 0
    csv_data = load_labels(str(tmp_path / "labels.csv"), os.path.join(app.label_dir, "queries.npz"))
    np.testing.assert_array_equal(csv_data.x, data.x)


@pytest.mark.parametrize("content,msg", [
    ('{"qid": 0, "choice": "left"}\n{"qid": 1, "choice": "sideways"}\n', "labels.jsonl:2: choice"),
    ('{"qid": 0, "choice": "left"}\nnot json\n', "labels.jsonl:2: not JSON"),
    ('{"qid": "a", "choice": "left"}\n', "qid must be"),
    ('{"qid": 0, "choice": "left", "left_xy": [[0, 0]], "right_xy": [[0, 0], [1, 1]]}\n', "equal-length"),
    ('{"qid": 0, "choice": "skip"}\n', "every answer is a skip"),
    ("", "no labels"),
])
def test_malformed_label_file_is_one_error_line(tmp_path, capsys, content, msg):
    path = tmp_path / "labels.jsonl"
    path.write_text(content)
    assert main(["train", "--labels", str(path), "--out", str(tmp_path / "m.npz")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and msg in err, err
    assert not (tmp_path / "m.npz").exists()


def test_cli_errors_are_one_line(tmp_path, capsys):
    cases = [["serve", "--run", str(tmp_path / "missing")], ["train", "--labels", str(tmp_path / "x.txt"), "--out", "m"],
             ["export", "--run", str(tmp_path), "--out", "x.jsonl"], ["train", "--labels", "a", "--out", "b", "--hidden", "x"],
             ["frobnicate"]]
    for argv in cases:
        with pytest.raises(SystemExit) if argv[0] == "frobnicate" or "--hidden" in argv else _nullcontext():
            assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1, (argv, err)


class _nullcontext:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False


@pytest.mark.parametrize("content", [None, b"garbage", b"PK\x03\x04broken"])
def test_learned_teacher_rejects_bad_files(tmp_path, content):
    path = tmp_path / "model.npz"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(ValueError, match="reward model"):
        load_learned_teacher(str(path))


def test_learned_teacher_rejects_mismatched_header(tmp_path):
    from hasd_jax.labeling.learned import init_params, save_reward_model

    params = init_params(2, (8,), 4, jax.random.PRNGKey(0))
    path = str(tmp_path / "m.npz")
    save_reward_model(path, params, {"ensemble": 3, "hidden": [8], "input_keys": ["prev_pos", "pos"], "in_dim": 4})
    with pytest.raises(ValueError, match="do not match its header"):
        load_learned_teacher(path)


def _tiny_fit_inputs():
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.normal(size=(20, 2, 5, 4)), jnp.float32)
    label = jnp.asarray(rng.integers(0, 2, 20), jnp.float32)
    return x, label


def test_chunked_epochs_match_one_call():
    """Progress chunks must not change the result: the key and optimiser state carry across."""
    from hasd_jax.labeling.learned import init_params
    from hasd_jax.labeling.reward_model import run_epochs

    x, label = _tiny_fit_inputs()
    s = TrainSettings(max_epochs=25, ensemble=2, hidden=(8,), lr=1e-2, batch_size=8)
    p0 = init_params(2, (8,), 4, jax.random.PRNGKey(0))
    seen = []
    a = run_epochs(s, p0, jax.random.PRNGKey(1), x, label, chunk=25)
    b = run_epochs(s, p0, jax.random.PRNGKey(1), x, label, progress=lambda e, l: seen.append(e), chunk=10)
    assert seen == [10, 20, 25] and a.epochs == b.epochs == 25
    np.testing.assert_allclose(a.loss, b.loss, rtol=1e-5, atol=1e-6)
    jax.tree.map(lambda u, v: np.testing.assert_allclose(u, v, rtol=1e-4, atol=1e-6), a.params, b.params)


def test_offline_fit_is_the_training_loops_trainer():
    """The offline fit is `preference.train_reward` on the labels as valid preference data, early stop included."""
    from hasd_jax import preference
    from hasd_jax.labeling.learned import init_params
    from hasd_jax.labeling.reward_model import modules, pref_data, run_epochs

    x, label = _tiny_fit_inputs()
    s = TrainSettings(max_epochs=30, ensemble=2, hidden=(8,), lr=1e-2, batch_size=8)
    p0 = init_params(2, (8,), 4, jax.random.PRNGKey(0))
    m = modules(s)
    params, _, acc, epochs = jax.jit(lambda p, k: preference.train_reward(
        m, s, p, preference.reward_tx(s).init(p), pref_data(x, label), k))(p0, jax.random.PRNGKey(1))
    fit = run_epochs(s, p0, jax.random.PRNGKey(1), x, label, chunk=7)
    assert fit.epochs == int(epochs) == 30 and fit.accuracy == pytest.approx(float(acc), abs=1e-6)
    jax.tree.map(lambda u, v: np.testing.assert_allclose(u, v, rtol=1e-4, atol=1e-6), fit.params, params)
    early = run_epochs(dataclasses.replace(s, stop_accuracy=0.6), p0, jax.random.PRNGKey(1), x, label, chunk=7)
    assert early.epochs < 30 and early.accuracy > 0.6


def test_live_ask_human_blocks_until_answered(tmp_path):
    import threading

    from hasd_jax.labeling.live import LiveSession, ask_human
    from hasd_jax.labeling.queries import room_for_env

    session = LiveSession(str(tmp_path / "live"), room_for_env("nav2d"), annotator="ann", env="nav2d")
    rng = np.random.default_rng(0)
    result = {}
    try:
        for batch, choices in enumerate([["left", "right", "skip"], ["equal", "left"]]):
            xy = np.cumsum(rng.normal(size=(len(choices), 2, 6, 2)) * 0.05, axis=2)
            t = threading.Thread(target=lambda: result.update(out=ask_human(session, {"xy": xy}, timeout=20, poll=0.05)))
            t.start()
            while session.server is None or session.server.app.set_id != f"batch_{batch:03d}":
                threading.Event().wait(0.02)
            c = Client(session.server)
            st, _, body = c.request("GET", "/api/state?annotator=ann")
            assert json.loads(body)["total"] == len(choices) and json.loads(body)["set"] == f"batch_{batch:03d}"
            if batch == 1:  # an answer aimed at the previous set is refused
                st, _, _ = c.request("POST", "/api/answer", {"annotator": "ann", "qid": 0, "choice": "left", "set": "batch_000"})
                assert st == 409
            for q, ch in enumerate(choices):
                st, _, _ = c.request("POST", "/api/answer", {"annotator": "ann", "qid": q, "choice": ch, "set": f"batch_{batch:03d}"})
                assert st == 200
            t.join(10)
            label, valid = result.pop("out")
            want = [{"left": 0.0, "right": 1.0, "equal": 0.5, "skip": 0.0}[ch] for ch in choices]
            np.testing.assert_array_equal(label, want)
            np.testing.assert_array_equal(valid, [ch != "skip" for ch in choices])
        with pytest.raises(TimeoutError):
            ask_human(session, {"xy": np.zeros((1, 2, 3, 2))}, timeout=0.1, poll=0.02)
    finally:
        session.close()
