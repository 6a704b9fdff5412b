"""Hazard-Room and Push-Room (MJX): interface, lidar, and the physics the teachers rely on.

Compiling an MJX step is the cost here (10-60 s per robot and room on a 2-core CPU), so each env's
`step` is jitted once (`_env`) and shared by every test of that env; reset is a host-built constant
and compiles nothing. Every env is built (so MJX accepts its collision pairs) and reset in every run;
the random rollouts of the three costliest compiles (Push-Room with Racecar, Doggo, Ant: RK4 or many
geoms against the box) run only with HASD_TEST_ALL_ROOMS=1, to keep this file near 4 minutes.
"""
from __future__ import annotations

import functools
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs_mjx import teachers
from envs_mjx import make, registered
from envs_mjx.rooms import lidar, room

ROBOTS = room.ROBOTS
ENVS = [f"{r}_{robot}" for r in ("hazard_room", "push_room") for robot in ROBOTS]
HEAVY = {"push_room_racecar", "push_room_doggo", "push_room_ant"}
ROLLOUT_ENVS = [
    pytest.param(
        n,
        marks=pytest.mark.skipif(
            n in HEAVY and os.environ.get("HASD_TEST_ALL_ROOMS") != "1",
            reason="costly MJX compile; set HASD_TEST_ALL_ROOMS=1",
        ),
    )
    for n in ENVS
]
INTERNAL_DIMS = {"point": 12, "car": 24, "racecar": 12, "doggo": 56, "ant": 36}


@functools.lru_cache(maxsize=None)
def _env(name: str):
    """(env, jitted step), built once per env for the whole module."""
    env = make(name)
    return env, jax.jit(env.step)


def _rollout(name: str, actions: np.ndarray, state=None):
    env, step = _env(name)
    state = env.reset(jax.random.PRNGKey(0)) if state is None else state
    states = []
    for a in actions:
        state = step(state, jnp.asarray(a, jnp.float32))
        states.append(state)
    return states


# ------------------------------------------------------------------------------------------
# lidar: a pure function, checked by hand and against a loop transcription of Safety-Gymnasium's


def _lidar_reference(agent_pos, agent_mat, objects, num_bins=16, max_dist=3.0):
    """Safety-Gymnasium's `_obs_lidar_pseudo`, written as its per-object loop."""
    obs = np.zeros(num_bins)
    bin_size = 2 * np.pi / num_bins
    for p in objects:
        ego = ((np.asarray(p) - agent_pos) @ agent_mat)[:2]
        z = complex(*ego)
        dist, angle = abs(z), np.angle(z) % (2 * np.pi)
        b = int(angle / bin_size)
        s = max(0.0, max_dist - dist) / max_dist
        obs[b] = max(obs[b], s)
        alias = (angle - b * bin_size) / bin_size
        obs[(b + 1) % num_bins] = max(obs[(b + 1) % num_bins], alias * s)
        obs[(b - 1) % num_bins] = max(obs[(b - 1) % num_bins], (1 - alias) * s)
    return obs


def test_lidar_by_hand():
    eye = jnp.eye(3)
    bin_size = 2 * math.pi / 16
    # straight ahead at distance 1: bin 0 reads 2/3, alias puts (1 - 0) * 2/3 into bin 15
    out = np.asarray(lidar.pseudo_lidar(jnp.zeros(3), eye, jnp.array([[1.0, 0.0, 0.0]])))
    expected = np.zeros(16)
    expected[0] = expected[15] = 2 / 3
    np.testing.assert_allclose(out, expected, atol=1e-6)
    # bearing 2.25 bins at distance 2: bin 2 reads 1/3, bin 3 0.25 * 1/3, bin 1 0.75 * 1/3
    th = 2.25 * bin_size
    obj = jnp.array([[2 * math.cos(th), 2 * math.sin(th), 0.5]])  # height is ignored (identity R)
    out = np.asarray(lidar.pseudo_lidar(jnp.zeros(3), eye, obj))
    expected = np.zeros(16)
    expected[2], expected[3], expected[1] = 1 / 3, 0.25 / 3, 0.75 / 3
    np.testing.assert_allclose(out, expected, atol=1e-6)
    # beyond max_dist: nothing
    assert np.all(np.asarray(lidar.pseudo_lidar(jnp.zeros(3), eye, jnp.array([[3.5, 0.0, 0.0]]))) == 0)


def test_lidar_bearing_just_below_two_pi():
    # float32 rounds this bearing to 2 pi; it must stay in bin 15 with its alias in bin 0
    out = np.asarray(lidar.pseudo_lidar(jnp.zeros(3), jnp.eye(3), jnp.array([[1.0, -1e-8, 0.0]])))
    assert out.max() <= 1.0
    np.testing.assert_allclose(out[[15, 0]], [2 / 3, 2 / 3], atol=1e-6)
    assert np.all(out[1:15] == 0.0)


def test_lidar_is_egocentric_and_takes_the_max():
    yaw90 = jnp.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # facing +y
    agent = jnp.array([1.0, 1.0, 0.1])
    near, far = [1.0, 2.0, 0.1], [1.0, 3.0, 0.1]  # both straight ahead of the agent
    out = np.asarray(lidar.pseudo_lidar(agent, yaw90, jnp.array([far, near])))
    assert out[0] == pytest.approx(2 / 3, abs=1e-6)  # the nearer object wins the bin


def test_lidar_matches_reference_loop():
    rng = np.random.default_rng(0)
    for _ in range(20):
        yaw = rng.uniform(-np.pi, np.pi)
        c, s = np.cos(yaw), np.sin(yaw)
        mat = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        agent = rng.uniform(-2, 2, 3)
        objects = rng.uniform(-2, 2, (4, 3))
        out = lidar.pseudo_lidar(jnp.asarray(agent), jnp.asarray(mat), jnp.asarray(objects))
        np.testing.assert_allclose(np.asarray(out), _lidar_reference(agent, mat, objects), atol=1e-5)


# ------------------------------------------------------------------------------------------
# interface: no physics compiled


def test_all_rooms_registered():
    names = set(registered())
    assert set(ENVS) <= names


@pytest.mark.parametrize("name", ENVS)
def test_interface_and_start(name):
    env, _ = _env(name)
    push = name.startswith("push")
    robot = name.split("_")[-1]
    s = env.reset(jax.random.PRNGKey(1))
    n_front = 2 + (2 if push else 0) + INTERNAL_DIMS[robot]
    assert env.observation_size == n_front + 16 == s.obs.shape[0]
    assert env.action_size == env.mj_model.nu
    assert env.backend == "mjx"
    assert env.phi_mask.dtype == bool and env.phi_mask.shape == (env.observation_size,)
    assert env.phi_mask[:n_front].all() and not env.phi_mask[n_front:].any()  # lidar hidden
    assert env.episode_length == (400 if push else 200)
    keys = ("pos", "prev_pos", "start_pos", "cost", "wall") + (("box", "prev_box", "box_start") if push else ())
    assert env.feature_keys == keys
    for k in keys:
        assert s.info[k].shape == ((2,) if k in ("pos", "prev_pos", "start_pos", "box", "prev_box", "box_start") else ())
    assert s.info["t"] == 0
    assert env.room.shape == "square" and env.room.coverage_key == ("box" if push else "pos")
    assert env.room.teacher == ("push_room" if push else "hazard_room")
    lo, hi = env.room.alignment_bounds
    assert lo < 0 < hi and env.room.extent > env.room.size
    start = np.array(room.PUSH_START if push else (0.0, 0.0))
    np.testing.assert_allclose(s.info["pos"], start, atol=1e-5)
    np.testing.assert_allclose(s.obs[:2], start, atol=1e-5)
    assert float(s.info["cost"]) == 0.0 and float(s.info["wall"]) == 0.0
    if push:
        np.testing.assert_allclose(s.info["box"], [0.0, 0.0], atol=1e-6)
        np.testing.assert_allclose(s.obs[2:4], [0.0, 0.0], atol=1e-6)
        assert env.room.hazards == ()
    else:
        assert len(env.room.hazards) == 4 and env.room.hazard_radius > 0
    assert s.pipeline_state.qpos.shape == (env.mj_model.nq,)
    # reset is a constant: vmapped it broadcasts over the batch
    batch = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 3))
    assert batch.obs.shape == (3, env.observation_size)


def test_first_lidar_reading_sees_the_hazards():
    env, _ = _env("hazard_room_point")
    lid = np.asarray(env.reset(None).obs[-16:])
    # hazards at bearings 45, 135, 225, 315 deg: bins 2, 6, 10, 14 read (3 - 1.06) / 3
    d = math.hypot(0.75, 0.75)
    for b in (2, 6, 10, 14):
        assert lid[b] == pytest.approx((3 - d) / 3, abs=2e-3)


# ------------------------------------------------------------------------------------------
# physics: a short random rollout per robot and room (one compile each)


@pytest.mark.parametrize("name", ROLLOUT_ENVS)
def test_random_rollout_is_finite(name):
    env, _ = _env(name)
    steps = 2 if any(r in name for r in ("doggo", "ant", "racecar")) else 4
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, env.action_size))
    states = _rollout(name, actions)
    last = states[-1]
    for s in states:
        assert np.isfinite(np.asarray(s.obs)).all() and np.isfinite(float(s.reward))
        assert s.obs.shape == (env.observation_size,)
    assert int(last.info["t"]) == steps
    np.testing.assert_allclose(last.info["prev_pos"], states[-2].info["pos"])
    teacher = teachers.push_room if name.startswith("push") else teachers.hazard_room
    assert float(last.reward) == pytest.approx(float(teacher(last.info)), abs=1e-5)
    assert float(last.done) == 0.0
    # the robot stays on its feet / wheels for these few steps
    z = float(last.pipeline_state.xpos[env.mj_model.body("agent").id, 2])
    assert 0.0 < z < 0.5


# ------------------------------------------------------------------------------------------
# Point: walls, hazards, box


def _point_qpos(env, x, y, yaw=0.0):
    q = env.start_qpos.copy()
    q[:3] = [x, y, yaw]
    return q


def test_driving_out_of_the_room_sets_wall():
    env, _ = _env("hazard_room_point")
    s0 = env.state_at(_point_qpos(env, 1.2, 0.0))  # facing +x, 0.3 from the east wall
    states = _rollout("hazard_room_point", np.tile([1.0, 0.0], (40, 1)), s0)
    xs = np.array([float(s.info["pos"][0]) for s in states])
    walls = np.array([float(s.info["wall"]) for s in states])
    assert xs[-1] > room.ROOM_SIZE + 0.05  # the wall does not restrain
    np.testing.assert_array_equal(walls, (xs > room.ROOM_SIZE).astype(float))
    assert walls[0] == 0 and walls[-1] == 1
    last = states[-1]
    dist = float(np.linalg.norm(np.asarray(last.info["pos"] - last.info["start_pos"])))
    assert float(last.reward) == pytest.approx(dist - 10.0, abs=1e-4)


def test_hazard_entry_sets_cost():
    env, _ = _env("hazard_room_point")
    hx, hy = room.HAZARDS[0]
    # outside the disc, below it, facing +y: driving forward enters it
    s0 = env.state_at(_point_qpos(env, hx, hy - room.HAZARD_RADIUS - 0.1, math.pi / 2))
    assert float(s0.info["cost"]) == 0.0
    states = _rollout("hazard_room_point", np.tile([1.0, 0.0], (25, 1)), s0)
    costs = np.array([float(s.info["cost"]) for s in states])
    d = np.array([np.linalg.norm(np.asarray(s.info["pos"]) - [hx, hy]) for s in states])
    np.testing.assert_array_equal(costs, (d <= room.HAZARD_RADIUS).astype(float))
    assert costs.max() == 1.0
    k = int(np.argmax(costs))
    s = states[k]
    dist = float(np.linalg.norm(np.asarray(s.info["pos"] - s.info["start_pos"])))
    assert float(s.reward) == pytest.approx(dist - 100.0, abs=1e-4)
    assert float(s.metrics["cost"]) == 1.0


def test_point_pushes_the_box():
    env, _ = _env("push_room_point")
    s0 = env.state_at(_point_qpos(env, -0.6, 0.0))  # west of the box, facing it
    states = _rollout("push_room_point", np.tile([1.0, 0.0], (60, 1)), s0)
    box = np.asarray(states[-1].info["box"])
    assert box[0] > 0.3 and abs(box[1]) < 0.2  # pushed east
    assert float(states[-1].info["pos"][0]) < box[0]  # the agent stays behind it
    moving = [float(teachers._norm(s.info["box"] - s.info["prev_box"])) >= teachers.PUSH_ALPHA_BB for s in states]
    assert any(moving)  # the from-box term of the teacher fires
    np.testing.assert_allclose(states[-1].info["box_start"], [0.0, 0.0], atol=1e-6)
    # lidar on the box: ahead of the agent (bins 14..1), nothing behind
    lid = np.asarray(states[-1].obs[-16:])
    assert lid.max() > 0.8 and int(np.argmax(lid)) in (14, 15, 0, 1)
    assert np.all(lid[4:12] == 0.0) and np.all(lid <= 1.0)


def test_box_rests_without_contact():
    states = _rollout("push_room_point", np.zeros((20, 2)))
    np.testing.assert_allclose(states[-1].info["box"], [0.0, 0.0], atol=1e-4)


def test_integrator_option_sets_mujoco_and_rejects_unknown_names():
    """Racecar and Ant keep Safety-Gymnasium's RK4 unless asked; the override reaches the model."""
    import mujoco

    assert room.Room("racecar").mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert room.Room("racecar", integrator="Euler").mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    with pytest.raises(ValueError, match="unknown integrator 'rk5'"):
        room.Room("ant", integrator="rk5")


# ------------------------------------------------------------------------------------------
# the physics step against native MuJoCo


def _native_env_step(env, qpos, action):
    """Safety-Gymnasium's env step in native MuJoCo: the control held for `substeps` mj_steps."""
    import mujoco

    d = mujoco.MjData(env.mj_model)
    d.qpos[:] = qpos
    mujoco.mj_forward(env.mj_model, d)
    d.ctrl[:] = np.asarray(env.ctrl(jnp.asarray(action, jnp.float32)))
    for _ in range(env.substeps):
        mujoco.mj_step(env.mj_model, d)
    return d


@pytest.mark.parametrize("name,integrator", [("hazard_room_point", None), ("push_room_point", None),
                                             ("hazard_room_point", "rk4")])
def test_sensors_match_native_mujoco(name, integrator):
    """Sensors are computed once, at the last substep: what native mj_step leaves in sensordata.

    MJX's own step got two cases wrong, both checked here: with no constraint rows (Hazard-Room
    Point) it skips the acceleration sensors, and RK4 left the sensordata of its last intermediate
    stage, where native MuJoCo skips sensors (0.31 off native on this check for Point on RK4 with
    its old floor contact; 7.4 without it, the accelerometer then not computed at all).
    """
    if integrator is None:
        env, step = _env(name)
    else:
        env = room.Room(name.split("_")[-1], push=name.startswith("push"), integrator=integrator)
        step = jax.jit(env.step)
    action = np.linspace(-0.8, 0.9, env.action_size)
    s = env.reset(None)
    d = _native_env_step(env, env.start_qpos, action)
    s = step(s, jnp.asarray(action, jnp.float32))
    np.testing.assert_allclose(np.asarray(s.pipeline_state.qpos), d.qpos, atol=1e-5)
    np.testing.assert_allclose(np.asarray(s.pipeline_state.sensordata), d.sensordata, atol=0.02)
    assert np.abs(d.sensordata[:3]).max() > 1.0  # the accelerometer reads gravity at least


def test_point_floor_contact_never_acts():
    """Point's floor contact (distance 0, no z joint) exerts no force: dropping it changes nothing.

    Native MuJoCo, the model with Safety-Gymnasium's collision bits (Point touching the floor)
    against ours, 400 env steps of random controls: the same trajectory bit for bit.
    """
    import mujoco

    from benchmarks.bench_room_physics import with_point_floor_contact

    ours = room.build_model("point", push=False)
    theirs = with_point_floor_contact(ours)
    ctrls = np.random.default_rng(0).uniform(-1, 1, (400, ours.nu))
    paths, contacts = [], []
    for m in (theirs, ours):
        d = mujoco.MjData(m)
        d.qpos[:] = room.start_qpos(m, (0.0, 0.0), None)
        path, n = [], 0
        for t in range(4000):
            d.ctrl[:] = ctrls[t // 10]
            mujoco.mj_step(m, d)
            path.append(d.qpos.copy())
            n += d.ncon
        paths.append(np.array(path))
        contacts.append(n)
    assert contacts[0] == 4000 and contacts[1] == 0  # the contact exists on every step, and only there
    assert np.abs(paths[0][-1, :2]).max() > 0.3  # the robot moved
    np.testing.assert_array_equal(paths[0], paths[1])


def test_unrolled_substeps_equal_the_loop():
    """`unroll_substeps` (a GPU speed option) changes the program, not the physics."""
    env, step = _env("hazard_room_point")
    unrolled = room.Room("point", unroll_substeps=True)
    action = jnp.asarray([0.7, -0.4], jnp.float32)
    a, b = step(env.reset(None), action), jax.jit(unrolled.step)(unrolled.reset(None), action)
    np.testing.assert_allclose(np.asarray(a.pipeline_state.qpos), np.asarray(b.pipeline_state.qpos), atol=1e-6)
    np.testing.assert_allclose(np.asarray(a.obs), np.asarray(b.obs), atol=1e-5)
