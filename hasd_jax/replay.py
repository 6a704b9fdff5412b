"""Device replay buffer laid out [episode, t].

Episodes have a fixed length T (they end only by the time limit), so the buffer is a ring of
episodes. Observations are stored once per step, T + 1 per episode: the next observation of step t
is obs[ep, t + 1], which also keeps the pre-reset observation for bootstrapping through truncation.
Query segments are slices [u, u + seg) of one episode, so they can never cross episodes.
"""
from __future__ import annotations

from typing import Dict

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Replay:
    obs: jax.Array  # (C, T + 1, obs_dim)
    action: jax.Array  # (C, T, act_dim)
    feats: Dict[str, jax.Array]  # each (C, T, ...): teacher features of step t (after the step)
    z: jax.Array  # (C, z_dim)
    alpha: jax.Array  # (C,)
    ep_return: jax.Array  # (C,): the env's ground-truth return, written when the episode ends
    pred_return: jax.Array  # (C,): the return under r_psi (SMERL+PbRL), rewritten after each session
    episodes: jax.Array  # int32 scalar: episodes started so far (all envs)
    num_envs: int = struct.field(pytree_node=False, default=1)

    @property
    def capacity(self) -> int:
        return self.obs.shape[0]

    @property
    def horizon(self) -> int:
        return self.action.shape[1]


def init_replay(capacity: int, horizon: int, obs_dim: int, act_dim: int, z_dim: int,
                feat_shapes: Dict[str, tuple], num_envs: int) -> Replay:
    """An empty buffer of `capacity` episodes (rounded so the in-progress batch always fits)."""
    capacity = max(int(capacity), 2 * num_envs)
    return Replay(
        obs=jnp.zeros((capacity, horizon + 1, obs_dim), jnp.float32),
        action=jnp.zeros((capacity, horizon, act_dim), jnp.float32),
        feats={k: jnp.zeros((capacity, horizon) + tuple(s), jnp.float32) for k, s in feat_shapes.items()},
        z=jnp.zeros((capacity, z_dim), jnp.float32),
        alpha=jnp.zeros((capacity,), jnp.float32),
        ep_return=jnp.zeros((capacity,), jnp.float32),
        pred_return=jnp.zeros((capacity,), jnp.float32),
        episodes=jnp.zeros((), jnp.int32),
        num_envs=num_envs,
    )


def current_slots(buf: Replay) -> jax.Array:
    """Slots of the episodes being written now, one per env."""
    return (buf.episodes - buf.num_envs + jnp.arange(buf.num_envs)) % buf.capacity


def start_episodes(buf: Replay, obs0: jax.Array, z: jax.Array, alpha: jax.Array) -> Replay:
    """Open one new episode per env (overwriting the oldest) and store its first observation."""
    slots = (buf.episodes + jnp.arange(buf.num_envs)) % buf.capacity
    return buf.replace(
        obs=buf.obs.at[slots, 0].set(obs0),
        z=buf.z.at[slots].set(z),
        alpha=buf.alpha.at[slots].set(alpha),
        episodes=buf.episodes + buf.num_envs,
    )


def add_step(buf: Replay, t: jax.Array, action: jax.Array, next_obs: jax.Array,
             feats: Dict[str, jax.Array]) -> Replay:
    """Write step t of the in-progress episodes."""
    slots = current_slots(buf)
    return buf.replace(
        obs=buf.obs.at[slots, t + 1].set(next_obs),
        action=buf.action.at[slots, t].set(action),
        feats={k: buf.feats[k].at[slots, t].set(feats[k]) for k in buf.feats},
    )


def maybe_turn_over(buf: Replay, now: jax.Array, returns: jax.Array, obs0: jax.Array, z: jax.Array,
                    alpha: jax.Array, pred_returns: jax.Array | None = None) -> Replay:
    """Record the finished episodes' returns and open the next ones (as `start_episodes`) where
    `now`, else unchanged, without a `lax.cond`.

    Masked scatters of a few values keep the multi-megabyte buffer out of any conditional, which
    XLA would otherwise copy on every step.
    """
    cur = current_slots(buf)
    nxt = (buf.episodes + jnp.arange(buf.num_envs)) % buf.capacity

    def put(arr, idx, new):
        return arr.at[idx].set(jnp.where(now, new, arr[idx]))

    pred = buf.pred_return if pred_returns is None else put(buf.pred_return, cur, pred_returns)
    return buf.replace(
        pred_return=pred,
        ep_return=put(buf.ep_return, cur, returns),
        obs=buf.obs.at[nxt, 0].set(jnp.where(now, obs0, buf.obs[nxt, 0])),
        z=put(buf.z, nxt, z),
        alpha=put(buf.alpha, nxt, alpha),
        episodes=buf.episodes + jnp.where(now, buf.num_envs, 0),
    )


def num_complete(buf: Replay) -> jax.Array:
    """Completed episodes available for sampling (the in-progress ones are excluded)."""
    return jnp.clip(buf.episodes - buf.num_envs, 0, buf.capacity - buf.num_envs)


def recent_slots(buf: Replay, j: jax.Array) -> jax.Array:
    """Slot of the j-th most recent completed episode (j = 0 is the newest)."""
    return (buf.episodes - buf.num_envs - 1 - j) % buf.capacity


def sample_transitions(buf: Replay, key: jax.Array, shape: tuple) -> Dict[str, jax.Array]:
    """Uniform transitions from completed episodes: obs, next_obs, action, z, alpha, their returns and
    features, and where they lie (`slot`, `t`) for arrays kept beside the buffer."""
    k1, k2 = jax.random.split(key)
    n = jnp.maximum(num_complete(buf), 1)
    j = jax.random.randint(k1, shape, 0, n)
    t = jax.random.randint(k2, shape, 0, buf.horizon)
    ep = recent_slots(buf, j)
    return {
        "obs": buf.obs[ep, t],
        "next_obs": buf.obs[ep, t + 1],
        "action": buf.action[ep, t],
        "z": buf.z[ep],
        "alpha": buf.alpha[ep],
        "ep_return": buf.ep_return[ep],
        "pred_return": buf.pred_return[ep],
        "feats": {k: v[ep, t] for k, v in buf.feats.items()},
        "slot": ep,
        "t": t,
    }


def complete_mask(buf: Replay) -> jax.Array:
    """(C,) True for slots holding a completed episode."""
    age = (buf.episodes - buf.num_envs - 1 - jnp.arange(buf.capacity)) % buf.capacity
    return age < num_complete(buf)


def window_episodes(buf: Replay, transitions: int | jax.Array) -> int | jax.Array:
    """The newest episodes that hold `transitions` transitions (at least one; 0: the whole buffer);
    `transitions` may be a run's traced setting."""
    if isinstance(transitions, int):
        if transitions <= 0:
            return buf.capacity
        return max(1, min(buf.capacity, -(-transitions // buf.horizon)))
    episodes = jnp.clip(-(-transitions // buf.horizon), 1, buf.capacity)
    return jnp.where(transitions <= 0, buf.capacity, episodes)


def sample_segments(buf: Replay, key: jax.Array, num: int, length: int, recent: int) -> Dict[str, jax.Array]:
    """`num` segments of `length` steps, each inside one of the `recent` newest completed episodes.

    Start uniform in [0, T - length] (PEBBLE); episodes in progress are excluded.
    """
    k1, k2 = jax.random.split(key)
    n = jnp.maximum(jnp.minimum(num_complete(buf), recent), 1)
    j = jax.random.randint(k1, (num,), 0, n)
    u = jax.random.randint(k2, (num,), 0, buf.horizon - length + 1)
    ep = recent_slots(buf, j)[:, None]
    t = u[:, None] + jnp.arange(length)[None, :]
    return {
        "obs": buf.obs[ep, t],
        "next_obs": buf.obs[ep, t + 1],
        "action": buf.action[ep, t],
        "feats": {k: v[ep, t] for k, v in buf.feats.items()},
        "episode": ep[:, 0],
        "start": u,
    }
