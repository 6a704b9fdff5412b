"""HaSD and alpha-HaSD: r = alpha * r_psi + r_DSD (under the run's reward scale), with a fixed alpha
per run or alpha drawn per episode and fed to the policy and critics.

The paper fixes neither term's units; `scale.mode` picks a reading (hasd_jax/reward_scale.py), the
literal sum (`raw`) by default. docs/collapse.md compares the readings."""
from __future__ import annotations

from dataclasses import dataclass

import jax

from hasd_jax.methods.base import Method, Parts, hasd_reward
from hasd_jax.reward_scale import MODES


@dataclass(frozen=True)
class HaSD(Method):
    def compose(self, parts: Parts, alpha: jax.Array) -> jax.Array:
        return hasd_reward(parts, alpha)


HASD = HaSD("hasd", "HaSD: alpha * r_psi + r_DSD with a fixed alpha per run", phi=True, reward_model=True,
            alpha_axis=True, scale_modes=MODES)
AHASD = HaSD("ahasd", "alpha-HaSD: alpha drawn per episode and fed to the policy and critics", phi=True,
             reward_model=True, alpha_input=True, alpha_sampled=True, scale_modes=MODES)
