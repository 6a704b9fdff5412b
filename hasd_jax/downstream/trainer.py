"""The meta-controller: SAC+TQC over a flat ring buffer (episodes end early here, so the skill
trainer's [episode, t] buffer does not fit), one jitted scan vmapped over runs, and its evaluation."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from hasd_jax import loop, scan, tqc
from hasd_jax.downstream.config import DownstreamConfig, validate
from hasd_jax.downstream.goal_env import GoalEnv, GoalState, SkillSet, make_goal_env
from hasd_jax.errors import ConfigError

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
        sac = tqc.init_sac(self.sac_m, self.cfg.sac, k_sac, self.genv.obs_size, self.act_dim)
        return MetaState(key=key, env=env, buf=init_ring(cap, self.genv.obs_size, self.act_dim), sac=sac, sk=sk)

    def _update(self, ms: MetaState, key: jax.Array):
        c = self.cfg.sac
        kb, ks = jax.random.split(key)
        b = ring_sample(ms.buf, kb, (c.utd, c.batch_size))
        return tqc.update_block(self.sac_m, c, ms.sac, b, b["reward"], ks, c.policy_delay)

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
        return scan.scan_steps(self.step, states, step0, length)

    def init_runs(self, keys: jax.Array, sk: dict) -> MetaState:
        return jax.vmap(self.init)(keys, sk)

    @property
    def total_steps(self) -> int:
        return self.cfg.scan_steps

    def next_chunk(self, step: int) -> int:
        """Length of the chunk starting at `step` (`loop.run_chunks`)."""
        return min(max(1, self.cfg.chunk // self.cfg.num_envs), self.total_steps - step)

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
    init, chunk = scan.jit_programs(trainer.init_runs, trainer.chunk)
    logs = loop.Logs()
    hooks = [logs] + ([loop.ProgressBar(trainer, f"meta-controller x{int(keys.shape[0])}")] if progress else [])
    states, _ = loop.run_chunks(trainer, chunk, init(keys, sk), 0, hooks)
    for log in logs.lines:
        eps = np.maximum(np.asarray(log.pop("episodes")), 1e-9)
        log["episode_success"] = (np.asarray(log.pop("goals")) / eps).tolist()
        log["episode_cost"] = (np.asarray(log.pop("cost_sum")) / eps).tolist()
    return trainer, states, logs.lines


def evaluate_meta(trainer: MetaTrainer, states: MetaState, num: int, key: jax.Array, policy: str = "meta") -> dict:
    """Evaluation episodes of every run (batched over runs) as numpy arrays; `policy` one of POLICIES.
    To evaluate several times, build `trainer.evaluator(num)` once instead."""
    return trainer.evaluator(num)(states, key, policy)


def score_and_cost(ev: dict) -> tuple[np.ndarray, np.ndarray]:
    """Per run: goal-achievement rate (%) and mean hazard steps per episode."""
    return 100.0 * np.asarray(ev["reached"]).mean(-1), np.asarray(ev["cost"]).mean(-1)
