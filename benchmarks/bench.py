"""Throughput of the full training step beside a bare TQC update loop in the same process.

The ratio (critic updates/s inside the full step) / (bare critic updates/s at the same batch and
run count) is the figure that transfers between cards; absolute numbers are reported with the
device they ran on. `make bench` runs the whole list in one process:

- the bare-TQC ceiling and the full Nav2D HaSD step (paper preset) at 1, 5, 25 and 125 vmapped runs,
  with the state memory per run and the largest run batch that fits the card;
- the same step through the general per-step path (per-step conds), for the gain of the episode scan;
- the `fast` preset (`presets.FAST_ENVS` envs per run, batches as many times larger);
- Hazard-Room Point's full HaSD step (paper preset) at 1 and 256 envs per run.

    python -m benchmarks.bench --out results/bench/bench.json            # the full list (GPU)
    python -m benchmarks.bench --runs 1 --steps 150 --no-rooms --out /tmp/b.json   # CPU smoke
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from hasd_jax import tqc
from hasd_jax.config import hyper, make_config
from hasd_jax.train import make_trainer, run_inputs


def bare_tqc_loop(cfg, obs_dim: int, act_dim: int, runs: int, updates: int):
    """The jitted bare `update_block` loop, its inputs (the runs' SAC states and one fixed random batch
    per run) and its critic updates per call.

    The batch is an input of the compiled loop, not a constant in it: XLA folds a constant batch into
    the networks (a dot with a broadcast operand becomes a reduction), which no sampled batch allows, so
    a ceiling built on one would count fewer kernels than any real step can."""
    m = tqc.make_sac(cfg.sac, act_dim)
    hp = hyper(cfg).sac  # the run's SAC settings as arrays, as the full step reads them
    B, U = cfg.sac.batch_size, cfg.sac.utd
    k_init, k_obs, k_next, k_act, k_rew = jax.random.split(jax.random.PRNGKey(0), 5)
    sac = jax.vmap(lambda k: tqc.init_sac(m, hp, k, obs_dim, act_dim))(jax.random.split(k_init, runs))
    batch = {"obs": jax.random.normal(k_obs, (runs, U, B, obs_dim)),
             "next_obs": jax.random.normal(k_next, (runs, U, B, obs_dim)),
             "action": jax.random.uniform(k_act, (runs, U, B, act_dim), minval=-1.0, maxval=1.0)}
    rewards = 0.1 * jax.random.normal(k_rew, (runs, U, B))
    steps = max(1, updates // U)

    @jax.jit
    def loop(inputs, key):
        sac, batch, rewards = inputs

        def body(s, k):
            s = jax.vmap(lambda si, bi, ri, ki: tqc.update_block(m, hp, si, bi, ri, ki, cfg.sac.policy_delay)[0])(
                s, batch, rewards, jax.random.split(k, runs))
            return s, None

        return jax.lax.scan(body, sac, jax.random.split(key, steps))[0]

    return loop, (sac, batch, rewards), steps * U * runs


def bare_tqc(cfg, obs_dim: int, act_dim: int, runs: int, updates: int) -> float:
    """Critic updates/s of `update_block` alone on fixed random batches (the ceiling)."""
    loop, states, total = bare_tqc_loop(cfg, obs_dim, act_dim, runs, updates)
    jax.block_until_ready(loop(states, jax.random.PRNGKey(1)))
    t = time.perf_counter()
    jax.block_until_ready(loop(states, jax.random.PRNGKey(2)))
    return total / (time.perf_counter() - t)


def _tree_bytes(tree) -> int:
    return int(sum(np.prod(x.shape) * x.dtype.itemsize for x in jax.tree.leaves(tree)))


def prepared_step(env: str, method: str, runs: int, steps: int, preset: str = "paper", per_step_path: bool = False,
                  **overrides):
    """The trainer's jitted chunk and its states filled past the learning start: what `full_step` times.

    Returns (cfg, trainer, chunk, states, steps, n): `steps` rounded to whole episodes, `n` the timed length."""
    cfg = make_config(env, method, preset, seeds=runs, **{"sac.learning_starts": 1000, **overrides})
    tr = make_trainer(cfg)
    T = tr.horizon
    steps = max(1, round(steps / T)) * T
    n = steps - 1 if per_step_path else steps
    init, chunk = tr.jitted()
    states = init(run_inputs(cfg))
    states, _ = chunk(states, 0, tr.update_start)  # fill past learning_starts
    jax.block_until_ready(states)
    return cfg, tr, chunk, states, steps, n


def full_step(env: str, method: str, runs: int, steps: int, preset: str = "paper", per_step_path: bool = False,
              **overrides) -> dict:
    """Env-steps/s of the whole training step (env, buffer, phi, reward model, UTD updates).

    `steps` (scan steps) is rounded to whole episodes; `per_step_path` times one step fewer, which
    sends the chunk through the general path with its per-step conds.
    """
    cfg, tr, chunk, states, steps, n = prepared_step(env, method, runs, steps, preset, per_step_path, **overrides)
    state_bytes = _tree_bytes(states)
    t = time.perf_counter()
    states, _ = chunk(states, tr.update_start, n)  # compile the timed length (and run it once)
    jax.block_until_ready(states)
    compile_and_first = time.perf_counter() - t
    t = time.perf_counter()
    states, _ = chunk(states, tr.update_start + steps, n)
    jax.block_until_ready(states)
    dt = time.perf_counter() - t
    sps = n * cfg.num_envs / dt
    mem = jax.devices()[0].memory_stats() or {}
    return {"env": env, "method": method, "preset": preset, "runs": runs, "num_envs": cfg.num_envs,
            "batch_size": cfg.sac.batch_size, "utd": cfg.sac.utd, "path": "per-step" if per_step_path else "episode",
            "env_steps_per_s_per_run": sps, "env_steps_per_s_total": sps * runs,
            "critic_updates_per_s_total": n * cfg.sac.utd * runs / dt, "compile_plus_first_s": compile_and_first,
            "timed_s": dt,
            "state_mb_per_run": state_bytes / runs / 2**20, "peak_device_mb": mem.get("peak_bytes_in_use", 0) / 2**20,
            "device_limit_mb": mem.get("bytes_limit", 0) / 2**20, "cfg": cfg, "obs_dim": tr.policy_obs_dim,
            "act_dim": tr.act_dim}


def bench_row(env: str, method: str, runs: int, steps: int, preset: str, ceilings: dict, **kw) -> dict:
    res = full_step(env, method, runs, steps, preset, **kw)
    cfg = res.pop("cfg")
    obs_dim, act_dim = res.pop("obs_dim"), res.pop("act_dim")
    ck = (env, preset, runs, cfg.sac.batch_size)
    if ck not in ceilings:
        ceilings[ck] = bare_tqc(cfg, obs_dim, act_dim, runs, max(400, steps) * cfg.sac.utd)
    ceiling = ceilings[ck]
    res.update(bare_tqc_updates_per_s=ceiling, ratio_to_bare=res["critic_updates_per_s_total"] / ceiling,
               ceiling_env_steps_per_s_per_run=ceiling / runs / cfg.sac.utd * cfg.num_envs,
               device=str(jax.devices()[0]), device_kind=jax.devices()[0].device_kind, backend=jax.default_backend(),
               prng_impl=jax.config.jax_default_prng_impl, xla_flags=os.environ.get("XLA_FLAGS", ""))
    if res["device_limit_mb"] and res["peak_device_mb"]:
        # peak device memory per run (state + buffers + temporaries); an upper bound on the batch
        res["max_runs_estimate"] = int(0.9 * res["device_limit_mb"] / (res["peak_device_mb"] / runs))
    print(f"{env:<18} {preset:<5} runs={runs:4d} envs={cfg.num_envs:4d} {res['path']:<8} "
          f"{res['env_steps_per_s_per_run']:9.0f} env-steps/s/run  {res['critic_updates_per_s_total']:9.0f} upd/s  "
          f"bare {ceiling:9.0f}  ratio {res['ratio_to_bare']:.2f}  {res['state_mb_per_run']:.0f} MB/run  "
          f"compile {res['compile_plus_first_s']:.0f}s", flush=True)
    return res


ROW_KINDS = ("paper", "per-step", "fast", "rooms-paper", "rooms-256", "rooms-fast")


def main(runs: list[int] = (1, 5, 25, 125), steps: int = 1500, out: str | None = None, method: str = "hasd",
         rooms: bool = True, fast: bool = True, per_step: bool = True, only: tuple[str, ...] = (),
         overrides: dict | None = None) -> list[dict]:
    """Every row in one process; the JSON is rewritten after each row, so a cut run keeps its rows.

    `only` keeps the rows of those kinds (ROW_KINDS), in the usual order: a short job can time
    the rows it needs first. `overrides` (config keys, as `--set`) go to every kept row's config."""
    rows, ceilings = [], {}
    print(f"device: {jax.devices()[0].device_kind} ({jax.default_backend()}), jax {jax.__version__}", flush=True)
    plan = [("paper", "nav2d", r, steps, "paper", {}) for r in runs]
    if per_step:
        plan.append(("per-step", "nav2d", 1, steps, "paper", {"per_step_path": True}))
    if fast:
        plan.append(("fast", "nav2d", 1, max(150, steps // 8), "fast", {}))
    if rooms:
        room_steps = max(200, steps // 5)
        plan += [("rooms-paper", "hazard_room_point", 1, room_steps, "paper", {}),
                 ("rooms-256", "hazard_room_point", 1, room_steps, "paper", {"num_envs": 256}),
                 ("rooms-fast", "hazard_room_point", 1, room_steps, "fast", {})]
    unknown = set(only) - set(ROW_KINDS)
    if unknown:
        raise SystemExit(f"bench: unknown row kind {sorted(unknown)[0]!r}; choose from {', '.join(ROW_KINDS)}")
    plan = [p for p in plan if not only or p[0] in only]
    for kind, env, r, n, preset, kw in plan:
        rows.append({"kind": kind, **bench_row(env, method, r, n, preset, ceilings, **kw, **(overrides or {}))})
        if out:
            os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
            with open(out, "w") as f:
                json.dump({"command": "python -m benchmarks.bench " + " ".join(sys.argv[1:]), "rows": rows}, f,
                          indent=2)
    return rows


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--method", default="hasd")
    p.add_argument("--runs", default="1,5,25,125")
    p.add_argument("--steps", type=int, default=1500, help="timed scan steps (rounded to whole episodes)")
    p.add_argument("--out", default=None)
    p.add_argument("--no-rooms", action="store_true")
    p.add_argument("--no-fast", action="store_true")
    p.add_argument("--no-per-step", action="store_true")
    p.add_argument("--only", default="", help=f"comma-separated row kinds to keep: {', '.join(ROW_KINDS)}")
    p.add_argument("--set", nargs="*", default=(), metavar="KEY=VALUE",
                   help="config overrides for every row, as train's --set (e.g. env.unroll_substeps=True)")
    a = p.parse_args()
    from hasd_jax.overrides import parse_overrides
    from hasd_jax.config import ConfigError

    try:
        main([int(x) for x in a.runs.split(",")], a.steps, a.out, a.method, not a.no_rooms, not a.no_fast,
             not a.no_per_step, tuple(k for k in a.only.split(",") if k),
             parse_overrides(tuple(a.set), a.method, "nav2d"))
    except ConfigError as e:
        raise SystemExit(f"bench: {e}") from None
