"""How few constraint-solver iterations each room x robot can take: speed against fidelity.

MuJoCo's defaults (`iterations=100`, `ls_iterations=50`, tolerance 1e-8) are sized for native
MuJoCo, which stops as soon as the solve converges. MJX runs the same solver as a `while_loop`, and
on a GPU each iteration is a round of small kernels plus a device-to-host check of the loop's
condition, so a contact-rich robot that needs many iterations pays for every one of them; MJX users
(MuJoCo Playground, LocoMuJoCo) cap them at a few. This script measures, per robot and setting:

- the time of one env step (10 physics steps; one env), timed as experiments/bench_rooms.py times it
  (vmapped, as training steps envs: on CPU the caps cost 3-4x more there than in an un-vmapped step,
  although the solve itself uses 0-1 iterations on every robot);
- the solver iterations actually used (MJX's `solver_niter`, mean over the physics steps);
- fidelity against the reference setting (MuJoCo's defaults) on the *same* random action sequences:
  the agent's mean displacement per env step and its final distance from the start (what coverage
  and the teachers read), and the mean xy gap between the two trajectories.

Chaotic robots (Doggo, Ant) diverge pointwise from any perturbation, so the displacement
statistics, not the xy gap, are the fidelity measure there.

    python -m experiments.rooms_solver --robots point car --settings 100/50 4/8 2/4 --out /tmp/solver.json
    python -m experiments.rooms_solver --robots racecar ant --settings 100/50 100/50/euler --out /tmp/int.json
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from envs_mjx.core import make
from envs_mjx.rooms.room import INTEGRATORS, ROBOTS, Room
from experiments import bench_rooms


def _rollout_fn(env: Room):
    """(state, actions [steps, nu]) -> (final state, xy [steps, 2], mean solver iterations)."""

    def one(state, action):
        def physics(carry, _):
            d, niter = carry
            d = mjx.step(env.sys, d)
            return (d, niter + d._impl.solver_niter.astype(jnp.float32)), None

        data = state.pipeline_state.replace(ctrl=env.ctrl(action))
        (data, niter), _ = jax.lax.scan(physics, (data, jnp.zeros(())), None, length=env.substeps)
        return env.advance(state, data), (data.xpos[env._agent, :2], niter / env.substeps)

    @jax.jit
    def rollout(state, actions):
        state, (xy, niter) = jax.lax.scan(one, state, actions)
        return state, xy, niter.mean()

    return rollout


def study(robot: str, settings: list[tuple[int, int, str | None]], episodes: int, steps: int, calls: int,
          push: bool = False) -> list[dict[str, Any]]:
    """One row per setting; the first setting is the fidelity reference."""
    key = jax.random.PRNGKey(0)
    rows, ref = [], None
    env_name = f"{'push' if push else 'hazard'}_room_{robot}"
    for it, ls, integrator in settings:
        kwargs = {"solver_iterations": it, "ls_iterations": ls, **({"integrator": integrator} if integrator else {})}
        env = make(env_name, **kwargs)
        acts = jax.random.uniform(key, (episodes, steps, env.action_size), minval=-1.0, maxval=1.0)
        rollout = _rollout_fn(env)
        xys, niters, finite = [], [], True
        for e in range(episodes):
            final, xy, niter = rollout(env.reset(key), acts[e])
            xys.append(np.asarray(xy))
            niters.append(float(niter))
            finite &= bool(jnp.isfinite(final.obs).all())
        xy = np.stack(xys)  # [episodes, steps, 2]
        start = np.asarray(env.reset(key).info["pos"])
        disp = np.linalg.norm(np.diff(np.concatenate([np.broadcast_to(start, (episodes, 1, 2)), xy], 1), axis=1), axis=-1)
        ms = bench_rooms.bench_one(env_name, 1, 10, calls, kwargs)["ms_per_call"] / 10  # bench_rooms' own timing
        row = {
            "env": env_name,
            "iterations": it, "ls_iterations": ls,
            "integrator": {int(v): k for k, v in INTEGRATORS.items()}[int(env.mj_model.opt.integrator)],
            "ms_per_env_step": round(ms, 3),
            "solver_niter_mean": round(float(np.mean(niters)), 2),
            "mean_step_displacement": float(disp.mean()),
            "mean_final_distance": float(np.linalg.norm(xy[:, -1] - start, axis=-1).mean()),
            "finite": finite,
        }
        if ref is None:
            ref = (xy, row)
        else:
            row["mean_xy_gap_to_reference"] = float(np.linalg.norm(xy - ref[0], axis=-1).mean())
            row["displacement_ratio"] = row["mean_step_displacement"] / max(ref[1]["mean_step_displacement"], 1e-9)
            row["speedup"] = ref[1]["ms_per_env_step"] / max(ms, 1e-9)
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def _setting(text: str) -> tuple[int, int, str | None]:
    """'iterations/ls_iterations[/integrator]' -> (iterations, ls_iterations, integrator or None)."""
    parts = text.split("/")
    try:
        it, ls = int(parts[0]), int(parts[1])
        ok = len(parts) in (2, 3) and min(it, ls) >= 1 and (len(parts) == 2 or parts[2].lower() in INTEGRATORS)
    except (ValueError, IndexError):
        ok = False
    if not ok:
        raise ValueError(f"a setting is iterations/ls_iterations[/{'|'.join(INTEGRATORS)}] with positive "
                         f"integers, got {text!r}")
    return it, ls, (parts[2].lower() if len(parts) == 3 else None)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--robots", nargs="+", default=list(ROBOTS), choices=ROBOTS)
    p.add_argument("--settings", nargs="+", default=["100/50", "8/16", "4/8", "2/4"],
                   help="iterations/ls_iterations[/integrator]; the first is the fidelity reference")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--steps", type=int, default=100, help="env steps per episode (a multiple of 10)")
    p.add_argument("--calls", type=int, default=5, help="timed calls of 10 env steps")
    p.add_argument("--push", action="store_true", help="Push-Room instead of Hazard-Room")
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    try:
        settings = [_setting(s) for s in a.settings]
    except ValueError as e:
        print(f"rooms_solver: {e}", file=sys.stderr)
        return 2
    if a.steps % 10:
        print(f"rooms_solver: --steps must be a multiple of 10, got {a.steps}", file=sys.stderr)
        return 2
    dev = jax.devices()[0]
    out = {"command": "python -m experiments.rooms_solver " + " ".join(argv if argv is not None else sys.argv[1:]),
           "device": dev.device_kind, "jax": jax.__version__, "rows": []}
    for robot in a.robots:
        out["rows"] += study(robot, settings, a.episodes, a.steps, a.calls, a.push)
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
        with open(a.out, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
