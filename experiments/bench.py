"""Throughput of the full HaSD training step beside a bare TQC update loop in the same process.

The ratio (critic updates/s inside the full step) / (bare critic updates/s) is the figure that
transfers between cards; absolute numbers are reported with the device they ran on.

    python -m experiments.bench --runs 1,5,25 --steps 2000 --out results/bench/nav2d.json
"""
from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp

from hasd_jax import tqc
from hasd_jax.config import make_config
from hasd_jax.train import make_trainer, run_keys_and_alphas


def bare_tqc(cfg, obs_dim: int, act_dim: int, runs: int, updates: int) -> float:
    """Critic+actor updates/s of `update_block` alone on fixed random batches (the ceiling)."""
    m = tqc.make_sac(cfg.sac, act_dim)
    B, U = cfg.sac.batch_size, cfg.sac.utd
    keys = jax.random.split(jax.random.PRNGKey(0), runs)
    states = jax.vmap(lambda k: tqc.init_sac(m, k, obs_dim, act_dim, 0.0))(keys)
    batch = {"obs": jnp.ones((U, B, obs_dim)), "next_obs": jnp.ones((U, B, obs_dim)), "action": jnp.zeros((U, B, act_dim))}
    rewards = jnp.zeros((U, B))
    steps = max(1, updates // U)

    @jax.jit
    def loop(states, key):
        def body(s, k):
            s = jax.vmap(lambda si, ki: tqc.update_block(m, si, batch, rewards, ki, cfg.sac.policy_delay)[0])(
                s, jax.random.split(k, runs))
            return s, None

        return jax.lax.scan(body, states, jax.random.split(key, steps))[0]

    jax.block_until_ready(loop(states, jax.random.PRNGKey(1)))
    t = time.perf_counter()
    jax.block_until_ready(loop(states, jax.random.PRNGKey(2)))
    return steps * U * runs / (time.perf_counter() - t)


def full_step(env: str, method: str, runs: int, steps: int, preset: str = "paper", **overrides) -> dict:
    """Env-steps/s of the whole training step (env, buffer, phi, reward model, UTD updates)."""
    seeds = runs
    cfg = make_config(env, method, preset, seeds=seeds, **{"sac.learning_starts": 1000, **overrides})
    tr = make_trainer(cfg)
    init, chunk = tr.jitted()
    states = init(*run_keys_and_alphas(cfg))
    warm = tr.update_start + 10
    states, _ = chunk(states, 0, warm)  # fill past learning_starts (also compiles)
    jax.block_until_ready(states)
    states, _ = chunk(states, warm, steps)  # compile the timed length
    jax.block_until_ready(states)
    t = time.perf_counter()
    states, _ = chunk(states, warm + steps, steps)
    jax.block_until_ready(states)
    dt = time.perf_counter() - t
    sps = steps * cfg.num_envs / dt
    return {"env": env, "method": method, "runs": runs, "num_envs": cfg.num_envs, "env_steps_per_s_per_run": sps,
            "env_steps_per_s_total": sps * runs, "critic_updates_per_s_total": steps * cfg.sac.utd * runs / dt,
            "cfg": cfg, "obs_dim": tr.policy_obs_dim, "act_dim": tr.act_dim}


def main(env: str = "nav2d", runs: list[int] = (1,), steps: int = 2000, out: str | None = None,
         method: str = "hasd", preset: str = "paper") -> list[dict]:
    rows = []
    dev = str(jax.devices()[0])
    for r in runs:
        res = full_step(env, method, r, steps, preset)
        cfg = res.pop("cfg")
        ceiling = bare_tqc(cfg, res.pop("obs_dim"), res.pop("act_dim"), r, steps * cfg.sac.utd)
        res.update(bare_tqc_updates_per_s=ceiling, ratio_to_bare=res["critic_updates_per_s_total"] / ceiling,
                   device=dev, backend=jax.default_backend(), preset=preset)
        rows.append(res)
        print(f"{env} {method} runs={r:4d}  {res['env_steps_per_s_per_run']:9.0f} env-steps/s/run  "
              f"{res['critic_updates_per_s_total']:9.0f} updates/s total  bare {ceiling:9.0f}  "
              f"ratio {res['ratio_to_bare']:.2f}  [{dev}]", flush=True)
    if out:
        os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
        with open(out, "w") as f:
            json.dump(rows, f, indent=2)
    return rows


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--env", default="nav2d")
    p.add_argument("--method", default="hasd")
    p.add_argument("--preset", default="paper")
    p.add_argument("--runs", default="1")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--out", default=None)
    a = p.parse_args()
    main(a.env, [int(x) for x in a.runs.split(",")], a.steps, a.out, a.method, a.preset)
