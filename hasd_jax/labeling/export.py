"""Export a labeling folder's effective labels as JSON lines (self-contained: each line carries the
pair's paths) or CSV (qid, choice, annotator, time; needs the query set to train from)."""
from __future__ import annotations

import csv
import json
import os

from hasd_jax.labeling import LabelingError
from hasd_jax.labeling.queries import QUERIES_FILE, load_query_set
from hasd_jax.labeling.store import DB_FILE, read_effective
from hasd_jax.rundir import atomic_write


def export_labels(label_dir: str, out: str) -> int:
    """Write the labels; returns how many rows. Atomic (`atomic_write`)."""
    qs = load_query_set(os.path.join(label_dir, QUERIES_FILE))
    try:
        rows = read_effective(os.path.join(label_dir, DB_FILE))
    except ValueError as e:
        raise LabelingError(str(e)) from None
    ext = os.path.splitext(out)[1].lower()
    if ext not in (".jsonl", ".csv"):
        raise LabelingError(f"export to .jsonl or .csv, not {ext or '(none)'}")
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with atomic_write(out) as tmp, open(tmp, "w", newline="", encoding="utf-8") as f:
        if ext == ".csv":
            w = csv.writer(f)
            w.writerow(["qid", "choice", "annotator", "time"])
            for r in rows:
                w.writerow([r["qid"], r["choice"], r["annotator"], f"{r['time']:.3f}"])
        else:
            for r in rows:
                xy = qs.seg_xy[r["qid"]]
                line = dict(r, env=qs.meta.get("env"), left_xy=xy[0].tolist(), right_xy=xy[1].tolist())
                f.write(json.dumps(line) + "\n")
    return len(rows)
