"""Train the Bradley-Terry reward ensemble offline from human labels (the paper: 1400 labels,
10,000 epochs), report held-out accuracy and save it for `TEACHER=learned:<path>`.

Labels come from a labeling folder's SQLite database, or from an exported file: JSON lines
(`{"qid": 3, "choice": "left", ...}`, optionally with the pair's paths as `left_xy`/`right_xy`,
which makes the file self-contained) or CSV with columns qid, choice. Without embedded paths the
segments come from the query set (`queries.npz` next to the label file, or --queries).
The fit is the training loop's own, `hasd_jax.preference.train_reward` (PEBBLE's Bradley-Terry
ensemble, one permutation per member), jitted and run in parts of `chunk` epochs so that a long fit
reports progress; its settings are FeedbackConfig's fields (`TrainSettings`).
"""
from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass

from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from hasd_jax import preference
from hasd_jax.config import FeedbackConfig
from hasd_jax.labeling import LabelingError
from hasd_jax.labeling.learned import INPUT_KEYS, init_params, save_reward_model
from hasd_jax.labeling.queries import QUERIES_FILE, load_query_set
from hasd_jax.labeling.store import CHOICES, LABEL_OF, read_effective


@dataclass(frozen=True)
class TrainSettings(FeedbackConfig):
    """The offline fit: the FeedbackConfig fields `preference.train_reward` reads (ensemble, hidden, lr,
    batch_size, max_epochs, stop_accuracy), with offline defaults, and the held-out split. The fields of
    the feedback sessions (queries, sessions, teacher, ...) play no part here."""

    max_epochs: int = 1000  # the paper trained 10,000
    stop_accuracy: float = 1.0  # train accuracy never exceeds 1: every epoch runs, as in the paper
    holdout: float = 0.2
    seed: int = 0


@dataclass(frozen=True)
class LabelData:
    x: np.ndarray  # (N, 2, L, in_dim) concat(prev_pos, pos) of both segments
    label: np.ndarray  # (N,) P[right preferred]: 0, 0.5 or 1
    skipped: int  # answers that carry no preference


# ---------------------------------------------------------------------------------------------
# Reading labels
def read_label_rows(path: str) -> list[dict]:
    """Rows {qid, choice[, left_xy, right_xy]} from a .sqlite/.db, .jsonl/.json or .csv file."""
    ext = os.path.splitext(path)[1].lower()
    if not os.path.isfile(path):
        raise LabelingError(f"no label file at {path}")
    if ext in (".sqlite", ".db", ".sqlite3"):
        try:
            return read_effective(path)
        except ValueError as e:
            raise LabelingError(str(e)) from None
    if ext == ".csv":
        return _read_csv(path)
    if ext in (".jsonl", ".json", ".ndjson"):
        return _read_jsonl(path)
    raise LabelingError(f"unknown label file type {ext or '(none)'} for {path}; use .sqlite, .jsonl or .csv")


def _read_jsonl(path: str) -> list[dict]:
    rows = []
    with open(path, encoding="utf-8", errors="strict") as f:
        try:
            lines = list(f)
        except UnicodeDecodeError:
            raise LabelingError(f"{path}: not UTF-8 text") from None
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            raise LabelingError(f"{path}:{i}: not JSON ({e.msg})") from None
        rows.append(_check_row(row, f"{path}:{i}"))
    return rows


def _read_csv(path: str) -> list[dict]:
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            if not reader.fieldnames or not {"qid", "choice"} <= set(reader.fieldnames):
                raise LabelingError(f"{path}: CSV needs a header with columns qid, choice")
            rows = []
            for i, row in enumerate(reader, 2):
                try:
                    row["qid"] = int(str(row["qid"]).strip())
                except ValueError:
                    raise LabelingError(f"{path}:{i}: qid {row['qid']!r} is not an integer") from None
                row["choice"] = str(row["choice"]).strip()
                rows.append(_check_row(row, f"{path}:{i}"))
            return rows
    except (UnicodeDecodeError, csv.Error) as e:
        raise LabelingError(f"{path}: unreadable CSV ({type(e).__name__})") from None


def _check_row(row: object, where: str) -> dict:
    if not isinstance(row, dict):
        raise LabelingError(f"{where}: expected an object with qid and choice")
    qid, choice = row.get("qid"), row.get("choice")
    if not isinstance(qid, int) or isinstance(qid, bool) or qid < 0:
        raise LabelingError(f"{where}: qid must be a non-negative integer")
    if choice not in CHOICES:
        raise LabelingError(f"{where}: choice {choice!r} is not one of {', '.join(CHOICES)}")
    out = {"qid": qid, "choice": choice}
    if "left_xy" in row or "right_xy" in row:
        try:
            left, right = (np.asarray(row[k], np.float32) for k in ("left_xy", "right_xy"))
        except (KeyError, ValueError, TypeError):
            raise LabelingError(f"{where}: left_xy and right_xy must both be lists of [x, y]") from None
        if left.ndim != 2 or left.shape[-1] != 2 or left.shape != right.shape or len(left) < 2 \
                or not np.all(np.isfinite(left)) or not np.all(np.isfinite(right)):
            raise LabelingError(f"{where}: left_xy and right_xy must be equal-length finite lists of [x, y]")
        out["xy"] = np.stack([left, right])
    return out


def pair_inputs(seg_xy: np.ndarray) -> np.ndarray:
    """(..., L+1, 2) paths -> (..., L, 4) concat(prev_pos, pos) per step (INPUT_KEYS order)."""
    assert INPUT_KEYS == ("prev_pos", "pos")
    return np.concatenate([seg_xy[..., :-1, :], seg_xy[..., 1:, :]], -1).astype(np.float32)


def load_labels(path: str, queries: str | None = None) -> LabelData:
    """Inputs and soft labels of every non-skip answer."""
    rows = read_label_rows(path)
    if not rows:
        raise LabelingError(f"{path}: no labels")
    kept = [r for r in rows if r["choice"] in LABEL_OF]
    if not kept:
        raise LabelingError(f"{path}: every answer is a skip; nothing to learn from")
    if all("xy" in r for r in kept):
        xys = [r["xy"] for r in kept]
        if len({x.shape for x in xys}) != 1:
            raise LabelingError(f"{path}: segments of different lengths")
        seg_xy = np.stack(xys)
    else:
        qpath = queries or os.path.join(os.path.dirname(os.path.abspath(path)), QUERIES_FILE)
        qs = load_query_set(qpath)
        bad = sorted({r["qid"] for r in kept if r["qid"] >= qs.size})
        if bad:
            raise LabelingError(f"{path}: query ids {bad[:5]} are not in {qpath} ({qs.size} queries)")
        seg_xy = qs.seg_xy[[r["qid"] for r in kept]]
    label = np.asarray([LABEL_OF[r["choice"]] for r in kept], np.float32)
    return LabelData(x=pair_inputs(seg_xy), label=label, skipped=len(rows) - len(kept))


def split(n: int, holdout: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Seeded train / held-out index split (held-out empty when holdout = 0 or n < 5)."""
    perm = np.random.default_rng(seed).permutation(n)
    k = int(round(n * holdout)) if n >= 5 else 0
    k = min(max(k, 1 if holdout > 0 and n >= 5 else 0), n - 1)
    return np.sort(perm[k:]), np.sort(perm[:k])


# ---------------------------------------------------------------------------------------------
# Training
@dataclass(frozen=True)
class Fit:
    params: Any
    epochs: int  # epochs run: max_epochs, or fewer where the train accuracy passed stop_accuracy
    accuracy: float  # train accuracy of the last epoch, the members' mean (train_reward's)
    loss: float  # Bradley-Terry loss on the training data after the fit (`data_loss`)


def _no_teacher(feats: dict) -> jax.Array:
    raise LabelingError("an offline fit learns from a label file; it has no teacher to ask")


def modules(s: TrainSettings) -> preference.RewardModules:
    """The training loop's reward modules for `s`; the labels are a person's, so there is no teacher."""
    return preference.make_reward(s, _no_teacher)


def pref_data(x: np.ndarray, label: np.ndarray) -> preference.PrefData:
    """Every label as valid preference data: what `preference.train_reward` trains on."""
    n = int(label.shape[0])
    return preference.PrefData(seg=jnp.asarray(x, jnp.float32), label=jnp.asarray(label, jnp.float32),
                               valid=jnp.ones((n,), bool), count=jnp.asarray(n, jnp.int32))


def data_loss(m: preference.RewardModules, params, data: preference.PrefData) -> jax.Array:
    """The ensemble's Bradley-Terry loss on `data`: the mean over pairs, summed over members, which
    train_reward descends in minibatches."""
    rets = preference.segment_returns(m, params, data.seg, per_member=False)  # (E, N, 2)
    return jnp.sum(jnp.mean(preference.bt_loss(rets, data.label), -1))


def run_epochs(s: TrainSettings, params, key, x, label, progress: Callable[[int, float], None] | None = None,
               chunk: int = 500) -> Fit:
    """Up to s.max_epochs epochs of `preference.train_reward`, jitted once and run in parts of `chunk`
    epochs (`train_reward_for`: the parts train as one call), so a 10,000-epoch fit can call
    `progress(epochs done, loss)` between them."""
    m, data = modules(s), pref_data(x, label)
    fit = jax.jit(lambda p, o, d, k, epochs: preference.train_reward_for(m, s, p, o, d, k, epochs))
    loss = jax.jit(lambda p, d: data_loss(m, p, d))
    opt, done, acc = preference.reward_tx(s).init(params), 0, 0.0
    while done < s.max_epochs:
        part = min(chunk, s.max_epochs - done)
        params, opt, acc, ran, key = fit(params, opt, data, key, jnp.asarray(part, jnp.int32))
        done += int(ran)
        if progress is not None:
            progress(done, float(loss(params, data)))
        if int(ran) < part or float(acc) > s.stop_accuracy:
            break
    return Fit(params=params, epochs=done, accuracy=float(acc), loss=float(loss(params, data)))


def accuracy(s: TrainSettings, params, x: np.ndarray, label: np.ndarray) -> float:
    """Agreement of the ensemble-mean preference with the hard labels (equal answers left out)."""
    hard = label != 0.5
    if not np.any(hard):
        return float("nan")
    rets = preference.segment_returns(modules(s), params, jnp.asarray(x[hard]), per_member=False)  # (E, N, 2)
    rets = np.asarray(jnp.mean(rets, 0))
    return float(np.mean((rets[:, 1] > rets[:, 0]) == (label[hard] > 0.5)))


def check(s: TrainSettings) -> None:
    """The settings an offline fit can run with, else one LabelingError line."""
    if s.max_epochs < 1 or s.ensemble < 1 or s.batch_size < 1 or not 0 <= s.holdout < 1 or not s.lr > 0 \
            or not 0 < s.stop_accuracy <= 1:
        raise LabelingError("epochs, ensemble, batch size and lr must be positive, 0 <= holdout < 1 and "
                            "0 < stop accuracy <= 1")


def train_reward_model(data: LabelData, s: TrainSettings, progress=None) -> tuple[object, dict]:
    """Fit on the train split; returns params and a report (accuracies, counts, epochs run, final loss)."""
    check(s)
    tr, ho = split(len(data.label), s.holdout, s.seed)
    key = jax.random.PRNGKey(s.seed)
    k_init, k_train = jax.random.split(key)
    params = init_params(s.ensemble, s.hidden, data.x.shape[-1], k_init)
    fit = run_epochs(s, params, k_train, data.x[tr], data.label[tr], progress)
    finite = all(bool(jnp.all(jnp.isfinite(v))) for v in jax.tree.leaves(fit.params))
    if not (np.isfinite(fit.loss) and finite):
        raise LabelingError("reward model training diverged (non-finite loss); lower --lr")
    report = {
        "n_labels": int(len(data.label)), "n_train": int(len(tr)), "n_heldout": int(len(ho)),
        "n_skipped": int(data.skipped), "epochs": fit.epochs, "final_loss": fit.loss,
        "train_accuracy": accuracy(s, fit.params, data.x[tr], data.label[tr]),
        "heldout_accuracy": accuracy(s, fit.params, data.x[ho], data.label[ho]) if len(ho) else float("nan"),
    }
    return fit.params, report


def train_and_save(labels: str, out: str, s: TrainSettings, queries: str | None = None, progress=None) -> dict:
    """The `train` command: load, fit, save (header records the settings and the report)."""
    data = load_labels(labels, queries)
    params, report = train_reward_model(data, s, progress)
    header = {"ensemble": s.ensemble, "hidden": list(s.hidden), "input_keys": list(INPUT_KEYS),
              "in_dim": int(data.x.shape[-1]), "segment": int(data.x.shape[2]), "lr": s.lr,
              "batch_size": s.batch_size, "max_epochs": s.max_epochs, "stop_accuracy": s.stop_accuracy,
              "seed": s.seed, "labels": os.path.abspath(labels),
              **{k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in report.items()}}
    save_reward_model(out, params, header)
    return report
