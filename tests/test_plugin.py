"""A method is a plug-in: one defined in this file alone (its options, a preset tweak, a check, its own
state and update, its reward) registers with one call and trains through the shared loop, with its
options settable and sweepable like any other's."""
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hasd_jax import loop, methods, replay, train
from hasd_jax.config import ConfigError, make_config, per_run_keys
from hasd_jax.errors import ConfigError as _ConfigError
from hasd_jax.methods.base import Context, Method, Parts
from hasd_jax.per_run import per_run, register

TINY = {"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16), "sac.batch_size": 32, "sac.learning_starts": 600,
        "eval_skills": 8}


@dataclass(frozen=True)
class EastOptions:
    weight: float = per_run(1.0)  # the reward per unit of eastward progress
    lr_scale: float = 1.0  # static: changes nothing here, but may not be swept


register(EastOptions)


@dataclass(frozen=True)
class East(Method):
    """Reward: eastward progress times `weight`. Its own state counts its updates."""

    def preset(self, preset: str, cfg: Any) -> dict[str, Any]:
        return {"sac.utd": 2}

    def check(self, cfg: Any) -> None:
        if cfg.options.weight <= 0:
            raise _ConfigError("east.weight must be positive")

    def init_state(self, ctx: Context, hp: Any, key: jax.Array) -> jax.Array:
        return jnp.zeros((), jnp.int32)

    def learn(self, ctx: Context, rs: Any, batch: dict) -> tuple[Any, dict]:
        return rs.extra + 1, {}

    def reward_parts(self, ctx: Context, rs: Any, batch: dict, parts: Parts) -> Parts:
        return {"east": rs.hyper.options.weight * (batch["next_obs"][..., 0] - batch["obs"][..., 0])}

    def compose(self, parts: Parts, alpha: jax.Array) -> jax.Array:
        return parts["east"]


EAST = East("east", "eastward progress, a method defined by a test", options_type=EastOptions, options_group="east")


@pytest.fixture
def east():
    methods.register(EAST)
    yield EAST
    methods.METHODS.pop(EAST.name)


def _cfg(**kw):
    return make_config("nav2d", "east", "quick", steps=2400, num_envs=4, chunk=1200, buffer_size=20_000, **TINY, **kw)


def test_a_method_of_one_file_trains_in_the_shared_loop(east):
    cfg = _cfg(**{"east.weight": 2.0})
    assert cfg.sac.utd == 2 and cfg.options == EastOptions(weight=2.0)
    trainer, states, logs = loop.train(cfg)
    assert trainer.method is EAST and not trainer.uses_phi and trainer.rew_m is None
    # its own state counted one update per scan step from the learning start on
    assert int(states.extra[0]) == trainer.total_steps - trainer.update_start
    assert np.isfinite(logs[-1]["critic_loss"]).all()
    # the SAC reward of a sampled batch is the plug-in's own: weight x eastward progress
    run = jax.tree.map(lambda x: x[0], states)
    batch = replay.sample_transitions(run.buf, jax.random.PRNGKey(1), (2, 8))
    reward = EAST.compose(trainer.reward_parts(run, batch), jnp.zeros(()))
    np.testing.assert_allclose(reward, 2.0 * (batch["next_obs"][..., 0] - batch["obs"][..., 0]), rtol=1e-6)


def test_its_options_are_checked_set_and_swept(east):
    with pytest.raises(ConfigError, match="east.weight must be positive"):
        _cfg(**{"east.weight": -1.0})
    with pytest.raises(ConfigError, match="unknown option east.nope"):
        _cfg(**{"east.nope": 1.0})
    assert "east.weight" in per_run_keys(_cfg())
    from hasd_jax.overrides import parse_sweep

    grid = _cfg(variants=parse_sweep(("east.weight=1,3",), _cfg()))
    assert [train.run_config(grid, r).options.weight for r in train.run_table(grid)] == [1.0, 3.0]
    with pytest.raises(ConfigError, match="east.lr_scale changes shapes or code paths"):
        parse_sweep(("east.lr_scale=1,2",), _cfg())
    assert make_config("nav2d", "east", "quick").to_dict()["options"] == {"weight": 1.0, "lr_scale": 1.0}
