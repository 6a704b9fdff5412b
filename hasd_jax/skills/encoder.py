"""LSD / DSD state encoder phi trained by dual gradient descent (CSD/METRA form).

J = E[(phi(s') - phi(s))^T z]  s.t.  ||phi(s') - phi(s)||^2 <= d(s, s')^2, as
  cst  = min(eps, mean_dims((s' - s)^2) - mean_dims((phi(s') - phi(s))^2))
         (with `distance_one`, METRA's --dual_dist one: 1 in place of mean_dims((s' - s)^2))
  L_phi = -mean(r + lambda * cst)    (lambda held fixed)
  L_lam = log(lambda) * mean(cst)    (stop-gradient; lambda rises while the constraint is violated)
phi sees only the observation dims in `mask` (the paper hides the lidar from phi).
"""
from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from hasd_jax import networks


@struct.dataclass
class PhiState:
    params: Any
    opt: Any
    log_lambda: jax.Array
    lambda_opt: Any


@struct.dataclass
class PhiModules:
    """phi's network and static settings; its numbers (lrs, lambda0, eps) come with each call as `hp`,
    a SkillConfig whose fields may be traced arrays (`hasd_jax.config.hyper`)."""

    net: Any = struct.field(pytree_node=False)
    index: tuple = struct.field(pytree_node=False)  # observation dims phi sees
    distance_one: bool = struct.field(pytree_node=False, default=False)  # d(s, s') = 1 per step (METRA)


def make_phi(cfg, obs_dim: int, mask: np.ndarray | None, distance_one: bool = False) -> PhiModules:
    index = tuple(range(obs_dim)) if mask is None else tuple(int(i) for i in np.flatnonzero(mask))
    return PhiModules(
        net=networks.phi_encoder(cfg.phi_hidden, cfg.z_dim),
        index=index,
        distance_one=distance_one,
    )


def phi_tx(hp) -> optax.GradientTransformation:
    return networks.flat_adam(hp.phi_lr)


def lambda_tx(hp) -> optax.GradientTransformation:
    return optax.adam(hp.dual_lr)


def init_phi(m: PhiModules, hp, key: jax.Array) -> PhiState:
    params = m.net.init(key, jnp.zeros((1, len(m.index))))
    log_lambda = jnp.log(jnp.asarray(hp.dual_lambda0, jnp.float32))
    return PhiState(params=params, opt=phi_tx(hp).init(params), log_lambda=log_lambda,
                    lambda_opt=lambda_tx(hp).init(log_lambda))


def phi_input(m: PhiModules, obs: jax.Array) -> jax.Array:
    return obs[..., jnp.asarray(m.index)] if len(m.index) != obs.shape[-1] else obs


def _delta(m: PhiModules, params, obs: jax.Array, next_obs: jax.Array):
    """(phi inputs of s, of s', phi(s') - phi(s)), with one forward pass over both."""
    x, xn = phi_input(m, obs), phi_input(m, next_obs)
    both = m.net.apply(params, jnp.concatenate([x, xn], 0))
    n = obs.shape[0]
    return x, xn, both[n:] - both[:n]


def skill_reward(m: PhiModules, params, obs: jax.Array, next_obs: jax.Array, z: jax.Array) -> jax.Array:
    """r_DSD = (phi(s') - phi(s))^T z."""
    return jnp.sum(_delta(m, params, obs, next_obs)[2] * z, axis=-1)


def phi_update(m: PhiModules, hp, s: PhiState, obs, next_obs, z) -> tuple[PhiState, dict]:
    lam = jnp.exp(s.log_lambda)

    def loss_fn(params):
        x, xn, dphi = _delta(m, params, obs, next_obs)
        r = jnp.sum(dphi * z, axis=-1)
        dist = 1.0 if m.distance_one else jnp.mean((xn - x) ** 2, -1)
        cst = jnp.minimum(hp.dual_eps, dist - jnp.mean(dphi**2, -1))
        return -jnp.mean(r + lam * cst), (jnp.mean(r), jnp.mean(cst))

    (loss, (r, cst)), grads = jax.value_and_grad(loss_fn, has_aux=True)(s.params)
    updates, opt = phi_tx(hp).update(grads, s.opt, s.params)
    params = optax.apply_updates(s.params, updates)
    lam_grad = jax.lax.stop_gradient(cst)  # d/dlog_lambda of log_lambda * mean(cst)
    lupd, lambda_opt = lambda_tx(hp).update(lam_grad, s.lambda_opt, s.log_lambda)
    log_lambda = optax.apply_updates(s.log_lambda, lupd)
    new = s.replace(params=params, opt=opt, log_lambda=log_lambda, lambda_opt=lambda_opt)
    return new, {"phi_loss": loss, "skill_reward": r, "constraint": cst, "lambda": jnp.exp(log_lambda)}
