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
import os
import sys
from typing import Any

import numpy as np

from experiments.common import SCALES, prepare_results, scale_config, skills_panels, stored_eval, train_eval, write_csv
from hasd_jax import evaluate, plots
from hasd_jax.cli import parse_numbers
from hasd_jax.config import SELECTIONS, ConfigError

ALL_METHODS = ("diayn", "lsd", "cdp", "smerl", "smerl_pbrl", "hasd")
BUDGETS = (40, 80, 160, 320, 640, 1280)
SELECTION_BUDGETS = (40, 160, 640)
SMOKE_BUDGETS = (40, 160)  # the smoke scale (CI) runs two budgets of each grid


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
    front = evaluate.pareto_front(pts)
    ax.plot(front[:, 0], front[:, 1], "k--", lw=1, label="front")
    ax.set_xlabel("alignment (normalised)")
    ax.set_ylabel("coverage (normalised)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    plots._save(fig, path)
    return evaluate.hypervolume_2d(pts)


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


def experiment(name: str, scale: str, seeds: int, results: str, runs: str, steps: int | None = None,
               budgets: tuple[int, ...] | None = None, methods: tuple[str, ...] = ALL_METHODS,
               stored_evals: bool = False) -> list[dict]:
    """Run one experiment; `steps` shortens the preset's runs (fast / paper scale on a GPU budget),
    `budgets` replaces the budget grid of nav2d_budget / nav2d_query_selection (a subset on a CPU),
    `methods` picks the methods of nav2d_skill_sets / nav2d_pareto, and `stored_evals` reads every
    group's stored evaluation instead of training or re-evaluating (groups brought back from a GPU)."""
    out = os.path.join(runs, "experiments", scale)  # shared by all experiments of a scale
    rows: list[dict] = []

    def cfg_for(env: str, method: str, **overrides: Any):
        return scale_config(scale, env, method, seeds, steps, **overrides)

    def group_rows(tag: str, cfg, alphas=None) -> list[dict]:
        return (stored_eval if stored_evals else train_eval)(out, tag, cfg, alphas)

    if name == "nav2d_skill_sets":
        for m in methods:
            rows += group_rows(m, cfg_for("nav2d", m))
        first = [next(r for r in rows if r["method"] == m) for m in methods]
        skills_panels(os.path.join(results, "figure.png"), first, "method")
    elif name == "nav2d_alpha":
        rows += group_rows("ahasd", cfg_for("nav2d", "ahasd"))
        skills_panels(os.path.join(results, "figure.png"), [r for r in rows if r["seed"] == rows[0]["seed"]], "alpha")
    elif name == "nav2d_alpha_generalisation":
        cfg = cfg_for("nav2d", "ahasd")
        rows += group_rows("ahasd", cfg, alphas=(0.0, 0.1, 0.2, 0.5, 1.0, 0.4, 0.7, 0.8, -1.0, 1.5, 2.0))
        for r in rows:
            r["kind"] = ("seen" if r["alpha"] in cfg.alpha_set else
                         "interpolation" if 0 <= r["alpha"] <= 1 else "extrapolation")
        picks = [r for r in rows if r["seed"] == rows[0]["seed"] and r["alpha"] in (0.4, 0.7, 0.8, -1.0, 1.5, 2.0)]
        skills_panels(os.path.join(results, "figure.png"), picks, "alpha")
    elif name == "nav2d_pareto":
        for m in methods:
            rows += group_rows(m, cfg_for("nav2d", m))
        rows += group_rows("ahasd", cfg_for("nav2d", "ahasd"))
        for r in rows:
            r["label"] = r["method"] if r["method"] != "ahasd" else f"a-HaSD {r['alpha']:g}"
        hv = pareto_figure(os.path.join(results, "figure.png"), rows, title="Nav2D Pareto front")
        rows.append({"tag": "all", "hypervolume": hv})
    elif name in ("nav2d_budget", "nav2d_query_selection"):
        # One vmapped group per (method, selection rule) with every budget on its run axis. The
        # uniform HaSD group is nav2d_budget's in both experiments (its grid holds the selection
        # grid), so it is trained once; nav2d_query_selection keeps its rows at its own budgets.
        budget_grid = budgets or (SMOKE_BUDGETS if scale == "smoke" else BUDGETS)
        if name == "nav2d_budget":
            settings = [(m, "uniform", budget_grid, budget_grid) for m in ("hasd", "smerl_pbrl", "ahasd")]
        else:
            kept = budgets or (SMOKE_BUDGETS if scale == "smoke" else SELECTION_BUDGETS)
            settings = [("hasd", s, budget_grid if s == "uniform" else kept, kept) for s in SELECTIONS]
        hv_rows = []
        for m, sel, trained, kept in settings:
            cfg = cfg_for("nav2d", m, budgets=tuple(trained), **{"feedback.selection": sel})
            got = [r for r in group_rows(budget_tag(m, sel, trained), cfg) if r["budget"] in kept]
            for r in got:
                b = r.pop("budget")  # re-added last, after the run's metrics
                r.update(budget=b, selection=sel, label=f"{m} {sel} {b}")
            rows += got
            for b, seed in sorted({(r["budget"], r["seed"]) for r in got}):
                pts = [(r["alignment_norm"], r["coverage_norm"]) for r in got if (r["budget"], r["seed"]) == (b, seed)]
                hv_rows.append({"method": m, "selection": sel, "budget": b, "seed": seed,
                                "hypervolume": evaluate.hypervolume_2d(pts)})
        pareto_figure(os.path.join(results, "figure.png"), rows, title=name)
        write_csv(os.path.join(results, "hypervolume.csv"), hv_rows)
        hypervolume_figure(os.path.join(results, "hypervolume.png"), hv_rows)
    elif name == "nav2d_conflicting":
        for env in ("nav2d_north_east", "nav2d_stack3"):
            rows += [dict(r, preference=env) for r in group_rows(env, cfg_for(env, "ahasd"), alphas=(0.0, 0.2, 0.5))]
        skills_panels(os.path.join(results, "figure.png"), [r for r in rows if r["seed"] == rows[0]["seed"]], "alpha")
    else:
        raise ValueError(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}")
    write_csv(os.path.join(results, "metrics.csv"), rows)
    return rows


EXPERIMENTS = ("nav2d_skill_sets", "nav2d_alpha", "nav2d_pareto", "nav2d_budget", "nav2d_conflicting",
               "nav2d_alpha_generalisation", "nav2d_query_selection")


def main(argv: list[str] | None = None, prog: str = "experiments") -> int:
    """The command line of the experiments above (argv starts with the name)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(prog=f"python -m {prog}", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", choices=EXPERIMENTS)
    p.add_argument("--scale", default="quick", choices=SCALES,
                   help="smoke: CI-sized; quick: the CPU preset; fast / paper: those presets (a GPU)")
    p.add_argument("--seeds", type=int, default=None, help="default: 1 (smoke), 2 (quick), 5 (fast, paper)")
    p.add_argument("--results", default=None, help="default: results/<name>/<scale>")
    p.add_argument("--runs", default="runs")
    p.add_argument("--steps", type=int, default=None,
                   help="env steps per run instead of the preset's (results default to results/<name>/<scale>_<k>k)")
    p.add_argument("--budgets", default=None,
                   help="nav2d_budget / nav2d_query_selection: comma-separated total budgets instead of the grid "
                        "(results default to results/<name>/<scale>_b<b1>-<b2>...)")
    p.add_argument("--methods", default=None,
                   help="nav2d_skill_sets / nav2d_pareto: comma-separated methods instead of all six "
                        f"({','.join(ALL_METHODS)})")
    p.add_argument("--stored-evals", action="store_true",
                   help="read every group's stored evaluation (eval/metrics.json) instead of training or "
                        "re-evaluating: tables and figures from groups trained on a GPU whose checkpoints "
                        "stayed there; a group missing one is an error")
    a = p.parse_args(argv)
    methods = ALL_METHODS
    if a.methods is not None:
        if a.name not in ("nav2d_skill_sets", "nav2d_pareto"):
            p.error("--methods applies to nav2d_skill_sets and nav2d_pareto")
        methods = tuple(m.strip() for m in a.methods.split(","))
        bad = [m for m in methods if m not in ALL_METHODS]
        if bad or not methods or len(set(methods)) < len(methods):
            p.error(f"--methods must be distinct names from {','.join(ALL_METHODS)}, got {a.methods!r}")
    budgets = None
    if a.budgets is not None:
        if a.name not in ("nav2d_budget", "nav2d_query_selection"):
            p.error("--budgets applies to nav2d_budget and nav2d_query_selection")
        try:
            budgets = parse_numbers(a.budgets, "--budgets", int)
        except ConfigError as e:
            p.error(str(e))
        if not budgets:
            p.error(f"--budgets must be comma-separated integers, got {a.budgets!r}")
        if min(budgets) <= 0:
            p.error("--budgets must be positive")
    seeds, results = prepare_results(p, a, prog, argv,
                                     suffix="_b" + "-".join(map(str, budgets)) if budgets else "")
    try:
        experiment(a.name, a.scale, seeds, results, a.runs, steps=a.steps, budgets=budgets, methods=methods,
                   stored_evals=a.stored_evals)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {results}")
    return 0


if __name__ == "__main__":  # `python -m experiments.nav2d NAME`, as older commands name it: any experiment
    from experiments.registry import main as run_experiment

    sys.exit(run_experiment(sys.argv[1:], prog="experiments.nav2d"))
