"""Benchmark: env-steps/s of Hazard-Room and Push-Room per robot, 1 env and a batch of envs.

Each timed call is one jitted `lax.scan` of `--steps-per-call` env steps (random actions) over
`vmap`ped envs, after one warm-up call; compile time (XLA's, of the lowered program) is reported
apart. `--compile-workers 4` compiles the rows side by side first: on a GPU the slow robots take a
minute each to compile and seconds to time. Prints a table and writes JSON to `--out`. The
physics is what training steps: the robot's own integrator and the room presets' line-search cap of
8 (`hasd_jax.presets.ROOM_LS_ITERATIONS`); `--ls-iterations 50` is MuJoCo's default.

    python -m benchmarks.bench_rooms --out /tmp/bench_rooms.json               # GPU: all robots, 1 and 256 envs
    python -m benchmarks.bench_rooms --quick --out /tmp/bench_rooms.json       # CPU smoke: Point and Car, 1 and 16 envs
    python -m benchmarks.bench_rooms --robots racecar ant --integrator euler --out /tmp/euler.json   # RK4's cost
    python -m benchmarks.bench_rooms --robots car doggo --ls-iterations 50 --out /tmp/mujoco_default.json   # the cap's saving
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from envs_mjx import make  # noqa: E402
from envs_mjx.rooms.room import INTEGRATORS, ROBOTS  # noqa: E402
from hasd_jax.presets import ROOM_LS_ITERATIONS  # noqa: E402

ROOMS = ("hazard_room", "push_room")


def make_rollout(env, num_envs: int, steps: int, step_fn=None):
    """A jitted (states, key) -> (states, key) running `steps` vmapped env steps (of `step_fn`,
    default `env.step`)."""
    step = jax.vmap(step_fn or env.step)

    def one(carry, _):
        states, key = carry
        key, sub = jax.random.split(key)
        actions = jax.random.uniform(sub, (num_envs, env.action_size), minval=-1.0, maxval=1.0)
        return (step(states, actions), key), None

    @jax.jit
    def rollout(states, key):
        (states, key), _ = jax.lax.scan(one, (states, key), None, length=steps)
        return states, key

    return rollout


def prepare(name: str, num_envs: int, steps: int, env_kwargs: dict[str, Any]):
    """(env, first states, jitted rollout) of one row; nothing compiled yet."""
    env = make(name, **env_kwargs)
    states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), num_envs))
    return env, states, make_rollout(env, num_envs, steps)


def compile_row(row) -> tuple[Any, float]:
    """XLA-compile one prepared row; (executable, seconds). Threads may run these side by side:
    XLA compiles outside the GIL, and the slow robots take a minute each."""
    _, states, rollout = row
    t0 = time.perf_counter()
    compiled = rollout.lower(states, jax.random.PRNGKey(1)).compile()
    return compiled, time.perf_counter() - t0


def time_row(name: str, num_envs: int, steps: int, calls: int, row, compiled, compile_s: float) -> dict[str, Any]:
    """One warm-up call, then `calls` timed calls; env-steps/s counts every env of the batch."""
    env, states, _ = row
    key = jax.random.PRNGKey(1)
    states, key = compiled(states, key)
    jax.block_until_ready(states.obs)
    t0 = time.perf_counter()
    for _ in range(calls):
        states, key = compiled(states, key)
    jax.block_until_ready(states.obs)
    run_s = time.perf_counter() - t0
    finite = bool(jnp.isfinite(states.obs).all())
    return {
        "env": name,
        "num_envs": num_envs,
        "steps_per_call": steps,
        "calls": calls,
        "compile_s": round(compile_s, 2),
        "run_s": round(run_s, 4),
        "env_steps_per_s": round(num_envs * steps * calls / run_s, 1),
        "ms_per_call": round(1000 * run_s / calls, 3),
        "physics_dt": float(env.mj_model.opt.timestep),
        "substeps": env.substeps,
        "finite": finite,
    }


def bench_one(name: str, num_envs: int, steps: int, calls: int, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """Compile one row, then time it."""
    row = prepare(name, num_envs, steps, env_kwargs)
    compiled, compile_s = compile_row(row)
    return time_row(name, num_envs, steps, calls, row, compiled, compile_s)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="JSON output path")
    p.add_argument("--quick", action="store_true", help="CPU-sized: Point and Car, 1 and 16 envs, 2 calls")
    p.add_argument("--robots", nargs="+", default=None, choices=ROBOTS)
    p.add_argument("--rooms", nargs="+", default=list(ROOMS), choices=ROOMS)
    p.add_argument("--num-envs", nargs="+", type=int, default=None)
    p.add_argument("--steps-per-call", type=int, default=10)
    p.add_argument("--calls", type=int, default=None)
    p.add_argument("--substeps", type=int, default=None, help="physics steps per env step (default 10)")
    p.add_argument("--timestep", type=float, default=None, help="physics dt override (default: the robot's)")
    p.add_argument("--integrator", default=None, choices=sorted(INTEGRATORS),
                   help="integrator override (default: the robot's; Racecar and Ant use RK4)")
    p.add_argument("--solver-iterations", type=int, default=None,
                   help="MuJoCo opt.iterations override (default 100; see benchmarks/rooms_solver.py)")
    p.add_argument("--compile-workers", type=int, default=1,
                   help="compile this many rows side by side (threads) before timing them one by one; "
                        "compile_s is then each row's compile under that contention")
    p.add_argument("--unroll", action="store_true", help="unroll the physics substeps (no while loop)")
    p.add_argument("--ls-iterations", type=int, default=ROOM_LS_ITERATIONS,
                   help=f"MuJoCo opt.ls_iterations (default {ROOM_LS_ITERATIONS}, the room presets' cap; "
                        "50 is MuJoCo's own)")
    args = p.parse_args(argv)

    robots = args.robots or (["point", "car"] if args.quick else list(ROBOTS))
    num_envs = args.num_envs or ([1, 16] if args.quick else [1, 256])
    calls = args.calls or (2 if args.quick else 10)
    env_kwargs: dict[str, Any] = {}
    if args.substeps is not None:
        env_kwargs["substeps"] = args.substeps
    if args.timestep is not None:
        env_kwargs["timestep"] = args.timestep
    if args.integrator is not None:
        env_kwargs["integrator"] = args.integrator
    if args.unroll:
        env_kwargs["unroll_substeps"] = True
    if args.compile_workers < 1:
        p.error("--compile-workers must be at least 1")
    for name in ("solver_iterations", "ls_iterations"):
        value = getattr(args, name)
        if value is not None:
            if value < 1:
                p.error(f"--{name.replace('_', '-')} must be at least 1")
            env_kwargs[name] = value

    dev = jax.devices()[0]
    results = []

    def write() -> None:  # after every row, so a call cut by its timeout keeps the rows it timed
        out = {
            "command": "python -m benchmarks.bench_rooms " + " ".join(argv if argv is not None else sys.argv[1:]),
            "device": {"platform": dev.platform, "kind": dev.device_kind, "count": jax.device_count()},
            "jax": jax.__version__,
            "env_kwargs": env_kwargs,
            "results": results,
        }
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(out, f, indent=2)

    header = f"{'env':<22}{'envs':>6}{'compile s':>11}{'ms/call':>10}{'env-steps/s':>14}"
    print(f"device: {dev.platform} {dev.device_kind}  ({args.steps_per_call} env steps per call)")
    print(header)
    plan = [(f"{room}_{robot}", n) for room in args.rooms for robot in robots for n in num_envs]

    def report(r: dict[str, Any]) -> None:
        results.append(r)
        print(f"{r['env']:<22}{r['num_envs']:>6}{r['compile_s']:>11.1f}{r['ms_per_call']:>10.2f}"
              f"{r['env_steps_per_s']:>14,.0f}" + ("" if r["finite"] else "  NaN!"), flush=True)
        write()

    if args.compile_workers == 1:
        for name, n in plan:
            report(bench_one(name, n, args.steps_per_call, calls, env_kwargs))
    else:  # compile every row side by side, then time them one at a time (nothing else on the device)
        from concurrent.futures import ThreadPoolExecutor

        rows = [prepare(name, n, args.steps_per_call, env_kwargs) for name, n in plan]
        with ThreadPoolExecutor(args.compile_workers) as pool:
            compiled = list(pool.map(compile_row, rows))  # all of them before any timing: no compile beside a timed row
        for (name, n), row, (exe, compile_s) in zip(plan, rows, compiled):
            report(time_row(name, n, args.steps_per_call, calls, row, exe, compile_s))
    print(f"wrote {args.out}")
    return 0 if all(r["finite"] for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
