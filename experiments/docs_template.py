"""Docs pages whose numbers come from the committed result folders, as docs/results.md does.

A template in `docs/templates/` holds a page's prose; every measured number in it is a placeholder
that `make report` fills from `results/`, so no number is typed in by hand and `report --check` fails
once a page no longer says what its results say:

    {{ EXPR }}              the value of EXPR, formatted as results.md formats numbers (`fmt`)
    {{ EXPR : SPEC }}       formatted with Python's format SPEC (`,.0f`, `.2f`, ...)
    {{! NAME = EXPR }}      a name for later placeholders (a line of its own, left out of the page)

EXPR is a Python expression over these functions and the names defined before it:

    j(FILE, KEY)            a JSON value; KEY dotted, list items by index ("rows.0.ratio_to_bare")
    c(FILE, COLUMN, **ROW)  the COLUMN of the one CSV row whose columns equal ROW's values
    card(FOLDER)            the device of a result folder's manifest ("NVIDIA H200")
    link(FOLDER)            its section in results.md ("results.md#bench-...")

FILE and FOLDER are relative to the results root (`bench/rooms_256envs_hidden_dtype_h200/x.json`).
A placeholder that names a missing file, key or row is one `TemplateError` that says which.
"""
from __future__ import annotations

import functools
import glob
import os
import re
from typing import Any, Callable

from experiments.results_io import (RESULTS, ManifestError, anchor, dig, fmt, load_manifest, parse_cell, read_csv,
                                    read_json)

TEMPLATES = os.path.join("docs", "templates")
_PLACEHOLDER = re.compile(r"\{\{(.+?)\}\}", re.S)
_DEFINITION = re.compile(r"^\{\{!\s*([A-Za-z_]\w*)\s*=(.+?)\}\}[ \t]*\n", re.S | re.M)
_SAFE = {"min": min, "max": max, "abs": abs, "round": round, "sum": sum, "len": len, "str": str}


class TemplateError(ManifestError):
    """A placeholder that cannot be filled from the results (the message names it)."""


def functions(root: str = RESULTS) -> dict[str, Callable[..., Any]]:
    """The functions a placeholder's expression may call, reading under `root`; each file is read once
    per page, however many placeholders name it."""
    json_of, csv_of, manifest_of = (functools.cache(f) for f in (read_json, read_csv, load_manifest))

    def path(rel: str) -> str:
        p = os.path.join(root, rel)
        if not os.path.exists(p):
            raise TemplateError(f"no {p}")
        return p

    def j(file: str, key: str) -> Any:
        v = dig(json_of(path(file)), key)
        if v is None:
            raise TemplateError(f"{file} has no {key!r}")
        return v

    def c(file: str, column: str, **row: Any) -> Any:
        header, rows = csv_of(path(file))
        if column not in header:
            raise TemplateError(f"{file} has no column {column!r}")
        hits = [r for r in rows if all(r.get(k) == str(v) for k, v in row.items())]
        if len(hits) != 1:
            raise TemplateError(f"{file}: {len(hits)} rows match {row}, not one")
        return parse_cell(hits[0][column])

    def card(folder: str) -> str:
        return manifest_of(path(folder))["device"]

    def link(folder: str) -> str:
        return "results.md#" + anchor(path(folder))

    return {"j": j, "c": c, "card": card, "link": link}


def render(text: str, root: str = RESULTS, source: str = "template") -> str:
    """`text` with its definitions removed and its placeholders filled from the results under `root`."""
    # one dict as the globals of every expression, so that a defined lambda sees the names too
    names: dict[str, Any] = {"__builtins__": {}, **_SAFE, **functions(root)}

    def value(expr: str) -> Any:
        try:
            return eval(expr, names)  # noqa: S307 - the repository's own templates
        except TemplateError as e:
            raise TemplateError(f"{source}: {{{{{expr.strip()}}}}}: {e}") from None
        except Exception as e:  # noqa: BLE001 - any other failure is the template's: say which placeholder
            raise TemplateError(f"{source}: {{{{{expr.strip()}}}}}: {type(e).__name__}: {e}") from None

    def define(m: re.Match) -> str:
        names[m.group(1)] = value(m.group(2))
        return ""

    # definitions first, in order, so that any placeholder may use any name
    text = _DEFINITION.sub(define, text)

    def fill(m: re.Match) -> str:
        body = m.group(1)
        if body.startswith("!"):
            raise TemplateError(f"{source}: {{{{{body.strip()}}}}}: a definition must be a line of its own")
        expr, spec = body.rsplit(" : ", 1) if " : " in body else (body, None)
        v = value(expr)
        try:
            return fmt(v) if spec is None else format(v, spec.strip())
        except (TypeError, ValueError) as e:  # a format the value does not take
            raise TemplateError(f"{source}: {{{{{body.strip()}}}}}: {e}") from None

    return _PLACEHOLDER.sub(fill, text)


def header(template: str) -> str:
    """The first line of a generated page: where to edit it."""
    return (f"<!-- Generated by `make report` from {template} and the committed results; edit the template, "
            "not this page. -->\n")


def pages(root: str = RESULTS, templates: str = TEMPLATES, docs: str = "docs") -> dict[str, str]:
    """Output path -> text of every template under `templates`, rendered (`docs/<name>.md`)."""
    out = {}
    for t in sorted(glob.glob(os.path.join(templates, "*.md"))):
        with open(t) as f:
            out[os.path.join(docs, os.path.basename(t))] = header(t) + render(f.read(), root, t)
    return out
