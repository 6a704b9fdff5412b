"""CDP (Hussonnois et al., "Controlled Diversity with Preference"): preference-focused goals.

Phase 1 (exploration): the policy maximises a state-entropy bonus plus w * r_psi while the reward
ensemble learns from the teacher. SMM with a uniform target density is state-entropy maximisation;
we estimate the entropy of s' with the k-nearest-neighbour particle estimator over the sampled
batch (as PEBBLE's unsupervised phase, APT and RE3 do): it needs no density model of its own, is a
pure function of the batch, and its reward is the distance to the k-th neighbour (normalised by its
batch mean, so its scale does not depend on the room's units).
Switch: r_psi is evaluated on sampled buffer transitions, min-max normalised to [0, 1]; the next
states scoring above beta form the preferred region, on which a VQ-VAE with K codes is fit.
Phase 2 (discovery): skill k is a goal, g_k = decoder(e_k), with reward -||x(s') - g_k||^2.
Nothing in phase 2 asks the path to the goal to be aligned: that is CDP's characteristic failure.

The skill z ~ N(0, I) that the shared loop draws is mapped to a code by the angle of its first two
dims (`code_index`), so every method keeps the same z shape and evaluation's Gaussian z covers
the K codes uniformly; the policy sees one-hot(code) in place of z.
"""
from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from hasd_jax import networks


@struct.dataclass
class VQState:
    params: Any  # {"enc", "dec", "codebook" (K, code_dim)}
    opt: Any
    mean: jax.Array  # (d,) normaliser of the kept states
    std: jax.Array  # (d,)
    goals: jax.Array  # (K, d): decoded codes, in observation units
    fitted: jax.Array  # bool: phase 2 has started
    kept: jax.Array  # fraction of the sampled states above beta (diagnostic)
    loss: jax.Array  # reconstruction loss at the end of the fit (diagnostic)


@struct.dataclass
class VQModules:
    enc: Any = struct.field(pytree_node=False)
    dec: Any = struct.field(pytree_node=False)
    cfg: Any = struct.field(pytree_node=False)  # CDPOptions: the static settings (the run's numbers come as `hp`)
    in_dim: int = struct.field(pytree_node=False)


def make_vq(cfg, in_dim: int) -> VQModules:
    return VQModules(enc=networks.MLP(tuple(cfg.hidden), cfg.code_dim), dec=networks.MLP(tuple(cfg.hidden), in_dim),
                     cfg=cfg, in_dim=in_dim)


def vq_tx(hp) -> optax.GradientTransformation:
    return optax.adam(hp.lr)


def init_vq(m: VQModules, hp, key: jax.Array) -> VQState:
    ke, kd, kc = jax.random.split(key, 3)
    K, c = m.cfg.codes, m.cfg.code_dim
    params = {
        "enc": m.enc.init(ke, jnp.zeros((1, m.in_dim))),
        "dec": m.dec.init(kd, jnp.zeros((1, c))),
        "codebook": jax.random.uniform(kc, (K, c), minval=-1.0 / K, maxval=1.0 / K),  # as the reference
    }
    d = m.in_dim
    return VQState(params=params, opt=vq_tx(hp).init(params), mean=jnp.zeros((d,)), std=jnp.ones((d,)),
                   goals=jnp.zeros((K, d)), fitted=jnp.zeros((), bool), kept=jnp.zeros(()), loss=jnp.zeros(()))


# ---------------------------------------------------------------------------------------------
# Skills, rewards
def code_index(z: jax.Array, codes: int) -> jax.Array:
    """Code of each skill: the angle of (z_0, z_1) cut into `codes` equal sectors.

    For z ~ N(0, I) the angle is uniform, so every code is equally likely; the plots colour skills
    by the same angle, so one code is one hue sector.
    """
    u = (jnp.arctan2(z[..., 1], z[..., 0]) + jnp.pi) / (2 * jnp.pi)
    return jnp.clip(jnp.floor(u * codes).astype(jnp.int32), 0, codes - 1)


def skill_input(z: jax.Array, codes: int) -> jax.Array:
    """What the policy sees of the skill: one-hot(code)."""
    return jax.nn.one_hot(code_index(z, codes), codes)


def knn_bonus(x: jax.Array, k: int) -> jax.Array:
    """Particle state-entropy reward: distance of each of N points (..., N, d) to its k-th nearest
    other point in the batch, divided by the batch mean of those distances."""
    d2 = jnp.sum((x[..., :, None, :] - x[..., None, :, :]) ** 2, -1)  # (..., N, N)
    kth = -jax.lax.top_k(-d2, k + 1)[0][..., k]  # index 0 is the point itself
    dist = jnp.sqrt(jnp.maximum(kth, 0.0))
    return jax.lax.stop_gradient(dist / (jnp.mean(dist, -1, keepdims=True) + 1e-8))


def goal_reward(goals: jax.Array, x_next: jax.Array, code: jax.Array) -> jax.Array:
    """r = -||x(s') - g_code||^2."""
    return -jnp.sum((x_next - goals[code]) ** 2, -1)


# ---------------------------------------------------------------------------------------------
# VQ-VAE
def quantize(codebook: jax.Array, z_e: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(index of the nearest code, that code) for each encoding (..., c)."""
    d2 = jnp.sum((z_e[..., None, :] - codebook) ** 2, -1)
    idx = jnp.argmin(d2, -1)
    return idx, codebook[idx]


def vq_loss(m: VQModules, hp, params, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """VQ-VAE loss on normalised x: reconstruction + codebook + commitment * ||z_e - sg(e)||^2.

    The decoder sees z_e + sg(e - z_e) (straight-through), so the encoder gets the reconstruction
    gradient although the nearest-code choice has none.
    """
    z_e = m.enc.apply(params["enc"], x)
    _, e = quantize(params["codebook"], z_e)
    z_st = z_e + jax.lax.stop_gradient(e - z_e)
    recon = jnp.mean(jnp.sum((x - m.dec.apply(params["dec"], z_st)) ** 2, -1))
    book = jnp.mean(jnp.sum((jax.lax.stop_gradient(z_e) - e) ** 2, -1))
    commit = jnp.mean(jnp.sum((z_e - jax.lax.stop_gradient(e)) ** 2, -1))
    return recon + book + hp.commitment * commit, recon


def decode_goals(m: VQModules, s: VQState) -> jax.Array:
    """g_k = decoder(e_k), back in observation units."""
    return m.dec.apply(s.params["dec"], s.params["codebook"]) * s.std + s.mean


def preferred_weights(score: jax.Array, beta: float) -> jax.Array:
    """1 where the min-max normalised score exceeds beta (all ones if none does, or all tie)."""
    lo, hi = jnp.min(score), jnp.max(score)
    keep = ((score - lo) / jnp.maximum(hi - lo, 1e-8) > beta) & (hi > lo)
    return jnp.where(jnp.any(keep), keep, True).astype(jnp.float32)


def fit(m: VQModules, hp, s: VQState, x: jax.Array, score: jax.Array, key: jax.Array) -> VQState:
    """Fit the VQ-VAE on the states x (N, d) whose normalised score exceeds beta, then decode goals.

    `fit_steps` Adam steps on minibatches drawn from the kept states (a fixed-length fori_loop, so
    it jits and vmaps). The codebook starts at the encodings of K random kept states rather than the
    reference's tiny uniform init, so no code starts dead in a short run.
    """
    cfg = m.cfg
    w = preferred_weights(score, hp.beta)
    p = w / jnp.sum(w)
    mean = jnp.sum(p[:, None] * x, 0)
    std = jnp.maximum(jnp.sqrt(jnp.sum(p[:, None] * (x - mean) ** 2, 0)), 1e-3)
    xn = (x - mean) / std
    k_init, k_loop = jax.random.split(key)
    first = jax.random.choice(k_init, x.shape[0], (cfg.codes,), replace=False, p=p)  # N >= K (validated)
    params = dict(s.params, codebook=m.enc.apply(s.params["enc"], xn[first]))
    tx = vq_tx(hp)
    opt = tx.init(params)

    def body(i, carry):
        params, opt, _ = carry
        idx = jax.random.choice(jax.random.fold_in(k_loop, i), x.shape[0], (cfg.fit_batch,), p=p)
        (_, recon), g = jax.value_and_grad(vq_loss, argnums=2, has_aux=True)(m, hp, params, xn[idx])
        upd, opt = tx.update(g, opt, params)
        return optax.apply_updates(params, upd), opt, recon

    params, opt, recon = jax.lax.fori_loop(0, cfg.fit_steps, body, (params, opt, jnp.zeros(())))
    s = s.replace(params=params, opt=opt, mean=mean, std=std, fitted=jnp.ones((), bool), kept=jnp.mean(w),
                  loss=recon)
    return s.replace(goals=decode_goals(m, s))
