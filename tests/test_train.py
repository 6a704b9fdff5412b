"""The one-scan trainer: vmapped seeds differ, the same seed repeats bit for bit, alpha sweeps."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hasd_jax import checkpoint, loop, preference, replay, runner, train
from hasd_jax.config import make_config

TINY = {"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16), "feedback.hidden": (16, 16), "sac.batch_size": 32,
        "sac.learning_starts": 600, "feedback.start": 1200, "feedback.frequency": 600, "feedback.sessions": 2,
        "feedback.queries": 8, "feedback.max_epochs": 3, "feedback.segment": 10}


def _cfg(method="hasd", **kw):
    return make_config("nav2d", method, "quick", steps=2400, num_envs=4, chunk=1200, buffer_size=20_000,
                       **{**TINY, **kw})


def _leaves(states):
    return [np.asarray(x) for x in jax.tree.leaves(states.sac.actor)]


def test_two_seeds_differ_and_same_seed_repeats():
    cfg = _cfg(seeds=2)
    _, s1, logs1 = loop.train(cfg)
    _, s2, logs2 = loop.train(cfg)
    a1, a2 = _leaves(s1), _leaves(s2)
    for x, y in zip(a1, a2):
        np.testing.assert_array_equal(x, y)  # same seeds -> identical
    assert logs1 == logs2
    assert not np.allclose(a1[0][0], a1[0][1])  # seed 0 vs seed 1 inside one vmap
    # both feedback sessions ran inside the scan and labelled their queries
    assert np.all(np.asarray(s1.reward.sessions) == 2)
    assert np.all(np.asarray(s1.reward.data.count) == 16)


def test_alpha_sweep_is_one_vmapped_group():
    cfg = _cfg(alphas=(0.0, 1.0))
    assert cfg.num_runs == 2
    trainer, states, logs = loop.train(cfg)
    np.testing.assert_allclose(np.asarray(states.run_alpha), [0.0, 1.0])
    assert len(logs[-1]["critic_loss"]) == 2


def test_ahasd_samples_alpha_per_episode_from_the_set():
    cfg = _cfg("ahasd")
    trainer, states, _ = loop.train(cfg)
    assert trainer.policy_obs_dim == 2 + 2 + 1
    seen = set(np.round(np.asarray(states.buf.alpha[0, : int(states.buf.episodes[0]) - 4], np.float64), 3).tolist())
    assert seen <= {1.0, 0.5, 0.2, 0.1, 0.0} and len(seen) >= 3


def test_lsd_has_no_reward_model():
    trainer, states, logs = loop.train(_cfg("lsd"))
    assert states.reward is None and "pref_reward" not in logs[-1]


def test_episode_scan_equals_the_per_step_path():
    """Chunks of whole episodes scan over episodes (no per-step conds); any other length takes the
    general per-step path. Both must give the same run: same keys, same updates, same sessions."""
    cfg = _cfg(**{"sac.learning_starts": 100, "feedback.start": 400, "feedback.frequency": 300})
    trainer = train.make_trainer(cfg)
    T = trainer.horizon
    assert trainer.update_start == T and all(s % T == T - 1 for s in trainer.feedback_steps)
    init, chunk = trainer.jitted()
    inputs = train.run_inputs(cfg)
    n = 4 * T  # crosses the learning start and both feedback sessions (scan steps 149 and 224)
    a, ma = chunk(init(inputs), 0, n)
    b, mb1 = chunk(init(inputs), 0, n - 1)
    b, mb2 = chunk(b, n - 1, 1)
    assert int(a.reward.sessions[0]) == 2
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(ma["critic_loss"][T:n - 1]), np.asarray(mb1["critic_loss"][T:]), rtol=1e-5)
    assert np.all(np.isnan(np.asarray(ma["critic_loss"][:T])))  # no updates before the learning start


def _r_psi_now(trainer, states, run: int = 0):
    """(stored r_psi, the run's current ensemble on the same transitions), completed episodes only."""
    buf = jax.tree.map(lambda x: x[run], states.buf)
    params = jax.tree.map(lambda x: x[run], states.reward.params)
    done = np.asarray(replay.complete_mask(buf))
    model = preference.predict(trainer.rew_m, params, jnp.concatenate([buf.obs[:, :-1], buf.action], -1))
    return np.asarray(states.pref[run])[done], np.asarray(model)[done]


@pytest.mark.parametrize("method", ["hasd", "smerl_pbrl"])
def test_stored_r_psi_is_what_the_current_reward_model_says(method):
    """r_psi is stored as each step is written and relabelled for the whole buffer after each
    session, so an update reads what the current ensemble says of a sampled transition (as if it
    were evaluated at sample time), and SMERL+PbRL's episode returns are their steps' sum."""
    trainer, states, logs = loop.train(_cfg(method))
    assert int(states.reward.sessions[0]) == 2 and states.pref.shape == states.buf.action.shape[:3]
    stored, model = _r_psi_now(trainer, states)
    assert stored.shape[0] >= 20  # episodes from before the last session, relabelled, and after it
    np.testing.assert_allclose(stored, model, rtol=1e-5, atol=1e-6)
    if method == "smerl_pbrl":
        done = np.asarray(replay.complete_mask(jax.tree.map(lambda x: x[0], states.buf)))
        np.testing.assert_allclose(np.asarray(states.buf.pred_return[0])[done], model.sum(-1), rtol=1e-4, atol=1e-4)
    assert np.isfinite(logs[-1]["pref_reward"][0])


def test_a_checkpoint_without_stored_r_psi_is_relabelled(tmp_path):
    """A checkpoint written before RunState.pref existed lacks it: restored, it is computed from the
    restored reward model, not left at zeros."""
    cfg = _cfg()
    group = runner.create_group(cfg, str(tmp_path), "old")
    trainer, states, _ = loop.train(cfg)
    checkpoint.save(group.checkpoints, cfg.steps, states.replace(pref=None))
    _, _, trainer, step, restored = runner.restore_group(group)
    stored, model = _r_psi_now(trainer, restored)
    assert step == cfg.steps and np.abs(stored).max() > 0
    np.testing.assert_allclose(stored, model, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(stored, _r_psi_now(trainer, states)[0], rtol=1e-5, atol=1e-6)
