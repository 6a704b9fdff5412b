"""CDP (Hussonnois et al., "Controlled Diversity with Preference") as a plug-in of the loop: a k-NN
exploration bonus plus w * r_psi until its switch, then goal skills at the VQ-VAE codes of the
preferred region (the functions are `hasd_jax.skills.cdp`). Its extra state is the VQ-VAE with
its decoded goals; its scheduled work is the fit at the switch."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from hasd_jax import replay, tqc
from hasd_jax.methods.base import Method, Parts, episode_end
from hasd_jax.skills import cdp, lsd


@dataclass(frozen=True)
class GoalModules:
    vq: cdp.VQModules
    switch_step: int  # scan step of the switch (an episode's last step)


@dataclass(frozen=True)
class CDP(Method):
    def skill_input(self, cfg: Any, z: jax.Array) -> jax.Array:
        return cdp.skill_input(z, cfg.cdp.codes)

    def skill_dim(self, cfg: Any) -> int:
        return cfg.cdp.codes

    def make_extra(self, cfg: Any, phi_m: Any, horizon: int) -> GoalModules:
        switch = episode_end(int(math.ceil(cfg.cdp.switch / cfg.num_envs)), horizon)
        return GoalModules(vq=cdp.make_vq(cfg.cdp, len(phi_m.index)), switch_step=switch)

    def init_extra(self, t: Any, hp: Any, key: jax.Array) -> cdp.VQState:
        return cdp.init_vq(t.extra_m.vq, hp.cdp, key)

    def reward_parts(self, t: Any, rs: Any, batch: dict, parts: Parts) -> Parts:
        c, hp = t.cfg.cdp, rs.hyper.cdp
        x_next = lsd.phi_input(t.phi_m, batch["next_obs"])  # the dims phi would see (Nav2D: x, y)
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

    def fit_goals(self, t: Any, rs: Any, key: jax.Array) -> tuple[tqc.SACState, cdp.VQState]:
        """The switch: score sampled buffer transitions with r_psi, fit the VQ-VAE on the next states
        above beta, decode the goals, and (by default) start a fresh SAC for the goal skills."""
        c = t.cfg.cdp
        k_data, k_fit, k_sac = jax.random.split(key, 3)
        b = replay.sample_transitions(rs.buf, k_data, (c.fit_samples,))
        score = rs.pref[b["slot"], b["t"]]  # the stored r_psi of the sampled (completed) transitions
        vq = cdp.fit(t.extra_m.vq, rs.hyper.cdp, rs.extra, lsd.phi_input(t.phi_m, b["next_obs"]), score, k_fit)
        sac = tqc.init_sac(t.sac_m, rs.hyper.sac, k_sac, t.policy_obs_dim, t.act_dim) if c.reset_sac else rs.sac
        return sac, vq

    def scheduled(self, t: Any, rs: Any, step: jax.Array, key: jax.Array) -> Any:
        """The goal fit at the switch step (the predicate is the unbatched step, so it stays a real cond
        under vmap)."""
        sac, vq = jax.lax.cond(step == t.extra_m.switch_step, lambda: self.fit_goals(t, rs, jax.random.fold_in(key, 1)),
                               lambda: (rs.sac, rs.extra))
        return rs.replace(sac=sac, extra=vq)


METHOD = CDP("cdp", "CDP: k-NN exploration + r_psi, then goal skills at VQ-VAE codes of the preferred region",
             reward_model=True, goals=True, extra_module=("VQ-VAE", "vq_loss"))
