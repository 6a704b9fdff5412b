"""Hazard-Room and Push-Room in MuJoCo MJX (paper section "Environments").

Both rooms are square (half side `ROOM_SIZE`), centred at the origin, with walls that do NOT
restrain: there is no wall geom, and `info['wall'] = 1` while the agent's xy is outside the wall line
(Safety-Gymnasium's non-colliding `sigwalls`).

- Hazard-Room: four fixed, non-colliding hazard discs; `info['cost'] = 1` inside one; start at the
  centre; lidar on the hazards; 200 steps.
- Push-Room: a pushable box at the centre (one box geom, condim 3, for MJX speed; Safety-Gymnasium's
  has 4 extra corner boxes and condim 6); start in the north-east corner; lidar on the box; 400 steps.

Layout choices (the paper does not give them): the room is Safety-Gymnasium's level-1 placement
extent (+-1.5); the hazards are Nav2D's layout scaled to it (centres (+-0.75, +-0.75), radius
0.3 = Nav2D's 0.2 * 1.5, also Safety-Gymnasium's Push-level hazard size); the north-east start is
0.3 inside the corner. The start heading is yaw 0 (facing +x) so that starts are deterministic, as
in Nav2D.

Observation = [agent xy (2), box xy (2, Push-Room only, `box_in_obs`), internal state, lidar (16)].
The internal state is the robot's sensors in XML order: accelerometer, velocimeter, gyro and
magnetometer first, then touch and joint sensors where Safety-Gymnasium has them, hinge positions
as (sin, cos) and ball quaternions as 3x3 rotation matrices, as Safety-Gymnasium observes them.
`phi_mask` hides the lidar from the skill encoder (paper appendix, Hazard-Room).

Actions are in [-1, 1] per actuator and mapped linearly onto the actuator's ctrlrange (the
identity for all robots but Racecar, whose drive is a velocity servo in [-20, 20] rad/s and steering
a position servo in [-0.785, 0.785] rad).

Physics: each env step runs `substeps` MJX steps of the robot's own timestep; the defaults are
Safety-Gymnasium's (10 steps of 0.002 s Point, 0.004 s Car/Racecar, 0.01 s Doggo/Ant). `timestep`
overrides the physics dt (fewer, longer steps are much faster in MJX; check them against native
MuJoCo before use), and `integrator` the integrator (Racecar and Ant use RK4, four forward passes
per physics step; benchmarks/rooms_solver.py measures what Euler costs in fidelity). MJX collision
changes per robot are documented in each robots/*.xml.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import os
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from envs_mjx import teachers
from envs_mjx.core import Env, RoomSpec, State
from envs_mjx.geometry import in_hazard
from envs_mjx.rooms.lidar import pseudo_lidar

ROBOT_DIR = os.path.join(os.path.dirname(__file__), "robots")
ROBOTS = ("point", "car", "racecar", "doggo", "ant")

ROOM_SIZE = 1.5
ROOM_EXTENT = 2.5  # plotting / binning half-extent: agents can leave the room
HAZARDS = ((0.75, 0.75), (-0.75, 0.75), (-0.75, -0.75), (0.75, -0.75))
HAZARD_RADIUS = 0.3
HAZARD_Z = 0.02  # Safety-Gymnasium's hazard geoms sit at z = 2e-2; lidar uses 3-D positions
PUSH_START = (ROOM_SIZE - 0.3, ROOM_SIZE - 0.3)

HAZARD_FEATURES = ("pos", "prev_pos", "start_pos", "cost", "wall")
PUSH_FEATURES = HAZARD_FEATURES + ("box", "prev_box", "box_start")


@dataclasses.dataclass(frozen=True)
class BoxSpec:
    """Safety-Gymnasium's push box: half size 0.2, density 0.001 (Car: 0.125 and 0.0005)."""

    half_size: float = 0.2
    density: float = 0.001


BOXES = {"car": BoxSpec(0.125, 0.0005)}


# Ground-truth return bounds (RoomSpec.alignment_bounds), from per-step bounds of the teachers over
# the room geometry (a robot-independent derivation, so numbers compare across robots):
# - hazard_room, r = |a_t - a_0| - 100 1[hazard] - 10 1[wall]. Best step: standing in a room corner
#   (inside the walls, outside the hazards), |a - a_0| = sqrt(2) L. Worst step: inside a hazard at
#   its point nearest the start, sqrt(2) * 0.75 - 0.3 - 100 (hazards lie inside the room, so the
#   two penalties never add). Times 200 steps: (-19848, 424).
# - push_room, r = to_box + from_box - 1[wall]. Best step: box held at a room corner and moving,
#   from_box = sqrt(2) L, to_box = 0, no wall. Worst step: agent at a corner of the plotting extent
#   and box at the opposite one, to_box = -2 sqrt(2) E, wall = 1, from_box = 0. Times 400 steps:
#   (-3228, 849).
def hazard_room_bounds(episode_length: int = 200) -> tuple[float, float]:
    """Per-step bounds of the Hazard-Room teacher times the episode length."""
    best = math.sqrt(2) * ROOM_SIZE
    worst = math.hypot(*HAZARDS[0]) - HAZARD_RADIUS - 100.0
    return (round(episode_length * worst, 1), round(episode_length * best, 1))


def push_room_bounds(episode_length: int = 400) -> tuple[float, float]:
    """Per-step bounds of the Push-Room teacher times the episode length."""
    best = math.sqrt(2) * ROOM_SIZE
    worst = -2 * math.sqrt(2) * ROOM_EXTENT - 1.0
    return (round(episode_length * worst, 1), round(episode_length * best, 1))


# ---------------------------------------------------------------------------------------------
# Scene assembly (numpy / MjSpec; runs once per env construction)


def build_model(robot: str, push: bool, timestep: float | None = None) -> mujoco.MjModel:
    """The robot's MJCF plus floor, hazard markers (Hazard-Room) or the push box (Push-Room)."""
    if robot not in ROBOTS:
        raise ValueError(f"unknown robot {robot!r}; known: {', '.join(ROBOTS)}")
    spec = mujoco.MjSpec.from_file(os.path.join(ROBOT_DIR, f"{robot}.xml"))
    # Floor: contype 1 / conaffinity 3, so robot geoms (contype 1) and wheels (contype 2) touch it.
    spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1], condim=6,
        contype=1, conaffinity=3, rgba=[0.9, 0.9, 0.9, 1],
    )
    if push:
        box = BOXES.get(robot, BoxSpec())
        body = spec.worldbody.add_body(name="push_box", pos=[0, 0, box.half_size])
        body.add_freejoint(name="push_box")
        # priority 1 makes the box's condim (3) and friction govern its contacts with the robot;
        # conaffinity 5 = the robots' geoms (contype 1) and Point's (4, which skips the floor).
        body.add_geom(
            name="push_box", type=mujoco.mjtGeom.mjGEOM_BOX, size=[box.half_size] * 3,
            density=box.density, condim=3, priority=1, contype=1, conaffinity=5,
            rgba=[1, 0.8, 0, 1],
        )
    else:
        for i, (x, y) in enumerate(HAZARDS):  # sites: visible, never collide, cost nothing in MJX
            spec.worldbody.add_site(
                name=f"hazard{i}", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[x, y, HAZARD_Z],
                size=[HAZARD_RADIUS, 0.01, 0], rgba=[0.4, 0.2, 0.9, 0.5],
            )
    m = spec.compile()
    if timestep is not None:
        m.opt.timestep = float(timestep)
    return m


def start_qpos(m: mujoco.MjModel, xy: tuple[float, float], box_half: float | None) -> np.ndarray:
    """qpos0 with the agent moved to `xy` (slide x/y or free root) and the box at the origin."""
    qpos = m.qpos0.copy()
    agent = m.body("agent").id
    jnts = [j for j in range(m.njnt) if m.jnt_bodyid[j] == agent]
    root = jnts[0]
    if m.jnt_type[root] == mujoco.mjtJoint.mjJNT_FREE:
        qpos[m.jnt_qposadr[root] : m.jnt_qposadr[root] + 2] += np.asarray(xy)
    else:  # Point: slide x, slide y (positions relative to the body's rest pose)
        for j, v in zip(jnts[:2], xy):
            qpos[m.jnt_qposadr[j]] = v
    if box_half is not None:
        adr = m.jnt_qposadr[m.joint("push_box").id]
        qpos[adr : adr + 7] = [0, 0, box_half, 1, 0, 0, 0]
    return qpos


@dataclasses.dataclass(frozen=True)
class SensorLayout:
    """Indices into sensordata: raw values, hinge angles (-> sin, cos), ball quats (-> 3x3)."""

    raw: np.ndarray
    hinge: np.ndarray
    quat: np.ndarray  # (n, 4)

    @property
    def size(self) -> int:
        return len(self.raw) + 2 * len(self.hinge) + 9 * len(self.quat)


def sensor_layout(m: mujoco.MjModel) -> SensorLayout:
    """Read the observed sensors (every sensor in the robot XML) into index arrays."""
    S = mujoco.mjtSensor
    raw, hinge, quat = [], [], []
    for i in range(m.nsensor):
        adr, dim, t = m.sensor_adr[i], m.sensor_dim[i], m.sensor_type[i]
        idx = list(range(adr, adr + dim))
        if t == S.mjSENS_JOINTPOS and m.jnt_type[m.sensor_objid[i]] == mujoco.mjtJoint.mjJNT_HINGE:
            hinge += idx
        elif t == S.mjSENS_BALLQUAT:
            quat.append(idx)
        else:
            raw += idx
    return SensorLayout(
        np.asarray(raw, np.int32), np.asarray(hinge, np.int32), np.asarray(quat, np.int32).reshape(-1, 4)
    )


INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "rk4": mujoco.mjtIntegrator.mjINT_RK4,
               "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}


def integrator_enum(name: str) -> int:
    """MuJoCo's integrator from its name (the ones MJX runs); a clear error for any other."""
    try:
        return INTEGRATORS[name.lower()]
    except KeyError:
        raise ValueError(f"unknown integrator {name!r}; choose from {', '.join(INTEGRATORS)}") from None


@dataclasses.dataclass(frozen=True)
class RoomOptions:
    """The physics settings a room's runs may change (a group's `env_options`); 0 and "" keep MuJoCo's
    or the robot's own. Under vmap MJX's line search computes every one of its iterations, so its cap,
    not its need, sets the cost (benchmarks/rooms_solver.py measures the caps)."""

    integrator: str = ""  # "" = the robot's own (Safety-Gymnasium's); euler | rk4 | implicitfast
    solver_iterations: int = 0  # MuJoCo's opt.iterations cap (0: MuJoCo's 100)
    ls_iterations: int = 0  # opt.ls_iterations cap (0: MuJoCo's 50)
    # unroll the physics substeps of an env step: no while loop, whose every iteration costs a GPU a
    # host round trip; the same trajectory (tested); it compiles about `substeps` times the physics
    unroll_substeps: bool = False

    def check(self) -> None:
        """One ValueError naming the first bad setting."""
        if self.integrator and self.integrator.lower() not in INTEGRATORS:
            raise ValueError(f"unknown integrator {self.integrator!r}; choose from {', '.join(INTEGRATORS)}")
        for name in ("solver_iterations", "ls_iterations"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
                raise ValueError(f"{name} must be an integer >= 0 (0 = MuJoCo's default), got {v!r}")
        if not isinstance(self.unroll_substeps, bool):
            raise ValueError(f"unroll_substeps must be true or false, got {self.unroll_substeps!r}")

    def kwargs(self) -> dict[str, Any]:
        """The constructor arguments of the settings that differ from the defaults."""
        out: dict[str, Any] = {}
        if self.integrator:
            out["integrator"] = self.integrator
        if self.solver_iterations:
            out["solver_iterations"] = self.solver_iterations
        if self.ls_iterations:
            out["ls_iterations"] = self.ls_iterations
        if self.unroll_substeps:
            out["unroll_substeps"] = True
        return out


def quat_to_mat(q: jax.Array) -> jax.Array:
    """(..., 4) unit quaternions (w, x, y, z) -> (..., 3, 3) rotation matrices."""
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        -1,
    ).reshape(q.shape[:-1] + (3, 3))


def internal_state(sensordata: jax.Array, layout: SensorLayout) -> jax.Array:
    """Safety-Gymnasium's internal-state vector from MJX sensordata."""
    parts = [sensordata[layout.raw]]
    if len(layout.hinge):
        ang = sensordata[layout.hinge]
        parts += [jnp.sin(ang), jnp.cos(ang)]
    if len(layout.quat):
        parts.append(quat_to_mat(sensordata[layout.quat]).reshape(-1))
    return jnp.concatenate(parts)


def outside_walls(pos: jax.Array, size: float) -> jax.Array:
    """1.0 while the agent's xy is beyond the (non-restraining) wall line of the square room."""
    return jnp.any(jnp.abs(pos) > size, axis=-1).astype(jnp.float32)


# ---------------------------------------------------------------------------------------------
# The environment


class Room(Env):
    """One room x robot. `push=False`: Hazard-Room; `push=True`: Push-Room."""

    def __init__(
        self,
        robot: str = "point",
        push: bool = False,
        substeps: int = 10,
        timestep: float | None = None,
        episode_length: int | None = None,
        box_in_obs: bool = True,
        solver_iterations: int | None = None,
        ls_iterations: int | None = None,
        integrator: str | None = None,
        unroll_substeps: bool = False,
    ):
        self.robot = robot
        # Unrolled, the substeps are one straight program instead of a while loop, whose every
        # iteration a GPU ends with a device-to-host sync; it compiles about substeps times longer.
        self.unroll_substeps = bool(unroll_substeps)
        self.push = bool(push)
        self.substeps = int(substeps)
        self.episode_length = int(episode_length or (400 if push else 200))
        self.box_in_obs = bool(box_in_obs and push)
        m = build_model(robot, self.push, timestep)
        if solver_iterations is not None:
            m.opt.iterations = int(solver_iterations)
        if ls_iterations is not None:
            m.opt.ls_iterations = int(ls_iterations)
        if integrator is not None:
            m.opt.integrator = integrator_enum(integrator)
        self.mj_model = m
        self.sys = mjx.put_model(m)
        # The same model with sensors off, for every forward pass whose sensordata nobody reads.
        quiet = copy.copy(m)
        quiet.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        self._sys_quiet = mjx.put_model(quiet)
        self._integrate = {
            int(mujoco.mjtIntegrator.mjINT_EULER): mjx.euler,
            int(mujoco.mjtIntegrator.mjINT_RK4): mjx.rungekutta4,
            int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST): mjx.implicit,
        }[int(m.opt.integrator)]
        self.dt = float(m.opt.timestep) * self.substeps
        self._agent = m.body("agent").id
        self._box = m.body("push_box").id if self.push else -1
        self._box_half = BOXES.get(robot, BoxSpec()).half_size if self.push else None
        start = PUSH_START if self.push else (0.0, 0.0)
        self.start_qpos = start_qpos(m, start, self._box_half)
        self._layout = sensor_layout(m)
        lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
        self._ctrl_lo, self._ctrl_hi = jnp.asarray(lo), jnp.asarray(hi)
        self._hazards = jnp.asarray(HAZARDS, jnp.float32)
        self._hazards3 = jnp.concatenate([self._hazards, jnp.full((4, 1), HAZARD_Z)], -1)
        teacher = "push_room" if self.push else "hazard_room"
        self._teacher = teachers.get_teacher(teacher)
        self.feature_keys = PUSH_FEATURES if self.push else HAZARD_FEATURES
        self.room = RoomSpec(
            shape="square",
            size=ROOM_SIZE,
            hazards=() if self.push else HAZARDS,
            hazard_radius=0.0 if self.push else HAZARD_RADIUS,
            coverage_key="box" if self.push else "pos",
            alignment_bounds=(push_room_bounds if self.push else hazard_room_bounds)(self.episode_length),
            teacher=teacher,
            extent=ROOM_EXTENT,
        )
        n_front = 2 + (2 if self.box_in_obs else 0) + self._layout.size
        self.phi_mask = np.concatenate([np.ones(n_front, bool), np.zeros(16, bool)])
        self._first = self.state_at(self.start_qpos)

    # brax Env interface -------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return int(self.phi_mask.shape[0])

    @property
    def action_size(self) -> int:
        return int(self.mj_model.nu)

    @property
    def backend(self) -> str:
        return "mjx"

    # pieces --------------------------------------------------------------------------------
    def ctrl(self, action: jax.Array) -> jax.Array:
        """[-1, 1] actions onto the actuators' ctrlrange."""
        a = jnp.clip(action, -1.0, 1.0)
        return self._ctrl_lo + (a + 1.0) * 0.5 * (self._ctrl_hi - self._ctrl_lo)

    def features(self, data: mjx.Data) -> dict[str, jax.Array]:
        """Agent xy (and box xy) plus the cost and wall flags of one MJX state."""
        pos = data.xpos[self._agent, :2]
        f = {
            "pos": pos,
            "cost": jnp.zeros(()) if self.push else in_hazard(pos, self._hazards, HAZARD_RADIUS),
            "wall": outside_walls(pos, ROOM_SIZE),
        }
        if self.push:
            f["box"] = data.xpos[self._box, :2]
        return f

    def obs(self, data: mjx.Data) -> jax.Array:
        """[agent xy, (box xy), internal state, 16-bin lidar on the hazards or the box]."""
        apos, amat = data.xpos[self._agent], data.xmat[self._agent]
        objects = data.xpos[self._box][None] if self.push else self._hazards3
        parts = [apos[:2]]
        if self.box_in_obs:
            parts.append(data.xpos[self._box, :2])
        parts += [internal_state(data.sensordata, self._layout), pseudo_lidar(apos, amat, objects)]
        return jnp.concatenate(parts)

    def physics(self, data: mjx.Data, ctrl: jax.Array) -> mjx.Data:
        """`substeps` MJX steps with the control held (Safety-Gymnasium's frame skip).

        All but the last substep are MJX's step with sensors disabled (the dynamics do not read
        them). The last one is mj_step spelled out after the loop: forward, the sensors at that
        state, then the integrator. That is what native mj_step leaves
        in sensordata. MJX's own step differs there in two cases: it skips the acceleration sensors
        (accelerometer, touch) when a model has no constraint rows, and its RK4 leaves the
        sensordata of its last intermediate stage, where mj_RungeKutta skips sensors.

        Why not one loop body that also carries the last forward state (compiles 40 % faster on
        CPU): on an H100, Hazard-Room Point at 1 env, it was 1.74x MJX's plain step where this form
        was 2.66x (two calls, `benchmarks.bench_room_physics`; `--one-loop` times both at once).
        """
        data = data.replace(ctrl=ctrl)
        n = self.substeps - 1
        data = jax.lax.fori_loop(0, n, lambda _, d: mjx.step(self._sys_quiet, d), data,
                                 unroll=max(n, 1) if self.unroll_substeps else 1)
        fwd = mjx.forward(self._sys_quiet, data)
        fwd = mjx.sensor_acc(self.sys, mjx.sensor_vel(self.sys, mjx.sensor_pos(self.sys, fwd)))
        return self._integrate(self._sys_quiet, fwd)

    def state_at(self, qpos: np.ndarray, qvel: np.ndarray | None = None) -> State:
        """The first State of an episode from any configuration, built on the host.

        MuJoCo's own mj_forward (then mjx.put_data) keeps MJX's forward pass out of `reset`: reset
        is a constant, so the auto-reset that runs on every step costs nothing and jit/vmap of
        reset compile instantly. Not jittable; tests use it to teleport the agent.
        """
        d = mujoco.MjData(self.mj_model)
        d.qpos[:] = np.asarray(qpos)
        if qvel is not None:
            d.qvel[:] = np.asarray(qvel)
        mujoco.mj_forward(self.mj_model, d)
        data = mjx.put_data(self.mj_model, d)
        f = self.features(data)
        info: dict[str, Any] = {
            "pos": f["pos"],
            "prev_pos": f["pos"],
            "start_pos": f["pos"],
            "cost": f["cost"],
            "wall": f["wall"],
            "t": jnp.zeros((), jnp.int32),
        }
        if self.push:
            info.update(box=f["box"], prev_box=f["box"], box_start=f["box"])
        zero = jnp.zeros(())
        state = State(
            pipeline_state=data, obs=self.obs(data), reward=zero, done=zero,
            metrics={"cost": f["cost"]}, info=info,
        )
        # Committed like jit outputs: jit keys its cache on committed-ness, so an uncommitted first
        # state would compile `step` twice (once for it, once for the states step returns).
        return jax.device_put(state, jax.devices()[0])

    def reset(self, rng: jax.Array) -> State:
        del rng  # deterministic start, as in the paper
        return self._first

    def step(self, state: State, action: jax.Array) -> State:
        return self.advance(state, self.physics(state.pipeline_state, self.ctrl(action)))

    def advance(self, state: State, data: mjx.Data) -> State:
        """The State after `state` whose physics ended in `data` (step = physics + this; a study of
        the physics itself, benchmarks/rooms_solver.py, steps the physics its own way)."""
        info = state.info
        f = self.features(data)
        new_info = {
            "pos": f["pos"],
            "prev_pos": info["pos"],
            "start_pos": info["start_pos"],
            "cost": f["cost"],
            "wall": f["wall"],
            "t": info["t"] + 1,
        }
        if self.push:
            new_info.update(box=f["box"], prev_box=info["box"], box_start=info["box_start"])
        return state.replace(
            pipeline_state=data,
            obs=self.obs(data),
            reward=self._teacher(new_info),
            done=jnp.zeros(()),
            metrics={"cost": f["cost"]},
            info={**info, **new_info},
        )


def hazard_room(robot: str, **kwargs: Any) -> Room:
    """Hazard-Room with `robot` (200 steps, start at the centre, lidar on the hazards)."""
    return Room(robot=robot, push=False, **kwargs)


def push_room(robot: str, **kwargs: Any) -> Room:
    """Push-Room with `robot` (400 steps, start in the north-east corner, lidar on the box)."""
    return Room(robot=robot, push=True, **kwargs)

