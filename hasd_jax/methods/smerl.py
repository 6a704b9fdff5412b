"""SMERL (Kumar et al.): the task reward plus a diversity bonus on near-optimal episodes, with the
true reward (complete information) or with r_psi learned from preferences (SMERL+PbRL).

The bonus is r_DSD over LSD's phi (`smerl_bonus='dsd'`, as the paper) or DIAYN's (`'diayn'`); an
episode is near-optimal when its return clears R* - epsilon |R*|, R* the env's simulated optimum
(SMERL) or the best predicted episode return in the buffer (SMERL+PbRL).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from hasd_jax import replay
from hasd_jax.methods.base import Method, Parts, near_optimal


@dataclass(frozen=True)
class SMERL(Method):
    needs_gt: bool = False  # the env's ground-truth reward and optimum, not r_psi

    def trains_phi(self, cfg: Any) -> bool:
        return cfg.smerl_bonus != "diayn"

    def trains_disc(self, cfg: Any) -> bool:
        return cfg.smerl_bonus == "diayn"

    def reward_parts(self, t: Any, rs: Any, batch: dict, parts: Parts) -> Parts:
        cfg, hp = t.cfg, rs.hyper
        out = {"bonus": parts["diayn"] if cfg.smerl_bonus == "diayn" else parts["dsd"],
               "weight": jnp.asarray(hp.smerl_weight, jnp.float32)}
        if self.needs_gt:
            out["gt"] = t.gt_teacher(batch["feats"])
            best = t.env.room.alignment_bounds[1]  # R*: the env's simulated optimum
            out["ep_return"] = batch["ep_return"]
        else:
            pr = jnp.where(replay.complete_mask(rs.buf), rs.buf.pred_return, -jnp.inf)
            best = jnp.max(pr)  # R_hat*: the best predicted episode return in the buffer
            out["pred_return"] = batch["pred_return"]
        out["threshold"] = best - hp.smerl_epsilon * jnp.abs(best)
        return out

    def compose(self, parts: Parts, alpha: jax.Array) -> jax.Array:
        """SMERL: r_gt + w * 1[R_gt(episode) >= R* - eps] * r_skill; SMERL+PbRL: r_psi in place of r_gt,
        and the episode's predicted return in place of R_gt."""
        if self.needs_gt:
            return parts["gt"] + parts["weight"] * near_optimal(parts["ep_return"], parts["threshold"]) * parts["bonus"]
        return parts["pref"] + parts["weight"] * near_optimal(parts["pred_return"], parts["threshold"]) * parts["bonus"]


SMERL_GT = SMERL("smerl", "SMERL with the true reward, LSD bonus on near-optimal episodes", phi=True, needs_gt=True)
SMERL_PBRL = SMERL("smerl_pbrl", "SMERL with r_psi learned from preferences in place of the true reward", phi=True,
                   reward_model=True, pred_returns=True)
