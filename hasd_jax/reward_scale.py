"""How HaSD puts its two reward terms on one scale before alpha weighs them (`scale.mode`).

The paper's reward r = alpha r_psi(s, a) + (phi(s') - phi(s))^T z fixes neither term's units. Under
LSD's Euclidean constraint r_DSD is at most |z| |s' - s| per step (about 0.04 |z| in Nav2D), while
r_psi is a tanh output of order 1, so what a given alpha means depends on the state's units and on how
far the Bradley-Terry logits have grown. Each mode is one reading, with the code it follows
(k = skill.dsd_scale, alpha = 0 until the first feedback session):

  raw         alpha r_psi + k r_DSD: the literal equation.
  metra       raw, with phi constrained to mean_d (phi(s') - phi(s))_d^2 <= 1 per step and unit-length z
              (seohongpark/METRA iod/metra.py, --dual_dist one, --unit_length 1), so r_DSD is O(1) per
              step whatever the step length.
  normalised  alpha r_psi / sd(r_psi) + k r_DSD / sd(r_DSD): each term over its own standard deviation, so
              alpha is a ratio of standardised rewards (morl-baselines' MONormalizeReward and PGMORL's
              per-objective running std; BPref's PEBBLE divides its entropy bonus by a running std).
              sd(r_psi) is taken over the buffer's stored r_psi at each session (r_psi changes only
              there); sd(r_DSD) is a bias-corrected running estimate over the sampled batches.
  threshold   k r_DSD + alpha min(0, r~_psi - tau), r~_psi = r_psi min-max normalised over the buffer at
              each session (HussonnoisMaxence/CDP utils/oracles.py::focus, tau = 0.7 on Nav2D): every
              transition the teacher's model rates well costs nothing, only the rest is penalised.
  gate        g max(k r_DSD, 0) + min(k r_DSD, 0), g = 1 - alpha (1 - clip(r~_psi, 0, 1)): r_psi gates the
              skill reward's gains instead of adding to it (DoDont, Kim et al. 2024; a departure from the
              paper). alpha = 0 is LSD's reward, alpha = 1 gates by r~_psi itself.

All modes but raw and metra read a `ScaleState` that the trainer keeps beside the reward model.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

MODES = ("raw", "metra", "normalised", "threshold", "gate")
# modes whose reward reads the min-max normalised r_psi
MINMAX_MODES = ("threshold", "gate")
STD_FLOOR = 1e-6  # the smallest standard deviation or min-max range a term is divided by


@struct.dataclass
class ScaleState:
    """Statistics of the two terms: r_psi's over the stored buffer at the last session, r_DSD's running."""

    psi_min: jax.Array
    psi_max: jax.Array
    psi_std: jax.Array
    dsd_mean: jax.Array  # exponential moving averages of r_DSD and r_DSD^2 (biased; see `dsd_std`)
    dsd_sq: jax.Array
    dsd_updates: jax.Array  # int32: batches seen, for the bias correction


def init_state() -> ScaleState:
    zero = jnp.zeros((), jnp.float32)
    return ScaleState(psi_min=zero, psi_max=zero + 1.0, psi_std=zero + 1.0, dsd_mean=zero, dsd_sq=zero,
                      dsd_updates=jnp.zeros((), jnp.int32))


def phi_distance_is_one(mode: str) -> bool:
    """phi's per-step distance: 1 (METRA's `one`) or the state's own Euclidean step (LSD)."""
    return mode == "metra"


def unit_z(mode: str) -> bool:
    """Skills are drawn on the unit sphere (METRA's --unit_length) rather than from N(0, I)."""
    return mode == "metra"


def sample_z(mode: str, key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """Skills of the mode's prior: N(0, I), or its draws scaled to unit length."""
    z = jax.random.normal(key, shape)
    if unit_z(mode):
        z = z / jnp.linalg.norm(z, axis=-1, keepdims=True)
    return z


def observe_psi(state: ScaleState, pref: jax.Array, valid: jax.Array) -> ScaleState:
    """r_psi's min, max and standard deviation over the stored transitions of completed episodes
    (`pref` (C, T), `valid` (C,)), after the reward model changed."""
    mask = jnp.broadcast_to(valid[:, None], pref.shape)
    n = jnp.maximum(jnp.sum(mask), 1)
    mean = jnp.sum(jnp.where(mask, pref, 0.0)) / n
    var = jnp.sum(jnp.where(mask, (pref - mean) ** 2, 0.0)) / n
    return state.replace(psi_min=jnp.min(jnp.where(mask, pref, jnp.inf)),
                         psi_max=jnp.max(jnp.where(mask, pref, -jnp.inf)),
                         psi_std=jnp.sqrt(var))


def observe_dsd(state: ScaleState, r_dsd: jax.Array, momentum: jax.Array | float) -> ScaleState:
    """One sampled batch of r_DSD into its running mean and mean square."""
    mean, sq = jnp.mean(r_dsd), jnp.mean(r_dsd**2)
    return state.replace(dsd_mean=momentum * state.dsd_mean + (1 - momentum) * mean,
                         dsd_sq=momentum * state.dsd_sq + (1 - momentum) * sq,
                         dsd_updates=state.dsd_updates + 1)


def dsd_std(state: ScaleState, momentum: jax.Array | float) -> jax.Array:
    """The bias-corrected running standard deviation of r_DSD (floored at STD_FLOOR)."""
    correction = 1.0 - momentum ** jnp.maximum(state.dsd_updates, 1).astype(jnp.float32)
    mean, sq = state.dsd_mean / correction, state.dsd_sq / correction
    return jnp.sqrt(jnp.maximum(sq - mean**2, STD_FLOOR**2))


def minmax_psi(state: ScaleState, r_psi: jax.Array) -> jax.Array:
    """r~_psi: r_psi min-max normalised over the buffer at the last session (in [0, 1] on the buffer)."""
    return (r_psi - state.psi_min) / jnp.maximum(state.psi_max - state.psi_min, STD_FLOOR)


def combine(mode: str, state: ScaleState | None, r_psi: jax.Array, r_dsd: jax.Array, alpha: jax.Array,
            dsd_scale: jax.Array, threshold: jax.Array | float, momentum: jax.Array | float) -> jax.Array:
    """The policy's reward from r_psi, r_DSD (unscaled) and the effective alpha under `mode`."""
    if mode in ("raw", "metra"):
        return alpha * r_psi + dsd_scale * r_dsd
    if mode == "normalised":
        return (alpha * r_psi / jnp.maximum(state.psi_std, STD_FLOOR)
                + dsd_scale * r_dsd / dsd_std(state, momentum))
    gain = minmax_psi(state, r_psi)
    if mode == "threshold":
        return dsd_scale * r_dsd + alpha * jnp.minimum(0.0, gain - threshold)
    if mode == "gate":
        d = dsd_scale * r_dsd
        g = jnp.clip(1.0 - alpha * (1.0 - jnp.clip(gain, 0.0, 1.0)), 0.0, 1.0)
        return g * jnp.maximum(d, 0.0) + jnp.minimum(d, 0.0)
    raise ValueError(f"unknown scale mode {mode!r}; known: {', '.join(MODES)}")
