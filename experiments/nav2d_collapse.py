"""Why HaSD's Nav2D skills collapse, one cause at a time: `python -m experiments nav2d_collapse`.

Each variant changes one thing of a `baseline` that collapses (PEBBLE's query pool read as 100 Nav2D
episodes, the temperature stepped at the actor's lr), and is one HaSD group with alpha 0 and the paper's
0.2 over the same seeds, so every row has its own alpha = 0 control (LSD's reach under the same
settings, its reward model trained but unused).
Variants that differ only in per-run numbers (the query window, k, the teacher's settings, ...) train as
one compiled group, their differences as the group's `variants`; a variant that changes a code path
(the temperature schedule, r_psi's input, the query selection) is a group of its own. Every run is
evaluated with the collapse probe (`hasd_jax.probe`). Writes results/nav2d_collapse/<tag>/:
metrics.csv (one row per run), ablation.csv and ablation.md (per variant and alpha: the mean over seeds
and its range), figure.png (the alpha = 0.2 skills of the first seed per variant), probes.png (their
probes) and command.txt.

Variants (`--variants`, comma-separated; default all): see VARIANTS, or `key=value` for a number of
PARAMETERS (e.g. `dsd_scale=3`); `a+b` combines two. Scales: `smoke` (CI), `quick` (the
CPU preset), `testbed` (the quick preset with the paper's updates per env step, where the collapse shows
on a CPU) and `paper` (a GPU).
"""
from __future__ import annotations

import os
import sys
from dataclasses import replace
from typing import Any, Callable

import numpy as np

from experiments import common
from hasd_jax import plots
from hasd_jax.config import ConfigError, TrainConfig, per_run_keys, setting, validate, variant_label, with_settings
from hasd_jax.overrides import parse_numbers, parse_overrides
from hasd_jax.rundir import RunDir

NAME = "nav2d_collapse"
TESTBED_SCALES = ("smoke", "quick", "testbed", "paper")  # the testbed in the fast preset's place
TESTBED_SEEDS = {"smoke": 1, "quick": 2, "testbed": 2, "paper": 2}  # --seeds' default at each
TESTBED_SEEDS_HELP = "default: 1 (smoke), 2 (quick, testbed, paper)"

Overrides = Callable[[TrainConfig], dict[str, Any]]


def _temperature(cfg: TrainConfig) -> dict[str, Any]:
    """cleanRL's schedule (sac_continuous_action.py): the temperature's Adam at the critic's lr
    (`q_lr`), and with the delayed update compensated, one temperature and one actor step per critic step."""
    return {"sac.temperature_lr": cfg.sac.critic_lr, "sac.compensate_delay": True}


def baseline(scale: str) -> dict[str, Any]:
    """The collapsing reading of the paper that every named variant changes one thing of: the literal
    reward (`scale.mode=raw`), PEBBLE's query pool as 100 Nav2D episodes (7,500 transitions), and the
    entropy temperature stepped once per actor step at the actor's lr (at the testbed, the lr that moves
    it as far per env step as that does at the paper preset's 2 actor steps per env step: 0.5 actor steps
    per env step there, so 4e-4)."""
    return {**RAW, "feedback.query_window": 7_500, "sac.compensate_delay": False,
            "sac.temperature_lr": 4e-4 if scale == "testbed" else None}


# every group of this ablation reads the paper's equation literally (HaSD's default scale is another reading)
RAW = {"scale.mode": "raw"}


# name -> (what it changes of the baseline, its overrides given the variant's base config)
VARIANTS: dict[str, tuple[str, Overrides]] = {
    "baseline": ("the baseline itself", lambda cfg: {}),
    "preset": ("the preset's query window and temperature, not the baseline's (the two below)",
               lambda cfg: {}),
    "window_100k": ("queries from the newest 100K transitions (BPref's 100 episodes x 1000 steps)",
                    lambda cfg: {"feedback.query_window": 100_000}),
    "window_all": ("queries from the whole buffer", lambda cfg: {"feedback.query_window": 0}),
    "temperature": ("cleanRL's temperature schedule: critic lr, a step per critic step", _temperature),
    "dsd_scale_5": ("r = alpha r_psi + 5 r_DSD (alpha / 5 in the paper's equation)",
                    lambda cfg: {"skill.dsd_scale": 5.0}),
    "dsd_scale_10": ("r = alpha r_psi + 10 r_DSD (alpha / 10 in the paper's equation; CSD's --sac_scale_reward 10)",
                     lambda cfg: {"skill.dsd_scale": 10.0}),
    "next_state": ("r_psi(s') in place of r_psi(s, a)", lambda cfg: {"feedback.reward_input": "next_state"}),
    "pessimism": ("the policy's r_psi = ensemble mean - 1 std", lambda cfg: {"feedback.pessimism": 1.0}),
    "disagreement": ("queries picked by ensemble disagreement (BPref)",
                     lambda cfg: {"feedback.selection": "disagreement"}),
    "equal_labels": ("the teacher labels pairs within 1.0 of each other 'equal' (BPref's eps_equal)",
                     lambda cfg: {"feedback.equal_threshold": 1.0}),
    "rational_teacher": ("BPref's rational teacher, beta = 1: P[sigma2] = sigmoid(R2 - R1)",
                         lambda cfg: {"feedback.teacher_beta": 1.0}),
}

# `key=value` variants set one number: e.g. dsd_scale=3, teacher_beta=2
PARAMETERS = {"dsd_scale": "skill.dsd_scale", "teacher_beta": "feedback.teacher_beta",
              "query_window": "feedback.query_window", "equal_threshold": "feedback.equal_threshold",
              "pessimism": "feedback.pessimism"}


def _parameter(part: str) -> dict[str, Any]:
    """The override of a `key=value` variant (KeyError: an unknown key; ValueError: not a number)."""
    key, value = part.split("=", 1)
    number = float(value)
    return {PARAMETERS[key]: int(number) if key == "query_window" else number}


def _changes(part: str, cfg: TrainConfig) -> dict[str, Any]:
    """The overrides of one named or `key=value` variant."""
    return _parameter(part) if "=" in part else VARIANTS[part][1](cfg)


def _known(part: str) -> bool:
    if "=" not in part:
        return part in VARIANTS
    try:
        _parameter(part)
    except (KeyError, ValueError):
        return False
    return True


# The quick preset with the paper's updates per env step and its initial entropy temperature: 4 envs with
# UTD 4 (one critic step per env step, against the quick preset's 0.25) and the temperature from 1 (log 0;
# the quick preset starts it at 0.01, so its skills form before the first feedback session whatever the
# temperature's schedule). The baseline's temperature schedule at this scale is in `baseline`.
TESTBED = {"num_envs": 4, "sac.utd": 4, "sac.init_log_temperature": 0.0}

# columns of ablation.csv: mean and range over seeds
SUMMARY_KEYS = ("coverage", "hazard_rate", "skills_in_hazard", "alignment_norm", "rpsi_pair_agreement",
                "probe_headings", "probe_hazard_share", "probe_rpsi_safe_range", "probe_rpsi_hazard_gap",
                "probe_dsd_range")


def variant_config(scale: str, seeds: int, steps: int | None, alphas: tuple[float, ...], variant: str,
                   extra: dict[str, Any] | None = None) -> TrainConfig:
    """The HaSD group of one variant (`a+b`: both) at a scale (`extra`: overrides for every variant). Every
    variant changes the baseline, but one that starts with `preset`, which changes the preset itself."""
    preset = "quick" if scale == "testbed" else scale
    start = RAW if variant.split("+")[0] == "preset" else baseline(scale)
    base = {**(TESTBED if scale == "testbed" else {}), **start, **(extra or {})}
    cfg = common.scale_config(preset, "nav2d", "hasd", seeds, steps, alphas=alphas, **base)
    changes = {k: v for part in variant.split("+") for k, v in _changes(part, cfg).items()}
    return common.scale_config(preset, "nav2d", "hasd", seeds, steps, alphas=alphas, **{**base, **changes})


def _numbers(cfg: TrainConfig) -> dict[str, Any]:
    """The per-run settings of `cfg` that hold a number (those a group's variants may vary)."""
    values = {k: setting(cfg, k) for k in per_run_keys(cfg)}
    return {k: v for k, v in values.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}


def variant_groups(configs: dict[str, TrainConfig]) -> list[tuple[str, TrainConfig, dict[str, list[str]]]]:
    """The compiled groups of the variants `configs` ({name: its group's config}): those equal but for
    per-run numbers share one, with their differences as `variants`. Each is (tag, config, {a run's
    variant label ('' without variants): the variant names it stands for})."""
    buckets: dict[str, list[str]] = {}
    for name, cfg in configs.items():
        buckets.setdefault(repr(with_settings(cfg, {k: None for k in _numbers(cfg)})), []).append(name)
    groups = []
    for names in buckets.values():
        base = configs[names[0]]
        values = {n: _numbers(configs[n]) for n in names}
        differ = [k for k in values[names[0]] if len({values[n][k] for n in names}) > 1]
        if not differ:
            groups.append((f"collapse_{names[0]}", base, {"": names}))
            continue
        of_name = {n: tuple((k, values[n][k]) for k in differ) for n in names}
        cfg = replace(base, variants=tuple(dict.fromkeys(of_name.values())))
        validate(cfg)
        labels: dict[str, list[str]] = {}
        for n in names:
            labels.setdefault(variant_label(of_name[n])[1:], []).append(n)
        groups.append((f"collapse_{names[0]}_and_{len(names) - 1}_more", cfg, labels))
    return groups


def summarise(rows: list[dict]) -> list[dict]:
    """Per (variant, alpha): the mean of SUMMARY_KEYS over seeds, and their min and max."""
    out = []
    for variant, alpha in dict.fromkeys((r["variant"], r["alpha"]) for r in rows):
        mine = [r for r in rows if (r["variant"], r["alpha"]) == (variant, alpha)]
        row: dict[str, Any] = {"variant": variant, "alpha": alpha, "seeds": len(mine)}
        for k in SUMMARY_KEYS:
            v = np.asarray([float(r[k]) for r in mine if r.get(k) not in (None, "")], np.float64)
            if len(v):
                row.update({k: float(v.mean()), f"{k}_min": float(v.min()), f"{k}_max": float(v.max())})
        out.append(row)
    return out


def markdown_table(summary: list[dict]) -> str:
    """ablation.md: one line per variant and alpha, means over seeds with their range."""
    cols = [("coverage", "coverage (bins)", "{:.0f}"), ("hazard_rate", "hazard rate", "{:.3f}"),
            ("alignment_norm", "alignment", "{:.3f}"), ("probe_headings", "probe headings", "{:.0f}"),
            ("probe_hazard_share", "through hazards", "{:.0%}"),
            ("probe_rpsi_safe_range", "R_psi safe range", "{:.2f}"), ("probe_rpsi_hazard_gap", "R_psi hazard gap", "{:.2f}"),
            ("rpsi_pair_agreement", "pair agreement", "{:.2f}")]
    return common.summary_markdown(summary, [("variant", lambda r: r["variant"]), ("alpha", lambda r: f"{r['alpha']:g}")],
                                   cols)


def experiment(scale: str, seeds: int, results: str, runs: str, steps: int | None = None,
               variants: tuple[str, ...] = tuple(VARIANTS), alphas: tuple[float, ...] = (0.0, 0.2),
               extra: dict[str, Any] | None = None, stored_evals: bool = False) -> list[dict]:
    out = os.path.join(runs, "experiments", scale)
    configs = {v: variant_config(scale, seeds, steps, alphas, v, extra) for v in variants}
    by_variant: dict[str, list[dict]] = {v: [] for v in variants}
    for tag, cfg, labels in variant_groups(configs):
        for r in (common.stored_eval if stored_evals else common.train_eval)(out, tag, cfg):
            for v in labels[r.get("variant", "")]:
                by_variant[v].append(dict(r, variant=v))
    rows = [r for v in variants for r in by_variant[v]]
    common.write_csv(os.path.join(results, "metrics.csv"), rows)
    summary = summarise(rows)
    common.write_csv(os.path.join(results, "ablation.csv"), summary)
    with open(os.path.join(results, "ablation.md"), "w") as f:
        f.write(markdown_table(summary))
    shown = max(alphas)
    first = [next(r for r in rows if r["variant"] == v and r["alpha"] == shown) for v in variants]
    for r in first:
        r["panel"] = f"{r['variant']} alpha={shown:g}"
    common.skills_panels(os.path.join(results, "figure.png"), first, "panel")
    probes = [RunDir(r["group"]).run(r["run"]).plot("probe") for r in first]
    if all(os.path.isfile(p) for p in probes):
        plots.image_grid(os.path.join(results, "probes.png"), probes, [r["variant"] for r in first])
    return rows


def main(argv: list[str] | None = None, prog: str = "experiments") -> int:
    """`nav2d_collapse`'s command line (the module docstring)."""
    argv = common.own_argv(NAME, argv)
    p = common.parser(NAME, __doc__, prog, TESTBED_SCALES, seeds_help=TESTBED_SEEDS_HELP)
    p.add_argument("--variants", default=",".join(VARIANTS),
                   help=f"comma-separated, of {','.join(VARIANTS)} or key=value of {','.join(PARAMETERS)}; a+b combines")
    p.add_argument("--alphas", default="0,0.2")
    p.add_argument("--set", nargs="*", default=[], help="overrides for every variant: feedback.query_window=0 ...")
    common.add_stored_evals(p, "read stored evaluations, never train")
    a = p.parse_args(argv[1:])
    variants = tuple(v.strip() for v in a.variants.split(",") if v.strip())
    if not variants or not all(_known(part) for v in variants for part in v.split("+")):
        p.error(f"--variants must name some of {','.join(VARIANTS)}, got {a.variants!r}")
    try:
        alphas = parse_numbers(a.alphas, "--alphas")
        extra = parse_overrides(tuple(a.set), "hasd", "nav2d")  # every variant's group
    except ConfigError as e:
        p.error(str(e))
    seeds, results = common.prepare_results(p, a, prog, argv, default_seeds=TESTBED_SEEDS)
    try:
        experiment(a.scale, seeds, results, a.runs, a.steps, variants, alphas, extra, a.stored_evals)
    except ConfigError as e:
        return common.error(e)
    print(f"wrote {results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
