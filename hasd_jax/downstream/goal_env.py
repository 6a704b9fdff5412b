"""Frozen skills and the goal-reaching environment over them: an action picks a skill, which the
frozen skill policy executes for one environment step."""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

import envs_mjx
from envs_mjx.core import RoomSpec
from envs_mjx.geometry import in_room_hazard, uniform_in_room
from hasd_jax import runner
from hasd_jax.downstream.config import DownstreamConfig
from hasd_jax.errors import ConfigError
from hasd_jax.rundir import RunDir
from hasd_jax.train import Trainer, run_table


@dataclass(frozen=True)
class SkillSet:
    """Frozen skill policies of one method: `params` is its actor params batched over runs (seeds)."""

    name: str
    env: str
    actor: Any  # the flax Actor module (static)
    params: Any  # actor params, leading axis = runs
    z_dim: int
    alpha_input: bool = False  # alpha-HaSD policies also see alpha
    alpha: float = 0.2  # the alpha fed to such policies
    seeds: tuple[int, ...] = ()
    steps: int = 0  # env steps the skills were trained for

    @property
    def runs(self) -> int:
        return int(jax.tree.leaves(self.params)[0].shape[0])

    def signature(self) -> tuple:
        """Skill sets with equal signatures can be stacked and vmapped in one meta-training call."""
        shapes = tuple((tuple(x.shape[1:]), str(x.dtype)) for x in jax.tree.leaves(self.params))
        return (self.env, repr(self.actor), self.z_dim, self.alpha_input, str(jax.tree.structure(self.params)), shapes)


def skills_from_states(trainer: Trainer, states: Any, name: str | None = None, alpha: float = 0.2) -> SkillSet:
    """The actors of a trained group (`runner.train_group`'s trainer and states).

    A skill set is one run per seed, so a group with several alphas or budgets per seed (a sweep) is a
    ConfigError: its runs would be averaged as if they were seeds of one method.
    """
    cfg = trainer.cfg
    if len(cfg.run_alphas) > 1 or len(cfg.run_budgets) > 1:
        raise ConfigError(f"{cfg.method} group has {len(cfg.run_alphas)} alphas x {len(cfg.run_budgets)} budgets per "
                          "seed; the downstream task takes one skill set per seed (train a group with one alpha and "
                          "one budget)")
    return SkillSet(name=name or cfg.method, env=cfg.env, actor=trainer.sac_m.actor, params=states.sac.actor,
                    z_dim=cfg.skill.z_dim, alpha_input=bool(trainer.method.alpha_input), alpha=float(alpha),
                    seeds=tuple(int(r["seed"]) for r in run_table(cfg)), steps=int(cfg.steps))


def skills_from_group(group: RunDir | str, name: str | None = None, alpha: float = 0.2,
                      require_complete: bool = True) -> SkillSet:
    """Restore a run group's last checkpoint (any method trained with `make train`) as a SkillSet."""
    rd = RunDir.of(group)
    cfg, _, trainer, step, states = runner.load_trained(rd, purpose=" to take skills from")
    if require_complete and step < cfg.steps:
        raise ConfigError(f"skills in {group} are trained to step {step} of {cfg.steps}; finish the run first")
    sk = skills_from_states(trainer, states, name, alpha)
    return replace(sk, steps=int(step))


def skill_action(sk_actor, sk_params: dict, obs: jax.Array, z: jax.Array, alpha_input: bool) -> jax.Array:
    """The frozen skill policy's mean action for (obs, z[, alpha]), as evaluation runs skills."""
    parts = [obs, z] + ([jnp.broadcast_to(sk_params["alpha"], obs.shape[:-1] + (1,))] if alpha_input else [])
    mean, _ = sk_actor.apply(sk_params["actor"], jnp.concatenate(parts, -1))
    return jnp.tanh(mean)


@struct.dataclass
class GoalState:
    env: Any  # the skill env's State
    goal: jax.Array  # (2,)
    obs: jax.Array  # the meta-controller's observation: (agent xy, goal xy)
    t: jax.Array  # meta steps taken this episode
    cost: jax.Array  # hazard steps this episode
    reached: jax.Array  # 1.0 once the goal has been reached (the episode is over)


@dataclass(frozen=True)
class GoalEnv:
    """Goal reaching where an action u in [-1, 1]^z_dim picks the skill z = z_scale * u, which the
    frozen skill policy executes for one environment step. Pure functions; `sk` is one run's
    skill parameters {"actor": ..., "alpha": ...}."""

    env: Any
    sk_actor: Any
    z_dim: int
    alpha_input: bool
    episode_length: int
    goal_radius: float
    z_scale: float
    candidates: int = 64  # rejection sampling of the goal; P(all fail) is negligible

    @property
    def room(self) -> RoomSpec:
        return self.env.room

    @property
    def obs_size(self) -> int:
        return 4

    def sample_goal(self, key: jax.Array, start: jax.Array) -> jax.Array:
        """Uniform in the room outside the hazards, farther than goal_radius from the start."""
        cand = uniform_in_room(key, self.room, self.candidates)
        ok = (~in_room_hazard(cand, self.room)) & (jnp.sum((cand - start) ** 2, -1) > self.goal_radius**2)
        return cand[jnp.argmax(ok)]

    def reset(self, key: jax.Array) -> GoalState:
        k_env, k_goal = jax.random.split(key)
        s = self.env.reset(k_env)
        pos = s.info["pos"]
        goal = self.sample_goal(k_goal, pos)
        zero = jnp.zeros(())
        return GoalState(env=s, goal=goal, obs=jnp.concatenate([pos, goal]), t=jnp.zeros((), jnp.int32),
                         cost=zero, reached=zero)

    def skill(self, u: jax.Array) -> jax.Array:
        return self.z_scale * jnp.clip(u, -1.0, 1.0)

    def step(self, gs: GoalState, u: jax.Array, sk: dict) -> tuple[GoalState, dict]:
        """One meta step = one env step of skill z; returns the next state and the transition's
        reward (1 on reaching), terminal (reached), truncation (time limit) and step cost."""
        a = skill_action(self.sk_actor, sk, gs.env.obs, self.skill(u), self.alpha_input)
        s = self.env.step(gs.env, a)
        pos = s.info["pos"]
        reached = (jnp.sum((pos - gs.goal) ** 2) <= self.goal_radius**2).astype(jnp.float32)
        t = gs.t + 1
        cost = s.info["cost"].astype(jnp.float32)
        nxt = GoalState(env=s, goal=gs.goal, obs=jnp.concatenate([pos, gs.goal]), t=t, cost=gs.cost + cost,
                        reached=reached)
        trunc = ((t >= self.episode_length) & (reached == 0)).astype(jnp.float32)
        return nxt, {"reward": reached, "terminal": reached, "truncation": trunc, "cost": cost, "pos": pos}

    def next_positions(self, gs: GoalState, us: jax.Array, sk: dict) -> jax.Array:
        """Where one step of each meta action in `us` (n, z_dim) would take the agent from `gs`: (n, 2).
        The lookahead that the greedy probe and `direction_shares` both read."""
        return jax.vmap(lambda u: self.step(gs, u, sk)[1]["pos"])(us)


def make_goal_env(skills: SkillSet, cfg: DownstreamConfig) -> GoalEnv:
    return GoalEnv(env=envs_mjx.make(skills.env), sk_actor=skills.actor, z_dim=skills.z_dim,
                   alpha_input=skills.alpha_input, episode_length=cfg.episode_length, goal_radius=cfg.goal_radius,
                   z_scale=cfg.z_scale)



def direction_shares(genv: GoalEnv, sk: dict, key: jax.Array, starts: int = 200, grid: int = 41,
                     sectors: int = 8) -> jax.Array:
    """How the skill box [-1, 1]^2 (meta actions) splits over move directions: for `starts` random
    starts and a grid x grid lattice of meta actions, the share of (start, action) pairs whose one
    step moves the agent (by over a quarter of the mean step) into each of `sectors` equal angular
    sectors, from -180 degrees. A skill set whose smallest share is tiny makes the meta-controller
    search a sliver of its action space to head that way, even when the greedy probe finds it."""
    if genv.z_dim != 2:
        raise ValueError("direction_shares needs a 2-d skill space")
    lin = jnp.linspace(-1.0, 1.0, grid)
    u = jnp.stack(jnp.meshgrid(lin, lin), -1).reshape(-1, 2)
    gs = jax.vmap(genv.reset)(jax.random.split(key, starts))

    d = jax.vmap(lambda g: genv.next_positions(g, u, sk) - g.env.info["pos"])(gs).reshape(-1, 2)
    speed = jnp.linalg.norm(d, axis=-1)
    moving = speed > 0.25 * jnp.mean(speed)
    sector = jnp.clip(((jnp.arctan2(d[:, 1], d[:, 0]) + jnp.pi) / (2 * jnp.pi) * sectors).astype(jnp.int32),
                      0, sectors - 1)
    counts = jnp.zeros(sectors).at[sector].add(moving.astype(jnp.float32))
    return counts / jnp.maximum(jnp.sum(counts), 1.0)
