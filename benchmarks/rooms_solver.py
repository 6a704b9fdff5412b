"""How few constraint-solver iterations each room x robot can take: speed against fidelity.

MuJoCo's defaults (`iterations=100`, `ls_iterations=50`, tolerance 1e-8) are sized for native
MuJoCo, which stops as soon as the solve converges. MJX's solve is a `while_loop` over Newton
iterations, which stops when they converge, but each iteration's line search is `_while_loop_scan`: a `lax.scan` of
`ls_iterations` steps whose body is a `lax.cond` that turns into a no-op once the search has
converged. Under `vmap` (training steps envs vmapped, even one) that `cond` has a batched predicate
and becomes a `select`, which computes the line-search step every time: 50 of them per iteration,
however few are needed. So `ls_iterations`, not `iterations`, is what a vmapped step pays for, and any
cap at or above the iterations the search really needs returns the same trajectories. MJX users
(MuJoCo Playground, LocoMuJoCo) cap both at a few. This script measures, per robot and setting:

- the time of one env step (10 physics steps; one env), timed as benchmarks/bench_rooms.py times it
  (vmapped, as training steps envs);
- the Newton iterations and line-search evaluations the solve needs, counted by native MuJoCo on the
  same model, start and actions (MJX leaves its `solver_niter` unwritten);
- fidelity against the reference setting (the first one, normally MuJoCo's defaults) on the *same*
  random action sequences: the agent's mean displacement per env step and its final distance from the
  start (what coverage and the teachers read), the mean xy gap between the two trajectories, and in
  Push-Room the box's path gap.

Chaotic robots (Doggo, Ant) diverge pointwise from any perturbation, so the displacement
statistics, not the xy gap, are the fidelity measure there. `--near-box` starts the agent just west
of the Push-Room box, facing it, and `--action-bias` adds a constant to every action (forward for
Point and Car), so that the rollouts push the box and its contacts reach the solver.

    python -m benchmarks.rooms_solver --robots point car --settings 100/50 100/8 4/8 --out /tmp/solver.json
    python -m benchmarks.rooms_solver --robots racecar ant --settings 100/50 100/50/euler --out /tmp/int.json
    python -m benchmarks.rooms_solver --robots point car --push --near-box --action-bias 0.5 \
        --settings 100/50 100/8 --out /tmp/box.json
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from envs_mjx import make
from envs_mjx.rooms.room import INTEGRATORS, ROBOTS, Room, start_qpos
from benchmarks import bench_rooms


def _rollout_fn(env: Room):
    """(state, actions [steps, nu]) -> (final state, agent xy [steps, 2], box xy [steps, 2] (zeros
    outside Push-Room))."""

    def one(state, action):
        def physics(d, _):
            return mjx.step(env.sys, d), None

        data = state.pipeline_state.replace(ctrl=env.ctrl(action))
        data, _ = jax.lax.scan(physics, data, None, length=env.substeps)
        box = data.xpos[env._box, :2] if env.push else jnp.zeros(2)
        return env.advance(state, data), (data.xpos[env._agent, :2], box)

    @jax.jit
    def rollout(state, actions):
        state, (xy, box) = jax.lax.scan(one, state, actions)
        return state, xy, box

    return rollout


def native_solver_stats(env: Room, qpos: np.ndarray, actions: np.ndarray) -> dict[str, float]:
    """Newton iterations and line-search cost evaluations that native MuJoCo's solve needs on the
    same model, start and actions. MJX does not write its iteration count back into Data (its
    `solver_niter` keeps the value `put_data` copied), so the C engine, with islanding off as in MJX,
    is the count; its line search is the same bracketing search, so `neval` bounds the MJX line-search
    steps that do work."""
    m = env.mj_model
    flags = m.opt.disableflags
    m.opt.disableflags = flags | mujoco.mjtDisableBit.mjDSBL_ISLAND
    try:
        d = mujoco.MjData(m)
        niters, evals = [], []
        for episode in np.asarray(env.ctrl(jnp.asarray(actions))):  # ctrl of every step, mapped at once
            mujoco.mj_resetData(m, d)
            d.qpos[:] = qpos
            mujoco.mj_forward(m, d)
            for ctrl in episode:
                d.ctrl[:] = ctrl
                for _ in range(env.substeps):
                    mujoco.mj_step(m, d)
                    n = int(d.solver_niter[0])
                    niters.append(n)
                    evals.append(int(np.asarray(d.solver.neval)[:n].max()) if n else 0)
    finally:
        m.opt.disableflags = flags
    return {"native_solver_niter_mean": round(float(np.mean(niters)), 2), "native_solver_niter_max": int(max(niters)),
            "native_ls_evals_max": int(max(evals))}


def _start_state(env: Room, key: jax.Array, near_box: bool):
    """The env's reset state, or with the agent moved just west of the Push-Room box (facing it)."""
    state = env.reset(key)
    if not near_box:
        return state
    qpos = start_qpos(env.mj_model, (-(env._box_half + 0.25), 0.0), env._box_half)
    data = mjx.forward(env.sys, state.pipeline_state.replace(qpos=jnp.asarray(qpos, jnp.float32),
                                                             qvel=jnp.zeros_like(state.pipeline_state.qvel)))
    return state.replace(pipeline_state=data)


def study(robot: str, settings: list[tuple[int, int, str | None]], episodes: int, steps: int, calls: int,
          push: bool = False, near_box: bool = False, action_bias: float = 0.0) -> list[dict[str, Any]]:
    """One row per setting; the first setting is the fidelity reference."""
    key = jax.random.PRNGKey(0)
    rows, ref = [], None
    env_name = f"{'push' if push else 'hazard'}_room_{robot}"
    for it, ls, integrator in settings:
        kwargs = {"solver_iterations": it, "ls_iterations": ls, **({"integrator": integrator} if integrator else {})}
        env = make(env_name, **kwargs)
        acts = jax.random.uniform(key, (episodes, steps, env.action_size), minval=-1.0, maxval=1.0)
        acts = jnp.clip(acts + action_bias, -1.0, 1.0)
        rollout = _rollout_fn(env)
        start_state = _start_state(env, key, near_box)
        xys, boxes, finite = [], [], True
        for e in range(episodes):
            final, xy, box = rollout(start_state, acts[e])
            xys.append(np.asarray(xy))
            boxes.append(np.asarray(box))
            finite &= bool(jnp.isfinite(final.obs).all())
        xy, box = np.stack(xys), np.stack(boxes)  # [episodes, steps, 2]
        start = np.asarray(start_state.pipeline_state.xpos[env._agent, :2])
        disp = np.linalg.norm(np.diff(np.concatenate([np.broadcast_to(start, (episodes, 1, 2)), xy], 1), axis=1), axis=-1)
        ms = bench_rooms.bench_one(env_name, 1, 10, calls, kwargs)["ms_per_call"] / 10  # bench_rooms' own timing
        row = {
            "env": env_name,
            "iterations": it, "ls_iterations": ls,
            "integrator": {int(v): k for k, v in INTEGRATORS.items()}[int(env.mj_model.opt.integrator)],
            "ms_per_env_step": round(ms, 3),
            **native_solver_stats(env, np.asarray(start_state.pipeline_state.qpos), np.asarray(acts)),
            "mean_step_displacement": float(disp.mean()),
            "mean_final_distance": float(np.linalg.norm(xy[:, -1] - start, axis=-1).mean()),
            "finite": finite,
        }
        if push:
            row["box_path_length"] = float(np.linalg.norm(np.diff(box, axis=1), axis=-1).sum(-1).mean())
        if ref is None:
            ref = (xy, row, box)
        else:
            row["mean_xy_gap_to_reference"] = float(np.linalg.norm(xy - ref[0], axis=-1).mean())
            if push:
                row["mean_box_gap_to_reference"] = float(np.linalg.norm(box - ref[2], axis=-1).mean())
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
    p.add_argument("--near-box", action="store_true", help="Push-Room: start just west of the box, facing it")
    p.add_argument("--action-bias", type=float, default=0.0, help="added to every random action (then clipped)")
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    try:
        settings = [_setting(s) for s in a.settings]
    except ValueError as e:
        print(f"rooms_solver: {e}", file=sys.stderr)
        return 2
    if a.near_box and not a.push:
        print("rooms_solver: --near-box needs --push (only Push-Room has a box)", file=sys.stderr)
        return 2
    if a.steps % 10:
        print(f"rooms_solver: --steps must be a multiple of 10, got {a.steps}", file=sys.stderr)
        return 2
    dev = jax.devices()[0]
    out = {"command": "python -m benchmarks.rooms_solver " + " ".join(argv if argv is not None else sys.argv[1:]),
           "device": dev.device_kind, "jax": jax.__version__, "rows": []}
    for robot in a.robots:
        out["rows"] += study(robot, settings, a.episodes, a.steps, a.calls, a.push, a.near_box, a.action_bias)
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
        with open(a.out, "w") as f:
            json.dump(out, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
