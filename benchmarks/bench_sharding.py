"""Throughput of a Nav2D alpha grid (HaSD, seeds x alphas vmapped) with its run axis sharded over
1..all local devices (hasd_jax/sharding.py), beside the unsharded one-device path.

    python -m benchmarks.bench_sharding --out results/bench/sharding_nav2d.json        # a multi-GPU host
    XLA_FLAGS=--xla_force_host_platform_device_count=4 python -m benchmarks.bench_sharding \
        --preset quick --seeds 2 --alphas 0,1 --steps 50 --devices 1,4 --set sac.hidden=(16,16)   # CPU smoke

Per layout: compile and fill the buffer past the first update, compile the timed chunk length, then
time one chunk of `steps` scan steps. Reported: env-steps/s per run and in all (real runs only, the
padding copies are not counted), and runs/hour = all env-steps/s / the preset's steps per run.
On forced CPU host devices the numbers say only that the code runs: the "devices" share the same
cores, so the JSON carries a note saying so.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import jax

from hasd_jax import sharding
from hasd_jax.overrides import parse_numbers, parse_overrides
from hasd_jax.config import make_config
from hasd_jax.train import make_trainer, run_inputs


def time_layout(cfg, devices: int | None, steps: int) -> dict:
    """Env-steps/s of `steps` scan steps of every run, the runs sharded over `devices` (None: the
    unsharded path)."""
    tr = make_trainer(cfg)
    shards = sharding.make_run_sharding(devices, cfg.num_runs)
    init, chunk, inputs = sharding.programs(tr, run_inputs(cfg), shards)
    t = time.perf_counter()
    states = init(inputs)
    warm = tr.update_start  # whole episodes, so the chunks take the episode scan
    steps = max(1, round(steps / tr.horizon)) * tr.horizon
    states, _ = chunk(states, 0, warm)  # up to the first update (also compiles)
    jax.block_until_ready(states)
    states, _ = chunk(states, warm, steps)  # compile the timed length
    jax.block_until_ready(states)
    setup = time.perf_counter() - t
    t = time.perf_counter()
    states, _ = chunk(states, warm + steps, steps)
    jax.block_until_ready(states)
    dt = time.perf_counter() - t
    per_run = steps * cfg.num_envs / dt
    total = per_run * cfg.num_runs
    return {"devices": 0 if shards is None else shards.num_devices, "sharded": shards is not None,
            "runs": cfg.num_runs,
            "padded_runs": cfg.num_runs if shards is None else shards.padded, "scan_steps": steps,
            "env_steps_per_s_per_run": per_run, "env_steps_per_s_total": total,
            "runs_per_hour": total / cfg.steps * 3600, "seconds_timed": dt, "seconds_compile_and_warmup": setup}


def device_counts(text: str) -> list[int]:
    """'1,2,4,8' (those above the visible count dropped) or 'all' = 1, 2, 4, ... and every device."""
    n = len(jax.devices())
    if text == "all":
        out = [d for d in (1, 2, 4, 8, 16, 32, 64) if d < n] + [n]
    else:
        out = [int(x) for x in text.split(",") if x and int(x) <= n]
    return sorted(set(out))


def main(preset: str = "paper", seeds: int = 5, alphas: tuple[float, ...] = (0.0, 0.1, 0.2, 0.5, 1.0),
         steps: int = 2000, devices: str = "all", baseline: bool = True, out: str | None = None,
         overrides: dict | None = None) -> dict:
    cfg = make_config("nav2d", "hasd", preset, seeds=seeds, alphas=tuple(alphas),
                      **{"sac.learning_starts": 1000, **(overrides or {})})
    rows = []
    layouts = ([None] if baseline else []) + device_counts(devices)
    for d in layouts:
        row = time_layout(cfg, d, steps)
        rows.append(row)
        print(f"devices={row['devices'] or 'unsharded':>9}  runs={row['runs']} (padded {row['padded_runs']})  "
              f"{row['env_steps_per_s_total']:10.0f} env-steps/s total  {row['runs_per_hour']:8.2f} runs/h  "
              f"[{jax.devices()[0].device_kind}]", flush=True)
    base = next((r for r in rows if r["devices"] == 1), rows[0])
    for r in rows:
        r["speedup_vs_1_device"] = r["env_steps_per_s_total"] / base["env_steps_per_s_total"]
    res = {"bench": "nav2d alpha grid, run axis sharded over devices", "env": "nav2d", "method": "hasd",
           "preset": preset, "seeds": seeds, "alphas": list(alphas), "num_envs": cfg.num_envs,
           "steps_per_run": cfg.steps, "overrides": {k: str(v) for k, v in (overrides or {}).items()},
           "backend": jax.default_backend(), "device_kind": jax.devices()[0].device_kind,
           "visible_devices": len(jax.devices()), "processes": jax.process_count(), "jax": jax.__version__,
           "rows": rows}
    if jax.default_backend() == "cpu":
        res["note"] = ("CPU run: forced host devices share the same cores, so these numbers only show that "
                       "the code runs; measure on a multi-GPU host")
    if out:
        os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
        with open(out, "w") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="paper")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--alphas", default="0,0.1,0.2,0.5,1")
    p.add_argument("--steps", type=int, default=2000, help="timed scan steps per layout")
    p.add_argument("--devices", default="all", help="'all' or a list such as 1,2,4,8")
    p.add_argument("--no-baseline", action="store_true", help="skip the unsharded one-device path")
    p.add_argument("--set", nargs="*", default=(), help="config overrides, e.g. sac.hidden=(16,16)")
    p.add_argument("--out", default=None)
    a = p.parse_args()
    sharding.maybe_initialize_distributed()
    main(a.preset, a.seeds, parse_numbers(a.alphas, "alphas"), a.steps, a.devices, not a.no_baseline, a.out,
         parse_overrides(tuple(a.set), "hasd", "nav2d"))
