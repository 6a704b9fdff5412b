"""Skill rollouts of a trainer's policy: one jitted, vmapped episode per skill z, as host arrays.

`make_rollout` compiles a trainer's rollout once; `rollout_skills` draws skills and runs it;
`eval_key` is the key every tool that rolls out a run's evaluated skills starts from, and
`host_actors` the actors they roll out (gathered from a device mesh where sharded). The arrays go to
`hasd_jax.metrics` for scores and to `hasd_jax.evaluate` for a group's eval/ and plots/.
"""
from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from hasd_jax import sharding, tqc
from hasd_jax.train import Trainer

Rollout = Callable[[Any, jax.Array, jax.Array, jax.Array], dict]

# On CPU, skills roll out in vmapped batches of this many. jaxlib 0.10's CPU Cholesky (LAPACK potrf)
# splits a large batch over the intra-op thread pool and waits for the pieces; MJX runs two of them
# at once, and on a 2-thread pool both waiters hold the threads their pieces need. Doggo deadlocked
# at 128 envs and ran at 96 on this project's 2-core machine (docs/fidelity.md, platform notes).
CPU_ROLLOUT_BATCH = 64


def eval_key(seed: int) -> jax.Array:
    """The key a run of this seed draws its evaluated skills from, so that every tool that rolls out a
    run's skills again (the alpha grid, the frames) shows the same ones."""
    return jax.random.PRNGKey(10_000 + seed)


def host_actors(states: Any) -> Any | None:
    """Every run's actor as host arrays, or None on a process that does not write. A sharded
    state's shards may sit on other hosts, and gathering them is collective: every process calls this."""
    actors = states.sac.actor
    if sharding.is_sharded(actors):
        actors = sharding.to_host(actors)
        if not sharding.is_writer():
            return None
    return actors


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
