"""Environment protocol, wrappers and registry.

Our environments are `brax.envs.Env`s with brax's `State`, so brax's own wrappers and trainers run on
them unchanged. Environments know nothing of learning: everything a teacher or a metric needs is put
in `state.info` (see `FEATURE_KEYS` below) and the trainer copies the keys an env declares.
"""
from __future__ import annotations

import dataclasses
import importlib
from typing import Any, Callable, Dict

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper

__all__ = [
    "Env",
    "State",
    "Wrapper",
    "EpisodeWrapper",
    "AutoResetWrapper",
    "VmapWrapper",
    "register",
    "make",
    "registered",
    "UnknownEnvError",
]


class UnknownEnvError(ValueError):
    """Raised for an environment name that is not registered."""


class EpisodeWrapper(Wrapper):
    """Counts steps and flags the time limit as truncation (not termination).

    Skill discovery episodes end only by the time limit, so `done` is set with `truncation=1`: a
    learner must bootstrap through it, and store the pre-reset observation.
    """

    def __init__(self, env: Env, episode_length: int):
        super().__init__(env)
        self.episode_length = int(episode_length)

    def reset(self, rng: jax.Array) -> State:
        state = self.env.reset(rng)
        info = dict(state.info)
        info["steps"] = jnp.zeros((), jnp.int32)
        info["truncation"] = jnp.zeros(())
        return state.replace(info=info)

    def step(self, state: State, action: jax.Array) -> State:
        next_state = self.env.step(state, action)
        steps = state.info["steps"] + 1
        truncated = (steps >= self.episode_length).astype(jnp.float32)
        done = jnp.maximum(next_state.done, truncated)
        info = dict(next_state.info)
        info["steps"] = steps
        info["truncation"] = truncated
        return next_state.replace(done=done, info=info)


class AutoResetWrapper(Wrapper):
    """Resets finished episodes with a *fresh* key, so random starts are re-randomised.

    brax's own AutoResetWrapper restores the first start state; ours draws a new one. The
    observation before the reset is kept in `info['last_obs']` for bootstrapping.
    """

    def reset(self, rng: jax.Array) -> State:
        rng, sub = jax.random.split(rng)
        state = self.env.reset(sub)
        info = dict(state.info)
        info["reset_key"] = rng
        info["last_obs"] = state.obs
        return state.replace(info=info)

    def step(self, state: State, action: jax.Array) -> State:
        key, sub = jax.random.split(state.info["reset_key"])
        stepped = self.env.step(state, action)
        fresh = self.env.reset(sub)
        done = stepped.done

        def pick(a, b):
            cond = done.reshape(done.shape + (1,) * (a.ndim - done.ndim)) > 0
            return jnp.where(cond, b, a)

        obs = pick(stepped.obs, fresh.obs)
        pipeline_state = jax.tree.map(pick, stepped.pipeline_state, fresh.pipeline_state)
        info = dict(stepped.info)
        for k, v in fresh.info.items():
            if k in info and k not in ("truncation", "reset_key", "last_obs"):
                info[k] = jax.tree.map(pick, info[k], v)
        info["reset_key"] = key
        info["last_obs"] = stepped.obs
        return stepped.replace(obs=obs, pipeline_state=pipeline_state, info=info)


class VmapWrapper(Wrapper):
    """Vectorises reset and step over a leading batch axis."""

    def __init__(self, env: Env, batch_size: int | None = None):
        super().__init__(env)
        self.batch_size = batch_size

    def reset(self, rng: jax.Array) -> State:
        if self.batch_size is not None:
            rng = jax.random.split(rng, self.batch_size)
        return jax.vmap(self.env.reset)(rng)

    def step(self, state: State, action: jax.Array) -> State:
        return jax.vmap(self.env.step)(state, action)


_REGISTRY: Dict[str, Callable[..., Env] | str] = {}


def register(name: str, constructor: Callable[..., Env] | str) -> None:
    """Register an environment constructor (or a lazy 'module:attr' path) under `name`."""
    _REGISTRY[name] = constructor


def registered() -> list[str]:
    """Names of every registered environment."""
    _load_builtin()
    return sorted(_REGISTRY)


def make(name: str, **kwargs: Any) -> Env:
    """Build a registered environment; unknown names raise one clear error."""
    _load_builtin()
    if name not in _REGISTRY:
        raise UnknownEnvError(f"unknown env {name!r}; known: {', '.join(sorted(_REGISTRY))}")
    ctor = _REGISTRY[name]
    if isinstance(ctor, str):
        module, attr = ctor.split(":")
        ctor = getattr(importlib.import_module(module), attr)
    return ctor(**kwargs)


_LOADED = False


def _load_builtin() -> None:
    """Import the built-in env modules once; each registers its own names."""
    global _LOADED
    if _LOADED:
        return
    _LOADED = True
    importlib.import_module("envs_mjx.nav2d")
    try:
        importlib.import_module("envs_mjx.rooms")
    except ModuleNotFoundError as e:  # rooms are optional until written
        if "envs_mjx.rooms" not in str(e):
            raise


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
        import numpy as np

        ext = self.extent or self.size
        edges = np.arange(-ext, ext + 1e-9, self.bin_size)
        centres = edges[:-1] + self.bin_size / 2
        cx, cy = np.meshgrid(centres, centres)
        if self.shape == "circle":
            inside = cx**2 + cy**2 <= self.size**2
        else:
            inside = (np.abs(cx) <= self.size) & (np.abs(cy) <= self.size)
        return int(inside.sum())
