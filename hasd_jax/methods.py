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


def _lsd(parts: Parts, alpha: jax.Array) -> jax.Array:
    return parts["dsd"]


def _hasd(parts: Parts, alpha: jax.Array) -> jax.Array:
    """r = alpha * r_psi(s, a) + (phi(s') - phi(s))^T z; alpha_eff is 0 before the first session."""
    return alpha * parts["pref"] + parts["dsd"]


METHODS: Dict[str, Method] = {
    "lsd": Method("lsd", phi=True, reward_model=False, alpha_input=False, alpha_sampled=False, compose=_lsd,
                  description="LSD/DSD skills, no human information"),
    "hasd": Method("hasd", phi=True, reward_model=True, alpha_input=False, alpha_sampled=False, compose=_hasd,
                   description="HaSD: alpha * r_psi + r_DSD with a fixed alpha per run"),
    "ahasd": Method("ahasd", phi=True, reward_model=True, alpha_input=True, alpha_sampled=True, compose=_hasd,
                    description="alpha-HaSD: alpha drawn per episode and fed to the policy and critics"),
}


def get_method(name: str) -> Method:
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; known: {', '.join(METHODS)}")
    return METHODS[name]
