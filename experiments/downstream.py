"""`nav2d_downstream`: the paper's downstream table ("Comparison of baselines ... performance scores
and associated costs"): a meta-controller that picks a skill each step reaches random goals; its
goal-achievement rate (score) and hazard steps per episode (cost) per skill-discovery method.

    python -m experiments nav2d_downstream --scale smoke|quick|paper
    make experiment NAME=nav2d_downstream SCALE=quick

1. Skills: one vmapped group per method on `nav2d_random_start` (the paper's random start outside the
   hazards), through the public runner API like the other experiments (skill presets: smoke = the
   experiments' smoke overrides, quick = the quick preset, paper = the appendix preset, 1M steps).
   `--skills lsd=runs/nav2d_random_start/lsd/<name>` takes a method's skills from an existing run
   group instead (its last checkpoint; `--unfinished-skills` also takes a run cut short, recording the
   step it reached); `--reuse-skills` reuses this experiment's own finished groups;
   `--skill-steps N` / `--steps N` shorten skill / meta-controller training (say so when reporting);
   `--meta-seed N` starts the meta-controllers (and the evaluation goals) at another seed.
2. Meta-controllers: `hasd_jax.downstream` (SAC+TQC; paper scale = the appendix's downstream table),
   one per skill run, all methods vmapped in one scan when their actors have the same shapes.
3. Evaluation: `eval_goals` episodes (1000 at quick and paper), the same starts and goals for every
   run; beside it, for reference, two policies over the same skills: uniform random skills, and a
   greedy one-step lookahead through the true dynamics (`hasd_jax.downstream.POLICIES`), which probes
   whether the skill set can carry the agent to each goal at all.

Writes results/nav2d_downstream/<scale>/: metrics.csv (one row per method x seed, with per-seed ranks,
the random and greedy references' score and cost, and `min_direction_share`: the smallest share of the
skill box that moves the agent into one of 8 directions, `hasd_jax.downstream.direction_shares`, and
`thinnest_direction_deg`, where that 45-degree sector starts),
summary.csv (mean +- std over seeds, the paper's rank, and the paper's numbers beside ours: PAPER_TABLE),
figure.png (goal-reaching trajectories, the same 12 episodes for every method), config.json, command.txt.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from typing import Sequence

import jax
import numpy as np

from experiments import common
from experiments.common import scale_config, write_csv
from hasd_jax import downstream as ds
from hasd_jax import evaluate, plots, runner
from hasd_jax.config import ConfigError, validate
from hasd_jax.rundir import RunDir, write_json

NAME = "nav2d_downstream"
DOWNSTREAM_SCALES = ds.SCALES  # the downstream presets' scales
SKILL_ENV = "nav2d_random_start"
TABLE_METHODS = ("hasd", "lsd", "smerl_pbrl", "smerl", "diayn")  # the paper's table order
SKILL_METHODS = ("lsd", "hasd", "ahasd", "diayn", "smerl", "smerl_pbrl")  # what --methods may name
DOWNSTREAM_SEEDS = {"smoke": 1, "quick": 2, "paper": 9}  # --seeds' default: the paper's table has 9
FIGURE_EPISODES = 12
LABELS = {"hasd": "HaSD", "lsd": "LSD", "smerl_pbrl": "SMERL+PbRL", "smerl": "SMERL", "diayn": "DIAYN"}
# The paper's table "Comparison of baselines ... performance scores and associated costs" (9 seeds).
PAPER_TABLE = {
    "hasd": {"score": 98.5, "score_std": 1.0, "cost": 6.7, "cost_std": 0.5, "rank": "4 (2,2)"},
    "lsd": {"score": 99.5, "score_std": 0.6, "cost": 12.01, "cost_std": 0.3, "rank": "5 (1,4)"},
    "smerl_pbrl": {"score": 68.9, "score_std": 4.1, "cost": 3.86, "cost_std": 1.23, "rank": "5 (4,1)"},
    "smerl": {"score": 75.6, "score_std": 4.0, "cost": 9.49, "cost_std": 2.0, "rank": "6 (3,3)"},
    "diayn": {"score": 23.9, "score_std": 3.3, "cost": 23.9, "cost_std": 7.2, "rank": "10 (5,5)"},
}


# Ranks as in the paper's table
def competition_rank(values: Sequence[float], higher_better: bool) -> list[int]:
    """1 = best; ties share the best rank of their group (1, 2, 2, 4)."""
    v = np.asarray(values, np.float64)
    key = -v if higher_better else v
    return [int(1 + np.sum(key < key[i])) for i in range(len(v))]


def method_ranks(scores: dict[str, float], costs: dict[str, float]) -> dict[str, dict[str, int]]:
    """Per method: rank on score (higher better), on cost (lower better), and their sum (the table's
    'Rank' column, lower better; e.g. HaSD's '4 (2,2)')."""
    names = list(scores)
    rs = competition_rank([scores[n] for n in names], higher_better=True)
    rc = competition_rank([costs[n] for n in names], higher_better=False)
    return {n: {"rank": a + b, "rank_score": a, "rank_cost": b} for n, a, b in zip(names, rs, rc)}


def _skill_metrics(group: RunDir | str) -> dict:
    """Mean coverage_norm and hazard_rate of the skills themselves (their stored evaluations)."""
    rd = RunDir.of(group)
    vals = []
    for r in rd.load()[1]:
        try:
            vals.append(rd.run(r["name"]).read_eval())
        except ConfigError:
            pass  # not evaluated
    if not vals:
        return {}
    return {"skills_coverage_norm": float(np.mean([v["coverage_norm"] for v in vals])),
            "skills_hazard_rate": float(np.mean([v["hazard_rate"] for v in vals]))}


def get_skills(method: str, scale: str, seeds: int, out: str, given: str | None, reuse: bool,
               skill_steps: int | None = None, unfinished: bool = False) -> tuple[ds.SkillSet, dict]:
    """A method's frozen skills: from `given` (a run group), a finished group of ours, or trained now."""
    if given is not None:
        sk = ds.skills_from_group(given, name=method, require_complete=not unfinished)
        return sk, {"skill_group": given, **_skill_metrics(given)}
    cfg = scale_config(scale, SKILL_ENV, method, seeds)
    if skill_steps:
        cfg = dataclasses.replace(cfg, steps=skill_steps)
        validate(cfg)
    rd = RunDir.for_group(out, cfg, method)
    if reuse and rd.exists():
        try:
            if rd.load()[0] == cfg:
                sk = ds.skills_from_group(rd, name=method)
                if not _skill_metrics(rd):
                    runner.evaluate_checkpoint(rd)  # our own group, finished but not yet evaluated
                return sk, {"skill_group": str(rd), **_skill_metrics(rd)}
        except ConfigError:
            pass  # unfinished or different: train afresh
    rd = runner.create_group(cfg, out, method, overwrite=True)
    trainer, states = runner.train_group(rd, cfg, progress=False)
    evaluate.evaluate_group(rd, trainer, states)
    return ds.skills_from_states(trainer, states, method), {"skill_group": str(rd), **_skill_metrics(rd)}


def run_meta(sets: list[ds.SkillSet], dcfg: ds.DownstreamConfig) -> dict[str, dict]:
    """Train and evaluate the meta-controllers; {method: {policy: eval for ds.POLICIES, "logs": ...}}
    with arrays batched over that method's runs. Sets with equal signatures share one vmapped call."""
    key = jax.random.PRNGKey(10_000 + dcfg.seed)  # the same starts and goals for every run
    out: dict[str, dict] = {}
    pending = list(sets)
    while pending:
        batch = [s for s in pending if s.signature() == pending[0].signature()]
        pending = [s for s in pending if s.signature() != pending[0].signature()]
        trainer, states, logs = ds.train_meta(batch, dcfg)
        evaluator = trainer.evaluator(dcfg.eval_goals)
        evs = {p: evaluator(states, key, p) for p in ds.POLICIES}
        shares = (np.asarray(jax.jit(jax.vmap(lambda sk: ds.direction_shares(trainer.genv, sk, key)))(states.sk))
                  if trainer.genv.z_dim == 2 else None)
        i = 0
        for s in batch:
            take = lambda d: {k: v[i:i + s.runs] for k, v in d.items()}  # noqa: E731
            out[s.name] = {**{p: take(ev) for p, ev in evs.items()},
                           "direction_shares": None if shares is None else shares[i:i + s.runs],
                           "logs": [{k: (v[i:i + s.runs] if isinstance(v, list) else v) for k, v in l.items()}
                                    for l in logs]}
            i += s.runs
    return out


def thinnest_direction(shares: np.ndarray | None, j: int) -> dict:
    """Run j's smallest share of the skill box over the 8 move directions, and where that 45-degree
    sector starts (degrees from east, counter-clockwise); NaN without a 2-d skill space."""
    if shares is None:
        return {"min_direction_share": float("nan"), "thinnest_direction_deg": float("nan")}
    k = int(np.argmin(shares[j]))
    return {"min_direction_share": float(shares[j][k]), "thinnest_direction_deg": -180.0 + 360.0 * k / len(shares[j])}


def tables(sets: list[ds.SkillSet], res: dict[str, dict], extra: dict[str, dict], dcfg) -> tuple[list, list]:
    """metrics.csv rows (method x seed, ranks within each seed index) and summary.csv rows."""
    rows = []
    for s in sets:
        score, cost = ds.score_and_cost(res[s.name]["meta"])
        rscore, rcost = ds.score_and_cost(res[s.name]["random"])
        gscore, gcost = ds.score_and_cost(res[s.name]["greedy"])
        steps = np.asarray(res[s.name]["meta"]["steps"], np.float64)
        train_success = res[s.name]["logs"][-1]["episode_success"]
        for j in range(s.runs):
            rows.append({"method": s.name, "seed": s.seeds[j] if j < len(s.seeds) else j, "meta_seed": dcfg.seed + j,
                         "score": float(score[j]), "cost": float(cost[j]), "mean_steps": float(steps[j].mean()),
                         "random_score": float(rscore[j]), "random_cost": float(rcost[j]),
                         "greedy_score": float(gscore[j]), "greedy_cost": float(gcost[j]),
                         **thinnest_direction(res[s.name]["direction_shares"], j),
                         "train_success_last_chunk": float(train_success[j]), "skill_steps": s.steps,
                         "meta_steps": dcfg.steps, "goal_radius": dcfg.goal_radius,
                         "episode_length": dcfg.episode_length, "eval_goals": dcfg.eval_goals})
    for j in sorted({r["meta_seed"] for r in rows}):
        same = [r for r in rows if r["meta_seed"] == j]
        rk = method_ranks({r["method"]: r["score"] for r in same}, {r["method"]: r["cost"] for r in same})
        for r in same:
            r.update(rk[r["method"]])
    summary = []
    means = {s.name: {k: float(np.mean([r[k] for r in rows if r["method"] == s.name])) for k in ("score", "cost")}
             for s in sets}
    rk = method_ranks({m: v["score"] for m, v in means.items()}, {m: v["cost"] for m, v in means.items()})
    for s in sets:
        mine = [r for r in rows if r["method"] == s.name]
        paper = PAPER_TABLE.get(s.name, {})
        r = rk[s.name]
        summary.append({
            "method": s.name, "seeds": len(mine),
            "score": means[s.name]["score"], "score_std": float(np.std([x["score"] for x in mine])),
            "cost": means[s.name]["cost"], "cost_std": float(np.std([x["cost"] for x in mine])),
            "rank": f"{r['rank']} ({r['rank_score']},{r['rank_cost']})",
            "random_score": float(np.mean([x["random_score"] for x in mine])),
            "random_cost": float(np.mean([x["random_cost"] for x in mine])),
            "greedy_score": float(np.mean([x["greedy_score"] for x in mine])),
            "greedy_cost": float(np.mean([x["greedy_cost"] for x in mine])),
            "min_direction_share": float(np.mean([x["min_direction_share"] for x in mine])),
            **{k: v for k, v in extra.get(s.name, {}).items() if k != "skill_group"},
            **{f"paper_{k}": v for k, v in paper.items()},
        })
    return rows, summary


def figure(path: str, sets: list[ds.SkillSet], res: dict[str, dict], summary: list[dict], room) -> None:
    """Goal-reaching trajectories of each method's first run (LSD and HaSD first), the same episodes."""
    import matplotlib.pyplot as plt

    order = [m for m in ("lsd", "hasd") if m in res] + [s.name for s in sets if s.name not in ("lsd", "hasd")]
    by = {r["method"]: r for r in summary}
    fig, axes = plt.subplots(1, len(order), figsize=(3.3 * len(order), 3.6), squeeze=False)
    cmap = plt.get_cmap("tab20")
    for ax, m in zip(axes[0], order):
        ev = res[m]["meta"]
        plots.draw_room(ax, room)
        for e in range(min(FIGURE_EPISODES, ev["xy"].shape[1])):
            n = int(ev["steps"][0, e])
            xy = ev["xy"][0, e, : n + 1]
            ok = ev["reached"][0, e] > 0
            c = cmap(e % 20)
            ax.plot(xy[:, 0], xy[:, 1], color=c, lw=1.0, ls="-" if ok else ":")
            ax.plot(*xy[0], "o", color=c, ms=3)
            ax.plot(*ev["goal"][0, e], "*", color=c, ms=8, mec="k", mew=0.4)
        ax.set_title(f"{LABELS.get(m, m)}: {by[m]['score']:.0f} %, cost {by[m]['cost']:.1f}", fontsize=9)
    fig.suptitle("goal reaching with a meta-controller over frozen skills (o start, * goal, dotted = missed)",
                 fontsize=9)
    fig.tight_layout()
    plots._save(fig, path)


def experiment(scale: str, seeds: int, results: str, runs: str, methods: tuple[str, ...],
               given: dict[str, str], reuse: bool, meta_steps: int | None = None,
               skill_steps: int | None = None, meta_seed: int | None = None,
               unfinished: bool = False) -> list[dict]:
    import envs_mjx

    dcfg = ds.make_downstream_config(scale, steps=meta_steps, seed=meta_seed)
    out = os.path.join(runs, "experiments", "nav2d_downstream", scale)
    sets, extra = [], {}
    for m in methods:
        sk, info = get_skills(m, scale, seeds, out, given.get(m), reuse, skill_steps, unfinished)
        sets.append(sk)
        extra[m] = info
    res = run_meta(sets, dcfg)
    rows, summary = tables(sets, res, extra, dcfg)
    write_csv(os.path.join(results, "metrics.csv"), rows)
    write_csv(os.path.join(results, "summary.csv"), summary)
    skills = {s.name: {"env": s.env, "steps": s.steps, "seeds": list(s.seeds), "group": extra[s.name]["skill_group"]}
              for s in sets}
    # the results folder's config.json, not a run directory's
    write_json(os.path.join(results, "config.json"), {"downstream": dcfg.to_dict(), "skills": skills})
    os.makedirs(out, exist_ok=True)  # not there yet when every method's skills were given
    np.savez_compressed(os.path.join(out, "downstream_eval.npz"),
                        **{f"{m}_{p}_{k}": np.asarray(v) for m, d in res.items() for p in ds.POLICIES
                           for k, v in d[p].items() if k != "xy"})
    figure(os.path.join(results, "figure.png"), sets, res, summary, envs_mjx.make(sets[0].env).room)
    return summary


def _parse_given(items: list[str]) -> dict[str, str]:
    given = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--skills takes METHOD=RUN_GROUP_DIR, got {item!r}")
        m, g = item.split("=", 1)
        if not RunDir(g).exists():
            raise ConfigError(f"--skills {m}: no run group at {g}")
        given[m] = g
    return given


def main(argv: list[str] | None = None, prog: str = "experiments") -> int:
    """`nav2d_downstream`'s command line (the module docstring)."""
    argv = common.own_argv(NAME, argv)
    a = _parser(prog).parse_args(argv[1:])
    try:
        methods = _checked(a)
        given = _parse_given(a.skills)
        results = common.results_folder(a.results or os.path.join("results", NAME, a.scale), prog, argv)
        summary = experiment(a.scale, a.seeds or DOWNSTREAM_SEEDS[a.scale], results, a.runs, methods, given,
                             a.reuse_skills, a.steps, a.skill_steps, a.meta_seed, a.unfinished_skills)
    except ConfigError as e:
        return common.error(e)
    for r in summary:
        print(f"{r['method']:>10}  score {r['score']:5.1f} % +- {r['score_std']:4.1f}  cost {r['cost']:6.2f} "
              f"+- {r['cost_std']:5.2f}  rank {r['rank']:>9}   paper: {r.get('paper_score', '-')} % / "
              f"{r.get('paper_cost', '-')} / {r.get('paper_rank', '-')}")
    print(f"wrote {results}")
    return 0


def _parser(prog: str) -> argparse.ArgumentParser:
    p = common.parser(NAME, __doc__, prog, DOWNSTREAM_SCALES,
                      seeds_help="default: 1 (smoke), 2 (quick), 9 (paper, as the table)",
                      results_help="default: results/nav2d_downstream/<scale>",
                      steps_help="meta-controller env steps (default: the scale's)")
    p.add_argument("--methods", default=",".join(TABLE_METHODS), help="comma-separated, default: all five")
    p.add_argument("--skills", action="append", default=[], metavar="METHOD=GROUP",
                   help="take METHOD's skills from an existing run group (repeatable)")
    p.add_argument("--unfinished-skills", action="store_true",
                   help="take a --skills group's last checkpoint even if its run stopped short of its step count "
                        "(e.g. cut by a time limit); metrics.csv's skill_steps records the step it reached")
    p.add_argument("--reuse-skills", action="store_true", help="reuse this experiment's finished skill groups")
    p.add_argument("--skill-steps", type=int, default=None, help="skill-training env steps (default: the scale's)")
    p.add_argument("--meta-seed", type=int, default=None,
                   help="first meta-controller seed (default 0; run j of every method uses it + j, and it "
                        "also draws the evaluation's starts and goals)")
    return p


def _checked(a: argparse.Namespace) -> tuple[str, ...]:
    """The methods of --methods, once every number flag is in range (a ConfigError names the first that is not)."""
    methods = tuple(m for m in a.methods.split(",") if m)
    bad = [m for m in methods if m not in SKILL_METHODS]
    if bad or not methods:
        raise ConfigError(f"unknown method {bad[0] if bad else ''!r} in --methods")
    if a.seeds is not None and a.seeds < 1:
        raise ConfigError("--seeds must be >= 1")
    if a.meta_seed is not None and a.meta_seed < 0:
        raise ConfigError("--meta-seed must be >= 0")
    if a.steps is not None and a.steps < 1 or a.skill_steps is not None and a.skill_steps < 1:
        raise ConfigError("--steps and --skill-steps must be >= 1")
    return methods


if __name__ == "__main__":
    sys.exit(main())
