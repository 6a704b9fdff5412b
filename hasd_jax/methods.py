"""Methods differ only in how the policy reward is composed and which modules update.

Every method runs through the same training loop (`hasd_jax.train`); a `Method` tells it which
modules exist and how to turn the reward parts of a sampled batch into the SAC reward.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict

import jax
import jax.numpy as jnp

Parts = Dict[str, jax.Array]


@dataclass(frozen=True)
class Method:
    name: str
    phi: bool  # LSD's phi is trained and r_DSD is available
    reward_model: bool  # the preference ensemble is trained from the teacher
    alpha_input: bool  # the policy and critics see alpha (alpha-HaSD)
    alpha_sampled: bool  # alpha is drawn per episode from the alpha set
    compose: Callable[[Parts, jax.Array], jax.Array]  # (parts, alpha_eff) -> reward
    description: str = ""
    discriminator: bool = False  # DIAYN's q(z | s') is trained
    needs_gt: bool = False  # uses the env's ground-truth reward (complete information)
    pred_returns: bool = False  # keeps each episode's predicted return under r_psi
    goals: bool = False  # CDP: exploration phase, then VQ-VAE goal skills; the policy sees one-hot(code)


def _lsd(parts: Parts, alpha: jax.Array) -> jax.Array:
    return parts["dsd"]


def _hasd(parts: Parts, alpha: jax.Array) -> jax.Array:
    """r = alpha * r_psi(s, a) + k (phi(s') - phi(s))^T z; alpha_eff is 0 before the first session, and
    k = skill.dsd_scale (1 in the paper)."""
    return alpha * parts["pref"] + parts["dsd_scale"] * parts["dsd"]


def _diayn(parts: Parts, alpha: jax.Array) -> jax.Array:
    return parts["diayn"]


def _smerl(parts: Parts, alpha: jax.Array) -> jax.Array:
    """SMERL: r_gt + w * 1[R_gt(episode) >= R* - eps] * r_skill (r_skill = r_DSD, over LSD)."""
    near_optimal = (parts["ep_return"] >= parts["threshold"]).astype(jnp.float32)
    return parts["gt"] + parts["weight"] * near_optimal * parts["bonus"]


def _smerl_pbrl(parts: Parts, alpha: jax.Array) -> jax.Array:
    """SMERL+PbRL: r_psi in place of r_gt, and the episode's predicted return in place of R_gt."""
    near_optimal = (parts["pred_return"] >= parts["threshold"]).astype(jnp.float32)
    return parts["pref"] + parts["weight"] * near_optimal * parts["bonus"]


def _cdp(parts: Parts, alpha: jax.Array) -> jax.Array:
    """CDP: explore + w * r_psi before the switch (w = 0 before the first session), then the goal
    reward -||s' - decoder(e_code)||^2."""
    return jnp.where(parts["goal_phase"], parts["goal"], parts["explore"] + parts["pref_weight"] * parts["pref"])


METHODS: Dict[str, Method] = {
    "lsd": Method("lsd", phi=True, reward_model=False, alpha_input=False, alpha_sampled=False, compose=_lsd,
                  description="LSD/DSD skills, no human information"),
    "hasd": Method("hasd", phi=True, reward_model=True, alpha_input=False, alpha_sampled=False, compose=_hasd,
                   description="HaSD: alpha * r_psi + r_DSD with a fixed alpha per run"),
    "ahasd": Method("ahasd", phi=True, reward_model=True, alpha_input=True, alpha_sampled=True, compose=_hasd,
                    description="alpha-HaSD: alpha drawn per episode and fed to the policy and critics"),
    "diayn": Method("diayn", phi=False, reward_model=False, alpha_input=False, alpha_sampled=False, compose=_diayn,
                    discriminator=True, description="DIAYN with continuous z and a Gaussian discriminator"),
    "smerl": Method("smerl", phi=True, reward_model=False, alpha_input=False, alpha_sampled=False, compose=_smerl,
                    needs_gt=True, description="SMERL with the true reward, LSD bonus on near-optimal episodes"),
    "smerl_pbrl": Method("smerl_pbrl", phi=True, reward_model=True, alpha_input=False, alpha_sampled=False,
                         compose=_smerl_pbrl, pred_returns=True,
                         description="SMERL with r_psi learned from preferences in place of the true reward"),
    "cdp": Method("cdp", phi=False, reward_model=True, alpha_input=False, alpha_sampled=False, compose=_cdp,
                  goals=True, description="CDP: k-NN exploration + r_psi, then goal skills at VQ-VAE codes of "
                                          "the preferred region"),
}


def get_method(name: str) -> Method:
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; known: {', '.join(METHODS)}")
    return METHODS[name]
