"""The environment protocol: brax's `Env` and `State`, and what the skill trainer reads beyond them.

Our environments are `brax.envs.Env`s with brax's `State`, so brax's own wrappers and trainers run on
them unchanged. Environments know nothing of learning: everything a teacher or a metric needs is put
in `state.info`, and the trainer copies the keys an env declares in `feature_keys` (`SkillEnv`).
The registry of names is `envs_mjx.ENVS`.
"""
from __future__ import annotations

import dataclasses
from typing import Protocol, runtime_checkable

import jax
import numpy as np
from brax.envs.base import Env, State

__all__ = ["Env", "State", "RoomSpec", "SkillEnv", "StraightRays", "UnknownEnvError"]


class UnknownEnvError(ValueError):
    """Raised for an environment name that is not registered."""


@dataclasses.dataclass(frozen=True)
class RoomSpec:
    """What evaluation and plots need to know of an env's geometry (no dynamics here).

    shape: 'circle' (radius = size) or 'square' (half side = size), centred at the origin.
    hazards: ((x, y), ...) disc centres with `hazard_radius`.
    coverage_key: the info key whose xy is binned for coverage ('pos', or 'box' in Push-Room).
    alignment_bounds: (lo, hi) of the ground-truth episode return used to normalise alignment,
    fixed per env so numbers compare across runs.
    """

    shape: str
    size: float
    hazards: tuple[tuple[float, float], ...] = ()
    hazard_radius: float = 0.0
    coverage_key: str = "pos"
    bin_size: float = 0.1
    alignment_bounds: tuple[float, float] = (0.0, 1.0)
    teacher: str = "nav2d"
    extent: float | None = None  # plotting / binning half-extent (defaults to size)

    def bins_in_room(self) -> int:
        """Number of coverage bins whose centre lies inside the room (coverage_norm's divisor)."""
        ext = self.extent or self.size
        edges = np.arange(-ext, ext + 1e-9, self.bin_size)
        centres = edges[:-1] + self.bin_size / 2
        cx, cy = np.meshgrid(centres, centres)
        if self.shape == "circle":
            inside = cx**2 + cy**2 <= self.size**2
        else:
            inside = (np.abs(cx) <= self.size) & (np.abs(cy) <= self.size)
        return int(inside.sum())


@runtime_checkable
class SkillEnv(Protocol):
    """What the skill trainer, its teachers and its metrics read of an env beyond brax's `Env`.

    feature_keys: the `state.info` keys stored with every transition (what teachers score and the
        reward model's queries show); every env has at least pos, prev_pos, start_pos, cost, wall.
    phi_mask: which observation dims the skill encoder phi sees (None: all of them).
    room: the geometry evaluation and plots use.
    episode_length: steps per episode (episodes end by this time limit only).
    """

    feature_keys: tuple[str, ...]
    phi_mask: np.ndarray | None
    room: RoomSpec
    episode_length: int

    def reset(self, rng: jax.Array) -> State: ...

    def step(self, state: State, action: jax.Array) -> State: ...


@runtime_checkable
class StraightRays(Protocol):
    """Envs the collapse probe (`hasd_jax.probe`) can cast straight full-speed rays in."""

    random_start: bool

    def heading_action(self, theta: jax.Array) -> jax.Array:
        """The action of a full-speed step towards `theta` (radians)."""
        ...
