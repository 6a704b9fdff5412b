"""Safety-Gymnasium's pseudo-lidar in jnp: no ray casting, one reading per object type.

Each object is put in the agent's frame (ego = ((p - a) @ R)[:2], R the agent body's rotation
matrix), its bearing picks one of `num_bins` equal angular bins and its reading is
max(0, max_dist - d) / max_dist. Readings of several objects take the maximum per bin. With aliasing
the two neighbouring bins also get alias * s and (1 - alias) * s, where alias is the fractional
position of the bearing inside its bin, exactly as Safety-Gymnasium's `_obs_lidar_pseudo`.
Dense (objects x bins) comparisons instead of a scatter keep it vmap- and GPU-friendly.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

NUM_BINS = 16
MAX_DIST = 3.0


def pseudo_lidar(
    agent_pos: jax.Array,
    agent_mat: jax.Array,
    objects: jax.Array,
    num_bins: int = NUM_BINS,
    max_dist: float = MAX_DIST,
    alias: bool = True,
) -> jax.Array:
    """(num_bins,) readings in [0, 1] of `objects` (K, 3) seen from `agent_pos` (3,), `agent_mat` (3, 3)."""
    ego = ((objects - agent_pos) @ agent_mat)[:, :2]
    dist = jnp.sqrt(jnp.sum(ego**2, axis=-1))
    angle = jnp.mod(jnp.arctan2(ego[:, 1], ego[:, 0]), 2 * jnp.pi)
    bin_size = 2 * jnp.pi / num_bins
    # float32 rounds a bearing just below 2 pi up to 2 pi: keep it in the last bin (frac = 1), as
    # float64 Safety-Gymnasium would, instead of wrapping to bin 0 with frac = num_bins.
    b = jnp.minimum(jnp.floor(angle / bin_size).astype(jnp.int32), num_bins - 1)
    s = jnp.maximum(0.0, max_dist - dist) / max_dist
    bins = jnp.arange(num_bins)
    vals = jnp.where(bins[None, :] == b[:, None], s[:, None], 0.0)  # (K, num_bins)
    if alias:
        frac = jnp.clip((angle - b * bin_size) / bin_size, 0.0, 1.0)
        plus = jnp.where(bins[None, :] == ((b + 1) % num_bins)[:, None], (frac * s)[:, None], 0.0)
        minus = jnp.where(bins[None, :] == ((b - 1) % num_bins)[:, None], ((1 - frac) * s)[:, None], 0.0)
        vals = jnp.maximum(vals, jnp.maximum(plus, minus))
    return jnp.max(vals, axis=0)
