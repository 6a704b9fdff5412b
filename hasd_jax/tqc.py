"""SAC + TQC (Kuznetsov et al. 2020) losses and updates, pure functions over a flax struct.

Critic target: pool the N x M target atoms, keep the N*M - k*N smallest (a top-k mask), then
r + gamma * (z - temperature * log pi(a'|s')). Quantile Huber loss with kappa = 1. SAC's entropy
temperature (its `alpha`, called temperature here: alpha is HaSD's trade-off) is auto-tuned towards
an entropy of -|A|.
"""
from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from hasd_jax import networks


@struct.dataclass
class SACState:
    actor: Any
    critic: Any
    target_critic: Any
    log_temperature: jax.Array
    actor_opt: Any
    critic_opt: Any
    temperature_opt: Any


@struct.dataclass
class SACModules:
    """Static (non-array) parts: modules and the static settings. The numbers a run may set on its
    own (learning rates, gamma, tau, the initial temperature) come with each call as `hp`, a SACConfig
    whose fields may be traced arrays (`hasd_jax.config.hyper`); the optimisers are built from them."""

    actor: Any = struct.field(pytree_node=False)
    critic: Any = struct.field(pytree_node=False)
    target_entropy: float = struct.field(pytree_node=False)
    keep: int = struct.field(pytree_node=False)  # atoms kept after truncation
    fused_loss: bool = struct.field(pytree_node=False, default=False)  # quantile_huber_loss_fused
    # cleanRL's delayed update: `policy_delay` actor + temperature steps after each `policy_delay` critic steps
    compensate_delay: bool = struct.field(pytree_node=False, default=False)


def make_sac(cfg, action_size: int) -> SACModules:
    """Modules and optimisers from a SACConfig."""
    hidden_dtype = None if cfg.hidden_dtype == "float32" else jnp.dtype(cfg.hidden_dtype)
    return SACModules(
        actor=networks.Actor(tuple(cfg.hidden), action_size, hidden_dtype),
        critic=networks.critic_ensemble(cfg.n_critics, cfg.hidden, cfg.n_quantiles, hidden_dtype),
        target_entropy=-float(action_size),
        keep=cfg.n_critics * cfg.n_quantiles - cfg.drop_per_net * cfg.n_critics,
        fused_loss=cfg.quantile_loss == "fused",
        compensate_delay=cfg.compensate_delay,
    )


def actor_tx(hp) -> optax.GradientTransformation:
    return networks.flat_adam(hp.actor_lr)


def critic_tx(hp) -> optax.GradientTransformation:
    return networks.flat_adam(hp.critic_lr)


def temperature_tx(hp) -> optax.GradientTransformation:
    """The entropy temperature's Adam (`hp.temperature_lr`; in a SACConfig of Python numbers None means
    the actor's lr, as `SACConfig.effective_temperature_lr` says)."""
    return optax.adam(hp.actor_lr if hp.temperature_lr is None else hp.temperature_lr)


def init_sac(m: SACModules, hp, key: jax.Array, obs_dim: int, action_size: int) -> SACState:
    k1, k2 = jax.random.split(key)
    actor = m.actor.init(k1, jnp.zeros((1, obs_dim)))
    critic = m.critic.init(k2, jnp.zeros((1, obs_dim + action_size)))
    log_temperature = jnp.asarray(hp.init_log_temperature, jnp.float32)
    return SACState(
        actor=actor, critic=critic, target_critic=critic, log_temperature=log_temperature,
        actor_opt=actor_tx(hp).init(actor), critic_opt=critic_tx(hp).init(critic),
        temperature_opt=temperature_tx(hp).init(log_temperature),
    )


def act(m: SACModules, actor_params, obs: jax.Array, key: jax.Array | None) -> jax.Array:
    """Sample an action (key given) or take the mean action (key None, for evaluation)."""
    mean, log_std = m.actor.apply(actor_params, obs)
    if key is None:
        return jnp.tanh(mean)
    return networks.sample_tanh_normal(key, mean, log_std)[0]


def truncated_target(next_atoms: jax.Array, keep: int) -> tuple[jax.Array, jax.Array | None]:
    """(N, B, M) target atoms -> the pooled (B, N*M) atoms and a 0/1 mask of the `keep` smallest
    (None when nothing is dropped).

    The loss averages over target atoms, so only which atoms are kept matters, not their order:
    finding the N*M - keep largest with top_k is cheaper than sorting all N*M (on CPU the sorts
    took 15 % of the training step). Tied atoms have equal values, so the kept
    multiset is the sort's."""
    pooled = jnp.moveaxis(next_atoms, 0, 1).reshape(next_atoms.shape[1], -1)
    drop = pooled.shape[-1] - keep
    if drop == 0:
        return pooled, None
    _, dropped = jax.lax.top_k(pooled, drop)
    # a one-hot sum, not a scatter: an elementwise reduction XLA can fuse into the loss
    return pooled, 1.0 - jnp.sum(jax.nn.one_hot(dropped, pooled.shape[-1], dtype=pooled.dtype), axis=-2)


def _pairs(atoms: jax.Array, target: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The pairwise (N, B, M, K) differences delta = target - atom, and the quantile midpoints tau
    shaped to broadcast against them."""
    m = atoms.shape[-1]
    tau = ((jnp.arange(m, dtype=jnp.float32) + 0.5) / m)[None, None, :, None]
    return target[None, :, None, :] - atoms[..., None], tau


def _weighted_huber(delta: jax.Array, tau: jax.Array) -> jax.Array:
    """|tau - 1{delta < 0}| * Huber(delta), kappa = 1: the loss of each pair."""
    abs_d = jnp.abs(delta)
    huber = jnp.where(abs_d <= 1.0, 0.5 * delta**2, abs_d - 0.5)
    return jnp.abs(tau - (delta < 0).astype(jnp.float32)) * huber


def _loss_denominator(atoms: jax.Array, target: jax.Array, mask: jax.Array | None) -> jax.Array:
    n, b, m = atoms.shape
    return n * m * (b * target.shape[-1] if mask is None else jnp.sum(mask))


def quantile_huber_loss(atoms: jax.Array, target: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """atoms (N, B, M), target (B, K): mean over nets, batch, quantiles and the (masked-in) target
    atoms of the quantile Huber loss (kappa = 1), differentiated by autodiff."""
    terms = _weighted_huber(*_pairs(atoms, target))
    if mask is not None:
        terms = terms * mask[None, :, None, :]
    return jnp.sum(terms) / _loss_denominator(atoms, target, mask)


@jax.custom_vjp
def quantile_huber_loss_fused(atoms: jax.Array, target: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """`quantile_huber_loss` with its gradient written out (the Huber slope is clip(delta, -1, 1);
    the weight is piecewise constant): same value and gradient.

    A candidate for large batches: the backward pass is then one reduction over K of elementwise
    terms, which a GPU fusion computes without storing the (N, B, M, K) pairs. Compiled for an H100
    (benchmarks/gpu_kernels.py's target), autodiff of the written form stores them (92 MB at batch
    4096) and this form does not. XLA CPU stores them either way and this form is slower there
    (bench_tqc_target); it is untimed on a GPU, so it is not the default."""
    return quantile_huber_loss(atoms, target, mask)


def _qh_fwd(atoms, target, mask):
    loss = quantile_huber_loss(atoms, target, mask)
    return loss, (atoms, target, mask, loss)


def _qh_bwd(res, g):
    atoms, target, mask, loss = res
    delta, tau = _pairs(atoms, target)
    clipped = jnp.clip(delta, -1.0, 1.0)  # the Huber slope
    slope = jnp.where(clipped < 0, 1.0 - tau, tau) * clipped  # d(weight * huber)/d delta
    if mask is not None:
        slope = slope * mask[None, :, None, :]
    scale = g / _loss_denominator(atoms, target, mask)
    d_atoms = -scale * jnp.sum(slope, axis=-1)
    d_target = scale * jnp.sum(slope, axis=(0, 2))
    d_mask = None
    if mask is not None:  # the mask enters the sum and the count (unused here: it comes from top_k)
        d_mask = scale * jnp.sum(_weighted_huber(delta, tau), axis=(0, 2)) - g * loss / jnp.sum(mask)
    return d_atoms, d_target, d_mask


quantile_huber_loss_fused.defvjp(_qh_fwd, _qh_bwd)


@partial(jax.named_call, name="critic_update")
def critic_update(m: SACModules, hp, s: SACState, obs, action, reward, next_obs, discount, key,
                  truncate=truncated_target, quantile_loss=None):
    """One critic step and a Polyak target step; discount = gamma * (1 - terminal).

    `truncate` (next_atoms, keep) -> (target atoms, mask or None) and `quantile_loss` (atoms, target,
    mask) -> scalar (default: the config's, `sac.quantile_loss`) are static; bench_tqc_target passes
    the reference's sort and each loss form to time them against ours in this same step."""
    if quantile_loss is None:
        quantile_loss = quantile_huber_loss_fused if m.fused_loss else quantile_huber_loss
    mean, log_std = m.actor.apply(s.actor, next_obs)
    next_a, next_logp = networks.sample_tanh_normal(key, mean, log_std)
    next_atoms = m.critic.apply(s.target_critic, jnp.concatenate([next_obs, next_a], -1))
    temperature = jnp.exp(s.log_temperature)
    pooled, kept = truncate(next_atoms, m.keep)
    target = jax.lax.stop_gradient(reward[:, None] + discount[:, None] * (pooled - temperature * next_logp[:, None]))

    def loss_fn(p):
        atoms = m.critic.apply(p, jnp.concatenate([obs, action], -1))
        return quantile_loss(atoms, target, kept)

    loss, grads = jax.value_and_grad(loss_fn)(s.critic)
    updates, critic_opt = critic_tx(hp).update(grads, s.critic_opt, s.critic)
    critic = optax.apply_updates(s.critic, updates)
    target_critic = optax.incremental_update(critic, s.target_critic, hp.tau)
    return s.replace(critic=critic, critic_opt=critic_opt, target_critic=target_critic), loss


@partial(jax.named_call, name="actor_update")
def actor_update(m: SACModules, hp, s: SACState, obs, key):
    """One actor step and one entropy-temperature step."""
    temperature = jnp.exp(s.log_temperature)

    def loss_fn(p):
        mean, log_std = m.actor.apply(p, obs)
        a, logp = networks.sample_tanh_normal(key, mean, log_std)
        atoms = m.critic.apply(s.critic, jnp.concatenate([obs, a], -1))
        q = jnp.mean(atoms, axis=(0, 2))
        return jnp.mean(temperature * logp - q), logp

    (loss, logp), grads = jax.value_and_grad(loss_fn, has_aux=True)(s.actor)
    updates, actor_opt = actor_tx(hp).update(grads, s.actor_opt, s.actor)
    actor = optax.apply_updates(s.actor, updates)

    ent_gap = jax.lax.stop_gradient(logp + m.target_entropy)
    a_loss, a_grad = jax.value_and_grad(lambda la: -jnp.mean(la * ent_gap))(s.log_temperature)
    a_updates, temperature_opt = temperature_tx(hp).update(a_grad, s.temperature_opt, s.log_temperature)
    log_temperature = optax.apply_updates(s.log_temperature, a_updates)
    s = s.replace(actor=actor, actor_opt=actor_opt, log_temperature=log_temperature, temperature_opt=temperature_opt)
    return s, (loss, -jnp.mean(logp))


MAX_UNROLLED_GROUPS = 4


def update_block(m: SACModules, hp, s: SACState, batch: dict, rewards: jax.Array, key: jax.Array,
                 policy_delay: int) -> tuple[SACState, dict]:
    """`utd` critic steps, with an actor + temperature step after every `policy_delay`-th (with
    `m.compensate_delay`, `policy_delay` of them, one on each of the group's batches, as cleanRL does).

    batch: obs / action / next_obs with a leading (utd, B) shape; rewards (utd, B); `hp` the SAC
    settings of this run (`SACModules`). Up to
    `MAX_UNROLLED_GROUPS` groups of `policy_delay` critic steps are unrolled in Python (paper
    settings: 2), since on GPU every iteration of an inner loop costs a device-to-host sync; more
    groups are scanned to keep compile times bounded.
    """
    utd = rewards.shape[0]
    groups = utd // policy_delay
    actor_steps = policy_delay if m.compensate_delay else 1

    def split(x):
        return x.reshape((groups, policy_delay) + x.shape[1:])

    xs = ({k: split(batch[k]) for k in ("obs", "action", "next_obs", "discount") if k in batch}, split(rewards),
          jax.random.split(key, groups * (policy_delay + actor_steps)).reshape(groups, policy_delay + actor_steps, -1))

    def group(s, x):
        b, r, k = x
        closses = []
        for i in range(policy_delay):
            # an optional batch["discount"] (gamma, or 0 at a terminal) replaces the constant gamma
            disc = b["discount"][i] if "discount" in b else hp.gamma * jnp.ones_like(r[i])
            s, closs = critic_update(m, hp, s, b["obs"][i], b["action"][i], r[i], b["next_obs"][i], disc, k[i])
            closses.append(closs)
        if actor_steps == 1:
            s, (aloss, entropy) = actor_update(m, hp, s, b["obs"][-1], k[-1])
        else:
            outs = []
            for j in range(actor_steps):
                s, out = actor_update(m, hp, s, b["obs"][j], k[policy_delay + j])
                outs.append(out)
            aloss, entropy = (jnp.mean(jnp.stack(v)) for v in zip(*outs))
        return s, {"critic_loss": jnp.mean(jnp.stack(closses)), "actor_loss": aloss, "entropy": entropy}

    if groups <= MAX_UNROLLED_GROUPS:
        outs = []
        for g in range(groups):
            s, out = group(s, jax.tree.map(lambda x: x[g], xs))
            outs.append(out)
        metrics = jax.tree.map(lambda *v: jnp.mean(jnp.stack(v)), *outs)
    else:
        s, metrics = jax.lax.scan(group, s, xs)
        metrics = jax.tree.map(jnp.mean, metrics)
    metrics["temperature"] = jnp.exp(s.log_temperature)
    return s, metrics
