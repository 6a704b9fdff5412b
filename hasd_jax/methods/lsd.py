"""LSD / DSD (Park et al.): the skill reward (phi(s') - phi(s))^T z alone, no human information."""
from __future__ import annotations

from dataclasses import dataclass

import jax

from hasd_jax.methods.base import Method, Parts, lsd_reward


@dataclass(frozen=True)
class LSD(Method):
    def compose(self, parts: Parts, alpha: jax.Array) -> jax.Array:
        return lsd_reward(parts, alpha)


METHOD = LSD("lsd", "LSD/DSD skills, no human information", phi=True)
