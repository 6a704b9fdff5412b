"""Reading the committed result folders, `results/<experiment>/<name>/`: their manifests, CSV and JSON
files, and the one number format and Markdown table that `experiments.report` (docs/results.md) and
`experiments.paper_claims` (the claims table) both write with.
"""
from __future__ import annotations

import csv
import datetime as _dt
import glob
import json
import math
import os
import re
from typing import Any, Iterable, Sequence

RESULTS = "results"
REQUIRED = ("experiment", "command", "commit", "date", "device", "preset", "steps", "seeds")


class ManifestError(ValueError):
    """A result folder whose manifest.json is missing or malformed."""


# ------------------------------------------------------------------------------------------- folders

def result_folders(root: str = RESULTS) -> list[str]:
    """Every `<root>/<experiment>/<name>/` directory, sorted: the unit the report and its test iterate over."""
    return sorted(p.rstrip("/") for p in glob.glob(os.path.join(root, "*", "*", "")))


def manifest_problems(m: Any, folder: str) -> list[str]:
    """What is wrong with a folder's manifest (empty: nothing). Strict, so provenance never goes missing quietly."""
    if not isinstance(m, dict):
        return ["manifest.json is not a JSON object"]
    bad = [f"missing key {k!r}" for k in REQUIRED if k not in m]
    if bad:
        return bad
    experiment = os.path.basename(os.path.dirname(os.path.normpath(folder)))
    if m["experiment"] != experiment:
        bad.append(f"experiment is {m['experiment']!r}, but the folder lies under {experiment!r}")
    cmd = m["command"]
    cmds = [cmd] if isinstance(cmd, str) else cmd
    if not isinstance(cmds, list) or not cmds or not all(isinstance(c, str) and c.strip() for c in cmds):
        bad.append("command must be a non-empty string or list of strings")
    if not (isinstance(m["commit"], str) and re.fullmatch(r"[0-9a-f]{7,40}|unknown", m["commit"])):
        bad.append(f"commit must be a hex commit id or 'unknown', got {m['commit']!r}")
    if not (isinstance(m["date"], str) and (m["date"] == "unknown" or _is_date(m["date"]))):
        bad.append(f"date must be YYYY-MM-DD or 'unknown', got {m['date']!r}")
    for k in ("device", "preset"):
        if not (isinstance(m[k], str) and m[k].strip()):
            bad.append(f"{k} must be a non-empty string")
    for k in ("steps", "seeds"):
        v = m[k]
        ok = (_is_count(v) or (isinstance(v, str) and v.strip())
              or (isinstance(v, dict) and v and all(_is_count(x) for x in v.values())))
        if not ok:
            bad.append(f"{k} must be a positive integer, a mapping of them, or a string such as 'unknown'")
    notes = m.get("notes", [])
    if not (isinstance(notes, list) and all(isinstance(n, str) for n in notes)):
        bad.append("notes must be a list of strings")
    for i, spec in enumerate(m.get("tables", [])):
        bad += [f"tables[{i}]: {p}" for p in _spec_problems(spec, folder)]
    return bad


def _is_count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v > 0


def _is_date(s: str) -> bool:
    try:
        _dt.date.fromisoformat(s)
        return True
    except ValueError:
        return False


def _spec_problems(spec: Any, folder: str) -> list[str]:
    if not isinstance(spec, dict):
        return ["a table spec must be an object"]
    kinds = [k for k in ("csv", "json", "runs") if k in spec]
    if len(kinds) != 1:
        return ["a table spec needs exactly one of 'csv', 'json', 'runs'"]
    if kinds[0] == "runs":
        return [] if glob.glob(os.path.join(folder, spec["runs"]), recursive=True) else [f"no file matches {spec['runs']!r}"]
    files = spec[kinds[0]] if isinstance(spec[kinds[0]], list) else [spec[kinds[0]]]
    return [f"no file {f!r}" for f in files if not os.path.isfile(os.path.join(folder, f))]


def load_manifest(folder: str) -> dict[str, Any]:
    """The folder's manifest, validated; ManifestError names the folder and every problem."""
    path = os.path.join(folder, "manifest.json")
    if not os.path.isfile(path):
        raise ManifestError(f"{folder}: no manifest.json")
    try:
        with open(path) as f:
            m = json.load(f)
    except json.JSONDecodeError as e:
        raise ManifestError(f"{path}: not JSON ({e})") from None
    bad = manifest_problems(m, folder)
    if bad:
        raise ManifestError(f"{path}: " + "; ".join(bad))
    return m


# ------------------------------------------------------------------------------------------- cells

def parse_cell(s: str) -> Any:
    """A CSV cell as int, float or the string itself, so numbers can be formatted and compared."""
    for cast in (int, float):
        try:
            v = cast(s)
        except (TypeError, ValueError):
            continue
        return v if math.isfinite(v) else s  # '020e407' is a commit id, not infinity
    return s


def fmt(v: Any) -> str:
    """Four significant digits; integers as integers. One rule, so regenerated tables never churn."""
    if isinstance(v, str):
        v = parse_cell(v)
    if v is None or (isinstance(v, str) and v == ""):
        return ""
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v) or math.isinf(v):
            return str(v)
        if v == int(v) and abs(v) < 1e15:
            return str(int(v))
        if abs(v) >= 1000:
            return f"{v:.0f}"
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return ", ".join(fmt(x) for x in v)
    if isinstance(v, dict):
        return ", ".join(f"{k} {fmt(x)}" for k, x in v.items())
    return str(v)


def md_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> list[str]:
    """A GitHub Markdown table; `|` and newlines in cells are escaped so a cell never breaks the table."""
    def cell(x: Any) -> str:
        return fmt(x).replace("|", "\\|").replace("\n", " ")

    out = ["| " + " | ".join(cell(h) for h in header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(cell(x) for x in r) + " |" for r in rows]
    return out


def dig(d: Any, path: str) -> Any:
    """`a.b.c` into nested dicts, a number part indexing a list (`rows.0.x`); None where a key is missing."""
    for part in path.split("."):
        if isinstance(d, list) and part.isdigit() and int(part) < len(d):
            d = d[int(part)]
        elif isinstance(d, dict) and part in d:
            d = d[part]
        else:
            return None
    return d


def read_csv(path: str) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        return list(r.fieldnames or []), list(r)


def read_json(path: str) -> Any:
    with open(path) as f:
        return json.load(f)


def folder_id(folder: str) -> str:
    """`<experiment>/<name>`: how the report names a result folder."""
    parts = os.path.normpath(folder).split(os.sep)
    return "/".join(parts[-2:])


def anchor(folder: str) -> str:
    """A stable in-page anchor for a result folder (headings' own anchors vary between renderers)."""
    return re.sub(r"[^a-z0-9_-]+", "-", folder_id(folder).lower()).strip("-")
