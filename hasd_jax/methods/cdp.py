"""CDP (Hussonnois et al., "Controlled Diversity with Preference") as a plug-in of the loop: a k-NN
exploration bonus plus w * r_psi until its switch, then goal skills at the VQ-VAE codes of the
preferred region (the functions are `hasd_jax.skills.cdp`). Its own state is the VQ-VAE with its
decoded goals; its scheduled work is the fit at the switch; its options say when and how."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from hasd_jax import replay, tqc
from hasd_jax.errors import ConfigError
from hasd_jax.methods.base import Context, Method, NanReport, Parts, episode_end
from hasd_jax.per_run import per_run, register
from hasd_jax.skills import cdp, encoder


@dataclass(frozen=True)
class CDPOptions:
    """CDP's settings (`--set cdp.<name>=...`): exploration + preference until `switch`, then goal skills
    from a VQ-VAE (reference values from HussonnoisMaxence/CDP's Nav2D config: 10 codes of dim 10,
    2x32 nets, beta 0.7, 1000 steps)."""

    switch: int = 150_000  # env step: fit the VQ-VAE on the preferred region, start goal skills
    codes: int = 10  # K skills = codebook size
    code_dim: int = 10
    hidden: tuple[int, ...] = (32, 32)
    beta: float = per_run(0.7)  # keep states whose min-max normalised r_psi exceeds beta
    commitment: float = per_run(0.3)
    lr: float = per_run(1e-3)
    fit_steps: int = 1000
    fit_batch: int = 256
    fit_samples: int = 20_000  # buffer transitions scored by r_psi at the switch
    knn: int = 5  # k of the k-NN state-entropy bonus (phase 1)
    pref_weight: float = per_run(1.0)  # w of w * r_psi in phase 1 (the reference adds r_hat unscaled)
    reset_sac: bool = True  # phase 2 starts a fresh SAC, as the reference trains a new agent


register(CDPOptions)


@dataclass(frozen=True)
class GoalModules:
    vq: cdp.VQModules
    switch_step: int  # scan step of the switch (an episode's last step)


def _check(ok: bool, msg: str) -> None:
    if not ok:
        raise ConfigError(msg)


@dataclass(frozen=True)
class CDP(Method):
    def preset(self, preset: str, cfg: Any) -> dict[str, Any]:
        """CDP's schedule on top of a preset: every feedback session before the switch, since the region
        is fit once there (the reference asks all its labels during exploration). Same budget as HaSD.

        quick: switch at 40% of the run, sessions evenly from 10% until then; paper and fast: switch
        after the preset's last session."""
        f = cfg.feedback
        if preset in ("paper", "fast"):
            return {"cdp.switch": f.start + (f.sessions - 1) * f.frequency + f.frequency}
        switch, start = int(0.4 * cfg.steps), int(0.1 * cfg.steps)
        return {"cdp.switch": switch, "feedback.start": start,
                "feedback.frequency": max(1, (switch - start) // f.sessions)}

    def check(self, cfg: Any) -> None:
        c, f = cfg.options, cfg.feedback
        for name in ("codes", "code_dim", "fit_steps", "fit_batch", "fit_samples", "knn"):
            v = getattr(c, name)
            _check(isinstance(v, int) and not isinstance(v, bool) and v > 0,
                   f"cdp.{name} must be a positive integer, got {v!r}")
        _check(c.codes >= 2, "cdp.codes must be at least 2")
        _check(0.0 <= c.beta < 1.0, f"cdp.beta must be in [0, 1), got {c.beta}")
        _check(c.lr > 0 and c.commitment >= 0 and c.pref_weight >= 0,
               "cdp.lr must be > 0, cdp.commitment and cdp.pref_weight >= 0")
        _check(c.fit_samples >= c.codes, "cdp.fit_samples must be at least cdp.codes")
        _check(c.knn < c.fit_batch and c.knn < cfg.sac.batch_size, "cdp.knn must be below sac.batch_size and cdp.fit_batch")
        _check(cfg.skill.z_dim >= 2, "cdp maps z to a code by the angle of its first two dims: skill.z_dim must be >= 2")
        _check(0 < c.switch < cfg.steps, f"cdp.switch must be in (0, steps), got {c.switch}")
        last = f.start + (f.sessions - 1) * f.frequency
        _check(last < c.switch, f"cdp: the last feedback session (step {last}) must come before cdp.switch "
                                f"({c.switch}): the preferred region is fit once, at the switch")

    def options_from_legacy(self, d: dict[str, Any]) -> dict[str, Any] | None:
        return d.get("cdp")

    def skill_input(self, cfg: Any, z: jax.Array) -> jax.Array:
        return cdp.skill_input(z, cfg.options.codes)

    def skill_dim(self, cfg: Any) -> int:
        return cfg.options.codes

    def make_modules(self, cfg: Any, phi_m: Any, horizon: int) -> GoalModules:
        switch = episode_end(int(math.ceil(cfg.options.switch / cfg.num_envs)), horizon)
        return GoalModules(vq=cdp.make_vq(cfg.options, len(phi_m.index)), switch_step=switch)

    def init_state(self, ctx: Context, hp: Any, key: jax.Array) -> cdp.VQState:
        return cdp.init_vq(ctx.modules.vq, hp.options, jax.random.fold_in(key, 2))

    def nan_report(self, state: Any) -> NanReport:
        return [("VQ-VAE", "vq_loss", state.params)]

    def reward_parts(self, ctx: Context, rs: Any, batch: dict, parts: Parts) -> Parts:
        c, hp = ctx.cfg.options, rs.hyper.options
        x_next = encoder.phi_input(ctx.phi_m, batch["next_obs"])  # the dims phi would see (Nav2D: x, y)
        return {"explore": cdp.knn_bonus(x_next, c.knn),  # k-NN over each batch of the sample
                "goal": cdp.goal_reward(rs.extra.goals, x_next, cdp.code_index(batch["z"], c.codes)),
                "goal_phase": rs.extra.fitted,
                "pref_weight": jnp.where(rs.reward.sessions > 0, hp.pref_weight, 0.0)}

    def compose(self, parts: Parts, alpha: jax.Array) -> jax.Array:
        """explore + w * r_psi before the switch (w = 0 before the first session), then the goal
        reward -||s' - decoder(e_code)||^2."""
        return jnp.where(parts["goal_phase"], parts["goal"], parts["explore"] + parts["pref_weight"] * parts["pref"])

    def update_metrics(self, rs: Any, parts: Parts) -> dict:
        return {"explore_reward": jnp.mean(parts["explore"]), "goal_reward": jnp.mean(parts["goal"]),
                "cdp_kept": rs.extra.kept, "vq_loss": rs.extra.loss}

    def fit_goals(self, ctx: Context, rs: Any, key: jax.Array) -> tuple[tqc.SACState, cdp.VQState]:
        """The switch: score sampled buffer transitions with r_psi, fit the VQ-VAE on the next states
        above beta, decode the goals, and (by default) start a fresh SAC for the goal skills."""
        c = ctx.cfg.options
        k_data, k_fit, k_sac = jax.random.split(key, 3)
        b = replay.sample_transitions(rs.buf, k_data, (c.fit_samples,))
        score = rs.pref[b["slot"], b["t"]]  # the stored r_psi of the sampled (completed) transitions
        vq = cdp.fit(ctx.modules.vq, rs.hyper.options, rs.extra, encoder.phi_input(ctx.phi_m, b["next_obs"]), score, k_fit)
        sac = tqc.init_sac(ctx.sac_m, rs.hyper.sac, k_sac, ctx.policy_obs_dim, ctx.act_dim) if c.reset_sac else rs.sac
        return sac, vq

    def scheduled(self, ctx: Context, rs: Any, step: jax.Array, key: jax.Array) -> Any:
        """The goal fit at the switch step (the predicate is the unbatched step, so it stays a real cond
        under vmap)."""
        sac, vq = jax.lax.cond(step == ctx.modules.switch_step,
                               lambda: self.fit_goals(ctx, rs, jax.random.fold_in(key, 1)),
                               lambda: (rs.sac, rs.extra))
        return rs.replace(sac=sac, extra=vq)


METHOD = CDP("cdp", "CDP: k-NN exploration + r_psi, then goal skills at VQ-VAE codes of the preferred region",
             reward_model=True, goals=True, options_type=CDPOptions, options_group="cdp")
