"""DIAYN with continuous skills: a Gaussian discriminator q(z | s') = N(mu(s'), I).

r = log q(z | s') - log p(z) = -||z - mu(s')||^2 / 2 + ||z||^2 / 2 (the 2-pi terms cancel), so the
same z ~ N(0, I) skill space serves DIAYN, LSD and HaSD and the plots colour them alike. The
discriminator sees the same observation dims as phi (the lidar stays hidden in the rooms).
"""
from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from hasd_jax.skills.encoder import PhiModules, phi_input, phi_tx


@struct.dataclass
class DiscState:
    params: Any
    opt: Any


def init_disc(m: PhiModules, hp, key: jax.Array) -> DiscState:
    """The discriminator reuses PhiModules' net shape (obs dims -> z_dim) and phi's optimiser (`hp`:
    the run's SkillConfig)."""
    params = m.net.init(key, jnp.zeros((1, len(m.index))))
    return DiscState(params=params, opt=phi_tx(hp).init(params))


def diayn_reward(m: PhiModules, params, next_obs: jax.Array, z: jax.Array) -> jax.Array:
    mu = m.net.apply(params, phi_input(m, next_obs))
    return -0.5 * jnp.sum((z - mu) ** 2, -1) + 0.5 * jnp.sum(z**2, -1)


def disc_update(m: PhiModules, hp, s: DiscState, next_obs: jax.Array, z: jax.Array) -> tuple[DiscState, dict]:
    """One maximum-likelihood step of q(z | s')."""

    def loss_fn(p):
        mu = m.net.apply(p, phi_input(m, next_obs))
        return 0.5 * jnp.mean(jnp.sum((z - mu) ** 2, -1))

    loss, grads = jax.value_and_grad(loss_fn)(s.params)
    updates, opt = phi_tx(hp).update(grads, s.opt, s.params)
    return s.replace(params=optax.apply_updates(s.params, updates), opt=opt), {"disc_loss": loss}

