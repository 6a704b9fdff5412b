"""What the experiments share: their command line's common flags, configs at a scale, training or
reusing a group and its rows, stored evaluations, the skills figure, CSV files and the results folder
with its command.txt.

Experiments of one scale share their run groups under <runs>/experiments/<scale>/: a group already
trained with the same config is re-evaluated, not retrained (nav2d_pareto after nav2d_skill_sets
trains only alpha-HaSD), and a group cut mid-run with the same config is resumed.
"""
from __future__ import annotations

import argparse
import csv
import os
import shlex
import sys
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from hasd_jax import evaluate, plots, runner
from hasd_jax.config import ConfigError, TrainConfig, make_config, variant_label
from hasd_jax.labeling.learned import teacher_for
from hasd_jax.methods import get_method
from hasd_jax.rundir import RunDir

PRESET_SCALES = ("smoke", "quick", "fast", "paper")  # the smoke scale and the three presets
PRESET_SEEDS = {"smoke": 1, "quick": 2, "fast": 5, "paper": 5}  # --seeds' default at each of them
SEEDS_HELP = "default: 1 (smoke), 2 (quick), 5 (fast, paper)"
# The smoke scale (minutes, for the tests): the quick preset shrunk to these (Nav2D's values).
NAV2D_SMOKE = {"sac.hidden": (32, 32), "skill.phi_hidden": (32, 32), "feedback.hidden": (32, 32),
               "sac.batch_size": 64, "sac.learning_starts": 1000, "feedback.start": 1500, "feedback.frequency": 600,
               "feedback.sessions": 4, "feedback.queries": 16, "feedback.max_epochs": 10, "chunk": 6000,
               "buffer_size": 100_000, "eval_skills": 100}
SMOKE_STEPS = 4800
# CDP asks all its labels before its switch (smoke: 600..1800, switch at 2400 of 4800 steps).
CDP_SMOKE = {"feedback.start": 600, "feedback.frequency": 400, "cdp.switch": 2400, "cdp.fit_samples": 4000}
REWARD_MODEL_KEYS = ("rpsi_pair_agreement", "rpsi_return_corr")  # evaluate.evaluate_group, methods with r_psi


def scale_config(scale: str, env: str, method: str, seeds: int, steps: int | None = None,
                 smoke: dict[str, Any] | None = None, **overrides: Any) -> TrainConfig:
    """An experiment's config at a scale: `smoke` is the quick preset shrunk to `smoke` (default: the
    Nav2D smoke values), the other scales are their presets, with `steps` in place of the preset's."""
    if scale == "smoke":
        if steps is not None:
            raise ValueError("--steps applies to the quick, fast and paper scales (smoke has its own)")
        if smoke is None:
            smoke = {"steps": SMOKE_STEPS, "num_envs": 8, **NAV2D_SMOKE,
                     **(CDP_SMOKE if get_method(method).goals else {})}
        return make_config(env, method, "quick", seeds=seeds, **{**smoke, **overrides})
    return make_config(env, method, scale, seeds=seeds, **({"steps": steps} if steps else {}), **overrides)


def trained(rd: RunDir, cfg: TrainConfig) -> bool:
    """A group an earlier experiment trained to the end with this exact config."""
    return rd.is_done() and rd.holds(cfg)


def resumable(rd: RunDir, cfg: TrainConfig) -> bool:
    """A group cut before its end (a job's time limit) with this exact config and a checkpoint:
    the next run of the same experiment continues it instead of starting over."""
    return rd.has_checkpoints() and rd.holds(cfg)


def train_eval(out: str, tag: str, cfg: TrainConfig, alphas: tuple[float, ...] | None = None) -> list[dict]:
    """Train one vmapped group (or reuse it: experiments share their runs, so e.g. nav2d_pareto
    after nav2d_skill_sets trains only alpha-HaSD) and evaluate it; one row per (run, alpha).
    A group cut mid-run with the same config is resumed from its last checkpoint."""
    rd = RunDir.for_group(out, cfg, tag)
    teacher = teacher_for(cfg.feedback.teacher)
    if trained(rd, cfg):
        print(f"reusing {rd}", flush=True)
        res = runner.evaluate_checkpoint(rd, alphas=alphas, teacher=teacher)
    else:
        resume = resumable(rd, cfg)
        if resume:
            print(f"resuming {rd}", flush=True)
        else:
            rd = runner.create_group(cfg, out, tag, overwrite=True)
        trainer, states = runner.train_group(rd, cfg, resume=resume, progress=False, teacher=teacher)
        res = evaluate.evaluate_group(rd, trainer, states, alphas=alphas)
        rd.mark_done(cfg.steps)
    return group_rows(res, tag, cfg, rd)


def stored_eval(out: str, tag: str, cfg: TrainConfig, alphas: tuple[float, ...] | None = None) -> list[dict]:
    """`train_eval`'s rows from a group trained and evaluated earlier, read from its runs' stored
    evaluations instead of re-evaluated: for groups trained on another machine (a GPU) whose checkpoints
    stay there. Never trains; a group that is missing, unfinished, made with another config or evaluated
    without one of `alphas` is a ConfigError naming it."""
    rd = RunDir.for_group(out, cfg, tag)
    if not trained(rd, cfg):
        raise ConfigError(f"{rd}: no finished group with this config to read (--stored-evals never trains)")
    _, runs = rd.load()
    wanted = evaluate.eval_alphas(cfg, alphas)  # what evaluate_group would have evaluated
    res = {}
    for r in runs:
        run = rd.run(r["name"])
        m = run.read_eval()
        if wanted is not None:
            per = m.get("per_alpha", {})
            missing = [a for a in wanted if f"{a:g}" not in per]
            if missing:
                raise ConfigError(f"{run.eval_metrics()}: evaluated without alpha {missing[0]:g}")
            m = {**m, "per_alpha": {f"{a:g}": per[f"{a:g}"] for a in wanted}}
        res[r["name"]] = m
    print(f"using the stored evaluation of {rd}", flush=True)
    return group_rows(res, tag, cfg, rd)


def group_rows(res: dict[str, dict], tag: str, cfg: TrainConfig, rd: RunDir) -> list[dict]:
    """One CSV row per (run, evaluated alpha) of `evaluate.evaluate_group`'s result (with the run's
    `budget` in a group with a budget axis)."""
    rows = []
    group = str(rd)
    for name, m in res.items():
        base = {"tag": tag, "run": name, "method": cfg.method, "env": cfg.env, "seed": m["seed"], "steps": cfg.steps,
                **({"variant": variant_label(tuple(tuple(kv) for kv in m["settings"]))[1:]} if m.get("settings") else {}),
                **{k: m[k] for k in REWARD_MODEL_KEYS + ("budget",) if k in m},  # one reward model per run
                **{k: v for k, v in m.items() if k.startswith("probe_") and not isinstance(v, dict)}}
        if "per_alpha" in m:
            for a, pm in m["per_alpha"].items():
                rows.append({**base, "alpha": float(a), **_scalars(pm), "group": group})
        else:
            rows.append({**base, "alpha": m["alpha"], **_scalars(m), "group": group})
    return rows


def _scalars(m: dict) -> dict:
    keys = ("coverage", "coverage_norm", "alignment", "alignment_norm", "hazard_rate", "skills_in_hazard")
    extra = ("agent_coverage",)  # Push-Room: `coverage` is the box's, this the agent's
    return {**{k: m[k] for k in keys}, **{k: m[k] for k in extra if k in m}}


def mean_range_cells(row: dict, cols: list[tuple[str, str, str]]) -> list[str]:
    """A summary row's table cells, one per (key, header, format) column: the mean over seeds with its
    range in brackets (the mean alone for one seed or no spread; '' where the row lacks the key)."""
    cells = []
    for key, _, fmt in cols:
        if key not in row:
            cells.append("")
            continue
        mean, lo, hi = fmt.format(row[key]), fmt.format(row[f"{key}_min"]), fmt.format(row[f"{key}_max"])
        cells.append(mean if row["seeds"] == 1 or lo == hi else f"{mean} ({lo}–{hi})")
    return cells


def summary_markdown(summary: list[dict], lead: list[tuple[str, Callable[[dict], str]]],
                     cols: list[tuple[str, str, str]]) -> str:
    """A summary as a markdown table: the `lead` columns (header, cell of a row), then `cols` as
    `mean_range_cells` gives them."""
    lines = ["| " + " | ".join([h for h, _ in lead] + [c[1] for c in cols]) + " |",
             "|" + "---|" * (len(lead) + len(cols))]
    lines += ["| " + " | ".join([cell(r) for _, cell in lead] + mean_range_cells(r, cols)) + " |" for r in summary]
    return "\n".join(lines) + "\n"


def write_csv(path: str, rows: list[dict]) -> None:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def skills_panels(path: str, rows: list[dict], title_key: str) -> None:
    """One skills panel per row (its first-seed rollouts, filtered by alpha where given). Groups read
    with --stored-evals have no rollouts here (they stay on the machine that trained them); their runs' own
    skills plots are tiled instead, one per run."""
    import envs_mjx

    runs = [RunDir(r["group"]).run(r["run"]) for r in rows]
    if not all(run.has_rollouts() for run in runs):
        # one image per run; an alpha-input run's image already has a panel per alpha
        images = list(dict.fromkeys(
            (run.plot("skills"),
             f"{r['method']} {r['env']}, seed {r['seed']}" if get_method(r["method"]).alpha_input
             else f"{r[title_key]}, seed {r['seed']}")  # the image has its own title; say which seed it is
            for run, r in zip(runs, rows)))
        missing = [png for png, _ in images if not os.path.isfile(png)]
        if missing:
            raise ConfigError(f"{missing[0]}: neither rollouts nor a skills plot to draw {path} from")
        plots.image_grid(path, [png for png, _ in images], [t for _, t in images])
        return
    panels = []
    room = None
    for run, r in zip(runs, rows):
        roll = evaluate.load_rollouts(run.rollouts())
        sel = np.isclose(roll["alpha"], r["alpha"]) if "alpha" in roll and np.ptp(roll["alpha"]) > 0 else slice(None)
        panels.append((f"{r[title_key]}", roll["agent_xy"][sel], roll["z"][sel]))
        room = envs_mjx.make(r["env"]).room
    plots.skills_figure(path, panels, room)


# ------------------------------------------------------------------------------------------- command lines

def own_argv(name: str, argv: Sequence[str] | None) -> list[str]:
    """An experiment's command line starting with its name, as the registry passes it and command.txt
    records it; `python -m experiments.<module>` (sys.argv) may leave the name out."""
    argv = list(sys.argv[1:] if argv is None else argv)
    return argv if argv[:1] == [name] else [name, *argv]


def parser(name: str, description: str | None, prog: str = "experiments", scales: Sequence[str] = (), *,
           scale_help: str | None = None, seeds_help: str | None = SEEDS_HELP, steps_help: str | None = None,
           results_help: str | None = None) -> argparse.ArgumentParser:
    """`python -m <prog> NAME [flags]`, to parse the flags after the name. With `scales`, the flags every
    training experiment has (--scale, --seeds, --results, --runs, --steps), so each adds only its own."""
    p = argparse.ArgumentParser(prog=f"python -m {prog} {name}", description=description,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.set_defaults(name=name)
    if scales:
        p.add_argument("--scale", default="quick", choices=scales, help=scale_help)
        p.add_argument("--seeds", type=int, default=None, help=seeds_help)
        p.add_argument("--results", default=None, help=results_help)
        p.add_argument("--runs", default="runs")
        p.add_argument("--steps", type=int, default=None, help=steps_help)
    return p


def add_stored_evals(p: argparse.ArgumentParser, help_text: str) -> None:
    """--stored-evals: the experiment reads its groups' stored evaluations (`stored_eval`), never trains."""
    p.add_argument("--stored-evals", action="store_true", help=help_text)


def module_command(argv: Sequence[str] | None, prog: str, commands: Sequence[Callable[..., int]]) -> int:
    """`python -m experiments.<module> NAME [flags]` for a module of several experiments: the command
    (a function named as its experiment) that NAME names, given the whole command line."""
    argv = list(sys.argv[1:] if argv is None else argv)
    by_name = {f.__name__: f for f in commands}
    p = argparse.ArgumentParser(prog=f"python -m {prog}", description="NAME --help gives its flags")
    p.add_argument("name", choices=by_name, metavar="NAME", help=", ".join(by_name))
    return by_name[p.parse_args(argv[:1]).name](argv, prog)


def prepare_results(p: argparse.ArgumentParser, a: argparse.Namespace, prog: str, argv: list[str],
                    suffix: str = "", default_seeds: Mapping[str, int] = PRESET_SEEDS) -> tuple[int, str]:
    """After `parser`'s flags are parsed: check --steps, resolve the seeds (`default_seeds` per scale)
    and the results folder (results/<name>/<scale>[_<k>k]<suffix>), and record the exact command
    there. Returns (seeds, results)."""
    if a.steps is not None and (a.steps <= 0 or a.scale == "smoke"):
        p.error("--steps must be positive and applies to the quick, fast and paper scales")
    seeds = a.seeds or default_seeds[a.scale]
    tag = (a.scale if a.steps is None else f"{a.scale}_{a.steps // 1000}k") + suffix
    return seeds, results_folder(a.results or os.path.join("results", a.name, tag), prog, argv)


def results_folder(results: str, prog: str, argv: list[str]) -> str:
    """Make the results folder and write the command that fills it into its command.txt."""
    os.makedirs(results, exist_ok=True)
    record_command(results, prog, argv)
    return results


def record_command(results: str, prog: str, argv: list[str]) -> None:
    """results/.../command.txt: the exact command that wrote the folder."""
    with open(os.path.join(results, "command.txt"), "w") as f:
        f.write(f"python -m {prog} " + shlex.join(argv) + "\n")


def error(e: Exception) -> int:
    """How an experiment ends on bad input or a missing group: one line on stderr, exit code 2."""
    print(f"error: {e}", file=sys.stderr)
    return 2
