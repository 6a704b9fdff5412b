"""`nav2d_random_start_reward`: why HaSD's skills on the downstream task's random-start Nav2D are
barely safer than LSD's (docs/results.md, nav2d_downstream).

The Nav2D teacher scores r_t = |p_t - p_0| + |p_t - p_{t-1}| - 1[hazard]. With a random start, p_0 is
not in the observation, so r_psi(s, a) cannot represent the first (largest) term: the labels look
noisy to the reward model and the hazard term, small beside it, is learned weakly. This experiment
trains, per seed and at one scale:

- `lsd`: LSD on nav2d_random_start (the reference hazard rate);
- `hasd`: HaSD on nav2d_random_start (what nav2d_downstream trains);
- `hasd_observed`: HaSD on nav2d_random_start_observed (p_0 appended to the observation, hidden from phi);
- `hasd_fixed`: HaSD on nav2d (start at the origin, where |p_t - p_0| = |p_t| is observable);

and reports, beside each run's skill metrics, the reward model's train accuracy on its labels, its
agreement with the teacher on fresh buffer pairs (`preference.pair_agreement`, in every evaluation), and its
hazard contrast: the mean r_psi (over uniform actions, p_0 at the origin where observed) on grid points
inside the hazards minus on safe grid points in the same ring of radii (0.5, 0.92), so the radial trend
of |p_t| does not count as hazard knowledge, in units of r_psi's spread over the safe points.

    python -m experiments nav2d_random_start_reward --scale quick --seeds 3
    make experiment NAME=nav2d_random_start_reward SCALE=quick SEEDS=3
    python -m experiments nav2d_random_start_reward --scale quick --seeds 3 --variants hasd \
        --set "feedback.hidden=(256,256,256)" feedback.queries=256 --tag labels1536   # paper-sized r_psi, more labels

Writes results/nav2d_random_start_reward/<scale>[_<tag>]/: metrics.csv (one row per variant x seed),
summary.csv (mean and std over seeds), command.txt.
"""
from __future__ import annotations

import argparse
import os
import sys
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from envs_mjx import teachers
from envs_mjx.geometry import in_hazard
from experiments import common
from experiments.common import PRESET_SCALES, prepare_results, scale_config, train_eval, write_csv
from hasd_jax import preference, replay, runner
from hasd_jax.config import ConfigError
from hasd_jax.overrides import parse_overrides

NAME = "nav2d_random_start_reward"
VARIANTS = {  # variant: (env, method)
    "lsd": ("nav2d_random_start", "lsd"),
    "hasd": ("nav2d_random_start", "hasd"),
    "hasd_observed": ("nav2d_random_start_observed", "hasd"),
    "hasd_fixed": ("nav2d", "hasd"),
}
RING = (0.5, 0.92)  # the hazards' centres sit at radius 0.71, their discs span 0.51-0.91


def grid_points(step: float = 0.025) -> np.ndarray:
    """Points of a square grid inside the unit room."""
    g = np.arange(-1.0, 1.0 + 1e-9, step)
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    return xy[(xy**2).sum(-1) <= 1.0].astype(np.float32)


def hazard_contrast(reward_fn: Callable[[jax.Array], jax.Array], obs_extra: int, key: jax.Array,
                    actions: int = 64) -> dict[str, float]:
    """r_psi on the ring's hazard points against its safe points (module docstring).

    `reward_fn` maps concat(obs, action) of any leading shape to r; `obs_extra` zeros follow the
    position in obs (an observed start at the origin).
    """
    xy = grid_points()
    haz = np.asarray(in_hazard(jnp.asarray(xy), jnp.asarray(teachers.NAV2D_HAZARDS), teachers.NAV2D_HAZARD_RADIUS)) > 0
    rad = np.sqrt((xy**2).sum(-1))
    ring = (rad > RING[0]) & (rad < RING[1])
    acts = jax.random.uniform(key, (actions, 2), minval=-1.0, maxval=1.0)
    n = len(xy)
    x = jnp.concatenate([jnp.broadcast_to(jnp.asarray(xy)[:, None], (n, actions, 2)),
                         jnp.zeros((n, actions, obs_extra)), jnp.broadcast_to(acts[None], (n, actions, 2))], -1)
    r = np.asarray(reward_fn(x)).mean(1)
    safe = r[ring & ~haz]
    diff = float(safe.mean() - r[ring & haz].mean())
    return {"rpsi_ring_safe": float(safe.mean()), "rpsi_ring_hazard": float(r[ring & haz].mean()),
            "rpsi_hazard_contrast": diff / max(float(safe.std()), 1e-8)}


def _start_term_by_bin(pos: np.ndarray, dist: np.ndarray, bins: int) -> tuple[np.ndarray, Callable]:
    """Mean of |p_t - p_0| per square bin of p_t over [-1, 1]^2, and the bin index function."""
    def index(p: np.ndarray) -> np.ndarray:
        ij = np.clip(((p + 1.0) / 2.0 * bins).astype(int), 0, bins - 1)
        return ij[..., 0] * bins + ij[..., 1]
    i = index(pos)
    count = np.bincount(i, minlength=bins * bins)
    mean = np.bincount(i, weights=dist, minlength=bins * bins) / np.maximum(count, 1)
    return np.where(count > 0, mean, dist.mean()), index


def start_blind_ceiling(buf, key: jax.Array, segment: int, recent: int, pairs: int = 2048,
                        bins: int = 20) -> dict[str, float]:
    """About the best agreement with the Nav2D teacher that a reward blind to p_0 can reach on this buffer.

    The teacher's |p_t - p_{t-1}| and 1[hazard] terms are functions of (s, a); |p_t - p_0| is not
    when p_0 is not observed. Its best (least-squares) stand-in from p_t alone is its mean given p_t,
    estimated here per 0.1 x 0.1 bin from the buffer's newest episodes. That reward, scored on fresh
    pairs as `preference.pair_agreement` scores r_psi, estimates what an r_psi(s, a) can learn here at
    best (a least-squares stand-in need not be the best ranker, but no r(s, a) sees more of the start
    term). From the fixed start it is about 1: p_0 = 0, and the bin mean is |p_t| up to the bin width.
    """
    def start_term(f: dict) -> np.ndarray:
        return np.linalg.norm(f["pos"] - f["start_pos"], axis=-1)

    k_fit, k_eval = jax.random.split(key)
    fit = jax.device_get(replay.sample_segments(buf, k_fit, 4 * pairs, segment, recent)["feats"])
    table, index = _start_term_by_bin(fit["pos"].reshape(-1, 2), start_term(fit).reshape(-1), bins)
    f = jax.device_get(replay.sample_segments(buf, k_eval, 2 * pairs, segment, recent)["feats"])
    true = np.asarray(teachers.nav2d(f))
    blind = true - start_term(f) + table[index(f["pos"])]  # the teacher's other terms, as the teacher has them
    got = preference.ranking_agreement(jnp.asarray(blind.sum(-1)), jnp.asarray(true.sum(-1)))
    return {"blind_ceiling_agreement": float(got["rpsi_pair_agreement"]),
            "blind_ceiling_corr": float(got["rpsi_return_corr"])}


def reward_diagnostics(group: str) -> list[dict]:
    """Per run of a finished HaSD group: train accuracy of its last session, its hazard contrast and
    the start-blind agreement ceiling on its buffer."""
    _, runs, trainer, _, states = runner.load_trained(group)
    extra = trainer.env.observation_size - 2
    fcfg = trainer.rew_m.cfg
    out = []
    for i, r in enumerate(runs):
        params = jax.tree.map(lambda x: x[i], states.reward.params)
        c = hazard_contrast(lambda x: preference.predict(trainer.rew_m, params, x), extra, jax.random.PRNGKey(0))
        buf = jax.tree.map(lambda x: x[i], states.buf)
        ceiling = start_blind_ceiling(buf, jax.random.PRNGKey(1), fcfg.segment,
                                      replay.window_episodes(buf, fcfg.query_window))
        out.append({"run": r["name"], "rpsi_accuracy": float(np.asarray(states.reward.accuracy)[i]), **c, **ceiling})
    return out


def experiment(scale: str, seeds: int, results: str, runs: str, steps: int | None = None,
               variants: tuple[str, ...] = tuple(VARIANTS), overrides: dict | None = None,
               tag: str = "") -> list[dict]:
    """Train (or reuse) each variant's group and write the tables. `overrides` (config keys, as train's
    --set) go to every variant; their groups are named <method>_<tag>, so the preset's groups stay."""
    out = os.path.join(runs, "experiments", scale)
    rows = []
    for v in variants:
        env, method = VARIANTS[v]
        cfg = scale_config(scale, env, method, seeds, steps, **(overrides or {}))
        got = train_eval(out, f"{method}_{tag}" if tag else method, cfg)
        diag = {d["run"]: d for d in reward_diagnostics(got[0]["group"])} if method == "hasd" else {}
        rows += [{"variant": v, **row, **diag.get(row["run"], {})} for row in got]
    write_csv(os.path.join(results, "metrics.csv"), rows)
    keys = ("coverage", "alignment", "hazard_rate", "skills_in_hazard", "rpsi_accuracy", "rpsi_pair_agreement",
            "rpsi_hazard_contrast", "blind_ceiling_agreement")
    summary = []
    for v in variants:
        vr = [r for r in rows if r["variant"] == v]
        s = {"variant": v, "env": vr[0]["env"], "method": vr[0]["method"], "seeds": len(vr), "steps": vr[0]["steps"]}
        for k in keys:
            vals = [r[k] for r in vr if k in r]
            if vals:
                s[k], s[k + "_std"] = float(np.mean(vals)), float(np.std(vals))
        summary.append(s)
    write_csv(os.path.join(results, "summary.csv"), summary)
    return summary


def main(argv: list[str] | None = None, prog: str = "experiments") -> int:
    """`nav2d_random_start_reward`'s command line (the module docstring)."""
    argv = common.own_argv(NAME, argv)
    p = common.parser(NAME, __doc__, prog, PRESET_SCALES, results_help=f"default: results/{NAME}/<scale>",
                      steps_help="env steps per run instead of the preset's")
    p.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated, of {', '.join(VARIANTS)}")
    p.add_argument("--set", nargs="*", default=(), metavar="KEY=VALUE",
                   help="config overrides for every variant, as train's --set; needs --tag")
    p.add_argument("--tag", default="", help="names the overridden groups (<method>_<tag>) and the results "
                                             "(results/<name>/<scale>_<tag>)")
    a = p.parse_args(argv[1:])
    variants, overrides = _options(p, a)
    seeds, results = prepare_results(p, a, prog, argv, suffix=f"_{a.tag}" if a.tag else "")
    try:
        summary = experiment(a.scale, seeds, results, a.runs, a.steps, variants, overrides, a.tag)
    except ConfigError as e:
        return common.error(e)
    for s in summary:
        print(" ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in s.items()
                       if not k.endswith("_std")), flush=True)
    print(f"wrote {results}")
    return 0


def _options(p: argparse.ArgumentParser, a: argparse.Namespace) -> tuple[tuple[str, ...], dict]:
    """--variants, --set and --tag checked (an argparse error otherwise): the variants and the overrides."""
    variants = tuple(v for v in a.variants.split(",") if v)
    bad = [v for v in variants if v not in VARIANTS]
    if bad or not variants:
        p.error(f"--variants: unknown {bad[0] if bad else 'empty'}; choose from {', '.join(VARIANTS)}")
    if a.set and not a.tag:
        p.error("--set needs --tag, so the changed runs do not replace the preset's groups and results")
    if a.tag and not a.tag.replace("_", "").replace("-", "").isalnum():
        p.error(f"--tag must be letters, digits, '-' or '_', got {a.tag!r}")
    try:
        return variants, parse_overrides(tuple(a.set), "hasd", "nav2d_random_start")  # as HaSD's fields
    except ConfigError as e:
        p.error(str(e))


if __name__ == "__main__":
    sys.exit(main())
