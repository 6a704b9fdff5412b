"""DIAYN (Eysenbach et al.) with continuous z: log q(z | s') - log p(z) from a Gaussian discriminator."""
from __future__ import annotations

from dataclasses import dataclass

import jax

from hasd_jax.methods.base import Method, Parts


@dataclass(frozen=True)
class DIAYN(Method):
    def compose(self, parts: Parts, alpha: jax.Array) -> jax.Array:
        return parts["diayn"]


METHOD = DIAYN("diayn", "DIAYN with continuous z and a Gaussian discriminator", discriminator=True)
