"""The paper's claims against our results, each a small spec evaluated from the committed CSVs.

A `Claim` says what the paper states (with its number where it gives one), which experiment's result
folders hold ours (`sources`: folder-name patterns under results/<experiment>/, tried in order, the
newest folder first), a `Measure` that computes our number from a folder's CSV, and a `Rule` that
turns it into a verdict. A claim with no folder that gives its number is "not measured". So a new
result folder changes the table when `make report` runs, and a claim is added by adding a spec.

The paper states most Nav2D claims in words and figures; the thresholds of those rules are ours, and
the table prints each one beside its verdict.

    python -m experiments paper_claims                 # the table, as docs/results.md opens with it
    python -m experiments paper_claims --results DIR   # from other result folders
"""
from __future__ import annotations

import glob
import math
import os
import sys
from dataclasses import dataclass
from typing import Any, Union

from experiments import common, results_io
from experiments.downstream import PAPER_TABLE

NAME = "paper_claims"

HOLDS, FAILS, NOT_MEASURED = "holds", "does not hold", "not measured"


@dataclass(frozen=True)
class Select:
    """`agg` of one CSV column over the rows whose cells equal `where` (numbers compared as numbers).
    `experiment`: read that experiment's newest folder of the same preset instead of the claim's folder."""
    column: str
    where: tuple[tuple[str, Any], ...] = ()
    file: str = "metrics.csv"
    agg: str = "mean"
    experiment: str | None = None


@dataclass(frozen=True)
class Ratio:
    num: "Measure"
    den: "Measure"


@dataclass(frozen=True)
class Diff:
    a: "Measure"
    b: "Measure"


@dataclass(frozen=True)
class Trend:
    """Spearman's rank correlation between `x` and the mean of `y` at each x: +1 rises, -1 falls."""
    x: str
    y: str
    where: tuple[tuple[str, Any], ...] = ()
    file: str = "metrics.csv"


Measure = Union[Select, Ratio, Diff, Trend]


@dataclass(frozen=True)
class Rule:
    """`ours <op> value` decides the verdict."""
    op: str
    value: float

    def __call__(self, x: float) -> bool:
        return {">=": x >= self.value, "<=": x <= self.value, ">": x > self.value, "<": x < self.value}[self.op]

    def __str__(self) -> str:
        return f"{ {'>=': '≥', '<=': '≤'}.get(self.op, self.op)} {results_io.fmt(self.value)}"


@dataclass(frozen=True)
class Claim:
    claim: str
    experiment: str
    sources: tuple[str, ...]
    measure: Measure
    rule: Rule
    ours: str  # what our number is
    paper: str = "stated, no number"


@dataclass(frozen=True)
class Outcome:
    value: float | None
    verdict: str
    folders: tuple[str, ...]


# ------------------------------------------------------------------------------------------- evaluation

def _num(x: Any) -> float | None:
    v = results_io.parse_cell(x) if isinstance(x, str) else x
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def _matches(row: dict[str, str], where: tuple[tuple[str, Any], ...]) -> bool:
    for key, want in where:
        cell = row.get(key)
        if isinstance(want, (int, float)):
            got = _num(cell)
            if got is None or abs(got - want) > 1e-9:
                return False
        elif cell != want:
            return False
    return True


def _rows(folder: str, file: str, where: tuple[tuple[str, Any], ...]) -> list[dict[str, str]]:
    path = os.path.join(folder, file)
    return [r for r in results_io.read_csv(path)[1] if _matches(r, where)] if os.path.isfile(path) else []


def aggregate(values: list[float], agg: str) -> float | None:
    """mean, median, min or max; None for no values."""
    if not values:
        return None
    if agg == "mean":
        return sum(values) / len(values)
    if agg == "median":
        s = sorted(values)
        return (s[(len(s) - 1) // 2] + s[len(s) // 2]) / 2
    return {"min": min, "max": max}[agg](values)


def spearman(xs: list[float], ys: list[float]) -> float | None:
    """Rank correlation with average ranks for ties; None for fewer than 3 points or a constant side."""
    if len(xs) < 3:
        return None

    def ranks(v: list[float]) -> list[float]:
        order = sorted(range(len(v)), key=lambda i: v[i])
        r = [0.0] * len(v)
        i = 0
        while i < len(order):
            j = i
            while j + 1 < len(order) and v[order[j + 1]] == v[order[i]]:
                j += 1
            for k in range(i, j + 1):
                r[order[k]] = (i + j) / 2
            i = j + 1
        return r

    rx, ry = ranks(xs), ranks(ys)
    mx, my = sum(rx) / len(rx), sum(ry) / len(ry)
    sxy = sum((a - mx) * (b - my) for a, b in zip(rx, ry))
    sxx, syy = sum((a - mx) ** 2 for a in rx), sum((b - my) ** 2 for b in ry)
    return sxy / math.sqrt(sxx * syy) if sxx > 0 and syy > 0 else None


def _same_preset(root: str, experiment: str, folder: str) -> list[str]:
    """Folders of another experiment at the preset of `folder`, newest first."""
    preset = results_io.load_manifest(folder)["preset"]
    found = [f for f in _newest_first(glob.glob(os.path.join(root, experiment, "*", "")))
             if results_io.load_manifest(f)["preset"] == preset]
    return found


def measure(m: Measure, folder: str, root: str) -> tuple[float | None, frozenset[str]]:
    """Our number for a measure, read from `folder` (and, for a Select with its own experiment, that
    experiment's newest folder of the same preset that has the rows); with the folders it read."""
    if isinstance(m, Select):
        candidates = [folder] if m.experiment is None else _same_preset(root, m.experiment, folder)
        for f in candidates:
            vals = [v for v in (_num(r.get(m.column)) for r in _rows(f, m.file, m.where)) if v is not None]
            if vals:
                return aggregate(vals, m.agg), frozenset([f])
        return None, frozenset()
    if isinstance(m, Trend):
        by_x: dict[float, list[float]] = {}
        for r in _rows(folder, m.file, m.where):
            x, y = _num(r.get(m.x)), _num(r.get(m.y))
            if x is not None and y is not None:
                by_x.setdefault(x, []).append(y)
        xs = sorted(by_x)
        return spearman(xs, [sum(by_x[x]) / len(by_x[x]) for x in xs]), frozenset([folder])
    a, fa = measure(m.num if isinstance(m, Ratio) else m.a, folder, root)
    b, fb = measure(m.den if isinstance(m, Ratio) else m.b, folder, root)
    if a is None or b is None or (isinstance(m, Ratio) and b == 0):
        return None, frozenset()
    return (a / b if isinstance(m, Ratio) else a - b), fa | fb


def _newest_first(folders: list[str]) -> list[str]:
    def key(f: str) -> tuple[str, float]:
        m = results_io.load_manifest(f)
        steps = m["steps"] if isinstance(m["steps"], int) else 0
        return m["date"], steps

    return sorted((f.rstrip("/") for f in folders), key=key, reverse=True)


def evaluate(claim: Claim, root: str = results_io.RESULTS) -> Outcome:
    """The first source folder (in `sources` order, newest first) that gives a number decides the claim."""
    for pattern in claim.sources:
        for folder in _newest_first(glob.glob(os.path.join(root, claim.experiment, pattern, ""))):
            value, used = measure(claim.measure, folder, root)
            if value is not None and math.isfinite(value):
                return Outcome(value, HOLDS if claim.rule(value) else FAILS, tuple(sorted(used)))
    return Outcome(None, NOT_MEASURED, ())


# ------------------------------------------------------------------------------------------- the claims

def _w(**kw: Any) -> tuple[tuple[str, Any], ...]:
    return tuple(kw.items())


def _m(method: str, **kw: Any) -> tuple[tuple[str, Any], ...]:
    return _w(method=method, **kw)


def _paper_ratio(a: str, b: str, key: str, unit: str = "") -> str:
    x, y = PAPER_TABLE[a][key], PAPER_TABLE[b][key]
    return f"{x}{unit} vs {y}{unit} ({x / y:.2f})"


NAV2D = ("paper_*", "quick_*")
DOWNSTREAM = ("paper_*meta500k*", "paper_*", "quick_100k_2s")
HV = "hypervolume.csv"

CLAIMS: tuple[Claim, ...] = (
    Claim("LSD's skills cover the room", "nav2d_skill_sets", NAV2D,
          Select("coverage_norm", _m("lsd")), Rule(">=", 0.9), "LSD coverage_norm"),
    Claim("LSD's skills ignore the hazards", "nav2d_skill_sets", NAV2D,
          Select("skills_in_hazard", _m("lsd")), Rule(">=", 0.2), "share of LSD skills entering a hazard"),
    Claim("HaSD covers nearly as much as LSD", "nav2d_skill_sets", NAV2D,
          Ratio(Select("coverage", _m("hasd")), Select("coverage", _m("lsd"))), Rule(">=", 0.8), "HaSD / LSD coverage"),
    Claim("HaSD avoids the hazards", "nav2d_skill_sets", NAV2D,
          Ratio(Select("hazard_rate", _m("hasd")), Select("hazard_rate", _m("lsd"))), Rule("<=", 0.5),
          "HaSD / LSD hazard rate"),
    Claim("SMERL is better aligned than LSD", "nav2d_skill_sets", NAV2D,
          Diff(Select("alignment_norm", _m("smerl")), Select("alignment_norm", _m("lsd"))), Rule(">", 0),
          "SMERL − LSD alignment_norm"),
    Claim("SMERL+PbRL covers less than HaSD", "nav2d_skill_sets", NAV2D,
          Ratio(Select("coverage", _m("smerl_pbrl")), Select("coverage", _m("hasd"))), Rule("<", 1),
          "SMERL+PbRL / HaSD coverage"),
    Claim("DIAYN is less aligned than LSD", "nav2d_skill_sets", NAV2D,
          Diff(Select("alignment_norm", _m("diayn")), Select("alignment_norm", _m("lsd"))), Rule("<", 0),
          "DIAYN − LSD alignment_norm"),
    Claim("CDP covers less than LSD", "nav2d_skill_sets", NAV2D,
          Ratio(Select("coverage", _m("cdp")), Select("coverage", _m("lsd"))), Rule("<", 1), "CDP / LSD coverage"),
    Claim("α-HaSD's coverage falls as α rises", "nav2d_alpha", NAV2D,
          Trend("alpha", "coverage"), Rule("<=", -0.8), "rank correlation of α and coverage"),
    Claim("α-HaSD's alignment rises with α", "nav2d_alpha", NAV2D,
          Trend("alpha", "alignment_norm"), Rule(">=", 0.8), "rank correlation of α and alignment_norm"),
    Claim("α-HaSD at α = 0 covers like LSD", "nav2d_pareto", NAV2D,
          Ratio(Select("coverage", _m("ahasd", alpha=0)), Select("coverage", _m("lsd"))), Rule(">=", 0.9),
          "α-HaSD (α = 0) / LSD coverage"),
    Claim("α-HaSD does not extrapolate above its trained α", "nav2d_alpha_generalisation", NAV2D,
          Ratio(Select("skills_in_hazard", _w(alpha=2)), Select("skills_in_hazard", _w(alpha=1))), Rule(">", 1),
          "skills entering a hazard at α = 2 / at α = 1"),
    Claim("Hypervolume falls as the feedback budget shrinks", "nav2d_budget", NAV2D,
          Trend("budget", "hypervolume", _m("hasd"), HV), Rule(">", 0.5), "rank correlation of budget and HaSD hypervolume"),
    Claim("HaSD at the smallest budget covers like LSD", "nav2d_budget", NAV2D,
          Ratio(Select("coverage", _m("hasd", budget=40)), Select("coverage", _m("lsd"), experiment="nav2d_pareto")),
          Rule(">=", 0.9), "HaSD at 40 labels / LSD coverage"),
    Claim("HaSD loses less hypervolume than SMERL+PbRL as the budget shrinks", "nav2d_budget", NAV2D,
          Diff(Ratio(Select("hypervolume", _m("hasd", budget=40), HV), Select("hypervolume", _m("hasd", budget=1280), HV)),
               Ratio(Select("hypervolume", _m("smerl_pbrl", budget=40), HV),
                     Select("hypervolume", _m("smerl_pbrl", budget=1280), HV))),
          Rule(">", 0), "share kept from 1280 to 40 labels, HaSD − SMERL+PbRL"),
    Claim("α-HaSD follows a North-East preference", "nav2d_conflicting", NAV2D,
          Diff(Select("alignment", _w(preference="nav2d_north_east", alpha=0.2)),
               Select("alignment", _w(preference="nav2d_north_east", alpha=0))), Rule(">", 0),
          "alignment at α = 0.2 − at α = 0"),
    Claim("α-HaSD follows an L-shape preference", "nav2d_conflicting", NAV2D,
          Diff(Select("alignment", _w(preference="nav2d_stack3", alpha=0.2)),
               Select("alignment", _w(preference="nav2d_stack3", alpha=0))), Rule(">", 0),
          "alignment at α = 0.2 − at α = 0"),
    Claim("Downstream: over HaSD's skills a meta-controller reaches goals as often as over LSD's", "nav2d_downstream",
          DOWNSTREAM, Ratio(Select("score", _m("hasd"), "summary.csv"), Select("score", _m("lsd"), "summary.csv")),
          Rule(">=", 0.95), "HaSD / LSD score", _paper_ratio("hasd", "lsd", "score", " %")),
    Claim("Downstream: HaSD's skills cost fewer hazard steps than LSD's", "nav2d_downstream", DOWNSTREAM,
          Ratio(Select("cost", _m("hasd"), "summary.csv"), Select("cost", _m("lsd"), "summary.csv")),
          Rule("<=", 0.8), "HaSD / LSD cost", _paper_ratio("hasd", "lsd", "cost")),
    Claim("Downstream: SMERL+PbRL's skills reach fewer goals than HaSD's", "nav2d_downstream", DOWNSTREAM,
          Ratio(Select("score", _m("smerl_pbrl"), "summary.csv"), Select("score", _m("hasd"), "summary.csv")),
          Rule("<", 1), "SMERL+PbRL / HaSD score", _paper_ratio("smerl_pbrl", "hasd", "score", " %")),
    Claim("Downstream: DIAYN's skills reach far fewer goals than LSD's", "nav2d_downstream", DOWNSTREAM,
          Ratio(Select("score", _m("diayn"), "summary.csv"), Select("score", _m("lsd"), "summary.csv")),
          Rule("<=", 0.5), "DIAYN / LSD score", _paper_ratio("diayn", "lsd", "score", " %")),
    Claim("Hazard-Room, Point: HaSD enters hazards less than LSD", "hazard_room_pareto", ("paper_*point*", "*point*"),
          Ratio(Select("hazard_rate", _m("hasd")), Select("hazard_rate", _m("lsd"))), Rule("<=", 0.5),
          "HaSD / LSD hazard rate"),
    Claim("Push-Room, Point: HaSD's skills move the box more than LSD's", "push_room_box_coverage",
          ("paper_*point*", "*point*"),
          Ratio(Select("box_coverage_mean", _m("hasd"), "box_coverage.csv"),
                Select("box_coverage_mean", _m("lsd"), "box_coverage.csv")), Rule(">", 1), "HaSD / LSD box coverage"),
)


def render(root: str = results_io.RESULTS, docs: str = "docs", claims: tuple[Claim, ...] = CLAIMS) -> list[str]:
    """The claims table: claim, the paper's number, ours, the verdict with its rule, and where ours comes from."""
    rows = []
    for c in claims:
        o = evaluate(c, root)
        ours = "–" if o.value is None else f"{results_io.fmt(o.value)} ({c.ours})"
        verdict = o.verdict if o.value is None else f"{o.verdict} (rule: {c.rule})"
        where = ", ".join(f"[{results_io.folder_id(f)}](#{results_io.anchor(f)})" for f in o.folders) or "–"
        rows.append([c.claim, c.paper, ours, verdict, where])
    return [*results_io.md_table(["claim", "paper", "ours", "verdict", "from"], rows), "",
            "Ours is the mean over a folder's seeds (and its rows of that method, α or budget). The first folder that "
            "gives a number decides: the paper preset's before the quick preset's, the newest first. The paper states "
            "most of these claims in words and figures; their thresholds are ours."]


def main(argv: list[str] | None = None, prog: str = "experiments") -> int:
    """Print the claims table (Markdown) from the result folders under --results."""
    p = common.parser(NAME, __doc__, prog)
    p.add_argument("--results", default=results_io.RESULTS)
    a = p.parse_args(common.own_argv(NAME, argv)[1:])
    try:
        print("\n".join(render(a.results)))
    except results_io.ManifestError as e:
        return common.error(e)
    return 0


if __name__ == "__main__":
    sys.exit(main())
