"""Pure-functional environments for hasd-jax; they import nothing from `hasd_jax`.

`ENVS` is the registry, as MuJoCo Playground keeps its own: one explicit dict of name -> constructor,
so no env registers itself and every name is visible here, and beside it, as Playground keeps its
`_cfgs` beside its `_envs`, each env's family (what a trainer's presets key on) and the type of the
settings its runs may change (`options_type`, e.g. a room's physics). `make(name, options)` builds one.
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
from envs_mjx.rooms.room import ROBOTS, RoomOptions, hazard_room, push_room

ENVS: dict[str, Callable[..., Env]] = {
    "nav2d": Nav2D,
    "nav2d_random_start": functools.partial(Nav2D, random_start=True),
    "nav2d_random_start_observed": functools.partial(Nav2D, random_start=True, observe_start=True),
    "nav2d_stack3": lambda **kw: Nav2D(stack=3, **{"teacher": "l_shape", **kw}),
    "nav2d_north_east": lambda **kw: Nav2D(**{"teacher": "north_east", **kw}),
    **{f"hazard_room_{r}": functools.partial(hazard_room, r) for r in ROBOTS},
    **{f"push_room_{r}": functools.partial(push_room, r) for r in ROBOTS},
}


# name -> (family, robot): the 2-D navigation room or a MuJoCo room, and the room's robot
FAMILIES: dict[str, tuple[str, str]] = {
    **{n: ("nav2d", "") for n in ENVS if n.startswith("nav2d")},
    **{f"{room}_room_{r}": ("room", r) for room in ("hazard", "push") for r in ROBOTS},
}
# family -> the dataclass of settings its runs may change (its defaults build the env as registered)
OPTIONS: dict[str, type] = {"room": RoomOptions}


def registered() -> list[str]:
    """Names of every environment, sorted."""
    return sorted(ENVS)


def _check_name(name: str) -> None:
    if name not in ENVS:
        raise UnknownEnvError(f"unknown env {name!r}; known: {', '.join(registered())}")


def family(name: str) -> str:
    """'nav2d' or 'room': what presets and settings are chosen by."""
    _check_name(name)
    return FAMILIES[name][0]


def robot(name: str) -> str:
    """The robot of a MuJoCo room ('' for Nav2D)."""
    _check_name(name)
    return FAMILIES[name][1]


def options_type(name: str) -> type | None:
    """The dataclass of the env's settings (RoomOptions for the rooms), or None where it has none."""
    return OPTIONS.get(family(name))


def make(name: str, options: Any = None, **kwargs: Any) -> Env:
    """Build a registered environment with its `options` (an `options_type(name)` instance, or None
    for its defaults); an unknown name raises one clear error."""
    _check_name(name)
    if options is not None:
        options.check()
        kwargs = {**options.kwargs(), **kwargs}
    return ENVS[name](**kwargs)


__all__ = ["ENVS", "Env", "RoomOptions", "RoomSpec", "SkillEnv", "State", "StraightRays", "UnknownEnvError", "family",
           "make", "options_type", "registered", "robot"]
