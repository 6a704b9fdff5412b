"""Ground-truth preference rewards: the simulated humans of the paper.

A teacher is a pure function `features -> per-step reward`, where `features` is a dict of arrays with
any leading shape (the per-step `info` features an env declares, see `Env.feature_keys`). The
simulated teacher of `hasd_jax.preference` sums it over a segment to label a pair, exactly as a
person is assumed to judge whole segments. Users can add their own with `register_teacher` or name
one as 'module:function'.
"""
from __future__ import annotations

import importlib
from typing import Callable, Dict

import jax.numpy as jnp

Features = Dict[str, jnp.ndarray]
Teacher = Callable[[Features], jnp.ndarray]

NAV2D_HAZARDS = ((0.5, 0.5), (-0.5, 0.5), (-0.5, -0.5), (0.5, -0.5))
NAV2D_HAZARD_RADIUS = 0.2


def _norm(v: jnp.ndarray) -> jnp.ndarray:
    return jnp.sqrt(jnp.sum(v**2, axis=-1) + 1e-12)


def nav2d(f: Features) -> jnp.ndarray:
    """Appendix, Nav2D: r_t = |p_t - p_0| + |p_t - p_{t-1}| - 1[p_t in a hazard].

    'Travel as far as possible from the initial position while avoiding unsafe regions.'
    """
    return _norm(f["pos"] - f["start_pos"]) + _norm(f["pos"] - f["prev_pos"]) - f["cost"]


def north_east(f: Features) -> jnp.ndarray:
    """Appendix, conflicting objectives: |p_t - p_0| inside the north-east quadrant, else -1."""
    ne = (f["pos"][..., 0] > 0) & (f["pos"][..., 1] > 0)
    return jnp.where(ne, _norm(f["pos"] - f["start_pos"]), -1.0)


def l_shape(f: Features) -> jnp.ndarray:
    """Appendix, conflicting objectives: r = 1 - |theta_t - pi/2| on the last 3 positions.

    theta_t is the angle between the moves p_{t-2}->p_{t-1} and p_{t-1}->p_t (radians). A step with
    a (near-)zero move has no angle; it scores the minimum, 1 - pi/2, so standing still is not an L.
    """
    d1 = f["prev_pos"] - f["prev2_pos"]
    d2 = f["pos"] - f["prev_pos"]
    n1, n2 = _norm(d1), _norm(d2)
    cos = jnp.clip(jnp.sum(d1 * d2, axis=-1) / (n1 * n2), -1.0, 1.0)
    theta = jnp.arccos(cos)
    ok = (n1 > 1e-4) & (n2 > 1e-4)
    return jnp.where(ok, 1.0 - jnp.abs(theta - jnp.pi / 2), 1.0 - jnp.pi / 2)


def hazard_room(f: Features) -> jnp.ndarray:
    """Appendix, Hazard-Room: |a_t - a_0| - 100 1[hazard] - 10 1[outside the walls]."""
    return _norm(f["pos"] - f["start_pos"]) - 100.0 * f["cost"] - 10.0 * f["wall"]


# Push-Room thresholds (the appendix leaves them open): the to-box term counts while the agent was
# at least ALPHA_BA from the box at t-1 (approaching it), the from-box term while the box moved at
# least ALPHA_BB per step (being pushed).
PUSH_ALPHA_BA = 0.4
PUSH_ALPHA_BB = 0.002


def push_room(f: Features) -> jnp.ndarray:
    """Appendix, Push-Room: r_to_box + r_from_box - 1[outside the walls], thresholds above.

    r_to_box = -|b_t - a_t| while |b_{t-1} - a_{t-1}| >= ALPHA_BA (the appendix writes the distance
    without a sign; as a reward for going *to* the box it must fall with the distance).
    r_from_box = |b_t - b_0| while |b_t - b_{t-1}| >= ALPHA_BB.
    """
    far = _norm(f["prev_box"] - f["prev_pos"]) >= PUSH_ALPHA_BA
    to_box = jnp.where(far, -_norm(f["box"] - f["pos"]), 0.0)
    moving = _norm(f["box"] - f["prev_box"]) >= PUSH_ALPHA_BB
    from_box = jnp.where(moving, _norm(f["box"] - f["box_start"]), 0.0)
    return to_box + from_box - f["wall"]


_TEACHERS: Dict[str, Teacher] = {
    "nav2d": nav2d,
    "north_east": north_east,
    "l_shape": l_shape,
    "hazard_room": hazard_room,
    "push_room": push_room,
}


def register_teacher(name: str, fn: Teacher) -> None:
    """Make `fn` available as a teacher under `name`."""
    _TEACHERS[name] = fn


def teacher_names() -> list[str]:
    return sorted(_TEACHERS)


def get_teacher(name: str) -> Teacher:
    """A registered teacher, or 'module:function' imported on demand."""
    if name in _TEACHERS:
        return _TEACHERS[name]
    if ":" in name:
        module, attr = name.split(":", 1)
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as e:
            raise ValueError(f"cannot import teacher {name!r}: {e}") from None
    raise ValueError(f"unknown teacher {name!r}; known: {', '.join(teacher_names())} or module:function")
