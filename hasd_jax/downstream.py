"""Downstream goal reaching with a meta-controller over frozen skills (the paper's "Nav2D: Downstream
Task" section and its appendix table "Hyperparameter SAC-TQC Downstream-Task").

The setting, as the paper states it:
- start and goal are drawn uniformly in the room outside the hazards (the start by the skill env's own
  random start, `nav2d_random_start`; the goal here, from the room geometry);
- the reward is sparse: 1 on the step that reaches the goal, 0 otherwise;
- the meta-controller's action is a skill z, executed for ONE environment step by the frozen skill
  policy (its mean action), so the skill space replaces the action space;
- the meta-controller sees (agent position, goal) and nothing about hazards.

What the paper leaves open and we fix (fields of `DownstreamConfig`):
- `goal_radius` = 0.1 (the coverage bin size; 2.5 full Nav2D steps): the goal counts as reached when
  the agent is within it; the episode then ends (a terminal: no bootstrap);
- `episode_length` = 100 meta steps (about twice a full-speed crossing of the room), a time limit
  (truncation: bootstrapped);
- z = `z_scale` * tanh(u) with `z_scale` = 2, i.e. z in [-2, 2]^2, which holds about 95 % of each
  coordinate of the N(0, I) prior the skills were trained on;
- goals closer than `goal_radius` to the start are redrawn, so no episode is won before it starts.

Training is SAC+TQC (`hasd_jax.tqc`) over a small flat ring buffer (episodes end early here, so the
skill trainer's [episode, t] buffer does not fit), all in one jitted `lax.scan`, vmapped over runs:
every run is one (skill set, seed) pair, so several methods' frozen actors with the same shapes train
their meta-controllers in one call. Evaluation rolls out `eval_goals` episodes with the meta-controller's
mean action; score = goal-achievement rate, cost = mean hazard steps per episode (counted until the
goal is reached or time runs out). Methods are ranked as in the paper's table: a rank on score (higher
is better) and a rank on cost (lower is better), and their sum (lower is better).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs_mjx import core as env_core
from envs_mjx.core import RoomSpec
from hasd_jax import tqc
from hasd_jax.config import ConfigError, SACConfig
from hasd_jax.train import summarise

SCALES = ("smoke", "quick", "paper")
# The paper's table "Comparison of baselines ... performance scores and associated costs" (9 seeds).
PAPER_TABLE = {
    "hasd": {"score": 98.5, "score_std": 1.0, "cost": 6.7, "cost_std": 0.5, "rank": "4 (2,2)"},
    "lsd": {"score": 99.5, "score_std": 0.6, "cost": 12.01, "cost_std": 0.3, "rank": "5 (1,4)"},
    "smerl_pbrl": {"score": 68.9, "score_std": 4.1, "cost": 3.86, "cost_std": 1.23, "rank": "5 (4,1)"},
    "smerl": {"score": 75.6, "score_std": 4.0, "cost": 9.49, "cost_std": 2.0, "rank": "6 (3,3)"},
    "diayn": {"score": 23.9, "score_std": 3.3, "cost": 23.9, "cost_std": 7.2, "rank": "10 (5,5)"},
}

# Evaluation policies over the same frozen skills: the trained meta-controller; uniform random skills
# (what the skills give without any goal); and a greedy lookahead that tries GREEDY_CANDIDATES random
# skills each step and takes the one whose next position is nearest the goal. The greedy one uses the
# true dynamics, so it is not a learner but a probe of the skill set. Where it succeeds and the
# meta-controller does not, the meta-controller's training is at fault. Where it fails, some position on
# the straight way offers no skill that moves towards the goal; only a detour (which a trained
# meta-controller may find and this myopic probe does not) can get there.
POLICIES = ("meta", "random", "greedy")
GREEDY_CANDIDATES = 256


def policy_index(policy: str) -> int:
    """The traced index that `MetaTrainer.episode` switches on (a name, so callers never pass a bare int)."""
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {', '.join(POLICIES)}, got {policy!r}")
    return POLICIES.index(policy)


@dataclass(frozen=True)
class DownstreamConfig:
    """The meta-controller's run. `sac.utd` counts critic updates per scan step (all `num_envs` envs
    together), as in the skill trainer; the paper's UTD 1 with policy delay 2 is 2 envs x 2 updates."""

    steps: int = 500_000  # env (= meta) steps per run, all envs together
    num_envs: int = 2
    episode_length: int = 100
    goal_radius: float = 0.1
    z_scale: float = 2.0
    eval_goals: int = 1000
    seed: int = 0
    buffer_size: int = 1_000_000
    chunk: int = 50_000  # env steps per jitted call
    sac: SACConfig = field(default_factory=lambda: SACConfig(
        hidden=(256, 256), critic_lr=3e-3, actor_lr=1e-3, utd=2, policy_delay=2, batch_size=256,
        gamma=0.99, tau=0.005, learning_starts=5000, init_log_temperature=0.0))

    @property
    def scan_steps(self) -> int:
        return self.steps // self.num_envs

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def preset(scale: str) -> DownstreamConfig:
    """`paper`: the appendix's downstream table (500K steps, critic lr 3e-3, actor lr 1e-3, UTD 1,
    policy delay 2, 2x256, batch 256, gamma 0.99, buffer 1e6, 3 nets x 25 quantiles, drop 2; the
    initial entropy temperature is not given, we start at 1 as our skill preset does).
    `quick`: 2-core CPU minutes: 100K steps, 8 envs, 2 critic updates per 8 env steps, 2x64, and an
    initial temperature of exp(-5): the only reward is a 1 at the goal, so at temperature 1 the
    entropy bonus outweighs it for most of a short run. `smoke`: seconds, for the tests."""
    if scale == "paper":
        return DownstreamConfig()
    if scale == "quick":
        return DownstreamConfig(
            steps=100_000, num_envs=8, eval_goals=1000, chunk=25_000, buffer_size=100_000,
            sac=SACConfig(hidden=(64, 64), critic_lr=3e-3, actor_lr=1e-3, utd=2, policy_delay=2, batch_size=128,
                          learning_starts=2000, init_log_temperature=-5.0))
    if scale == "smoke":
        return DownstreamConfig(
            steps=4000, num_envs=8, eval_goals=64, chunk=2000, buffer_size=4000,
            sac=SACConfig(hidden=(32, 32), critic_lr=3e-3, actor_lr=1e-3, utd=2, policy_delay=2, batch_size=64,
                          learning_starts=800, init_log_temperature=-5.0))
    raise ConfigError(f"unknown scale {scale!r}; choose one of {', '.join(SCALES)}")


def make_downstream_config(scale: str = "quick", **overrides: Any) -> DownstreamConfig:
    """A preset with overrides ('sac.hidden' style keys for the SAC group), validated."""
    cfg = preset(scale)
    sac = {k.split(".", 1)[1]: v for k, v in overrides.items() if k.startswith("sac.") and v is not None}
    top = {k: v for k, v in overrides.items() if not k.startswith("sac.") and v is not None}
    names = {f.name for f in dataclasses.fields(DownstreamConfig)}
    bad = [k for k in top if k not in names] + [f"sac.{k}" for k in sac if k not in
                                                {f.name for f in dataclasses.fields(SACConfig)}]
    if bad:
        raise ConfigError(f"unknown downstream option {bad[0]}")
    cfg = replace(cfg, **top, sac=replace(cfg.sac, **sac))
    validate(cfg)
    return cfg


def validate(cfg: DownstreamConfig) -> None:
    def check(ok, msg):
        if not ok:
            raise ConfigError(msg)

    for name in ("steps", "num_envs", "episode_length", "eval_goals", "buffer_size", "chunk"):
        v = getattr(cfg, name)
        check(isinstance(v, int) and not isinstance(v, bool) and v > 0, f"{name} must be a positive integer, got {v!r}")
    check(cfg.steps >= cfg.num_envs, "steps must be at least num_envs")
    check(isinstance(cfg.seed, int) and not isinstance(cfg.seed, bool) and cfg.seed >= 0,
          f"seed (--meta-seed) must be an integer >= 0, got {cfg.seed!r}")
    check(cfg.goal_radius > 0 and math.isfinite(cfg.goal_radius), "goal_radius must be positive")
    check(cfg.z_scale > 0 and math.isfinite(cfg.z_scale), "z_scale must be positive")
    s = cfg.sac
    check(s.utd > 0 and s.policy_delay > 0 and s.utd % s.policy_delay == 0,
          "sac.utd must be a positive multiple of sac.policy_delay")
    check(s.batch_size > 0 and s.critic_lr > 0 and s.actor_lr > 0 and 0 < s.gamma < 1 and 0 < s.tau <= 1,
          "invalid sac settings")
    check(cfg.buffer_size >= cfg.num_envs, "buffer_size must be at least num_envs")


# -----------------------------------------------------------------------------------------------
# Frozen skills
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


def skills_from_states(trainer, states, name: str | None = None, alpha: float = 0.2) -> SkillSet:
    """The actors of a trained group (`runner.train_group`'s trainer and states).

    A skill set is one run per seed, so a group with several alphas or budgets per seed (a sweep) is a
    ConfigError: its runs would be averaged as if they were seeds of one method.
    """
    cfg = trainer.cfg
    from hasd_jax.train import run_table

    if len(cfg.run_alphas) > 1 or len(cfg.run_budgets) > 1:
        raise ConfigError(f"{cfg.method} group has {len(cfg.run_alphas)} alphas x {len(cfg.run_budgets)} budgets per "
                          "seed; the downstream task takes one skill set per seed (train a group with one alpha and "
                          "one budget)")
    return SkillSet(name=name or cfg.method, env=cfg.env, actor=trainer.sac_m.actor, params=states.sac.actor,
                    z_dim=cfg.skill.z_dim, alpha_input=bool(trainer.method.alpha_input), alpha=float(alpha),
                    seeds=tuple(int(r["seed"]) for r in run_table(cfg)), steps=int(cfg.steps))


def skills_from_group(group: str, name: str | None = None, alpha: float = 0.2, require_complete: bool = True) -> SkillSet:
    """Restore a run group's last checkpoint (any method trained with `make train`) as a SkillSet."""
    from hasd_jax import runner

    restored = runner.restore_group(group)
    if restored is None:
        raise ConfigError(f"no checkpoint in {group}/checkpoints to take skills from")
    cfg, _, trainer, step, states = restored
    if require_complete and step < cfg.steps:
        raise ConfigError(f"skills in {group} are trained to step {step} of {cfg.steps}; finish the run first")
    sk = skills_from_states(trainer, states, name, alpha)
    return replace(sk, steps=int(step))


def skill_action(sk_actor, sk_params: dict, obs: jax.Array, z: jax.Array, alpha_input: bool) -> jax.Array:
    """The frozen skill policy's mean action for (obs, z[, alpha]), as evaluation runs skills."""
    parts = [obs, z] + ([jnp.broadcast_to(sk_params["alpha"], obs.shape[:-1] + (1,))] if alpha_input else [])
    mean, _ = sk_actor.apply(sk_params["actor"], jnp.concatenate(parts, -1))
    return jnp.tanh(mean)


# -----------------------------------------------------------------------------------------------
# The goal-reaching environment over a frozen skill policy
def free_points(key: jax.Array, room: RoomSpec, num: int) -> jax.Array:
    """`num` points uniform in the room (circle or square), each possibly inside a hazard; callers
    reject those with `is_free`."""
    k1, k2 = jax.random.split(key)
    if room.shape == "circle":
        r = room.size * jnp.sqrt(jax.random.uniform(k1, (num,)))
        th = jax.random.uniform(k2, (num,), minval=0.0, maxval=2 * jnp.pi)
        return jnp.stack([r * jnp.cos(th), r * jnp.sin(th)], -1)
    return jax.random.uniform(k1, (num, 2), minval=-room.size, maxval=room.size)


def in_hazard(pos: jax.Array, room: RoomSpec) -> jax.Array:
    """True where pos (..., 2) lies in one of the room's hazard discs."""
    if not room.hazards:
        return jnp.zeros(pos.shape[:-1], bool)
    c = jnp.asarray(room.hazards, jnp.float32)
    return jnp.any(jnp.sum((pos[..., None, :] - c) ** 2, -1) <= room.hazard_radius**2, -1)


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
        cand = free_points(key, self.room, self.candidates)
        ok = (~in_hazard(cand, self.room)) & (jnp.sum((cand - start) ** 2, -1) > self.goal_radius**2)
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
    return GoalEnv(env=env_core.make(skills.env), sk_actor=skills.actor, z_dim=skills.z_dim,
                   alpha_input=skills.alpha_input, episode_length=cfg.episode_length, goal_radius=cfg.goal_radius,
                   z_scale=cfg.z_scale)


# -----------------------------------------------------------------------------------------------
# Meta-controller training: SAC+TQC over a flat ring buffer, one scan vmapped over runs
@struct.dataclass
class Ring:
    obs: jax.Array  # (C, obs)
    action: jax.Array  # (C, act)
    reward: jax.Array  # (C,)
    next_obs: jax.Array  # (C, obs): the pre-reset observation at episode ends
    discount: jax.Array  # (C,): gamma, or 0 where the goal was reached
    ptr: jax.Array
    size: jax.Array


def init_ring(capacity: int, obs_dim: int, act_dim: int) -> Ring:
    z = lambda *s: jnp.zeros(s, jnp.float32)  # noqa: E731
    return Ring(obs=z(capacity, obs_dim), action=z(capacity, act_dim), reward=z(capacity), next_obs=z(capacity, obs_dim),
                discount=z(capacity), ptr=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


def ring_add(buf: Ring, obs, action, reward, next_obs, discount) -> Ring:
    n = obs.shape[0]
    cap = buf.obs.shape[0]
    idx = (buf.ptr + jnp.arange(n)) % cap
    return buf.replace(obs=buf.obs.at[idx].set(obs), action=buf.action.at[idx].set(action),
                       reward=buf.reward.at[idx].set(reward), next_obs=buf.next_obs.at[idx].set(next_obs),
                       discount=buf.discount.at[idx].set(discount), ptr=(buf.ptr + n) % cap,
                       size=jnp.minimum(buf.size + n, cap))


def ring_sample(buf: Ring, key: jax.Array, shape: tuple) -> dict:
    idx = jax.random.randint(key, shape, 0, jnp.maximum(buf.size, 1))
    return {"obs": buf.obs[idx], "action": buf.action[idx], "reward": buf.reward[idx], "next_obs": buf.next_obs[idx],
            "discount": buf.discount[idx]}


@struct.dataclass
class MetaState:
    key: jax.Array
    env: GoalState  # batched over num_envs
    buf: Ring
    sac: tqc.SACState
    sk: dict  # this run's frozen skill params {"actor", "alpha"}


@dataclass(frozen=True)
class MetaTrainer:
    cfg: DownstreamConfig
    genv: GoalEnv
    sac_m: tqc.SACModules
    random_until: int  # scan steps with uniform random skills
    update_start: int

    @property
    def act_dim(self) -> int:
        return self.genv.z_dim

    def init(self, key: jax.Array, sk: dict) -> MetaState:
        k_env, k_sac, key = jax.random.split(key, 3)
        env = jax.vmap(self.genv.reset)(jax.random.split(k_env, self.cfg.num_envs))
        cap = max(min(self.cfg.buffer_size, self.cfg.steps), self.cfg.num_envs)
        sac = tqc.init_sac(self.sac_m, k_sac, self.genv.obs_size, self.act_dim, self.cfg.sac.init_log_temperature)
        return MetaState(key=key, env=env, buf=init_ring(cap, self.genv.obs_size, self.act_dim), sac=sac, sk=sk)

    def _update(self, ms: MetaState, key: jax.Array):
        c = self.cfg.sac
        kb, ks = jax.random.split(key)
        b = ring_sample(ms.buf, kb, (c.utd, c.batch_size))
        return tqc.update_block(self.sac_m, ms.sac, b, b["reward"], ks, c.policy_delay)

    def _no_update(self, ms: MetaState, key: jax.Array):
        shapes = jax.eval_shape(self._update, ms, key)[1]
        return ms.sac, jax.tree.map(lambda s: jnp.full(s.shape, jnp.nan, s.dtype), shapes)

    def step(self, ms: MetaState, step: jax.Array):
        """One meta step in every env of one run; finished episodes restart with a new start and goal."""
        E = self.cfg.num_envs
        key, k_act, k_rand, k_reset, k_upd = jax.random.split(ms.key, 5)
        u_pol = tqc.act(self.sac_m, ms.sac.actor, ms.env.obs, k_act)
        u_rand = jax.random.uniform(k_rand, (E, self.act_dim), minval=-1.0, maxval=1.0)
        u = jnp.where(step < self.random_until, u_rand, u_pol)
        nxt, tr = jax.vmap(self.genv.step, in_axes=(0, 0, None))(ms.env, u, ms.sk)
        discount = self.cfg.sac.gamma * (1.0 - tr["terminal"])
        buf = ring_add(ms.buf, ms.env.obs, u, tr["reward"], nxt.obs, discount)
        done = jnp.maximum(tr["terminal"], tr["truncation"])
        fresh = jax.vmap(self.genv.reset)(jax.random.split(k_reset, E))
        env = jax.tree.map(lambda a, b: jnp.where(done.reshape(done.shape + (1,) * (a.ndim - 1)) > 0, b, a), nxt, fresh)
        # Sums, not ratios: a chunk's success rate is sum(goals) / sum(episodes) (see train_meta).
        metrics = {"episodes": jnp.sum(done), "goals": jnp.sum(tr["terminal"]), "cost_sum": jnp.sum(done * nxt.cost)}
        ms = ms.replace(key=key, env=env, buf=buf)
        sac, um = jax.lax.cond(step >= self.update_start, self._update, self._no_update, ms, k_upd)
        return ms.replace(sac=sac), {**metrics, **um}

    def chunk(self, states: MetaState, step0: jax.Array, length: int):
        def body(carry, _):
            states, step = carry
            states, metrics = jax.vmap(self.step, in_axes=(0, None))(states, step)
            return (states, step + 1), metrics

        (states, _), metrics = jax.lax.scan(body, (states, jnp.asarray(step0, jnp.int32)), None, length=length)
        return states, metrics

    # ---------------------------------------------------------------------------------------
    def _greedy_skill(self, gs: GoalState, sk: dict, key: jax.Array) -> jax.Array:
        """The one of `GREEDY_CANDIDATES` uniform random skills whose next position is nearest the goal
        (one-step lookahead through the true dynamics, blind to hazards like the meta-controller)."""
        cand = jax.random.uniform(key, (GREEDY_CANDIDATES, self.act_dim), minval=-1.0, maxval=1.0)
        pos = self.genv.next_positions(gs, cand, sk)
        return cand[jnp.argmin(jnp.sum((pos - gs.goal) ** 2, -1))]

    def episode(self, actor_params, sk: dict, key: jax.Array, policy: jax.Array | int = 0) -> dict:
        """One evaluation episode; `policy` indexes POLICIES: the meta-controller's mean action, uniform
        random skills, or the greedy lookahead. The agent stops at the goal: later steps repeat its
        position and add no cost."""
        gs = self.genv.reset(key)
        choose = [
            lambda gs, k: tqc.act(self.sac_m, actor_params, gs.obs, None),
            lambda gs, k: jax.random.uniform(k, (self.act_dim,), minval=-1.0, maxval=1.0),
            lambda gs, k: self._greedy_skill(gs, sk, k),
        ]

        def body(gs, k):
            # `policy` is the same for every episode and run (unbatched), so the switch runs one branch.
            u = jax.lax.switch(policy, choose, gs, k)
            nxt, _ = self.genv.step(gs, u, sk)
            nxt = jax.tree.map(lambda a, b: jnp.where(gs.reached > 0, a, b), gs, nxt)
            return nxt, nxt.env.info["pos"]

        T = self.cfg.episode_length
        last, xy = jax.lax.scan(body, gs, jax.random.split(jax.random.fold_in(key, 1), T))
        steps = jnp.where(last.reached > 0, last.t, T)
        return {"xy": jnp.concatenate([gs.env.info["pos"][None], xy], 0), "goal": gs.goal, "reached": last.reached,
                "cost": last.cost, "steps": steps}

    def evaluate(self, actor_params, sk: dict, key: jax.Array, num: int, policy: jax.Array | int = 0) -> dict:
        """`num` episodes (the same starts and goals for every run and policy given the same key)."""
        return jax.vmap(lambda k: self.episode(actor_params, sk, k, policy))(jax.random.split(key, num))

    def evaluator(self, num: int):
        """Jitted (states batched over runs, key, policy name) -> episodes of every run; one
        compilation serves every policy of POLICIES."""
        f = jax.vmap(lambda a, sk, key, pol: self.evaluate(a, sk, key, num, pol), in_axes=(0, 0, None, None))
        jf = jax.jit(f)
        return lambda states, key, policy="meta": jax.device_get(
            jf(states.sac.actor, states.sk, key, jnp.asarray(policy_index(policy), jnp.int32)))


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


def make_meta_trainer(skills: SkillSet, cfg: DownstreamConfig) -> MetaTrainer:
    validate(cfg)
    genv = make_goal_env(skills, cfg)
    sac_m = tqc.make_sac(cfg.sac, skills.z_dim)
    random_until = int(math.ceil(cfg.sac.learning_starts / cfg.num_envs))
    update_start = max(random_until, int(math.ceil(cfg.sac.batch_size / cfg.num_envs)))
    return MetaTrainer(cfg=cfg, genv=genv, sac_m=sac_m, random_until=random_until, update_start=update_start)


def stack_skill_sets(sets: Sequence[SkillSet]) -> dict:
    """Every run of every set, in order, as one batched {"actor", "alpha"} (sets must share a signature)."""
    if any(s.signature() != sets[0].signature() for s in sets):
        raise ConfigError("skill sets differ in env, network shape or z_dim; train them in separate calls")
    actor = jax.tree.map(lambda *xs: jnp.concatenate(xs, 0), *[s.params for s in sets])
    alpha = jnp.concatenate([jnp.full((s.runs,), s.alpha, jnp.float32) for s in sets])
    return {"actor": actor, "alpha": alpha}


def train_meta(skills: Sequence[SkillSet], cfg: DownstreamConfig, progress: bool = False):
    """Train one meta-controller per skill run (all runs of `skills` vmapped in one scan).

    The meta seed of a skill set's j-th run is cfg.seed + j, so every method meets the same seeds.
    Returns (trainer, states, logs) with states batched over the runs in order.
    """
    trainer = make_meta_trainer(skills[0], cfg)
    sk = stack_skill_sets(skills)
    keys = jnp.stack([jax.random.PRNGKey(cfg.seed + j) for s in skills for j in range(s.runs)])
    states = jax.jit(jax.vmap(trainer.init))(keys, sk)
    chunk = jax.jit(trainer.chunk, static_argnums=2, donate_argnums=0)
    total, size = cfg.scan_steps, max(1, cfg.chunk // cfg.num_envs)
    logs, step = [], 0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total * cfg.num_envs, unit="step", dynamic_ncols=True,
                   desc=f"meta-controller x{int(keys.shape[0])}")
    while step < total:
        n = min(size, total - step)
        states, m = chunk(states, step, n)
        step += n
        log = summarise(m, step * cfg.num_envs)
        eps = np.maximum(np.asarray(log.pop("episodes")), 1e-9)
        log["episode_success"] = (np.asarray(log.pop("goals")) / eps).tolist()
        log["episode_cost"] = (np.asarray(log.pop("cost_sum")) / eps).tolist()
        logs.append(log)
        if bar is not None:
            bar.update(n * cfg.num_envs)
    if bar is not None:
        bar.close()
    return trainer, states, logs


def evaluate_meta(trainer: MetaTrainer, states: MetaState, num: int, key: jax.Array, policy: str = "meta") -> dict:
    """Evaluation episodes of every run (batched over runs) as numpy arrays; `policy` one of POLICIES.
    To evaluate several times, build `trainer.evaluator(num)` once instead."""
    return trainer.evaluator(num)(states, key, policy)


def score_and_cost(ev: dict) -> tuple[np.ndarray, np.ndarray]:
    """Per run: goal-achievement rate (%) and mean hazard steps per episode."""
    return 100.0 * np.asarray(ev["reached"]).mean(-1), np.asarray(ev["cost"]).mean(-1)


# -----------------------------------------------------------------------------------------------
# Ranks as in the paper's table
def competition_rank(values: Sequence[float], higher_better: bool) -> list[int]:
    """1 = best; ties share the best rank of their group (1, 2, 2, 4)."""
    v = np.asarray(values, np.float64)
    key = -v if higher_better else v
    return [int(1 + np.sum(key < key[i])) for i in range(len(v))]


def method_ranks(scores: dict[str, float], costs: dict[str, float]) -> dict[str, dict[str, int]]:
    """Per method: rank on score (higher better), on cost (lower better), and their sum (the table's
    'Rank' column, lower better; e.g. HaSD's '4 (2,2)')."""
    names = list(scores)
    rs = competition_rank([scores[n] for n in names], higher_better=True)
    rc = competition_rank([costs[n] for n in names], higher_better=False)
    return {n: {"rank": a + b, "rank_score": a, "rank_cost": b} for n, a, b in zip(names, rs, rc)}
