"""Device replay buffer laid out [episode, t].

Episodes have a fixed length T (they end only by the time limit), so the buffer is a ring of
episodes. Observations are stored once per step, T + 1 per episode: the next observation of step t
is obs[ep, t + 1], which also keeps the pre-reset observation for bootstrapping through truncation.
Query segments are slices [u, u + seg) of one episode, so they can never cross episodes.

Everything a step writes (the next observation, the action and the teacher's features) lies side by
side in one row of `steps`, so a step is one write into the buffer (one GPU kernel launch, where a
field apiece would cost 9; `benchmarks.gpu_kernels`). A transition's fields are read one gather
each: reading whole rows changes how XLA's CPU code rounds the φ loss.
"""
from __future__ import annotations

import math
from typing import Dict

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from hasd_jax.checkpoint import Upgrade


@struct.dataclass
class Replay:
    # (C, T + 1, width): row 0 holds the episode's first observation (the rest of it zero), row t + 1 the
    # observation after step t, that step's action and its teacher features (`columns` says where)
    steps: jax.Array
    z: jax.Array  # (C, z_dim)
    alpha: jax.Array  # (C,)
    ep_return: jax.Array  # (C,): the env's ground-truth return, written when the episode ends
    pred_return: jax.Array  # (C,): the return under r_psi (SMERL+PbRL), rewritten after each session
    episodes: jax.Array  # int32 scalar: episodes started so far (all envs)
    num_envs: int = struct.field(pytree_node=False, default=1)
    # ((name, first column, shape), ...): "obs", "action", then each feature
    columns: tuple = struct.field(pytree_node=False, default=())

    @property
    def capacity(self) -> int:
        return self.steps.shape[-3]

    @property
    def horizon(self) -> int:
        return self.steps.shape[-2] - 1

    @property
    def obs(self) -> jax.Array:
        """(C, T + 1, obs_dim), after any leading run axes (as every view)"""
        return field(self, "obs", self.steps)

    @property
    def action(self) -> jax.Array:
        """(C, T, act_dim)"""
        return field(self, "action", self.steps[..., 1:, :])

    @property
    def feats(self) -> Dict[str, jax.Array]:
        """each (C, T, ...): teacher features of step t (after the step)"""
        return {name: field(self, name, self.steps[..., 1:, :]) for name, _, _ in self.columns[2:]}


def _column(buf: Replay, name: str) -> tuple[int, tuple]:
    """(first column, shape) of field `name` in a row of `buf.steps`."""
    for n, start, shape in buf.columns:
        if n == name:
            return start, tuple(shape)
    raise KeyError(name)


def field(buf: Replay, name: str, rows: jax.Array) -> jax.Array:
    """Field `name` of rows read from `buf.steps` (any leading index shape), in its own shape."""
    start, shape = _column(buf, name)
    return rows[..., start:start + math.prod(shape)].reshape(rows.shape[:-1] + shape)


def _take(buf: Replay, name: str, ep: jax.Array, row: jax.Array) -> jax.Array:
    """Field `name` of rows `row` of episodes `ep`, read alone (one gather of its columns)."""
    start, shape = _column(buf, name)
    x = buf.steps[ep, row, start:start + math.prod(shape)]
    return x.reshape(x.shape[:-1] + shape)


def pack(buf: Replay, fields: Dict[str, jax.Array], lead: int) -> jax.Array:
    """`fields` (every column, each with `lead` leading axes) side by side in rows of `buf.steps`."""
    parts = [jnp.asarray(fields[name], jnp.float32).reshape(fields[name].shape[:lead] + (math.prod(shape),))
             for name, _, shape in buf.columns]
    return jnp.concatenate(parts, -1)


def init_replay(capacity: int, horizon: int, obs_dim: int, act_dim: int, z_dim: int,
                feat_shapes: Dict[str, tuple], num_envs: int) -> Replay:
    """An empty buffer of `capacity` episodes (rounded so the in-progress batch always fits)."""
    capacity = max(int(capacity), 2 * num_envs)
    columns, start = [], 0
    for name, shape in (("obs", (obs_dim,)), ("action", (act_dim,)), *feat_shapes.items()):
        columns.append((name, start, tuple(shape)))
        start += math.prod(shape)
    return Replay(
        steps=jnp.zeros((capacity, horizon + 1, start), jnp.float32),
        z=jnp.zeros((capacity, z_dim), jnp.float32),
        alpha=jnp.zeros((capacity,), jnp.float32),
        ep_return=jnp.zeros((capacity,), jnp.float32),
        pred_return=jnp.zeros((capacity,), jnp.float32),
        episodes=jnp.zeros((), jnp.int32),
        num_envs=num_envs,
        columns=tuple(columns),
    )


def checkpoint_upgrade(buf: Replay, prefix: str = "buf") -> Upgrade:
    """The `checkpoint.Upgrade` that builds `steps` from a checkpoint of the layout with a leaf per field
    (`<prefix>.obs`, `.action`, `.feats.<name>`), for a buffer of `buf`'s shape (leading run axes kept)."""
    names = [name for name, _, _ in buf.columns]
    sources = tuple(f"{prefix}.{n}" if n in ("obs", "action") else f"{prefix}.feats.{n}" for n in names)

    def build(arrays: list) -> np.ndarray:
        steps = np.zeros(buf.steps.shape, np.float32)
        for (name, start, shape), x in zip(buf.columns, arrays):
            width = math.prod(shape)
            rows = steps if name == "obs" else steps[..., 1:, :]
            rows[..., start:start + width] = np.reshape(x, x.shape[:rows.ndim - 1] + (width,))
        return steps

    return Upgrade(target=f"{prefix}.steps", sources=sources, build=build)


def with_episodes(buf: Replay, obs: jax.Array, action: jax.Array, feats: Dict[str, jax.Array]) -> Replay:
    """`buf` with its first episodes' steps replaced by given ones (obs (n, T + 1, ...), action and feats
    (n, T, ...)): for filling a buffer outside the training loop."""
    n = obs.shape[0]
    rows = pack(buf, {"action": action, **feats, "obs": obs[:, 1:]}, 2)
    first = jnp.zeros((n, 1, buf.steps.shape[-1]), jnp.float32).at[..., :obs.shape[-1]].set(obs[:, :1])
    return buf.replace(steps=buf.steps.at[:n].set(jnp.concatenate([first, rows], 1)))


def current_slots(buf: Replay) -> jax.Array:
    """Slots of the episodes being written now, one per env."""
    return (buf.episodes - buf.num_envs + jnp.arange(buf.num_envs)) % buf.capacity


def start_episodes(buf: Replay, obs0: jax.Array, z: jax.Array, alpha: jax.Array) -> Replay:
    """Open one new episode per env (overwriting the oldest) and store its first observation."""
    slots = (buf.episodes + jnp.arange(buf.num_envs)) % buf.capacity
    return buf.replace(
        steps=buf.steps.at[slots, 0, :obs0.shape[-1]].set(obs0),
        z=buf.z.at[slots].set(z),
        alpha=buf.alpha.at[slots].set(alpha),
        episodes=buf.episodes + buf.num_envs,
    )


def add_step(buf: Replay, t: jax.Array, action: jax.Array, next_obs: jax.Array,
             feats: Dict[str, jax.Array]) -> Replay:
    """Write step t of the in-progress episodes."""
    slots = current_slots(buf)
    row = pack(buf, {"obs": next_obs, "action": action, **feats}, 1)
    return buf.replace(steps=buf.steps.at[slots, t + 1].set(row))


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
        steps=buf.steps.at[nxt, 0, :obs0.shape[-1]].set(jnp.where(now, obs0, buf.steps[nxt, 0, :obs0.shape[-1]])),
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
        "obs": _take(buf, "obs", ep, t),
        "next_obs": _take(buf, "obs", ep, t + 1),
        "action": _take(buf, "action", ep, t + 1),
        "z": buf.z[ep],
        "alpha": buf.alpha[ep],
        "ep_return": buf.ep_return[ep],
        "pred_return": buf.pred_return[ep],
        "feats": {name: _take(buf, name, ep, t + 1) for name, _, _ in buf.columns[2:]},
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
    rows = buf.steps[ep, u[:, None] + jnp.arange(length + 1)[None, :]]  # (num, length + 1, width)
    after = rows[:, 1:]
    return {
        "obs": field(buf, "obs", rows[:, :-1]),
        "next_obs": field(buf, "obs", after),
        "action": field(buf, "action", after),
        "feats": {name: field(buf, name, after) for name, _, _ in buf.columns[2:]},
        "episode": ep[:, 0],
        "start": u,
    }
