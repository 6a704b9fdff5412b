"""A trained group's evaluation into its run directory (eval/, plots/; docs/design.md): each run's
skills rolled out (`hasd_jax.rollouts`) and scored (`hasd_jax.metrics`), r_psi's agreement with the
ground truth, the collapse probe (`hasd_jax.probe`), the rollouts.npz files and the learning curve.

Metrics are computed from `rollouts.npz` alone (plus the env's RoomSpec), so they can be recomputed
for any saved run.
"""
from __future__ import annotations

import json
import os
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from hasd_jax import plots, preference, probe, reward_scale, sharding
from hasd_jax.config import TrainConfig
from hasd_jax.methods import get_method
from hasd_jax.metrics import metrics_from_rollouts
from hasd_jax.rollouts import eval_key, host_actors, make_rollout, rollout_skills
from hasd_jax.rundir import RunDir, atomic_write, write_json
from hasd_jax.train import Trainer, run_config


# -------------------------------------------------------------------------------------------
# rollouts.npz: a run's evaluated skills on disk
def save_rollouts(path: str, r: dict[str, np.ndarray]) -> None:
    """Write rollouts.npz atomically (`rundir.atomic_write`)."""
    keep = {k: np.asarray(v, np.float32) for k, v in r.items() if k in
            ("xy", "agent_xy", "z", "alpha", "gt_reward", "cost", "box_xy")}
    with atomic_write(path) as tmp:
        np.savez_compressed(tmp, **keep)


def load_rollouts(path: str) -> dict[str, np.ndarray]:
    """Read rollouts.npz; a missing or corrupt file raises one clear ValueError."""
    try:
        with np.load(path) as f:
            r = {k: f[k] for k in f.files}
    except FileNotFoundError:
        raise ValueError(f"no rollouts file at {path}") from None
    except Exception as e:  # zipfile / pickle / format errors
        raise ValueError(f"corrupt rollouts file {path}: {type(e).__name__}") from None
    for k in ("xy", "gt_reward", "cost"):
        if k not in r:
            raise ValueError(f"rollouts file {path} lacks {k!r}")
    return r


# -------------------------------------------------------------------------------------------
# A trained group's evaluation, written into its run directory
def eval_alphas(cfg: TrainConfig, alphas: tuple[float, ...] | None) -> tuple[float, ...] | None:
    """The alphas `evaluate_group` rolls out: those asked, else an alpha-input method's training set,
    else None (each run at its own alpha)."""
    if alphas is not None:
        return tuple(alphas)
    return tuple(cfg.alpha_set) if get_method(cfg.method).alpha_input else None


def learning_curve(trainer: Trainer, runs: list[dict]) -> Callable[[Any], list[dict] | None]:
    """states -> per-run curve_* metrics of `cfg.curve_skills` skills (the same z every chunk, so a
    curve's steps differ by training alone), or None on processes that do not write. It is how a
    preset's time to reach a coverage is read off metrics.jsonl (with train_s, its training seconds)."""
    cfg = trainer.cfg
    rollout = make_rollout(trainer)

    def measure(states: Any) -> list[dict] | None:
        actors = host_actors(states)
        if actors is None:
            return None
        out = []
        for i, r in enumerate(runs):
            actor = jax.tree.map(lambda x: x[i], actors)
            rolled = rollout_skills(trainer, actor, jax.random.PRNGKey(20_000 + r["seed"]), cfg.curve_skills,
                                    alpha=r["alpha"], rollout=rollout)
            m = metrics_from_rollouts(rolled, trainer.env.room)
            out.append({f"curve_{k}": m[k] for k in ("coverage", "coverage_norm", "alignment", "alignment_norm")})
        return out

    return measure


def reward_agreement(trainer: Trainer, states: Any, runs: int) -> dict[str, np.ndarray]:
    """Per run: how r_psi ranks fresh buffer segments against the env's ground truth
    (`preference.pair_agreement`); {} for methods without a reward model or across hosts (the
    buffers are not all on this one); NaN for a run cut before its first session. A state padded for
    a device mesh (more rows than `runs`) gets the last run's key in its copies."""
    if not trainer.method.reward_model or jax.process_count() > 1:
        return {}
    fn = jax.jit(jax.vmap(lambda h, p, b, k: preference.pair_agreement(trainer.rew_m, h.feedback, p, b, k,
                                                                         trainer.gt_teacher)))
    keys = jax.random.split(jax.random.PRNGKey(30_000), runs)
    keys = jnp.concatenate([keys, jnp.repeat(keys[-1:], states.run_alpha.shape[0] - runs, axis=0)])
    out = fn(states.hyper, states.reward.params, states.buf, keys)
    sessions = np.asarray(sharding.to_host(states.reward.sessions))
    return {k: np.where(sessions > 0, np.asarray(sharding.to_host(v)), np.nan) for k, v in out.items()}


def probe_alpha(trainer: Trainer, run: dict) -> float:
    """The alpha a run's probe headline uses: its own for a method with one run per alpha (HaSD);
    an alpha-input method's at the paper's HaSD alpha (its whole set is in probe_per_alpha); 0 for
    methods whose reward is not alpha * r_psi + r_DSD."""
    if trainer.method.alpha_axis:
        return float(run["alpha"])
    return probe.AHASD_ALPHA if trainer.method.alpha_input else 0.0


def probe_runs(trainer: Trainer, states: Any, runs: list[dict]) -> tuple[dict, list[tuple[dict, Any, Any]]] | None:
    """The probe's rays and, per run, (metrics, R_psi, phi(s_T) - phi(s_0)) (`hasd_jax.probe`), or None
    where it does not apply: a method without phi, or an env without straight rays."""
    if not trainer.uses_phi or not probe.probe_supported(trainer.env):
        return None
    rays = probe.cast_rays(trainer.env)
    phi = sharding.to_host(states.phi.params)
    reward = sharding.to_host(states.reward.params) if trainer.method.reward_model else None
    scale = sharding.to_host(states.scale) if trainer.method.reward_model else None
    alphas = tuple(trainer.cfg.alpha_set) if trainer.method.alpha_input else ()
    unit = reward_scale.unit_z(trainer.scale_mode)
    out = []
    for i, r in enumerate(runs):
        pick = lambda tree: jax.tree.map(lambda x: x[i], tree)  # noqa: E731
        run_reward = None if reward is None else pick(reward)
        hp = run_config(trainer.cfg, r)
        r_psi, dphi = probe.ray_returns(trainer, hp, run_reward, pick(phi), rays)
        scorer = probe.ray_scorer(trainer, hp, run_reward, pick(phi), None if scale is None else pick(scale), rays)
        alpha = probe_alpha(trainer, r)
        metrics = probe.probe_metrics(rays, r_psi, dphi, alpha, probe.SWEEP_ALPHAS + alphas, scorer, unit)
        out.append((metrics, r_psi, dphi, scorer))
    return rays, out


def evaluate_group(group: RunDir | str, trainer: Trainer, states: Any, trained_steps: int | None = None,
                   alphas: tuple[float, ...] | None = None, sample_actions: bool = False,
                   runs: list[dict] | None = None) -> dict[str, dict]:
    """Roll out each run's skills from `states`, write eval/ and plots/; returns {run name: metrics}.

    `trained_steps` (env steps; default: the whole run) is what the states were trained for, and
    `runs` the group's run table (default: read from its config.json). `sample_actions` rolls out
    sampled instead of mean actions and writes eval_sampled/ and plots/skills_sampled.png beside the
    mean-action results. A sharded group is evaluated by process 0 alone from a host copy of the
    actors; the other processes return {}.
    """
    rd = RunDir.of(group)
    cfg = trainer.cfg
    if runs is None:
        runs = rd.load()[1]
    if trained_steps is None:
        trained_steps = trainer.total_steps * cfg.num_envs  # what a finished run trained
    agreement = reward_agreement(trainer, states, len(runs))
    probed = None if sample_actions else probe_runs(trainer, states, runs)  # collective where sharded
    actors = host_actors(states)
    if actors is None:
        return {}
    alphas = eval_alphas(cfg, alphas)
    results = {}
    rollout = make_rollout(trainer, sample_actions)
    for i, r in enumerate(runs):
        run = rd.run(r["name"])
        actor = jax.tree.map(lambda x: x[i], actors)
        key = eval_key(r["seed"])
        os.makedirs(run.eval_dir(sample_actions), exist_ok=True)
        if alphas is None:
            parts = [(None, rollout_skills(trainer, actor, key, cfg.eval_skills, alpha=r["alpha"], rollout=rollout))]
        else:
            parts = [(a, rollout_skills(trainer, actor, key, cfg.eval_skills, alpha=a, rollout=rollout))
                     for a in alphas]
        merged = {k: np.concatenate([p[k] for _, p in parts], 0) for k in parts[0][1]}
        save_rollouts(run.rollouts(sample_actions), merged)
        metrics = metrics_from_rollouts(merged, trainer.env.room)
        if alphas is not None:
            metrics["per_alpha"] = {f"{a:g}": metrics_from_rollouts(p, trainer.env.room) for a, p in parts}
        metrics.update({k: float(v[i]) for k, v in agreement.items()})
        if probed is not None:
            rays, (probe_metrics, r_psi, dphi, scorer) = probed[0], probed[1][i]
            metrics.update(probe_metrics)
            plots.probe_figure(run.plot("probe"), rays, r_psi, dphi, probe_metrics["probe_alpha"], probe_metrics,
                               scorer=scorer, unit_z=reward_scale.unit_z(trainer.scale_mode),
                               title=f"{cfg.method} {r['name']}")
        # evaluated at several alphas, the top-level numbers pool them: no alpha of its own is claimed
        pooled = {"alpha": None, "pooled_over_alphas": [float(a) for a in alphas]} if alphas is not None else {
            "alpha": r["alpha"]}
        metrics.update({"env": cfg.env, "method": cfg.method, "seed": r["seed"], **pooled,
                        **({"budget": r["budget"]} if "budget" in r else {}),
                        **({"settings": r["settings"]} if "settings" in r else {}),
                        "steps": int(trained_steps), "configured_steps": cfg.steps})
        metrics["actions"] = "sampled" if sample_actions else "mean"
        path = run.eval_metrics(sample_actions)
        write_json(path, keep_earlier_alphas(path, metrics, cfg.eval_skills))
        # runs of a method with one run per alpha differ only by alpha, so the title names it (as the run name does)
        run_alpha = r["alpha"] if trainer.method.alpha_axis else None
        shown = [a if a is not None else run_alpha for a, _ in parts]
        titles = [cfg.method if a is None else f"{cfg.method} alpha={a:g}" for a in shown]
        box = [p["box_xy"] for _, p in parts] if "box_xy" in merged else None
        plots.skills_figure(run.plot("skills_sampled" if sample_actions else "skills"),
                            [(t, p["agent_xy"], p["z"]) for t, (_, p) in zip(titles, parts)], trainer.env.room, box)
        plots.curves_figure(run.plot("curves"), run.read_metrics(), series=run.read_episodes(),
                            session_steps=[(s + 1) * cfg.num_envs for s in trainer.feedback_steps])
        results[r["name"]] = metrics
    return results


def keep_earlier_alphas(path: str, metrics: dict, skills: int) -> dict:
    """`metrics` with the per-alpha entries of the evaluation already at `path` that this one did not
    redo, where both evaluated the same checkpoint the same way (seed, steps trained and configured,
    `eval_skills`, action mode).

    The experiments evaluate one group at several alpha sets (nav2d_alpha, then the generalisation
    grid); without this each would overwrite the last one's table, and a group's stored evaluation would
    hold only the set evaluated last. The rollouts and the top-level metrics stay this evaluation's own.
    """
    if "per_alpha" not in metrics:
        return metrics
    metrics = {**metrics, "eval_skills": skills}
    try:
        with open(path) as f:
            old = json.load(f)
    except (OSError, ValueError):
        return metrics  # none yet, or unreadable: nothing to keep
    same = all(old.get(k) == metrics.get(k) for k in ("steps", "configured_steps", "actions", "seed"))
    if not same or old.get("eval_skills", skills) != skills or not isinstance(old.get("per_alpha"), dict):
        return metrics  # another checkpoint or another kind of evaluation: stale, dropped
    kept = {a: m for a, m in old["per_alpha"].items() if a not in metrics["per_alpha"]}
    return {**metrics, "per_alpha": {**kept, **metrics["per_alpha"]}}
