"""Benchmark: the rooms' physics step against MJX's plain step, in one process.

`Room.physics` differs from MJX's plain step in two ways that leave the trajectory unchanged:
- sensors are computed once per env step (at the last substep, as native mj_step records them)
  instead of in every one of the 10 substeps;
- Point's geoms do not collide with the floor (a contact at distance 0 that never exerts a force),
  so Hazard-Room Point has no contact and MJX skips the constraint solver.

`plain` is `mjx.step` in every substep, on the model with Point's floor contact. Both run the same
random actions from the same start through `Room.advance`, so the rows also report the largest state
difference between the two after the timed calls. `--one-loop` adds a one-loop form (one loop body
carrying the last forward state; slower on a GPU), `--unroll` `Room.physics` with its substeps unrolled.

    python -m benchmarks.bench_room_physics --out /tmp/physics.json                      # GPU: Point, both rooms, 1 and 256 envs
    python -m benchmarks.bench_room_physics --robots point car --num-envs 1 --out /tmp/p.json
    python -m benchmarks.bench_room_physics --rooms hazard_room --num-envs 1 --unroll --out /tmp/u.json  # no while loop
    python -m benchmarks.bench_room_physics --rooms hazard_room --one-loop --out /tmp/o.json  # the two loop forms
"""
from __future__ import annotations

import argparse
import json
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from envs_mjx.rooms.room import ROBOTS, Room
from benchmarks import bench_rooms
from hasd_jax.presets import ROOM_LS_ITERATIONS


def with_point_floor_contact(model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of a room model with Point's geoms touching the floor (contype 4 -> 1), as MJX's plain
    model has them; other robots' models come back unchanged."""
    m = model.__copy__()
    agent = m.body("agent").id
    point_geoms = (m.geom_bodyid == agent) & (m.geom_contype == 4)
    if point_geoms.any():
        m.geom_contype[point_geoms] = 1
        m.body_contype[agent] |= 1  # MuJoCo's broadphase filters on the compiled body bits too
    return m


def plain_physics(env: Room) -> tuple[Callable, mjx.Data]:
    """MJX's own step in every substep, on the model with Point touching the floor."""
    m = with_point_floor_contact(env.mj_model)
    sys_plain = mjx.put_model(m)
    d = mujoco.MjData(m)
    d.qpos[:] = env.start_qpos
    mujoco.mj_forward(m, d)

    def physics(data: mjx.Data, ctrl: jax.Array) -> mjx.Data:
        data = data.replace(ctrl=ctrl)
        return jax.lax.fori_loop(0, env.substeps, lambda _, x: mjx.step(sys_plain, x), data)

    return physics, mjx.put_data(m, d)


def one_loop_physics(env: Room) -> Callable:
    """A one-loop form: one loop body for all substeps, carrying the last substep's forward
    state beside the data; sensors from it after the loop. The same trajectory as `Room.physics`
    (which writes the last substep out after a loop of the others), kept to time the two."""
    def physics(data: mjx.Data, ctrl: jax.Array) -> mjx.Data:
        def substep(_, carry):
            fwd = mjx.forward(env._sys_quiet, carry[0])
            return env._integrate(env._sys_quiet, fwd), fwd

        data, fwd = jax.lax.fori_loop(0, env.substeps, substep, (data.replace(ctrl=ctrl),) * 2)
        fwd = mjx.sensor_acc(env.sys, mjx.sensor_vel(env.sys, mjx.sensor_pos(env.sys, fwd)))
        return data.replace(sensordata=fwd.sensordata)

    return physics


def make_rollout(env: Room, physics: Callable, num_envs: int, steps: int) -> Callable:
    """bench_rooms' rollout with the env step built on `physics`."""
    return bench_rooms.make_rollout(
        env, num_envs, steps, lambda s, a: env.advance(s, physics(s.pipeline_state, env.ctrl(a))))


def bench_pair(robot: str, push: bool, num_envs: int, steps: int, calls: int, ls_iterations: int,
               unroll: bool = False, one_loop: bool = False) -> dict[str, Any]:
    env = Room(robot, push=push, ls_iterations=ls_iterations)
    plain, plain_data = plain_physics(env)
    first = env.reset(None)
    starts = {"now": first, "plain": first.replace(pipeline_state=plain_data)}
    fns = {"now": make_rollout(env, env.physics, num_envs, steps), "plain": make_rollout(env, plain, num_envs, steps)}
    if one_loop:  # one loop body carrying the last forward state
        starts["one_loop"] = first
        fns["one_loop"] = make_rollout(env, one_loop_physics(env), num_envs, steps)
    if unroll:  # the same physics with its substeps unrolled (no while loop)
        unrolled = Room(robot, push=push, ls_iterations=ls_iterations, unroll_substeps=True)
        starts["unrolled"] = first
        fns["unrolled"] = make_rollout(unrolled, unrolled.physics, num_envs, steps)
    row: dict[str, Any] = {"env": f"{'push' if push else 'hazard'}_room_{robot}", "envs": num_envs,
                           "steps_per_call": steps, "ls_iterations": ls_iterations}
    states = {}
    for k, fn in fns.items():
        s = jax.vmap(lambda _: starts[k])(jnp.arange(num_envs))
        t0 = time.perf_counter()
        states[k] = jax.block_until_ready(fn(s, jax.random.PRNGKey(1)))
        row[f"{k}_compile_s"] = round(time.perf_counter() - t0, 2)
    times = {k: [] for k in fns}
    for _ in range(calls):  # interleaved, so drift in the machine's speed hits both alike
        for k, fn in fns.items():
            t0 = time.perf_counter()
            states[k] = jax.block_until_ready(fn(*states[k]))
            times[k].append(time.perf_counter() - t0)
    for k in fns:
        med = float(np.median(times[k]))
        row[f"{k}_ms_per_call"] = round(1000 * med, 3)
        row[f"{k}_env_steps_per_s"] = round(num_envs * steps / med, 1)
    row["speedup"] = round(row["now_env_steps_per_s"] / row["plain_env_steps_per_s"], 3)
    a, b = states["now"][0].pipeline_state, states["plain"][0].pipeline_state
    if one_loop:
        row["one_loop_speedup"] = round(row["one_loop_env_steps_per_s"] / row["plain_env_steps_per_s"], 3)
        row["one_loop_max_qpos_diff"] = float(jnp.abs(states["one_loop"][0].pipeline_state.qpos - a.qpos).max())
    if unroll:
        row["unrolled_speedup"] = round(row["unrolled_env_steps_per_s"] / row["plain_env_steps_per_s"], 3)
    row["max_qpos_diff"] = float(jnp.abs(a.qpos - b.qpos).max())
    row["max_obs_diff"] = float(jnp.abs(states["now"][0].obs - states["plain"][0].obs).max())
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="JSON output path")
    p.add_argument("--robots", nargs="+", default=["point"], choices=ROBOTS)
    p.add_argument("--rooms", nargs="+", default=["hazard_room", "push_room"], choices=("hazard_room", "push_room"))
    p.add_argument("--num-envs", nargs="+", type=int, default=[1, 256])
    p.add_argument("--steps-per-call", type=int, default=10)
    p.add_argument("--calls", type=int, default=5)
    p.add_argument("--ls-iterations", type=int, default=ROOM_LS_ITERATIONS)
    p.add_argument("--unroll", action="store_true", help="also time the physics with its substeps unrolled")
    p.add_argument("--one-loop", action="store_true",
                   help="also time a one-loop form (the last forward state carried through the loop)")
    a = p.parse_args(argv)
    rows = []
    print(f"{'env':22s}{'envs':>6s}{'plain steps/s':>15s}{'now steps/s':>13s}{'speedup':>9s}{'max |dq|':>10s}")
    for room in a.rooms:
        for robot in a.robots:
            for n in a.num_envs:
                r = bench_pair(robot, room == "push_room", n, a.steps_per_call, a.calls, a.ls_iterations, a.unroll, a.one_loop)
                rows.append(r)
                print(f"{r['env']:22s}{n:6d}{r['plain_env_steps_per_s']:15,.0f}{r['now_env_steps_per_s']:13,.0f}"
                      f"{r['speedup']:9.2f}{r['max_qpos_diff']:10.1e}"
                      + (f"  unrolled {r['unrolled_speedup']:.2f}x" if a.unroll else "")
                      + (f"  one-loop {r['one_loop_speedup']:.2f}x" if a.one_loop else ""), flush=True)
                with open(a.out, "w") as f:  # after every row: a call cut by its timeout keeps what it timed
                    json.dump({"device": str(jax.devices()[0].device_kind), "jax": jax.__version__, "rows": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
