"""Room geometry shared by the envs, the downstream task and the experiments: hazard discs and
uniform points in a room. Pure jnp."""
from __future__ import annotations

import jax
import jax.numpy as jnp

from envs_mjx.core import RoomSpec


def in_hazard(pos: jax.Array, centres: jax.Array, radius: float) -> jax.Array:
    """1.0 where `pos` (..., 2) lies inside any hazard disc (centres (H, 2)), else 0.0."""
    d2 = jnp.sum((pos[..., None, :] - centres) ** 2, axis=-1)
    return jnp.any(d2 <= radius**2, axis=-1).astype(jnp.float32)


def in_room_hazard(pos: jax.Array, room: RoomSpec) -> jax.Array:
    """True where `pos` (..., 2) lies in one of `room`'s hazard discs (a room without hazards: never)."""
    if not room.hazards:
        return jnp.zeros(pos.shape[:-1], bool)
    c = jnp.asarray(room.hazards, jnp.float32)
    return jnp.any(jnp.sum((pos[..., None, :] - c) ** 2, -1) <= room.hazard_radius**2, -1)


def uniform_in_room(key: jax.Array, room: RoomSpec, num: int) -> jax.Array:
    """`num` points uniform in the room (circle or square), hazards included: callers reject the
    points they cannot use (`in_room_hazard`)."""
    k1, k2 = jax.random.split(key)
    if room.shape == "circle":
        r = room.size * jnp.sqrt(jax.random.uniform(k1, (num,)))
        th = jax.random.uniform(k2, (num,), minval=0.0, maxval=2 * jnp.pi)
        return jnp.stack([r * jnp.cos(th), r * jnp.sin(th)], -1)
    return jax.random.uniform(k1, (num, 2), minval=-room.size, maxval=room.size)
