"""The paper's Nav2D experiments, one entry each: `python -m experiments.nav2d NAME --scale smoke|quick|paper`.

Each writes results/<name>/: metrics.csv (one row per run and evaluated alpha), figure.png, and
command.txt (the exact command). Runs go through the public runner API (one vmapped group per
method/setting), so every run directory is a normal one under --runs.

Scales: `smoke` (minutes, for the tests; the budget grids shrink to two budgets), `quick` (the CPU
preset), `fast` and `paper` (those presets; a GPU). Experiments of one scale share their run groups
under runs/experiments/<scale>/: a group already trained with the same config is re-evaluated, not
retrained (nav2d_pareto after nav2d_skill_sets trains only alpha-HaSD).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import shlex
import sys
from typing import Any

import numpy as np

from hasd_jax import evaluate, plots, runner
from hasd_jax.cli import parse_numbers
from hasd_jax.config import SELECTIONS, ConfigError, make_config
from hasd_jax.methods import get_method

SMOKE = {"sac.hidden": (32, 32), "skill.phi_hidden": (32, 32), "feedback.hidden": (32, 32), "sac.batch_size": 64,
         "sac.learning_starts": 1000, "feedback.start": 1500, "feedback.frequency": 600, "feedback.sessions": 4,
         "feedback.queries": 16, "feedback.max_epochs": 10, "chunk": 6000, "buffer_size": 100_000,
         "eval_skills": 100}
SMOKE_STEPS = 4800
# CDP asks all its labels before its switch (smoke: 600..1800, switch at 2400 of 4800 steps).
CDP_SMOKE = {"feedback.start": 600, "feedback.frequency": 400, "cdp.switch": 2400, "cdp.fit_samples": 4000}
ALL_METHODS = ("diayn", "lsd", "cdp", "smerl", "smerl_pbrl", "hasd")
BUDGETS = (40, 80, 160, 320, 640, 1280)
SELECTION_BUDGETS = (40, 160, 640)
SMOKE_BUDGETS = (40, 160)  # the smoke scale (CI) runs two budgets of each grid


def scale_config(scale: str, env: str, method: str, seeds: int, steps: int | None = None,
                 smoke: dict[str, Any] | None = None, **overrides: Any):
    """An experiment's config at a scale: `smoke` is the quick preset shrunk to `smoke` (default: the
    Nav2D smoke values), the other scales are their presets, with `steps` in place of the preset's."""
    if scale == "smoke":
        if steps is not None:
            raise ValueError("--steps applies to the quick, fast and paper scales (smoke has its own)")
        if smoke is None:
            smoke = {"steps": SMOKE_STEPS, "num_envs": 8, **SMOKE, **(CDP_SMOKE if method == "cdp" else {})}
        return make_config(env, method, "quick", seeds=seeds, **{**smoke, **overrides})
    return make_config(env, method, scale, seeds=seeds, **({"steps": steps} if steps else {}), **overrides)


def budget_tag(method: str, selection: str, budgets: tuple[int, ...]) -> str:
    """The group of one method and selection rule with these budgets on its run axis, e.g.
    hasd_uniform_b40-160: the budgets are in the name, so grids of other budgets never share a directory."""
    return f"{method}_{selection}_b" + "-".join(map(str, budgets))


DONE = "experiment_done.json"


def _holds(group: str, cfg, marker: str) -> bool:
    """`group` has `marker` (a file or folder) and was made with this exact config."""
    if not os.path.exists(os.path.join(group, marker)):
        return False
    try:
        return runner.load_group(group)[0] == cfg
    except Exception:  # a broken or foreign directory is retrained
        return False


def _trained(group: str, cfg) -> bool:
    """A group an earlier experiment trained to the end with this exact config."""
    return _holds(group, cfg, DONE)


def _resumable(group: str, cfg) -> bool:
    """A group cut before its end (a job's time limit) with this exact config and a checkpoint:
    the next run of the same experiment continues it instead of starting over."""
    return _holds(group, cfg, "checkpoints")


def train_eval(out: str, tag: str, cfg, alphas=None) -> list[dict]:
    """Train one vmapped group (or reuse it: experiments share their runs, so e.g. nav2d_pareto
    after nav2d_skill_sets trains only alpha-HaSD) and evaluate it; one row per (run, alpha).
    A group cut mid-run with the same config is resumed from its last checkpoint."""
    group = runner.group_path(out, cfg, tag)
    if _trained(group, cfg):
        print(f"reusing {group}", flush=True)
        res = runner.evaluate_group(group, alphas=alphas)
    else:
        resume = _resumable(group, cfg)
        if resume:
            print(f"resuming {group}", flush=True)
        else:
            group = runner.create_group(cfg, out, tag, overwrite=True)
        trainer, states = runner.train_group(group, resume=resume, progress=False)
        res = runner.evaluate_group(group, trainer, states, alphas=alphas)
        evaluate.write_json(os.path.join(group, DONE), {"steps": cfg.steps})
    return _rows(res, tag, cfg, group)


def stored_eval(out: str, tag: str, cfg, alphas=None) -> list[dict]:
    """`train_eval`'s rows from a group trained and evaluated earlier, read from its runs' stored
    eval/metrics.json instead of re-evaluated: for groups trained on a GPU whose checkpoints did not
    come back. Never trains; a group that is missing, unfinished, made with another config or
    evaluated without one of `alphas` is a ConfigError naming it."""
    group = runner.group_path(out, cfg, tag)
    if not _trained(group, cfg):
        raise ConfigError(f"{group}: no finished group with this config to read (--stored-evals never trains)")
    _, runs = runner.load_group(group)
    wanted = runner.eval_alphas(cfg, alphas)  # what evaluate_group would have evaluated
    res = {}
    for r in runs:
        path = os.path.join(group, r["name"], "eval", "metrics.json")
        try:
            with open(path) as f:
                m = json.load(f)
        except (OSError, ValueError) as e:
            raise ConfigError(f"{path}: no readable stored evaluation ({e})") from None
        if wanted is not None:
            per = m.get("per_alpha", {})
            missing = [a for a in wanted if f"{a:g}" not in per]
            if missing:
                raise ConfigError(f"{path}: evaluated without alpha {missing[0]:g}")
            m = {**m, "per_alpha": {f"{a:g}": per[f"{a:g}"] for a in wanted}}
        res[r["name"]] = m
    print(f"using the stored evaluation of {group}", flush=True)
    return _rows(res, tag, cfg, group)


def _rows(res: dict[str, dict], tag: str, cfg, group: str) -> list[dict]:
    """One CSV row per (run, evaluated alpha) of `runner.evaluate_group`'s result (with the run's
    `budget` in a group with a budget axis)."""
    rows = []
    for name, m in res.items():
        base = {"tag": tag, "run": name, "method": cfg.method, "env": cfg.env, "seed": m["seed"], "steps": cfg.steps,
                **{k: m[k] for k in REWARD_MODEL_KEYS + ("budget",) if k in m},  # one reward model per run
                **{k: v for k, v in m.items() if k.startswith("probe_") and not isinstance(v, dict)}}
        if "per_alpha" in m:
            for a, pm in m["per_alpha"].items():
                rows.append({**base, "alpha": float(a), **_scalars(pm), "group": group})
        else:
            rows.append({**base, "alpha": m["alpha"], **_scalars(m), "group": group})
    return rows


REWARD_MODEL_KEYS = ("rpsi_pair_agreement", "rpsi_return_corr")  # runner.evaluate_group, methods with r_psi


def _scalars(m: dict) -> dict:
    keys = ("coverage", "coverage_norm", "alignment", "alignment_norm", "hazard_rate", "skills_in_hazard")
    extra = ("agent_coverage",)  # Push-Room: `coverage` is the box's, this the agent's
    return {**{k: m[k] for k in keys}, **{k: m[k] for k in extra if k in m}}


def write_csv(path: str, rows: list[dict]) -> None:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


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


def skills_panels(path: str, rows: list[dict], title_key: str) -> None:
    """One skills panel per row (its first-seed rollouts, filtered by alpha where given). Groups read
    with --stored-evals have no rollouts here (they stayed on the GPU machine); their runs' own
    plots/skills.png are tiled instead, one per run."""
    import envs_mjx

    if not all(os.path.isfile(os.path.join(r["group"], r["run"], "eval", "rollouts.npz")) for r in rows):
        # one image per run; an alpha-input run's image already has a panel per alpha
        runs = list(dict.fromkeys(
            (os.path.join(r["group"], r["run"], "plots", "skills.png"),
             f"{r['method']} {r['env']}, seed {r['seed']}" if get_method(r["method"]).alpha_input
             else f"{r[title_key]}, seed {r['seed']}")  # the image has its own title; say which seed it is
            for r in rows))
        missing = [png for png, _ in runs if not os.path.isfile(png)]
        if missing:
            raise ConfigError(f"{missing[0]}: neither rollouts nor a skills plot to draw {path} from")
        plots.image_grid(path, [png for png, _ in runs], [t for _, t in runs])
        return
    panels = []
    room = None
    for r in rows:
        roll = evaluate.load_rollouts(os.path.join(r["group"], r["run"], "eval", "rollouts.npz"))
        sel = np.isclose(roll["alpha"], r["alpha"]) if "alpha" in roll and np.ptp(roll["alpha"]) > 0 else slice(None)
        panels.append((f"{r[title_key]}", roll["agent_xy"][sel], roll["z"][sel]))
        room = envs_mjx.make(r["env"]).room
    plots.skills_figure(path, panels, room)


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


def prepare_results(p: argparse.ArgumentParser, a: argparse.Namespace, prog: str, argv: list[str],
                    suffix: str = "") -> tuple[int, str]:
    """Shared by the experiment entry points: check --steps, resolve seeds and the results folder
    (results/<name>/<scale>[_<k>k]), and record the exact command there. Returns (seeds, results)."""
    if a.steps is not None and (a.steps <= 0 or a.scale == "smoke"):
        p.error("--steps must be positive and applies to the quick, fast and paper scales")
    seeds = a.seeds or {"smoke": 1, "quick": 2, "fast": 5, "paper": 5}[a.scale]
    tag = (a.scale if a.steps is None else f"{a.scale}_{a.steps // 1000}k") + suffix
    results = a.results or os.path.join("results", a.name, tag)
    os.makedirs(results, exist_ok=True)
    with open(os.path.join(results, "command.txt"), "w") as f:
        f.write(f"python -m {prog} " + shlex.join(argv) + "\n")
    return seeds, results


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["nav2d_downstream"]:  # the downstream table has its own entry (experiments/downstream.py)
        from experiments import downstream

        return downstream.main(argv, prog="experiments.nav2d")
    if argv[:1] == ["nav2d_collapse"]:  # the causes of HaSD's skill collapse, one at a time
        from experiments import nav2d_collapse

        return nav2d_collapse.main(argv, prog="experiments.nav2d")
    if argv[:1] == ["nav2d_random_start_reward"]:  # the downstream's reward-model diagnosis
        from experiments import random_start_reward

        return random_start_reward.main(argv, prog="experiments.nav2d")
    from experiments import rooms

    if argv[:1] and argv[0] in rooms.EXPERIMENTS:  # the MJX rooms' experiments (experiments/rooms.py)
        return rooms.main(argv)
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", choices=EXPERIMENTS + ("nav2d_downstream", "nav2d_random_start_reward", "nav2d_collapse"))
    p.add_argument("--scale", default="quick", choices=("smoke", "quick", "fast", "paper"),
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
    seeds, results = prepare_results(p, a, "experiments.nav2d", argv,
                                     suffix="_b" + "-".join(map(str, budgets)) if budgets else "")
    try:
        experiment(a.name, a.scale, seeds, results, a.runs, steps=a.steps, budgets=budgets, methods=methods,
                   stored_evals=a.stored_evals)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
