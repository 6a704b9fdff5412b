"""The downstream task's config: the meta-controller's run and its presets (smoke, quick, paper)."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, replace
from typing import Any

from hasd_jax.config import SACConfig
from hasd_jax.errors import ConfigError

SCALES = ("smoke", "quick", "paper")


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
