"""The Python API: what a researcher does with trained skills, in a notebook or a script.

    from hasd_jax import api

    cfg = api.config("nav2d", "hasd", "quick", steps=20_000, **{"sac.critic_lr": 1e-3})
    group = api.train(cfg, out="runs", name="mine")       # or api.load("runs/nav2d/hasd/mine")
    run = group.run("s0_a0.2")                           # one run's trained skills (group.runs lists them)
    z = run.sample_z(jax.random.PRNGKey(0), 16)           # skills from the run's prior
    a = run.policy(obs, z[0], alpha=0.2)                  # pi(a | s, z, alpha): the mean action, jitted
    f = run.phi(obs)                                      # phi(s): the skill encoder, jitted
    paths = run.rollout(z, key=jax.random.PRNGKey(1))      # the skills in the run's env, or another SkillEnv
    front = group.alpha_grid((0.0, 0.25, 0.5, 1.0))       # an alpha-HaSD group over an alpha grid

A group is what `make train` and `python -m hasd_jax train` write (the CLI trains, evaluates and
loads through the same functions); `Group` holds its config, run table and last checkpoint's states.
"""
from __future__ import annotations

import dataclasses
import os
from functools import cached_property
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from hasd_jax import evaluate, runner, tqc
from hasd_jax.config import TrainConfig, make_config
from hasd_jax.errors import ConfigError
from hasd_jax.rundir import RunDir
from hasd_jax.skills import encoder
from hasd_jax.train import Trainer

__all__ = ["Group", "Run", "config", "load", "rollout", "train"]


def config(env: str, method: str, preset: str = "quick", **settings: Any) -> TrainConfig:
    """A validated config: `preset`'s values for `env` and `method`, then `settings` (top-level fields
    by name, groups as dotted keys: {"sac.critic_lr": 1e-3, "cdp.codes": 4})."""
    return make_config(env, method, preset, **settings)


@dataclasses.dataclass(frozen=True)
class Run:
    """One run's trained skills: its actor and skill encoder, with the trainer that made them."""

    name: str
    row: dict  # the run's row of the group's table (seed, alpha, budget, settings)
    trainer: Trainer
    actor_params: Any
    phi_params: Any

    @property
    def alpha(self) -> float:
        """The alpha the run trained at (an alpha-input method's own default: its headline alpha)."""
        return evaluate.probe_alpha(self.trainer, self.row)

    def sample_z(self, key: jax.Array, num: int) -> jax.Array:
        """`num` skills from the run's prior (N(0, I), or unit-length under scale.mode=metra)."""
        return self.trainer.sample_z(key, (num, self.trainer.cfg.skill.z_dim))

    @cached_property
    def _act(self) -> Callable:
        tr = self.trainer
        return jax.jit(lambda p, obs, z, alpha: tqc.act(tr.sac_m, p, tr.policy_obs(obs, z, alpha), None))

    def policy(self, obs: jax.Array, z: jax.Array, alpha: float | None = None) -> jax.Array:
        """pi's mean action for observations `obs` (..., obs_dim) and skills `z` (..., z_dim), broadcast
        together; `alpha` feeds an alpha-input policy (default: the run's alpha)."""
        obs, z = jnp.asarray(obs, jnp.float32), jnp.asarray(z, jnp.float32)
        shape = jnp.broadcast_shapes(obs.shape[:-1], z.shape[:-1])
        a = jnp.full(shape, self.alpha if alpha is None else alpha, jnp.float32)
        return self._act(self.actor_params, jnp.broadcast_to(obs, shape + obs.shape[-1:]),
                         jnp.broadcast_to(z, shape + z.shape[-1:]), a)

    @cached_property
    def _phi(self) -> Callable:
        m = self.trainer.phi_m
        return jax.jit(lambda p, obs: m.net.apply(p, encoder.phi_input(m, obs)))

    def phi(self, obs: jax.Array) -> jax.Array:
        """phi(s) for observations (..., obs_dim): the skill encoder of the run's skill reward."""
        return self._phi(self.phi_params, jnp.asarray(obs, jnp.float32))

    def rollout(self, z: jax.Array, key: jax.Array | None = None, env: Any = None, alpha: float | None = None,
                steps: int | None = None) -> dict[str, np.ndarray]:
        """The skills `z` (n, z_dim) for one episode each in the run's env (or `env`, any env of the
        project's env API), mean actions: `rollout`'s arrays."""
        return rollout(lambda obs, zi: self.policy(obs, zi, alpha), env or self.trainer.env, z,
                       jax.random.PRNGKey(0) if key is None else key, steps)


@dataclasses.dataclass
class Group:
    """A trained group (`load`, `train`): its directory, config, run table, trainer and the states of
    its last checkpoint (`step` env steps)."""

    root: RunDir
    cfg: TrainConfig
    table: list[dict]
    trainer: Trainer
    states: Any
    step: int

    @property
    def runs(self) -> list[str]:
        return [r["name"] for r in self.table]

    def run(self, which: str | int = 0) -> Run:
        """One run by name (`runs`) or position."""
        i = which if isinstance(which, int) else self.runs.index(which) if which in self.runs else -1
        if not 0 <= i < len(self.table):
            raise ConfigError(f"no run {which!r} in {self.root}; its runs: {', '.join(self.runs)}")
        pick = lambda tree: jax.tree.map(lambda x: x[i], tree)  # noqa: E731
        return Run(name=self.table[i]["name"], row=self.table[i], trainer=self.trainer,
                   actor_params=pick(self.states.sac.actor), phi_params=pick(self.states.phi.params))

    def __iter__(self):
        return (self.run(i) for i in range(len(self.table)))

    def evaluate(self, alphas: Sequence[float] | None = None, sample_actions: bool = False) -> dict[str, dict]:
        """Every run's evaluation from these states (eval/ and plots/ rewritten); {run name: metrics}."""
        return evaluate.evaluate_group(self.root, self.trainer, self.states, self.step,
                                       tuple(alphas) if alphas is not None else None, sample_actions, runs=self.table)

    def alpha_grid(self, alphas: Sequence[float] | None = None, pick: str | None = None) -> Any:
        """An alpha-input group's policy over an alpha grid (`hasd_jax.alpha_front.alpha_group`)."""
        from hasd_jax import alpha_front

        return alpha_front.alpha_group(self.root, tuple(alphas) if alphas is not None else None, pick)


def load(path: str, teacher: Any = None) -> Group:
    """A group directory (or a run directory inside one) at its last checkpoint."""
    rd = RunDir.of(path)
    parent = RunDir(os.path.dirname(os.path.normpath(str(rd))))
    if not rd.has_checkpoints() and parent.has_checkpoints():  # a run directory: its group
        rd = parent
    cfg, table, trainer, step, states = runner.load_trained(rd, teacher, " to load")
    return Group(root=rd, cfg=cfg, table=[dict(r, name=r.get("name") or runner.run_name(cfg, r)) for r in table],
                 trainer=trainer, states=states, step=step)


def train(cfg: TrainConfig, out: str = "runs", name: str | None = None, evaluate_runs: bool = True,
          progress: bool = False, overwrite: bool = False, **kwargs: Any) -> Group:
    """Train a group of `cfg` into `out/<env>/<method>/<name>` (`runner.train_group`'s keyword arguments
    pass through: teacher, devices, logger, ...), evaluate it, and return it."""
    rd = runner.create_group(cfg, out, name, overwrite=overwrite)
    trainer, states = runner.train_group(rd, cfg, progress=progress, **kwargs)
    group = Group(root=rd, cfg=cfg, table=rd.load()[1], trainer=trainer, states=states,
                  step=trainer.total_steps * cfg.num_envs)
    if evaluate_runs:
        group.evaluate()
    return group


def rollout(policy: Callable[[jax.Array, jax.Array], jax.Array], env: Any, z: jax.Array, key: jax.Array,
            steps: int | None = None) -> dict[str, np.ndarray]:
    """Skills `z` (n, z_dim) for `steps` steps (default: the env's episode) in any env of the project's
    env API (`envs_mjx.SkillEnv`: reset(key), step(state, action), info["pos"], info["cost"]), one
    episode each, with `policy(obs, z) -> action`: obs (n, T+1, obs_dim), action (n, T, act_dim),
    pos (n, T+1, 2), reward (n, T) (the env's ground truth), cost (n, T)."""
    T = int(steps or env.episode_length)
    z = jnp.asarray(z, jnp.float32)

    def one(k, zi):
        s0 = env.reset(k)

        def body(s, _):
            a = policy(s.obs, zi)
            s = env.step(s, a)
            return s, (s.obs, a, s.info["pos"], s.reward, s.info["cost"])

        _, (obs, act, pos, rew, cost) = jax.lax.scan(body, s0, None, length=T)
        return {"obs": jnp.concatenate([s0.obs[None], obs]), "action": act,
                "pos": jnp.concatenate([s0.info["pos"][None], pos]), "reward": rew, "cost": cost}

    keys = jax.random.split(key, z.shape[0])
    return jax.device_get(jax.jit(jax.vmap(one))(keys, z))


