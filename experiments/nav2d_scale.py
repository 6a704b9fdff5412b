"""What alpha means under each reading of HaSD's reward scale: `python -m experiments nav2d_scale`.

For each `scale.mode` (hasd_jax/reward_scale.py) one HaSD group over the alphas, alpha-HaSD's front
(one group evaluated at the same alphas) and, for the downstream task, HaSD's skills trained from
random starts (`nav2d_random_start`) at the direction alphas, whose `min_direction_share` is the
smallest share of the meta-controller's skill box that moves the agent into one of 8 directions
(`hasd_jax.downstream.direction_shares`); LSD's groups (fixed and random start) are the reference.
Every fixed-start run is scored by the collapse probe (`hasd_jax.probe`) under its own mode.

Writes results/nav2d_scale/<tag>/: metrics.csv (one row per run and alpha), table.csv and table.md
(per mode, method and alpha: the mean over seeds with its range, and coverage and hazard rate as
ratios to LSD's), checks.csv (the fidelity checks per mode, with their numbers), figure.png (the
skills at alpha 0.2 per mode, first seed), front.png (coverage against hazard rate per mode) and
command.txt. Scales: smoke (CI), quick (the CPU preset), testbed (the quick preset at the paper's
updates per env step, `nav2d_collapse`'s testbed) and paper (a GPU).
"""
from __future__ import annotations

import argparse
import os
import re
import sys
from typing import Any

import jax
import numpy as np

from experiments import common
from experiments.nav2d_collapse import TESTBED, TESTBED_SCALES, TESTBED_SEEDS, TESTBED_SEEDS_HELP
from hasd_jax import downstream as ds
from hasd_jax import plots, reward_scale, runner
from hasd_jax.config import ConfigError, TrainConfig, sweep_variants
from hasd_jax.overrides import parse_numbers, parse_overrides, parse_sweep_grid
from hasd_jax.rundir import RunDir, write_json

NAME = "nav2d_scale"
ALPHAS = (0.0, 0.1, 0.2, 0.5, 1.0)
DIRECTION_ALPHAS = (0.0, 0.2)
THRESHOLDS = (0.5, 0.6, 0.7)  # tau of the threshold mode: one group, the taus as per-run variants
# the kinds of group a process trains: LSD's fixed and random-start references, and per mode HaSD's
# alphas, alpha-HaSD's front and HaSD's random-start skills ('threshold:ahasd' for one mode's only);
# several processes can share one GPU, each training some, and a last --stored-evals run with all of
# them writes the whole table
GROUPS = ("lsd", "lsd_rs", "hasd", "ahasd", "hasd_rs")
MODE_GROUPS = GROUPS[2:]
PAPER_ALPHA = 0.2
RANDOM_START_ENV = "nav2d_random_start"
# the fidelity checks' bars: HaSD at alpha 0.2 against LSD, its probe, alpha-HaSD's monotone front
COVERAGE_RATIO, HAZARD_RATIO = 0.9, 0.6
PROBE_HEADINGS, PROBE_HAZARD_SHARE = 60, 0.10
FRONT_RANK, FRONT_ALPHA0_COVERAGE = 0.9, 0.95
SUMMARY_KEYS = ("coverage", "hazard_rate", "alignment_norm", "probe_headings", "probe_hazard_share",
                "rpsi_pair_agreement", "min_direction_share", "coverage_vs_lsd", "hazard_vs_lsd")


def mode_config(scale: str, env: str, method: str, seeds: int, steps: int | None, mode: str | None,
                extra: dict[str, Any] | None = None, **kw: Any) -> TrainConfig:
    """A group of this experiment at a scale; `mode` None keeps the method's own (LSD's raw)."""
    preset = "quick" if scale == "testbed" else scale
    over = {**(TESTBED if scale == "testbed" else {}), **(extra or {}), **kw}
    if mode is not None:
        over["scale.mode"] = mode
    return common.scale_config(preset, env, method, seeds, steps, **over)


def direction_spread(group: RunDir | str) -> dict[str, float]:
    """{run name: min_direction_share} of a random-start group's skills at each run's own alpha, with
    the downstream task's skill box and starts (`nav2d_downstream`'s key)."""
    cfg, table, trainer, _, states = runner.load_trained(group, purpose=" to take skills from")
    dcfg = ds.make_downstream_config("quick")
    key = jax.random.PRNGKey(10_000 + dcfg.seed)
    out = {}
    for i, r in enumerate(table):
        actor = jax.tree.map(lambda x: x[i], states.sac.actor)
        sk = ds.SkillSet(name=cfg.method, env=cfg.env, actor=trainer.sac_m.actor,
                         params=jax.tree.map(lambda x: x[None], actor), z_dim=cfg.skill.z_dim,
                         alpha_input=bool(trainer.method.alpha_input), alpha=float(r["alpha"]))
        genv = ds.make_goal_env(sk, dcfg)
        shares = np.asarray(ds.direction_shares(genv, {"actor": actor, "alpha": np.float32(r["alpha"])}, key))
        out[r["name"]] = float(shares.min())
    return out


def _label(mode: str, row: dict) -> str:
    """A row's mode as the table names it: the mode, and the settings its group sweeps (the threshold
    mode's tau as `tau=`): 'threshold tau=0.5', 'raw skill.dsd_scale=5'."""
    variant = row.get("variant", "")
    if not variant:
        return mode
    parts = [p.replace("scale.threshold=", "tau=") for p in re.split(r"_(?=[A-Za-z]\w*\.\w+=)", variant) if p]
    return " ".join([mode, *parts])


def _rows(get, out: str, tag: str, cfg: TrainConfig, mode: str, alphas=None) -> list[dict]:
    return [dict(r, mode=_label(mode, r)) for r in get(out, tag, cfg, alphas)]


def _mode_sweep(mode: str, sweep: tuple[str, ...]) -> tuple[str, ...]:
    """`--sweep`'s items for one mode: those without a prefix and those with its own ('raw:...')."""
    return tuple(item.partition(":")[2] if ":" in item else item for item in sweep
                 if ":" not in item or item.partition(":")[0] == mode)


def _mode_variants(mode: str, thresholds: tuple[float, ...], items: tuple[str, ...], cfg: TrainConfig
                   ) -> dict[str, Any]:
    """The per-run variants of a mode's groups: the threshold mode's taus and its `--sweep` items."""
    taus = {"scale.threshold": thresholds} if mode == "threshold" and thresholds else {}
    grid = parse_sweep_grid(items, cfg, taus)
    return {"variants": sweep_variants(grid, cfg)} if grid else {}


def _spread_rows(get, out: str, tag: str, cfg: TrainConfig, stored: bool, mode: str) -> dict[tuple, float]:
    """{(mode label, seed, alpha): min_direction_share} of a random-start group. Trained here, the
    shares are computed from its checkpoint and written into each run's eval/metrics.json, where
    --stored-evals reads them."""
    rows = get(out, tag, cfg)
    runs = {r["run"]: RunDir(r["group"]).run(r["run"]) for r in rows}
    if not stored:
        for name, share in direction_spread(rows[0]["group"]).items():
            write_json(runs[name].eval_metrics(), {**runs[name].read_eval(), "min_direction_share": share})
    return {(_label(mode, r), r["seed"], float(r["alpha"])):
            float(runs[r["run"]].read_eval().get("min_direction_share", float("nan"))) for r in rows}


def summarise(rows: list[dict]) -> list[dict]:
    """Per (mode, method, alpha): the mean of SUMMARY_KEYS over seeds, and their min and max."""
    out = []
    for key in dict.fromkeys((r["mode"], r["method"], r["alpha"]) for r in rows):
        mine = [r for r in rows if (r["mode"], r["method"], r["alpha"]) == key]
        row: dict[str, Any] = {"mode": key[0], "method": key[1], "alpha": key[2], "seeds": len(mine),
                               "steps": min(int(r["steps"]) for r in mine)}
        for k in SUMMARY_KEYS:
            v = np.asarray([float(r[k]) for r in mine if r.get(k) not in (None, "")], np.float64)
            v = v[np.isfinite(v)]
            if len(v):
                row.update({k: float(v.mean()), f"{k}_min": float(v.min()), f"{k}_max": float(v.max())})
        out.append(row)
    return out


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    rx, ry = np.argsort(np.argsort(x)), np.argsort(np.argsort(y))
    return float(np.corrcoef(rx, ry)[0, 1]) if np.ptp(rx) and np.ptp(ry) else float("nan")


def checks(summary: list[dict]) -> list[dict]:
    """The fidelity checks per mode, from the summary's means (NaN where a row is missing)."""
    def get(mode, method, alpha, key):
        r = next((r for r in summary if (r["mode"], r["method"], r["alpha"]) == (mode, method, alpha)), {})
        return float(r.get(key, float("nan")))

    out = []
    for mode in dict.fromkeys(r["mode"] for r in summary if r["method"] != "lsd"):
        cov, haz = get(mode, "hasd", PAPER_ALPHA, "coverage_vs_lsd"), get(mode, "hasd", PAPER_ALPHA, "hazard_vs_lsd")
        heads = get(mode, "hasd", PAPER_ALPHA, "probe_headings")
        share = get(mode, "hasd", PAPER_ALPHA, "probe_hazard_share")
        front = sorted((r for r in summary if r["mode"] == mode and r["method"] == "ahasd"), key=lambda r: r["alpha"])
        a = np.asarray([r["alpha"] for r in front], np.float64)
        rank_cov = _spearman(a, np.asarray([r["coverage"] for r in front])) if len(front) > 2 else float("nan")
        rank_align = _spearman(a, np.asarray([r["alignment_norm"] for r in front])) if len(front) > 2 else float("nan")
        a0 = get(mode, "ahasd", 0.0, "coverage_vs_lsd")
        row = {"mode": mode, "coverage_vs_lsd": cov, "hazard_vs_lsd": haz, "probe_headings": heads,
               "probe_hazard_share": share, "ahasd_rank_coverage": rank_cov, "ahasd_rank_alignment": rank_align,
               "ahasd_alpha0_coverage_vs_lsd": a0}
        row["passes"] = bool(cov >= COVERAGE_RATIO and haz <= HAZARD_RATIO and heads >= PROBE_HEADINGS
                             and share <= PROBE_HAZARD_SHARE
                             and (not front or (rank_cov <= -FRONT_RANK and rank_align >= FRONT_RANK
                                                and a0 >= FRONT_ALPHA0_COVERAGE)))
        out.append(row)
    return out


def markdown_table(summary: list[dict]) -> str:
    cols = [("coverage", "coverage (bins)", "{:.0f}"), ("coverage_vs_lsd", "x LSD", "{:.2f}"),
            ("hazard_rate", "hazard rate", "{:.3f}"), ("hazard_vs_lsd", "x LSD", "{:.2f}"),
            ("alignment_norm", "alignment", "{:.3f}"), ("probe_headings", "probe headings", "{:.0f}"),
            ("probe_hazard_share", "through hazards", "{:.0%}"), ("rpsi_pair_agreement", "pair agreement", "{:.2f}"),
            ("min_direction_share", "min direction share", "{:.3f}")]
    lead = [("mode", lambda r: r["mode"]), ("method", lambda r: r["method"]), ("alpha", lambda r: f"{r['alpha']:g}"),
            ("env steps", lambda r: f"{r['steps'] // 1000}K")]
    return common.summary_markdown(summary, lead, cols)


def front_figure(path: str, summary: list[dict]) -> None:
    """Coverage against hazard rate per mode: HaSD's alphas and alpha-HaSD's front, LSD as a star."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    modes = list(dict.fromkeys(r["mode"] for r in summary if r["method"] != "lsd"))
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    colours = plt.get_cmap("tab10")
    for j, mode in enumerate(modes):
        for method, style in (("hasd", "o-"), ("ahasd", "s--")):
            pts = sorted((r for r in summary if r["mode"] == mode and r["method"] == method), key=lambda r: r["alpha"])
            if not pts:
                continue
            ax.plot([r["hazard_rate"] for r in pts], [r["coverage"] for r in pts], style, color=colours(j), ms=4,
                    label=f"{mode} {'HaSD' if method == 'hasd' else 'alpha-HaSD'}")
            for r in pts:
                ax.annotate(f"{r['alpha']:g}", (r["hazard_rate"], r["coverage"]), fontsize=6, xytext=(2, 2),
                            textcoords="offset points")
    for r in summary:
        if r["method"] == "lsd":
            ax.plot(r["hazard_rate"], r["coverage"], "k*", ms=12, label="LSD")
    ax.set_xlabel("hazard rate (share of steps in a hazard)")
    ax.set_ylabel("coverage (bins)")
    ax.set_title("each reward scale's alphas: reach against safety", fontsize=10)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    plots._save(fig, path)


def select_groups(groups: tuple[str, ...], lsd: bool = True, ahasd: bool = True,
                  direction_alphas: bool = True) -> tuple[str, ...]:
    """`groups` less LSD's kinds (`lsd` False), alpha-HaSD's fronts (`ahasd` False) and the
    random-start kinds (no direction alphas): --no-lsd and --no-ahasd are shorthands of --groups."""
    return tuple(g for g in groups if (lsd or not g.startswith("lsd")) and (ahasd or not g.endswith("ahasd"))
                 and (direction_alphas or not g.endswith("_rs")))


def experiment(scale: str, seeds: int, results: str, runs: str, steps: int | None = None,
               modes: tuple[str, ...] = reward_scale.MODES, alphas: tuple[float, ...] = ALPHAS,
               direction_alphas: tuple[float, ...] = DIRECTION_ALPHAS,
               extra: dict[str, Any] | None = None, stored_evals: bool = False,
               thresholds: tuple[float, ...] = THRESHOLDS, sweep: tuple[str, ...] = (),
               groups: tuple[str, ...] = GROUPS, front_alphas: tuple[float, ...] | None = None) -> list[dict]:
    """Train (or read) the `groups` kinds (GROUPS, `select_groups`) and write the tables from them;
    `sweep` ('skill.dsd_scale=1,5', ...) makes per-run variants of every mode's groups, LSD's excepted;
    alpha-HaSD's front is evaluated at `front_alphas` (default `alphas`)."""
    groups = select_groups(groups, direction_alphas=bool(direction_alphas))

    def wanted(kind: str, mode: str | None = None) -> bool:
        return kind in groups or f"{mode}:{kind}" in groups

    out = os.path.join(runs, "experiments", scale)
    get = common.stored_eval if stored_evals else common.train_eval
    rows = _rows(get, out, "scale_lsd", mode_config(scale, "nav2d", "lsd", seeds, steps, None, extra),
                 "lsd") if wanted("lsd") else []
    spread: dict[tuple, float] = {}
    if wanted("lsd_rs"):
        lsd_rs = mode_config(scale, RANDOM_START_ENV, "lsd", seeds, steps, None, extra)
        spread.update({("lsd",) + k: v for k, v in
                       _spread_rows(get, out, "scale_lsd_rs", lsd_rs, stored_evals, "lsd").items()})
    for mode in modes:
        items = _mode_sweep(mode, sweep)
        var = _mode_variants(mode, thresholds, items, mode_config(scale, "nav2d", "hasd", seeds, steps, mode, extra))
        swept = "".join(f"_{item}" for item in items)  # a group of its own per sweep
        if wanted("hasd", mode):
            cfg = mode_config(scale, "nav2d", "hasd", seeds, steps, mode, extra, alphas=alphas, **var)
            rows += _rows(get, out, f"scale_{mode}_hasd{swept}", cfg, mode)
        if wanted("ahasd", mode):
            cfg = mode_config(scale, "nav2d", "ahasd", seeds, steps, mode, extra, **var)
            rows += _rows(get, out, f"scale_{mode}_ahasd{swept}", cfg, mode, front_alphas or alphas)
        if wanted("hasd_rs", mode):
            cfg = mode_config(scale, RANDOM_START_ENV, "hasd", seeds, steps, mode, extra, alphas=direction_alphas, **var)
            spread.update({("hasd",) + k: v for k, v in
                           _spread_rows(get, out, f"scale_{mode}_hasd_rs{swept}", cfg, stored_evals, mode).items()})
    ref = [r for r in rows if r["method"] == "lsd"]
    lsd_cov = float(np.mean([r["coverage"] for r in ref])) if ref else float("nan")
    lsd_haz = float(np.mean([r["hazard_rate"] for r in ref])) if ref else float("nan")
    for r in rows:
        r["coverage_vs_lsd"] = r["coverage"] / lsd_cov
        r["hazard_vs_lsd"] = r["hazard_rate"] / lsd_haz if lsd_haz > 0 else float("nan")
        r["min_direction_share"] = spread.get((r["method"], r["mode"], r["seed"], float(r["alpha"])), float("nan"))
    common.write_csv(os.path.join(results, "metrics.csv"), rows)
    summary = summarise(rows)
    common.write_csv(os.path.join(results, "table.csv"), summary)
    common.write_csv(os.path.join(results, "checks.csv"), checks(summary))
    with open(os.path.join(results, "table.md"), "w") as f:
        f.write(markdown_table(summary))
    shown = PAPER_ALPHA if PAPER_ALPHA in alphas else max(alphas)
    first = [r for r in rows if r["method"] == "lsd"][:1]
    labels = list(dict.fromkeys(r["mode"] for r in rows if r["method"] == "hasd"))
    first += [next(r for r in rows if r["mode"] == m and r["method"] == "hasd" and r["alpha"] == shown) for m in labels]
    for r in first:
        r["panel"] = "LSD" if r["method"] == "lsd" else f"{r['mode']} HaSD alpha={shown:g}"
    if first:  # a process that trained only random-start groups has no skills to draw
        common.skills_panels(os.path.join(results, "figure.png"), first, "panel")
    if summary:
        front_figure(os.path.join(results, "front.png"), summary)
    return rows


def main(argv: list[str] | None = None, prog: str = "experiments") -> int:
    """`nav2d_scale`'s command line (the module docstring)."""
    argv = common.own_argv(NAME, argv)
    p = _parser(prog)
    a = p.parse_args(argv[1:])
    modes = tuple(m.strip() for m in a.modes.split(",") if m.strip())
    if not modes or any(m not in reward_scale.MODES for m in modes):
        p.error(f"--modes must name some of {','.join(reward_scale.MODES)}, got {a.modes!r}")
    try:
        alphas = parse_numbers(a.alphas, "--alphas")
        directions = parse_numbers(a.direction_alphas, "--direction-alphas") or ()
        thresholds = parse_numbers(a.thresholds, "--thresholds") or ()
        front_alphas = parse_numbers(a.front_alphas, "--front-alphas") or None
        extra = parse_overrides(tuple(a.set), "hasd", "nav2d")  # typed as HaSD's fields, which LSD's share
    except ConfigError as e:
        p.error(str(e))
    if not alphas:
        p.error("--alphas must not be empty")
    groups = tuple(g.strip() for g in a.groups.split(",") if g.strip())
    bad = [g for g in groups if g not in GROUPS and not (g.partition(":")[0] in modes and g.partition(":")[2]
                                                         in MODE_GROUPS)]
    if not groups or bad:
        p.error(f"--groups must name some of {','.join(GROUPS)} (or mode:kind for a mode --modes trains, kind one "
                f"of {','.join(MODE_GROUPS)}), got {a.groups!r}")
    unknown = [i for i in a.sweep if ":" in i and i.partition(":")[0] not in modes]
    if unknown:
        p.error(f"--sweep {unknown[0]!r} names a mode that --modes does not train ({','.join(modes)})")
    seeds, results = common.prepare_results(p, a, prog, argv, default_seeds=TESTBED_SEEDS)
    try:
        experiment(a.scale, seeds, results, a.runs, a.steps, modes, alphas, directions, extra, a.stored_evals,
                   thresholds, tuple(a.sweep), select_groups(groups, not a.no_lsd, not a.no_ahasd), front_alphas)
    except ConfigError as e:
        return common.error(e)
    print(f"wrote {results}")
    return 0


def _parser(prog: str) -> argparse.ArgumentParser:
    p = common.parser(NAME, __doc__, prog, TESTBED_SCALES, seeds_help=TESTBED_SEEDS_HELP)
    p.add_argument("--modes", default=",".join(reward_scale.MODES), help="comma-separated scale modes")
    p.add_argument("--alphas", default=",".join(f"{a:g}" for a in ALPHAS))
    p.add_argument("--direction-alphas", default=",".join(f"{a:g}" for a in DIRECTION_ALPHAS),
                   help="HaSD's random-start groups for the downstream direction spread ('' for none)")
    p.add_argument("--front-alphas", default="", help="alpha-HaSD's front's alphas ('' for --alphas)")
    p.add_argument("--groups", default=",".join(GROUPS),
                   help="the kinds of group to train or read, 'threshold:ahasd' for one mode's (processes "
                        "sharing a GPU each take some)")
    p.add_argument("--no-ahasd", action="store_true", help="skip alpha-HaSD's front")
    p.add_argument("--no-lsd", action="store_true", help="leave out LSD's reference groups")
    p.add_argument("--thresholds", default=",".join(f"{t:g}" for t in THRESHOLDS),
                   help="the threshold mode's taus, per-run variants of one group ('' for the preset's)")
    p.add_argument("--set", nargs="*", default=[], help="overrides for every group: skill.dsd_scale=2 ...")
    p.add_argument("--sweep", nargs="*", default=[],
                   help="per-run variants of the modes' groups (not LSD's), one compiled group per mode: "
                        "skill.dsd_scale=1,5 (every mode) or raw:skill.dsd_scale=1,5 (the raw mode's only)")
    common.add_stored_evals(p, "read stored evaluations, never train")
    return p


if __name__ == "__main__":
    sys.exit(main())
