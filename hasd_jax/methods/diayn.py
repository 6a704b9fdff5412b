"""DIAYN (Eysenbach et al.) with continuous z: log q(z | s') - log p(z) from a Gaussian discriminator,
which is the method's own state, trained by its own step on each sampled batch."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax

from hasd_jax.methods.base import Context, Method, NanReport, Parts
from hasd_jax.skills import diayn


def init_disc(ctx: Context, hp: Any, key: jax.Array) -> diayn.DiscState:
    """A fresh discriminator (the shape of phi; its optimiser at phi's lr)."""
    return diayn.init_disc(ctx.phi_m, hp.skill, jax.random.fold_in(key, 1))


def disc_step(ctx: Context, rs: Any, batch: dict) -> tuple[diayn.DiscState, dict]:
    """One maximum-likelihood step of q(z | s') on the batch's first update slice."""
    with jax.named_scope("disc_update"):
        return diayn.disc_update(ctx.phi_m, rs.hyper.skill, rs.extra, batch["next_obs"][0], batch["z"][0])


def diayn_part(ctx: Context, rs: Any, batch: dict) -> jax.Array:
    """r_DIAYN of every sampled transition, from the current discriminator."""
    shape = batch["obs"].shape[:-1]
    flat = lambda x: x.reshape((-1, x.shape[-1]))  # noqa: E731
    return diayn.diayn_reward(ctx.phi_m, rs.extra.params, flat(batch["next_obs"]), flat(batch["z"])).reshape(shape)


@dataclass(frozen=True)
class DIAYN(Method):
    def init_state(self, ctx: Context, hp: Any, key: jax.Array) -> diayn.DiscState:
        return init_disc(ctx, hp, key)

    def learn(self, ctx: Context, rs: Any, batch: dict) -> tuple[Any, dict]:
        return disc_step(ctx, rs, batch)

    def reward_parts(self, ctx: Context, rs: Any, batch: dict, parts: Parts) -> Parts:
        return {"diayn": diayn_part(ctx, rs, batch)}

    def compose(self, parts: Parts, alpha: jax.Array) -> jax.Array:
        return parts["diayn"]

    def nan_report(self, state: Any) -> NanReport:
        return [("discriminator", "disc_loss", state.params)]


METHOD = DIAYN("diayn", "DIAYN with continuous z and a Gaussian discriminator")
