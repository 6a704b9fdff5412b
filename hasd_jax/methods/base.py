"""What a method is: its flags, its options, its preset tweaks and checks, the reward it composes from
the parts of a sampled batch, and the state and work of its own that the shared loop carries for it.

Every method runs through the one training loop (`hasd_jax.train.Trainer`). The trainer builds the
modules a method's flags ask for (LSD's phi, the preference ensemble) and computes their reward parts
("dsd", "pref"); a method adds its own parts, composes the SAC reward, and may keep a state of its own
(`RunState.extra`, from `init_state`) with its own updates (`learn`) and scheduled work. Its hooks see a
`Context`: the group's static config and modules, never the trainer itself.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, Dict

import jax
import jax.numpy as jnp

from hasd_jax import reward_scale

Parts = Dict[str, jax.Array]
NanReport = list[tuple[str, str | None, Any]]  # (module name, loss key or None, its parameters)


def episode_end(step: int, horizon: int) -> int:
    """The first scan step >= `step` that is an episode's last step (where sessions and switches run)."""
    return step + (horizon - 1 - step % horizon)


@dataclasses.dataclass(frozen=True)
class Context:
    """What a method's hooks see of its group (`hasd_jax.train.make_trainer` builds it once): the
    static config, the env, the shared modules and the method's own (`Method.make_modules`)."""

    cfg: Any  # TrainConfig: static values (a run's own settings are `rs.hyper`)
    env: Any  # the envs_mjx SkillEnv
    sac_m: Any  # tqc.SACModules
    phi_m: Any  # skills.encoder.PhiModules (also the shape of DIAYN's discriminator)
    rew_m: Any  # preference.RewardModules, or None without a reward model
    modules: Any  # the method's static modules, or None
    obs_dim: int
    act_dim: int
    policy_obs_dim: int
    horizon: int
    gt_teacher: Callable[[dict], jax.Array]  # the env's ground-truth reward (SMERL's complete information)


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
    pred_returns: bool = False  # keeps each episode's predicted return under r_psi
    goals: bool = False  # the policy sees a one-hot code rather than z (CDP's goal skills)
    # the `scale.mode`s its reward honours (hasd_jax/reward_scale.py); raw alone for most
    scale_modes: tuple[str, ...] = ("raw",)
    # its options: a frozen dataclass (fields made with `hasd_jax.per_run.per_run` may differ per run),
    # held in TrainConfig.options, set with --set <options_group>.<field>=...
    options_type: type | None = None
    options_group: str = ""

    # -- configuration ----------------------------------------------------------------------
    def default_options(self) -> Any:
        """The options a fresh config holds (None for a method without options)."""
        return self.options_type() if self.options_type is not None else None

    def preset(self, preset: str, cfg: Any) -> dict[str, Any]:
        """Dotted overrides this method puts on top of `preset`'s values for `cfg` (e.g. its schedule)."""
        return {}

    def check(self, cfg: Any) -> None:
        """Raise hasd_jax.errors.ConfigError (one line) for settings this method cannot train with."""

    def options_from_legacy(self, d: dict[str, Any]) -> dict[str, Any] | None:
        """The options of a config.json written before methods held their own, from its keys; None
        when it has none."""
        return None

    # -- which shared modules train ---------------------------------------------------------
    def trains_phi(self, cfg: Any) -> bool:
        """LSD's phi is trained (and r_DSD is a reward part)."""
        return self.phi

    # -- the policy's skill input -----------------------------------------------------------
    def skill_input(self, cfg: Any, z: jax.Array) -> jax.Array:
        """What the policy sees of the skill z."""
        return z

    def skill_dim(self, cfg: Any) -> int:
        return cfg.skill.z_dim

    # -- its own state ----------------------------------------------------------------------
    def make_modules(self, cfg: Any, phi_m: Any, horizon: int) -> Any:
        """Static modules of the method's own state (Context.modules), or None."""
        return None

    def init_state(self, ctx: Context, hp: Any, key: jax.Array) -> Any:
        """A fresh run's own state (RunState.extra), or None; `hp` is the run's settings (config.hyper)."""
        return None

    def learn(self, ctx: Context, rs: Any, batch: dict) -> tuple[Any, dict]:
        """Its own gradient step on a sampled batch, before the reward is composed: (new RunState.extra,
        metrics)."""
        return rs.extra, {}

    def scheduled(self, ctx: Context, rs: Any, step: jax.Array, key: jax.Array) -> Any:
        """Its own work at an episode's last step (after the feedback session); `rs` unchanged by default."""
        return rs

    def nan_report(self, state: Any) -> NanReport:
        """(module name, loss key, parameters) of its own state, for the NaN guard."""
        return []

    # -- reward -----------------------------------------------------------------------------
    def reward_parts(self, ctx: Context, rs: Any, batch: dict, parts: Parts) -> Parts:
        """The method's own reward parts, beside the shared ones in `parts`."""
        return {}

    def compose(self, parts: Parts, alpha: jax.Array) -> jax.Array:
        """(parts, alpha_eff) -> the SAC reward of the batch."""
        raise NotImplementedError

    def update_metrics(self, rs: Any, parts: Parts) -> dict:
        """Extra metrics of an update step."""
        return {}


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
