"""Pure-functional environments for hasd-jax; they import nothing from `hasd_jax`.

`ENVS` is the registry, as MuJoCo Playground keeps its own: one explicit dict of name -> constructor,
so no env registers itself and every name is visible here. `make(name, **kwargs)` builds one.
"""
from __future__ import annotations

import contextlib
import functools
import io
import sys
from typing import Any, Callable


def _import_mjx_quietly() -> None:
    """Import mujoco.mjx (brax imports it too) without the two lines it prints where the optional Warp
    backend is absent ("Failed to import warp", "Failed to import mujoco_warp"): the rooms run MJX's JAX
    backend, which needs neither. Anything else it prints still goes to stdout."""
    if "mujoco.mjx" in sys.modules:
        return
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        import mujoco.mjx  # noqa: F401
    sys.stdout.writelines(line for line in out.getvalue().splitlines(keepends=True)
                          if not line.startswith(("Failed to import warp", "Failed to import mujoco_warp")))


_import_mjx_quietly()

from envs_mjx.core import Env, RoomSpec, SkillEnv, State, StraightRays, UnknownEnvError
from envs_mjx.nav2d import Nav2D
from envs_mjx.rooms.room import ROBOTS, hazard_room, push_room

ENVS: dict[str, Callable[..., Env]] = {
    "nav2d": Nav2D,
    "nav2d_random_start": functools.partial(Nav2D, random_start=True),
    "nav2d_random_start_observed": functools.partial(Nav2D, random_start=True, observe_start=True),
    "nav2d_stack3": lambda **kw: Nav2D(stack=3, **{"teacher": "l_shape", **kw}),
    "nav2d_north_east": lambda **kw: Nav2D(**{"teacher": "north_east", **kw}),
    **{f"hazard_room_{r}": functools.partial(hazard_room, r) for r in ROBOTS},
    **{f"push_room_{r}": functools.partial(push_room, r) for r in ROBOTS},
}


def registered() -> list[str]:
    """Names of every environment, sorted."""
    return sorted(ENVS)


def make(name: str, **kwargs: Any) -> Env:
    """Build a registered environment; an unknown name raises one clear error."""
    if name not in ENVS:
        raise UnknownEnvError(f"unknown env {name!r}; known: {', '.join(registered())}")
    return ENVS[name](**kwargs)


__all__ = ["ENVS", "Env", "RoomSpec", "SkillEnv", "State", "StraightRays", "UnknownEnvError", "make", "registered"]
