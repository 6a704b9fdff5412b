"""Skill rollouts, coverage, alignment, Pareto fronts and hypervolume (DESIGN sections 5 and 6).

Metrics are computed from `rollouts.npz` alone (plus the env's RoomSpec), so they can be recomputed
for any saved run.
"""
from __future__ import annotations

import json
import os
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from envs_mjx.core import RoomSpec
from hasd_jax import tqc


def make_rollout(trainer, sample_actions: bool = False):
    """The jitted rollout of `trainer`'s env and policy: (actor_params, key, z, alpha) -> arrays.

    Build it once per trainer and pass it to `rollout_skills`, so every run and alpha of a group
    reuses one compilation. `sample_actions` draws from the policy instead of taking its mean
    action (LSD's convention): Nav2D's heading wraps at a0 = +-1, where a wide Gaussian's samples and
    its mean can point opposite ways, so the two can tell different stories about a skill.
    """
    return jax.jit(lambda params, key, z, alpha: _rollout(trainer, params, key, z, alpha, trainer.horizon,
                                                          sample_actions))


def rollout_skills(trainer, actor_params, key: jax.Array, num: int, alpha: float | None = None,
                   z: jax.Array | None = None, rollout=None) -> dict[str, np.ndarray]:
    """Roll out `num` skills z ~ N(0, I) with the mean action for one episode each.

    Returns xy (num, T+1, 2) of the coverage object (agent, or box in Push-Room), agent_xy, z,
    alpha (num,), gt_reward (num, T), cost (num, T) and box_xy where the env has a box.
    """
    kz, kr = jax.random.split(key)
    if z is None:
        z = jax.random.normal(kz, (num, trainer.cfg.skill.z_dim))
    a = jnp.full((num,), 0.0 if alpha is None else alpha, jnp.float32)
    rollout = rollout or make_rollout(trainer)
    return jax.device_get(rollout(actor_params, kr, z, a))


# On CPU, skills roll out in vmapped batches of this many. jaxlib 0.10's CPU Cholesky (LAPACK potrf)
# splits a large batch over the intra-op thread pool and waits for the pieces; MJX runs two of them
# at once, and on a 2-thread pool both waiters hold the threads their pieces need. Doggo deadlocked
# at 128 envs and ran at 96 on this project's 2-core machine (README, "Notes on fidelity").
CPU_ROLLOUT_BATCH = 64


def rollout_batch(num: int) -> int:
    """The vmapped batch of an evaluation rollout: all `num` skills at once on an accelerator, chunks
    of CPU_ROLLOUT_BATCH (run one after another inside the same program) on CPU."""
    return min(num, CPU_ROLLOUT_BATCH) if jax.default_backend() == "cpu" else num


def _rollout(trainer, actor_params, key, z, alpha, T, sample_actions: bool = False):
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


def write_json(path: str, obj: Any) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=2, sort_keys=True)
    os.replace(tmp, path)


# -------------------------------------------------------------------------------------------
# Pareto front and hypervolume (maximisation of both objectives)
def pareto_front(points: Sequence[Sequence[float]]) -> np.ndarray:
    """Non-dominated points, sorted by the first objective."""
    p = np.asarray(points, np.float64).reshape(-1, 2)
    keep = []
    for i, q in enumerate(p):
        dominated = np.any(np.all(p >= q, axis=1) & np.any(p > q, axis=1))
        if not dominated:
            keep.append(i)
    front = np.unique(p[keep], axis=0)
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
