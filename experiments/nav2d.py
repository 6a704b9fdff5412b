"""The paper's Nav2D experiments: `python -m experiments NAME --scale smoke|quick|fast|paper`
(experiments/registry.py lists them).

Each writes results/<name>/<scale>/: metrics.csv (one row per run and evaluated alpha), figure.png, and
command.txt (the exact command). Runs go through the public runner API (one vmapped group per
method/setting), so every run directory is a normal one under --runs.

Scales: `smoke` (minutes, for the tests; the budget grids shrink to two budgets), `quick` (the CPU
preset), `fast` and `paper` (those presets; a GPU). Experiments of one scale share their run groups
(experiments/common.py).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from typing import Any, Callable

import numpy as np

from experiments import common
from experiments.common import (PRESET_SCALES, prepare_results, scale_config, skills_panels, stored_eval, train_eval,
                                write_csv)
from hasd_jax import metrics, plots
from hasd_jax.config import SELECTIONS, ConfigError, TrainConfig
from hasd_jax.overrides import parse_numbers

ALL_METHODS = ("diayn", "lsd", "cdp", "smerl", "smerl_pbrl", "hasd")
BUDGETS = (40, 80, 160, 320, 640, 1280)
SELECTION_BUDGETS = (40, 160, 640)
SMOKE_BUDGETS = (40, 160)  # the smoke scale (CI) runs two budgets of each grid
GENERALISATION_ALPHAS = (0.0, 0.1, 0.2, 0.5, 1.0, 0.4, 0.7, 0.8, -1.0, 1.5, 2.0)  # its set, then unseen ones
UNSEEN_PANELS = (0.4, 0.7, 0.8, -1.0, 1.5, 2.0)  # nav2d_alpha_generalisation's figure
CONFLICTING_PREFERENCES = ("nav2d_north_east", "nav2d_stack3")
STORED_EVALS_HELP = ("read every group's stored evaluation (eval/metrics.json) instead of training or "
                     "re-evaluating: tables and figures from groups trained on a GPU whose checkpoints "
                     "stayed there; a group missing one is an error")


def budget_tag(method: str, selection: str, budgets: tuple[int, ...]) -> str:
    """The group of one method and selection rule with these budgets on its run axis, e.g.
    hasd_uniform_b40-160: the budgets are in the name, so grids of other budgets never share a directory."""
    return f"{method}_{selection}_b" + "-".join(map(str, budgets))


def pareto_figure(path: str, rows: list[dict], label_key: str = "label", title: str = "") -> float:
    """Points (alignment_norm, coverage_norm) per label, the approximate front; returns its hypervolume."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4))
    labels = list(dict.fromkeys(str(r[label_key]) for r in rows))
    # one colour per label: methods from a qualitative map, the alpha-HaSD points (one label per alpha)
    # as triangles along a sequential one, so 11+ labels never share a colour
    per_alpha = [lab for lab in labels if lab.startswith("a-HaSD")]
    others = [lab for lab in labels if lab not in per_alpha]
    qualitative = plt.cm.tab10 if len(others) <= 10 else plt.cm.tab20
    style = {lab: (qualitative(i % qualitative.N), "o") for i, lab in enumerate(others)}
    style.update({lab: (plt.cm.viridis(i / max(1, len(per_alpha) - 1) * 0.9), "^") for i, lab in enumerate(per_alpha)})
    for lab in labels:
        pts = [(r["alignment_norm"], r["coverage_norm"]) for r in rows if str(r[label_key]) == lab]
        colour, marker = style[lab]
        ax.scatter(*zip(*pts), label=lab, s=25, color=colour, marker=marker)
    pts = [(r["alignment_norm"], r["coverage_norm"]) for r in rows]
    front = metrics.pareto_front(pts)
    ax.plot(front[:, 0], front[:, 1], "k--", lw=1, label="front")
    ax.set_xlabel("alignment (normalised)")
    ax.set_ylabel("coverage (normalised)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    plots._save(fig, path)
    return metrics.hypervolume_2d(pts)


def hypervolume_figure(path: str, hv_rows: list[dict]) -> None:
    """Hypervolume against the feedback budget per (method, selection): mean over seeds, min-max band."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for method, sel in dict.fromkeys((r["method"], r["selection"]) for r in hv_rows):
        mine = [r for r in hv_rows if (r["method"], r["selection"]) == (method, sel)]
        budgets = sorted({int(r["budget"]) for r in mine})
        hv = [[float(r["hypervolume"]) for r in mine if int(r["budget"]) == b] for b in budgets]
        line, = ax.plot(budgets, [np.mean(h) for h in hv], "o-", label=f"{method} ({sel})")
        ax.fill_between(budgets, [min(h) for h in hv], [max(h) for h in hv], color=line.get_color(), alpha=0.2)
    ax.set_xscale("log")
    ax.minorticks_off()
    ticks = sorted({int(r["budget"]) for r in hv_rows})
    ax.set_xticks(ticks, [str(b) for b in ticks])
    ax.set_xlabel("total feedback budget (labels)")
    ax.set_ylabel("hypervolume")
    ax.legend(fontsize=7)
    fig.tight_layout()
    plots._save(fig, path)


@dataclasses.dataclass(frozen=True)
class Groups:
    """The run groups of one experiment at its scale, under <runs>/experiments/<scale>/ where every
    experiment of the scale shares them: trained (or reused, or resumed) there, or with
    `stored_evals` read from their stored evaluations (groups trained on a GPU, checkpoints kept there)."""
    out: str
    scale: str
    seeds: int
    steps: int | None = None  # the preset's runs shortened (fast / paper scale on a GPU budget)
    stored_evals: bool = False

    def config(self, env: str, method: str, **overrides: Any) -> TrainConfig:
        return scale_config(self.scale, env, method, self.seeds, self.steps, **overrides)

    def rows(self, tag: str, cfg: TrainConfig, alphas: tuple[float, ...] | None = None) -> list[dict]:
        return (stored_eval if self.stored_evals else train_eval)(self.out, tag, cfg, alphas)


def _figure(results: str) -> str:
    return os.path.join(results, "figure.png")


def _first_seed(rows: list[dict]) -> list[dict]:
    return [r for r in rows if r["seed"] == rows[0]["seed"]]


# ------------------------------------------------------------------------------------------- the experiments
# Each trains (or reads) its groups, writes its figures and returns the rows of its metrics.csv.

def skill_sets_rows(g: Groups, results: str, methods: tuple[str, ...] = ALL_METHODS) -> list[dict]:
    """Each method's skills, one panel per method (its first run)."""
    rows = [r for m in methods for r in g.rows(m, g.config("nav2d", m))]
    skills_panels(_figure(results), [next(r for r in rows if r["method"] == m) for m in methods], "method")
    return rows


def alpha_rows(g: Groups, results: str) -> list[dict]:
    """alpha-HaSD at each alpha of its set, one panel per alpha (first seed)."""
    rows = g.rows("ahasd", g.config("nav2d", "ahasd"))
    skills_panels(_figure(results), _first_seed(rows), "alpha")
    return rows


def generalisation_rows(g: Groups, results: str) -> list[dict]:
    """alpha-HaSD's group evaluated at alphas off its set too, each row's `kind` saying which."""
    cfg = g.config("nav2d", "ahasd")
    rows = g.rows("ahasd", cfg, alphas=GENERALISATION_ALPHAS)
    for r in rows:
        r["kind"] = ("seen" if r["alpha"] in cfg.alpha_set else
                     "interpolation" if 0 <= r["alpha"] <= 1 else "extrapolation")
    skills_panels(_figure(results), [r for r in _first_seed(rows) if r["alpha"] in UNSEEN_PANELS], "alpha")
    return rows


def pareto_rows(g: Groups, results: str, methods: tuple[str, ...] = ALL_METHODS) -> list[dict]:
    """Every method's point and alpha-HaSD's, the front over them; the last row holds its hypervolume."""
    rows = [r for m in methods for r in g.rows(m, g.config("nav2d", m))]
    rows += g.rows("ahasd", g.config("nav2d", "ahasd"))
    for r in rows:
        r["label"] = r["method"] if r["method"] != "ahasd" else f"a-HaSD {r['alpha']:g}"
    hv = pareto_figure(_figure(results), rows, title="Nav2D Pareto front")
    return rows + [{"tag": "all", "hypervolume": hv}]


def budget_rows(g: Groups, results: str, budgets: tuple[int, ...] | None = None) -> list[dict]:
    """HaSD, SMERL+PbRL and alpha-HaSD over the budget grid (`budgets` in its place)."""
    grid = budgets or _scale_grid(g.scale, BUDGETS)
    return _budget_grid(g, results, "nav2d_budget",
                        [(m, "uniform", grid, grid) for m in ("hasd", "smerl_pbrl", "ahasd")])


def query_selection_rows(g: Groups, results: str, budgets: tuple[int, ...] | None = None) -> list[dict]:
    """HaSD with each query selection rule at the selection budgets (`budgets` in their place). The
    uniform group is nav2d_budget's (its grid holds the selection grid), so it is trained once; only
    its rows at the selection budgets are kept."""
    grid = budgets or _scale_grid(g.scale, BUDGETS)
    kept = budgets or _scale_grid(g.scale, SELECTION_BUDGETS)
    return _budget_grid(g, results, "nav2d_query_selection",
                        [("hasd", s, grid if s == "uniform" else kept, kept) for s in SELECTIONS])


def conflicting_rows(g: Groups, results: str) -> list[dict]:
    """alpha-HaSD under each preference that conflicts with diversity, at alphas 0, 0.2 and 0.5."""
    rows = [dict(r, preference=env) for env in CONFLICTING_PREFERENCES
            for r in g.rows(env, g.config(env, "ahasd"), alphas=(0.0, 0.2, 0.5))]
    skills_panels(_figure(results), _first_seed(rows), "alpha")
    return rows


def _scale_grid(scale: str, grid: tuple[int, ...]) -> tuple[int, ...]:
    return SMOKE_BUDGETS if scale == "smoke" else grid


Setting = tuple[str, str, tuple[int, ...], tuple[int, ...]]  # method, selection, budgets trained, budgets kept


def _budget_grid(g: Groups, results: str, title: str, settings: list[Setting]) -> list[dict]:
    """One vmapped group per (method, selection rule) with its budgets on the run axis: the kept rows,
    the Pareto figure, and the hypervolume per (setting, budget, seed) with its figure."""
    rows, hv_rows = [], []
    for m, sel, trained, kept in settings:
        cfg = g.config("nav2d", m, budgets=tuple(trained), **{"feedback.selection": sel})
        got = [r for r in g.rows(budget_tag(m, sel, trained), cfg) if r["budget"] in kept]
        for r in got:
            b = r.pop("budget")  # re-added last, after the run's metrics
            r.update(budget=b, selection=sel, label=f"{m} {sel} {b}")
        rows += got
        hv_rows += _hypervolumes(m, sel, got)
    pareto_figure(_figure(results), rows, title=title)
    write_csv(os.path.join(results, "hypervolume.csv"), hv_rows)
    hypervolume_figure(os.path.join(results, "hypervolume.png"), hv_rows)
    return rows


def _hypervolumes(method: str, selection: str, rows: list[dict]) -> list[dict]:
    """The hypervolume of each (budget, seed)'s points of one setting."""
    out = []
    for b, seed in sorted({(r["budget"], r["seed"]) for r in rows}):
        pts = [(r["alignment_norm"], r["coverage_norm"]) for r in rows if (r["budget"], r["seed"]) == (b, seed)]
        out.append({"method": method, "selection": selection, "budget": b, "seed": seed,
                    "hypervolume": metrics.hypervolume_2d(pts)})
    return out


# ------------------------------------------------------------------------------------------- command lines

def nav2d_skill_sets(argv: list[str] | None = None, prog: str = "experiments") -> int:
    return _command("nav2d_skill_sets", argv, prog, skill_sets_rows, methods=True)


def nav2d_alpha(argv: list[str] | None = None, prog: str = "experiments") -> int:
    return _command("nav2d_alpha", argv, prog, alpha_rows)


def nav2d_alpha_generalisation(argv: list[str] | None = None, prog: str = "experiments") -> int:
    return _command("nav2d_alpha_generalisation", argv, prog, generalisation_rows)


def nav2d_pareto(argv: list[str] | None = None, prog: str = "experiments") -> int:
    return _command("nav2d_pareto", argv, prog, pareto_rows, methods=True)


def nav2d_budget(argv: list[str] | None = None, prog: str = "experiments") -> int:
    return _command("nav2d_budget", argv, prog, budget_rows, budgets=True)


def nav2d_query_selection(argv: list[str] | None = None, prog: str = "experiments") -> int:
    return _command("nav2d_query_selection", argv, prog, query_selection_rows, budgets=True)


def nav2d_conflicting(argv: list[str] | None = None, prog: str = "experiments") -> int:
    return _command("nav2d_conflicting", argv, prog, conflicting_rows)


NAV2D_COMMANDS = (nav2d_skill_sets, nav2d_alpha, nav2d_alpha_generalisation, nav2d_pareto, nav2d_budget,
                  nav2d_query_selection, nav2d_conflicting)


def main(argv: list[str] | None = None, prog: str = "experiments") -> int:
    """`python -m experiments.nav2d NAME [flags]`: the command of NAME, one of NAV2D_COMMANDS."""
    return common.module_command(argv, prog, NAV2D_COMMANDS)


def _command(name: str, argv: list[str] | None, prog: str, rows_of: Callable[..., list[dict]],
             methods: bool = False, budgets: bool = False) -> int:
    """One experiment's command line: the shared flags, and --methods or --budgets where it takes them;
    `rows_of(groups, results, ...)` runs it."""
    argv = common.own_argv(name, argv)
    p = common.parser(name, __doc__, prog, PRESET_SCALES,
                      scale_help="smoke: CI-sized; quick: the CPU preset; fast / paper: those presets (a GPU)",
                      results_help="default: results/<name>/<scale>",
                      steps_help="env steps per run instead of the preset's "
                                 "(results default to results/<name>/<scale>_<k>k)")
    if budgets:
        p.add_argument("--budgets", default=None,
                       help="nav2d_budget / nav2d_query_selection: comma-separated total budgets instead of the "
                            "grid (results default to results/<name>/<scale>_b<b1>-<b2>...)")
    if methods:
        p.add_argument("--methods", default=None,
                       help="nav2d_skill_sets / nav2d_pareto: comma-separated methods instead of all six "
                            f"({','.join(ALL_METHODS)})")
    common.add_stored_evals(p, STORED_EVALS_HELP)
    a = p.parse_args(argv[1:])
    picks = {**({"methods": _methods(p, a.methods)} if methods else {}),
             **({"budgets": _budgets(p, a.budgets)} if budgets else {})}
    suffix = "_b" + "-".join(map(str, picks["budgets"])) if picks.get("budgets") else ""
    seeds, results = prepare_results(p, a, prog, argv, suffix=suffix)
    groups = Groups(os.path.join(a.runs, "experiments", a.scale), a.scale, seeds, a.steps, a.stored_evals)
    try:
        rows = rows_of(groups, results, **picks)
    except ConfigError as e:
        return common.error(e)
    write_csv(os.path.join(results, "metrics.csv"), rows)
    print(f"wrote {results}")
    return 0


def _methods(p: argparse.ArgumentParser, text: str | None) -> tuple[str, ...]:
    """--methods: distinct names of ALL_METHODS (all of them where not given)."""
    if text is None:
        return ALL_METHODS
    methods = tuple(m.strip() for m in text.split(","))
    if any(m not in ALL_METHODS for m in methods) or not methods or len(set(methods)) < len(methods):
        p.error(f"--methods must be distinct names from {','.join(ALL_METHODS)}, got {text!r}")
    return methods


def _budgets(p: argparse.ArgumentParser, text: str | None) -> tuple[int, ...] | None:
    """--budgets: positive integers (None where not given: the scale's grid)."""
    if text is None:
        return None
    try:
        budgets = parse_numbers(text, "--budgets", int)
    except ConfigError as e:
        p.error(str(e))
    if not budgets:
        p.error(f"--budgets must be comma-separated integers, got {text!r}")
    if min(budgets) <= 0:
        p.error("--budgets must be positive")
    return budgets


if __name__ == "__main__":
    sys.exit(main(prog="experiments.nav2d"))
