"""SMERL (Kumar et al.): the task reward plus a diversity bonus on near-optimal episodes, with the
true reward (complete information) or with r_psi learned from preferences (SMERL+PbRL).

The bonus is r_DSD over LSD's phi (`smerl.bonus=dsd`, as the paper) or DIAYN's (`diayn`, whose
discriminator is then this method's own state); an episode is near-optimal when its return clears
R* - epsilon |R*|, R* the env's simulated optimum (SMERL) or the best predicted episode return in the
buffer (SMERL+PbRL).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from hasd_jax import replay
from hasd_jax.errors import ConfigError
from hasd_jax.methods import diayn
from hasd_jax.methods.base import Context, Method, NanReport, Parts, near_optimal
from hasd_jax.per_run import per_run, register

BONUSES = ("dsd", "diayn")


@dataclass(frozen=True)
class SMERLOptions:
    """SMERL's settings (`--set smerl.<name>=...`)."""

    epsilon: float = per_run(0.1)  # the bonus goes to episodes with return >= R* - epsilon |R*|
    weight: float = per_run(10.0)  # w of the bonus
    bonus: str = "dsd"  # the diversity bonus: 'dsd' (over LSD, as the paper) or 'diayn'


register(SMERLOptions)


@dataclass(frozen=True)
class SMERL(Method):
    needs_gt: bool = False  # the env's ground-truth reward and optimum, not r_psi

    def check(self, cfg: Any) -> None:
        o = cfg.options
        if o.bonus not in BONUSES:
            raise ConfigError(f"smerl.bonus must be 'dsd' or 'diayn', got {o.bonus!r}")
        if not (o.epsilon >= 0 and o.weight >= 0):
            raise ConfigError("smerl.epsilon and smerl.weight must be >= 0")

    def options_from_legacy(self, d: dict[str, Any]) -> dict[str, Any] | None:
        keys = {"smerl_epsilon": "epsilon", "smerl_weight": "weight", "smerl_bonus": "bonus"}
        got = {new: d[old] for old, new in keys.items() if old in d}
        return got or None

    def trains_phi(self, cfg: Any) -> bool:
        return cfg.options.bonus != "diayn"

    def init_state(self, ctx: Context, hp: Any, key: jax.Array) -> Any:
        return diayn.init_disc(ctx, hp, key) if ctx.cfg.options.bonus == "diayn" else None

    def learn(self, ctx: Context, rs: Any, batch: dict) -> tuple[Any, dict]:
        return diayn.disc_step(ctx, rs, batch) if ctx.cfg.options.bonus == "diayn" else (rs.extra, {})

    def nan_report(self, state: Any) -> NanReport:
        return [("discriminator", "disc_loss", state.params)] if state is not None else []

    def reward_parts(self, ctx: Context, rs: Any, batch: dict, parts: Parts) -> Parts:
        hp = rs.hyper.options
        bonus = diayn.diayn_part(ctx, rs, batch) if ctx.cfg.options.bonus == "diayn" else parts["dsd"]
        out = {"bonus": bonus, "weight": jnp.asarray(hp.weight, jnp.float32)}
        if self.needs_gt:
            out["gt"] = ctx.gt_teacher(batch["feats"])
            best = ctx.env.room.alignment_bounds[1]  # R*: the env's simulated optimum
            out["ep_return"] = batch["ep_return"]
        else:
            pr = jnp.where(replay.complete_mask(rs.buf), rs.buf.pred_return, -jnp.inf)
            best = jnp.max(pr)  # R_hat*: the best predicted episode return in the buffer
            out["pred_return"] = batch["pred_return"]
        out["threshold"] = best - hp.epsilon * jnp.abs(best)
        return out

    def compose(self, parts: Parts, alpha: jax.Array) -> jax.Array:
        """SMERL: r_gt + w * 1[R_gt(episode) >= R* - eps] * r_skill; SMERL+PbRL: r_psi in place of r_gt,
        and the episode's predicted return in place of R_gt."""
        if self.needs_gt:
            return parts["gt"] + parts["weight"] * near_optimal(parts["ep_return"], parts["threshold"]) * parts["bonus"]
        return parts["pref"] + parts["weight"] * near_optimal(parts["pred_return"], parts["threshold"]) * parts["bonus"]


SMERL_GT = SMERL("smerl", "SMERL with the true reward, LSD bonus on near-optimal episodes", phi=True, needs_gt=True,
                 options_type=SMERLOptions, options_group="smerl")
SMERL_PBRL = SMERL("smerl_pbrl", "SMERL with r_psi learned from preferences in place of the true reward", phi=True,
                   reward_model=True, pred_returns=True, options_type=SMERLOptions, options_group="smerl")
