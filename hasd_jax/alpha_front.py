"""An alpha-HaSD group's policy over a grid of alphas, without retraining (`python -m hasd_jax alpha`).

The policy of method `ahasd` sees alpha, so one checkpoint answers for any alpha: each run rolls out
`eval_skills` skills per alpha of the grid (the same keys as its evaluation, so at a trained alpha the
numbers are its eval/metrics.json's `per_alpha` entry) and the group gets

    alpha/front.csv        one row per alpha x seed: coverage, alignment, alignment_norm, hazard_rate and
                           where the alpha lies against the trained set (trained, interpolated, extrapolated)
    alpha/front.png        the curve alpha traces in (coverage, alignment), per seed and the seeds' mean,
                           trained alphas marked, Pareto-optimal alphas (of the mean) highlighted
    alpha/pick_skills.png  with --pick: the skills of the alpha picked

A pick is `knee` (the mean front's point farthest from the chord between its ends) or a rule
`max|min METRIC [s.t. METRIC <=|>=|<|> NUMBER [and ...]]` over the seeds' means.
"""
from __future__ import annotations

import csv
import dataclasses
import os
import re
import sys
from typing import Sequence

import numpy as np

from hasd_jax import metrics
from hasd_jax.errors import ConfigError
from hasd_jax.rundir import RunDir, atomic_write

GRID = tuple(round(0.05 * i, 2) for i in range(21))  # 0, 0.05, ..., 1
METRICS = ("coverage", "coverage_norm", "alignment", "alignment_norm", "hazard_rate", "skills_in_hazard")
COLUMNS = ("alpha", "seed", "run", *METRICS, "alpha_range")
OPS = {"<=": np.less_equal, ">=": np.greater_equal, "<": np.less, ">": np.greater}


# -------------------------------------------------------------------------------------------
# Picking an alpha (pure functions of the rows)
@dataclasses.dataclass(frozen=True)
class Pick:
    """`max|min metric s.t. conditions`, or `knee` (sense 'knee', no metric)."""

    sense: str
    metric: str | None = None
    conditions: tuple[tuple[str, str, float], ...] = ()


def parse_pick(text: str) -> Pick:
    """'max coverage s.t. hazard_rate <= 0.01 and alignment_norm > 0.5' or 'knee' -> Pick."""
    words = " ".join(str(text).split())
    if words.lower() == "knee":
        return Pick("knee")
    m = re.fullmatch(r"(max|min) (\w+)(?: (?:s\.t\.|st|subject to) (.+))?", words, re.IGNORECASE)
    if m is None:
        raise ConfigError(f"--pick must be 'knee' or 'max|min METRIC [s.t. METRIC <= NUMBER [and ...]]', got {text!r}")
    sense, metric, rest = m.group(1).lower(), m.group(2), m.group(3)
    conditions = []
    for part in re.split(r" and ", rest, flags=re.IGNORECASE) if rest else []:
        c = re.fullmatch(r"(\w+) ?(<=|>=|<|>) ?([-+0-9.eE]+)", part.strip())
        if c is None:
            raise ConfigError(f"--pick condition must look like 'METRIC <= NUMBER', got {part!r}")
        try:
            conditions.append((c.group(1), c.group(2), float(c.group(3))))
        except ValueError:
            raise ConfigError(f"--pick condition {part!r}: {c.group(3)!r} is not a number") from None
    for name in [metric] + [c[0] for c in conditions]:
        if name not in METRICS + ("alpha",):
            raise ConfigError(f"--pick: unknown metric {name!r}; known: alpha, {', '.join(METRICS)}")
    return Pick(sense, metric, tuple(conditions))


def mean_front(rows: Sequence[dict]) -> list[dict]:
    """The seeds' mean of every metric per alpha, sorted by alpha."""
    out = []
    for a in sorted({float(r["alpha"]) for r in rows}):
        mine = [r for r in rows if float(r["alpha"]) == a]
        out.append({"alpha": a, **{k: float(np.mean([float(r[k]) for r in mine])) for k in METRICS if k in mine[0]}})
    return out


def pareto_mask(front: Sequence[dict], x: str = "coverage", y: str = "alignment") -> np.ndarray:
    """Which rows no other row dominates in (x, y), both maximised."""
    return metrics.pareto_mask([[r[x], r[y]] for r in front])


def knee_index(front: Sequence[dict], x: str = "coverage", y: str = "alignment") -> int:
    """The Pareto-optimal row farthest from the chord between the front's two ends, both objectives
    scaled to [0, 1] over the front; with no such point (two or fewer, or collinear), the one
    nearest the ideal corner (1, 1)."""
    idx = np.flatnonzero(pareto_mask(front, x, y))
    p = np.asarray([[front[i][x], front[i][y]] for i in idx], np.float64)
    span = np.ptp(p, axis=0)
    q = (p - p.min(0)) / np.where(span > 0, span, 1.0)
    order = np.argsort(q[:, 0])
    a, b = q[order[0]], q[order[-1]]
    chord = b - a
    norm = np.linalg.norm(chord)
    dist = np.abs(chord[0] * (q[:, 1] - a[1]) - chord[1] * (q[:, 0] - a[0])) / norm if norm > 0 else np.zeros(len(q))
    if len(q) <= 2 or dist.max() <= 1e-12:
        return int(idx[np.argmin(np.linalg.norm(1.0 - q, axis=1))])
    return int(idx[np.argmax(dist)])


def pick_alpha(front: Sequence[dict], pick: Pick) -> float:
    """The alpha of `front` (one row per alpha, e.g. `mean_front`) that `pick` chooses; ties go to the
    smaller alpha. No row meeting the conditions is a ConfigError."""
    if pick.sense == "knee":
        return float(front[knee_index(front)]["alpha"])
    ok = [r for r in front if all(OPS[op](r[m], v) for m, op, v in pick.conditions)]
    if not ok:
        cond = " and ".join(f"{m} {op} {v:g}" for m, op, v in pick.conditions)
        raise ConfigError(f"no alpha of the grid has {cond}")
    ok = sorted(ok, key=lambda r: r["alpha"])
    best = (max if pick.sense == "max" else min)(r[pick.metric] for r in ok)
    return float(next(r["alpha"] for r in ok if r[pick.metric] == best))


def alpha_range(alpha: float, trained: Sequence[float]) -> str:
    """trained, interpolated (inside the trained set's range) or extrapolated."""
    if any(abs(alpha - t) < 1e-9 for t in trained):
        return "trained"
    return "interpolated" if min(trained) <= alpha <= max(trained) else "extrapolated"


# -------------------------------------------------------------------------------------------
# A group over the grid
def write_csv(path: str, rows: Sequence[dict]) -> None:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with atomic_write(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def read_csv(path: str) -> list[dict]:
    with open(path, newline="") as f:
        return [{k: (v if k in ("run", "alpha_range") else float(v)) for k, v in r.items()} for r in csv.DictReader(f)]


def alpha_group(group: RunDir | str, alphas: Sequence[float] | None = None, pick: str | None = None,
                teacher=None, log=print) -> dict:
    """Roll out the group's last checkpoint at every alpha of `alphas` (default `GRID`), write front.csv
    and front.png and, with `pick`, pick_skills.png; returns {rows, front, trained, picked}."""
    import jax

    from hasd_jax import plots, rollouts, runner
    from hasd_jax.methods import get_method

    rd = RunDir.of(group)
    cfg, table = rd.load()
    if not get_method(cfg.method).alpha_input:
        raise ConfigError(f"{rd} is a {cfg.method} group: its policy does not see alpha (alpha needs an "
                          "alpha-conditioned group, method ahasd)")
    how = parse_pick(pick) if pick else None
    alphas = tuple(float(a) for a in (GRID if alphas is None else alphas))
    if not alphas or any(a < 0 for a in alphas):
        raise ConfigError(f"alphas must be numbers >= 0, got {alphas}")
    _, _, trainer, _, states = runner.load_trained(rd, teacher)
    trained = tuple(float(a) for a in cfg.alpha_set)
    outside = [a for a in alphas if alpha_range(a, trained) == "extrapolated"]
    if outside:
        print(f"warning: alphas {', '.join(f'{a:g}' for a in outside)} lie outside the trained range "
              f"[{min(trained):g}, {max(trained):g}]: extrapolated", file=sys.stderr)
    actors = rollouts.host_actors(states)
    rollout = rollouts.make_rollout(trainer)
    rows, skills = [], {}
    for i, r in enumerate(table):
        actor = jax.tree.map(lambda x: x[i], actors)
        key = rollouts.eval_key(r["seed"])  # evaluate_group's: the same skills
        for a in alphas:
            rolled = rollouts.rollout_skills(trainer, actor, key, cfg.eval_skills, alpha=a, rollout=rollout)
            m = metrics.metrics_from_rollouts(rolled, trainer.env.room)
            rows.append({"alpha": a, "seed": r["seed"], "run": r["name"], **{k: m[k] for k in METRICS},
                         "alpha_range": alpha_range(a, trained)})
            skills[(i, a)] = {k: rolled[k] for k in ("agent_xy", "z", "box_xy") if k in rolled}
    front = mean_front(rows)
    picked = pick_alpha(front, how) if how else None  # before anything is written: no alpha may qualify
    write_csv(rd.alpha_front_csv, rows)
    plots.alpha_front_figure(rd.alpha_front_png, rows, front, pareto_mask(front), trained, picked,
                             title=f"{cfg.env} {cfg.method}")
    log(f"front: {rd.alpha_front_csv}  {rd.alpha_front_png}")
    if picked is not None:
        at = next(f for f in front if f["alpha"] == picked)
        if alpha_range(picked, trained) == "extrapolated":
            print(f"warning: the picked alpha {picked:g} is extrapolated (trained range "
                  f"[{min(trained):g}, {max(trained):g}])", file=sys.stderr)
        parts = [skills[(i, picked)] for i in range(len(table))]
        box = [p["box_xy"] for p in parts] if "box_xy" in parts[0] else None
        plots.skills_figure(rd.alpha_pick_skills, [(f"{r['name']} alpha={picked:g}", p["agent_xy"], p["z"])
                                                   for r, p in zip(table, parts)], trainer.env.room, box)
        log(f"picked alpha={picked:g}: " + ", ".join(f"{k}={at[k]:.4g}" for k in METRICS)
            + f"  skills: {rd.alpha_pick_skills}")
    return {"rows": rows, "front": front, "trained": trained, "picked": picked}
