"""Evaluation: skill rollouts, coverage, alignment, Pareto fronts and hypervolume, and a trained group's
evaluation into its run directory (eval/, plots/; docs/design.md).

Metrics are computed from `rollouts.npz` alone (plus the env's RoomSpec), so they can be recomputed
for any saved run.
"""
from __future__ import annotations

import json
import os
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from envs_mjx.core import RoomSpec
from hasd_jax import plots, preference, probe, reward_scale, sharding, tqc
from hasd_jax.config import TrainConfig
from hasd_jax.methods import get_method
from hasd_jax.rundir import RunDir, write_json
from hasd_jax.train import Trainer, run_config

Rollout = Callable[[Any, jax.Array, jax.Array, jax.Array], dict]


def make_rollout(trainer: Trainer, sample_actions: bool = False) -> Rollout:
    """The jitted rollout of `trainer`'s env and policy: (actor_params, key, z, alpha) -> arrays.

    Build it once per trainer and pass it to `rollout_skills`, so every run and alpha of a group
    reuses one compilation. `sample_actions` draws from the policy instead of taking its mean
    action (LSD's convention): Nav2D's heading wraps at a0 = +-1, where a wide Gaussian's samples and
    its mean can point opposite ways, so the two can tell different stories about a skill.
    """
    return jax.jit(lambda params, key, z, alpha: _rollout(trainer, params, key, z, alpha, trainer.horizon,
                                                          sample_actions))


def rollout_skills(trainer: Trainer, actor_params: Any, key: jax.Array, num: int, alpha: float | None = None,
                   z: jax.Array | None = None, rollout: Rollout | None = None) -> dict[str, np.ndarray]:
    """Roll out `num` skills z ~ N(0, I) with the mean action for one episode each.

    Returns xy (num, T+1, 2) of the coverage object (agent, or box in Push-Room), agent_xy, z,
    alpha (num,), gt_reward (num, T), cost (num, T) and box_xy where the env has a box.
    """
    kz, kr = jax.random.split(key)
    if z is None:
        z = trainer.sample_z(kz, (num, trainer.cfg.skill.z_dim))
    a = jnp.full((num,), 0.0 if alpha is None else alpha, jnp.float32)
    rollout = rollout or make_rollout(trainer)
    return jax.device_get(rollout(actor_params, kr, z, a))


# On CPU, skills roll out in vmapped batches of this many. jaxlib 0.10's CPU Cholesky (LAPACK potrf)
# splits a large batch over the intra-op thread pool and waits for the pieces; MJX runs two of them
# at once, and on a 2-thread pool both waiters hold the threads their pieces need. Doggo deadlocked
# at 128 envs and ran at 96 on this project's 2-core machine (docs/fidelity.md, platform notes).
CPU_ROLLOUT_BATCH = 64


def rollout_batch(num: int) -> int:
    """The vmapped batch of an evaluation rollout: all `num` skills at once on an accelerator, chunks
    of CPU_ROLLOUT_BATCH (run one after another inside the same program) on CPU."""
    return min(num, CPU_ROLLOUT_BATCH) if jax.default_backend() == "cpu" else num


def _rollout(trainer: Trainer, actor_params, key, z, alpha, T, sample_actions: bool = False):
    env = trainer.env

    def one(k, zi, ai):
        s0 = env.reset(k)
        step_keys = jax.random.split(jax.random.fold_in(k, 1), T)

        def body(s, kt):
            obs = trainer.policy_obs(s.obs, zi, ai)
            action = tqc.act(trainer.sac_m, actor_params, obs, kt if sample_actions else None)
            s = env.step(s, action)
            out = {"pos": s.info["pos"], "reward": s.reward, "cost": s.info["cost"]}
            if "box" in s.info:
                out["box"] = s.info["box"]
            return s, out

        _, traj = jax.lax.scan(body, s0, step_keys)
        first = {"pos": s0.info["pos"][None]}
        if "box" in s0.info:
            first["box"] = s0.info["box"][None]
        res = {
            "agent_xy": jnp.concatenate([first["pos"], traj["pos"]], 0),
            "gt_reward": traj["reward"],
            "cost": traj["cost"],
        }
        if "box" in traj:
            res["box_xy"] = jnp.concatenate([first["box"], traj["box"]], 0)
        return res

    keys = jax.random.split(key, z.shape[0])
    out = jax.lax.map(lambda args: one(*args), (keys, z, alpha), batch_size=rollout_batch(z.shape[0]))
    out["xy"] = out.get("box_xy", out["agent_xy"]) if trainer.env.room.coverage_key == "box" else out["agent_xy"]
    out["z"] = z
    out["alpha"] = alpha
    return out


def coverage_bins(xy: np.ndarray, room: RoomSpec) -> int:
    """Distinct bin_size x bin_size bins visited by any skill at any step."""
    pts = np.asarray(xy, np.float64).reshape(-1, 2)
    cells = np.floor(pts / room.bin_size).astype(np.int64)
    return int(len(np.unique(cells, axis=0)))


def metrics_from_rollouts(r: dict[str, np.ndarray], room: RoomSpec) -> dict[str, float]:
    """coverage, coverage_norm, alignment (mean GT return), alignment_norm, hazard_rate."""
    cov = coverage_bins(r["xy"], room)
    ret = np.asarray(r["gt_reward"], np.float64).sum(-1)
    lo, hi = room.alignment_bounds
    out = {
        "coverage": cov,
        "coverage_norm": cov / room.bins_in_room(),
        "alignment": float(ret.mean()),
        "alignment_norm": float((ret.mean() - lo) / (hi - lo)),
        "alignment_std": float(ret.std()),
        "hazard_rate": float(np.asarray(r["cost"]).mean()),
        "skills_in_hazard": float((np.asarray(r["cost"]).sum(-1) > 0).mean()),
        "num_skills": int(ret.shape[0]),
    }
    if "agent_xy" in r and room.coverage_key == "box":
        out["agent_coverage"] = coverage_bins(r["agent_xy"], room)
    return out


def save_rollouts(path: str, r: dict[str, np.ndarray]) -> None:
    """Write rollouts.npz atomically (tmp file + rename)."""
    keep = {k: np.asarray(v, np.float32) for k, v in r.items() if k in
            ("xy", "agent_xy", "z", "alpha", "gt_reward", "cost", "box_xy")}
    tmp = path + ".tmp.npz"
    np.savez_compressed(tmp, **keep)
    os.replace(tmp, path)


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
# Pareto front and hypervolume (maximisation of both objectives)
def pareto_mask(points: Sequence[Sequence[float]]) -> np.ndarray:
    """Which points no other point dominates."""
    p = np.asarray(points, np.float64).reshape(-1, 2)
    return np.asarray([not np.any(np.all(p >= q, axis=1) & np.any(p > q, axis=1)) for q in p], bool)


def pareto_front(points: Sequence[Sequence[float]]) -> np.ndarray:
    """Non-dominated points, sorted by the first objective."""
    p = np.asarray(points, np.float64).reshape(-1, 2)
    front = np.unique(p[pareto_mask(p)], axis=0)
    return front[np.argsort(front[:, 0])]


def hypervolume_2d(points: Sequence[Sequence[float]], reference: tuple[float, float] = (0.0, 0.0)) -> float:
    """Exact 2-D hypervolume dominated by `points` above `reference` (both maximised)."""
    p = np.asarray(points, np.float64).reshape(-1, 2)
    p = p[np.all(p > np.asarray(reference), axis=1)]
    if len(p) == 0:
        return 0.0
    front = pareto_front(p)  # ascending x => descending y
    # sweep from the largest x down: each point adds a rectangle to the previous y level
    hv, prev_y = 0.0, reference[1]
    for x, y in front[::-1]:
        if y > prev_y:
            hv += (x - reference[0]) * (y - prev_y)
            prev_y = y
    return float(hv)


# -------------------------------------------------------------------------------------------
# A trained group's evaluation, written into its run directory
def eval_key(seed: int) -> jax.Array:
    """The key a run of this seed draws its evaluated skills from, so that every tool that rolls out a
    run's skills again (the alpha grid, the frames) shows the same ones."""
    return jax.random.PRNGKey(10_000 + seed)


def eval_alphas(cfg: TrainConfig, alphas: tuple[float, ...] | None) -> tuple[float, ...] | None:
    """The alphas `evaluate_group` rolls out: those asked, else an alpha-input method's training set,
    else None (each run at its own alpha)."""
    if alphas is not None:
        return tuple(alphas)
    return tuple(cfg.alpha_set) if get_method(cfg.method).alpha_input else None


def host_actors(states: Any) -> Any | None:
    """Every run's actor as host arrays, or None on a process that does not write. A sharded
    state's shards may sit on other hosts, and gathering them is collective: every process calls this."""
    actors = states.sac.actor
    if sharding.is_sharded(actors):
        actors = sharding.to_host(actors)
        if not sharding.is_writer():
            return None
    return actors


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
        metrics.update({"env": cfg.env, "method": cfg.method, "seed": r["seed"], "alpha": r["alpha"],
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
        plots.curves_figure(run.plot("curves"), run.read_metrics())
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
