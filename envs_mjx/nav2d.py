"""Nav2D: a circular room with four hazards, in pure jnp.

Circular room of radius 1 centred at the origin; obs = (x, y) (or the last 3 positions for the
L-shape preference); action a in [-1, 1]^2 maps to direction theta = pi (a0 + 1) and step length
(a1 + 1) / 2 * max_step, with max_step = 10/255 (gym-nav2d's 10 px step on its 255 px arena). A move
that would leave the room stops at the wall (projected back onto the circle). 75 steps per episode.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from envs_mjx import teachers
from envs_mjx.core import Env, RoomSpec, State
from envs_mjx.geometry import in_hazard

FEATURE_KEYS = ("pos", "prev_pos", "prev2_pos", "start_pos", "cost", "wall")

# Ground-truth episode-return bounds used to normalise alignment. nav2d: hi = straight to the wall at
# full speed then along it (65.6), lo = straight into a hazard centre and stay (-15.4), both simulated
# with this env; l_shape and north_east: per-step reward bounds times 75 steps.
ALIGNMENT_BOUNDS = {
    "nav2d": (-16.0, 66.0),
    "north_east": (-75.0, 66.0),
    "l_shape": (75.0 * (1.0 - 3.141592653589793 / 2), 75.0),
}


class Nav2D(Env):
    """The paper's 2-D navigation room; `random_start` and `stack` give the appendix variants."""

    def __init__(
        self,
        radius: float = 1.0,
        max_step: float = 10.0 / 255.0,
        episode_length: int = 75,
        hazards: tuple[tuple[float, float], ...] = teachers.NAV2D_HAZARDS,
        hazard_radius: float = teachers.NAV2D_HAZARD_RADIUS,
        random_start: bool = False,
        stack: int = 1,
        teacher: str = "nav2d",
        observe_start: bool = False,
    ):
        if stack not in (1, 3):
            raise ValueError("stack must be 1 or 3")
        self.radius = float(radius)
        self.max_step = float(max_step)
        self.episode_length = int(episode_length)
        self.hazard_centres = jnp.asarray(hazards, jnp.float32).reshape(-1, 2)
        self.hazard_radius = float(hazard_radius)
        self.random_start = bool(random_start)
        self.stack = int(stack)
        # The Nav2D teacher scores |p_t - p_0|; with a random start p_0 is not in the observation, so
        # r_psi(s, a) cannot represent that term. `observe_start` appends p_0 to the observation (hidden
        # from phi) to test what that costs (experiments/random_start_reward.py).
        self.observe_start = bool(observe_start)
        self.feature_keys = FEATURE_KEYS
        self._teacher = teachers.get_teacher(teacher)
        self.room = RoomSpec(
            shape="circle",
            size=self.radius,
            hazards=tuple(tuple(map(float, h)) for h in hazards),
            hazard_radius=self.hazard_radius,
            coverage_key="pos",
            alignment_bounds=ALIGNMENT_BOUNDS[teacher] if teacher in ALIGNMENT_BOUNDS else (0.0, 1.0),
            teacher=teacher,
        )
        # phi sees the whole observation in Nav2D (but not an observed start).
        self.phi_mask = np.r_[np.ones(2 * self.stack, bool), np.zeros(2, bool)] if self.observe_start else None

    # brax Env interface -------------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return 2 * self.stack + 2 * self.observe_start

    @property
    def action_size(self) -> int:
        return 2

    @property
    def backend(self) -> str:
        return "jnp"

    def _start(self, rng: jax.Array) -> jax.Array:
        if not self.random_start:
            return jnp.zeros(2, jnp.float32)
        # Rejection sampling with a fixed number of candidates keeps it jittable; with hazards
        # covering ~16% of the room the chance that all 64 fail is ~1e-51.
        k1, k2 = jax.random.split(rng)
        r = self.radius * jnp.sqrt(jax.random.uniform(k1, (64,)))
        th = jax.random.uniform(k2, (64,), minval=0.0, maxval=2 * jnp.pi)
        cand = jnp.stack([r * jnp.cos(th), r * jnp.sin(th)], -1)
        ok = in_hazard(cand, self.hazard_centres, self.hazard_radius) == 0
        return cand[jnp.argmax(ok)]

    def _obs(self, pos, prev, prev2, start):
        obs = pos if self.stack == 1 else jnp.concatenate([prev2, prev, pos], -1)
        return jnp.concatenate([obs, start], -1) if self.observe_start else obs

    def reset(self, rng: jax.Array) -> State:
        pos = self._start(rng)
        info = {
            "pos": pos,
            "prev_pos": pos,
            "prev2_pos": pos,
            "start_pos": pos,
            "cost": in_hazard(pos, self.hazard_centres, self.hazard_radius),
            "wall": jnp.zeros(()),
            "t": jnp.zeros((), jnp.int32),
        }
        zero = jnp.zeros(())
        return State(
            pipeline_state=None,
            obs=self._obs(pos, pos, pos, pos),
            reward=zero,
            done=zero,
            metrics={"cost": zero},
            info=info,
        )

    def heading_action(self, theta: jax.Array) -> jax.Array:
        """The action of a full-speed step towards `theta` (radians in [0, 2 pi)): the inverse of `move`'s map."""
        return jnp.stack([theta / jnp.pi - 1.0, jnp.ones_like(theta)])

    def move(self, pos: jax.Array, action: jax.Array) -> tuple[jax.Array, jax.Array]:
        """The deterministic dynamics: (new position, 1.0 if the wall stopped the move)."""
        a = jnp.clip(action, -1.0, 1.0)
        theta = jnp.pi * (a[0] + 1.0)
        step = (a[1] + 1.0) / 2.0 * self.max_step
        new = pos + step * jnp.stack([jnp.cos(theta), jnp.sin(theta)])
        dist = jnp.sqrt(jnp.sum(new**2))
        outside = dist > self.radius
        new = jnp.where(outside, new / jnp.maximum(dist, 1e-12) * self.radius, new)
        return new, outside.astype(jnp.float32)

    def step(self, state: State, action: jax.Array) -> State:
        info = state.info
        pos, wall = self.move(info["pos"], action)
        new_info = {
            "pos": pos,
            "prev_pos": info["pos"],
            "prev2_pos": info["prev_pos"],
            "start_pos": info["start_pos"],
            "cost": in_hazard(pos, self.hazard_centres, self.hazard_radius),
            "wall": wall,
            "t": info["t"] + 1,
        }
        reward = self._teacher(new_info)
        obs = self._obs(pos, info["pos"], info["prev_pos"], info["start_pos"])
        return state.replace(
            obs=obs,
            reward=reward,
            done=jnp.zeros(()),
            metrics={**state.metrics, "cost": new_info["cost"]},
            info={**state.info, **new_info},
        )

