"""What a method is: its flags, the reward it composes from the parts of a sampled batch, and the
state and work of its own that the shared loop carries for it.

Every method runs through the one training loop (`hasd_jax.train.Trainer`). The trainer builds the
modules a method's flags ask for (LSD's phi, DIAYN's discriminator, the preference ensemble) and
computes their reward parts ("dsd", "diayn", "pref"); a method adds its own parts, composes the
SAC reward, and may keep extra state (`RunState.extra`) with scheduled work on it. The hooks take
the trainer for its static modules (`t.cfg`, `t.phi_m`, `t.sac_m`, ...); none changes it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict

import jax
import jax.numpy as jnp

from hasd_jax import reward_scale

Parts = Dict[str, jax.Array]


def episode_end(step: int, horizon: int) -> int:
    """The first scan step >= `step` that is an episode's last step (where sessions and switches run)."""
    return step + (horizon - 1 - step % horizon)


@dataclass(frozen=True)
class Method:
    """A skill-discovery method as a plug-in of the shared loop; subclasses override the hooks."""

    name: str
    description: str
    phi: bool = False  # LSD's phi is trained and r_DSD is available
    reward_model: bool = False  # the preference ensemble is trained from the teacher
    alpha_input: bool = False  # the policy and critics see alpha (alpha-HaSD)
    alpha_sampled: bool = False  # alpha is drawn per episode from the alpha set
    alpha_axis: bool = False  # one run per alpha of `cfg.alphas` (HaSD); others run at alpha 0
    discriminator: bool = False  # DIAYN's q(z | s') is trained
    pred_returns: bool = False  # keeps each episode's predicted return under r_psi
    goals: bool = False  # an exploration phase, then goal skills (CDP); the policy sees one-hot(code)
    # (module name, loss key) of the extra state's parameters, for the NaN guard; None without any
    extra_module: tuple[str, str] | None = None
    # the `scale.mode`s its reward honours (hasd_jax/reward_scale.py); raw alone for most
    scale_modes: tuple[str, ...] = ("raw",)

    # -- which shared modules train ---------------------------------------------------------
    def trains_phi(self, cfg: Any) -> bool:
        """LSD's phi is trained (and r_DSD is a reward part)."""
        return self.phi

    def trains_disc(self, cfg: Any) -> bool:
        """DIAYN's discriminator is trained (and r_DIAYN is a reward part)."""
        return self.discriminator

    # -- the policy's skill input -----------------------------------------------------------
    def skill_input(self, cfg: Any, z: jax.Array) -> jax.Array:
        """What the policy sees of the skill z."""
        return z

    def skill_dim(self, cfg: Any) -> int:
        return cfg.skill.z_dim

    # -- reward -----------------------------------------------------------------------------
    def reward_parts(self, t: Any, rs: Any, batch: dict, parts: Parts) -> Parts:
        """The method's own reward parts, beside the shared ones in `parts`."""
        return {}

    def compose(self, parts: Parts, alpha: jax.Array) -> jax.Array:
        """(parts, alpha_eff) -> the SAC reward of the batch."""
        raise NotImplementedError

    def update_metrics(self, rs: Any, parts: Parts) -> dict:
        """Extra metrics of an update step."""
        return {}

    # -- extra state ------------------------------------------------------------------------
    def make_extra(self, cfg: Any, phi_m: Any, horizon: int) -> Any:
        """Static modules of the method's extra state (Trainer.extra_m), or None."""
        return None

    def init_extra(self, t: Any, hp: Any, key: jax.Array) -> Any:
        """A fresh run's extra state (RunState.extra), or None; `hp` is the run's settings (config.hyper)."""
        return None

    def scheduled(self, t: Any, rs: Any, step: jax.Array, key: jax.Array) -> Any:
        """The method's own work at an episode's last step (after the feedback session); `rs` unchanged
        by default."""
        return rs


def lsd_reward(parts: Parts, alpha: jax.Array) -> jax.Array:
    return parts["dsd"]


def hasd_reward(parts: Parts, alpha: jax.Array) -> jax.Array:
    """r = alpha * r_psi(s, a) + k (phi(s') - phi(s))^T z under the run's `scale.mode`
    (hasd_jax/reward_scale.py; raw is the literal equation); alpha_eff is 0 before the first session,
    and k = skill.dsd_scale (1 in the paper)."""
    mode = parts.get("scale_mode", "raw")
    if mode == "raw":
        return alpha * parts["pref"] + parts["dsd_scale"] * parts["dsd"]
    return reward_scale.combine(mode, parts["scale_state"], parts["pref"], parts["dsd"], alpha, parts["dsd_scale"],
                                parts["scale_threshold"], parts["scale_momentum"])


def near_optimal(returns: jax.Array, threshold: jax.Array) -> jax.Array:
    return (returns >= threshold).astype(jnp.float32)
