"""CDP: VQ-VAE known answers, the phase switch in the reward, and a tiny run of the shared loop."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hasd_jax import loop, tqc
from hasd_jax.config import ConfigError, make_config
from hasd_jax.methods.cdp import CDPOptions
from hasd_jax.methods import get_method
from hasd_jax.skills import cdp


def test_quantize_picks_the_nearest_code():
    book = jnp.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    z_e = jnp.array([[0.1, -0.1], [0.9, 0.3], [0.2, 1.5], [0.6, 0.0]])
    idx, e = cdp.quantize(book, z_e)
    np.testing.assert_array_equal(idx, [0, 1, 2, 1])
    np.testing.assert_allclose(e, book[np.array([0, 1, 2, 1])])


def test_code_index_sectors_and_uniform_cover():
    # angle (atan2 + pi) / 2pi cut into 4 sectors: (-1, -eps) -> just above 0, (1, eps) -> just above 0.5
    z = jnp.array([[-1.0, -1e-3], [0.0, -1.0], [1.0, 1e-3], [0.0, 1.0], [-1.0, 1e-3]])
    np.testing.assert_array_equal(cdp.code_index(z, 4), [0, 1, 2, 3, 3])
    counts = np.bincount(np.asarray(cdp.code_index(jax.random.normal(jax.random.PRNGKey(0), (5000, 2)), 10)),
                         minlength=10)
    assert counts.min() > 400 and counts.max() < 600  # evaluation's Gaussian z reaches every code
    np.testing.assert_array_equal(cdp.skill_input(z[:2], 4), [[1, 0, 0, 0], [0, 1, 0, 0]])


def test_knn_bonus_known_answer():
    x = jnp.array([[0.0], [1.0], [3.0], [7.0]])  # 1st-neighbour distances 1, 1, 2, 4; mean 2
    np.testing.assert_allclose(cdp.knn_bonus(x, 1), [0.5, 0.5, 1.0, 2.0], rtol=1e-6)
    # batched over a leading axis, each batch on its own
    np.testing.assert_allclose(cdp.knn_bonus(jnp.stack([x, 2 * x]), 1), [[0.5, 0.5, 1.0, 2.0]] * 2, rtol=1e-6)


def test_preferred_weights_min_max_threshold():
    np.testing.assert_array_equal(cdp.preferred_weights(jnp.array([0.0, 5.0, 8.0, 10.0]), 0.7), [0, 0, 1, 1])
    np.testing.assert_array_equal(cdp.preferred_weights(jnp.array([2.0, 2.0]), 0.7), [1, 1])  # ties: keep all


def _clusters(key, n=600):
    centres = jnp.array([[0.6, 0.6], [-0.6, 0.6], [-0.6, -0.6], [0.6, -0.6]])
    lab = jax.random.randint(key, (n,), 0, 4)
    x = centres[lab] + 0.03 * jax.random.normal(jax.random.fold_in(key, 1), (n, 2))
    score = jnp.where(lab == 3, -1.0, 1.0) + 0.01 * jax.random.normal(jax.random.fold_in(key, 2), (n,))
    return centres, x, score


def test_vq_fit_finds_the_preferred_clusters():
    """Three preferred clusters, one scored low: the goals sit on the preferred centres only."""
    centres, x, score = _clusters(jax.random.PRNGKey(0))
    cfg = CDPOptions(codes=3, code_dim=4, hidden=(32, 32), fit_steps=400, fit_batch=128, beta=0.5)
    m = cdp.make_vq(cfg, 2)
    s0 = cdp.init_vq(m, cfg, jax.random.PRNGKey(1))
    short = cdp.fit(m.replace(cfg=dataclasses.replace(cfg, fit_steps=1)), cfg, s0, x, score, jax.random.PRNGKey(2))
    s = cdp.fit(m, cfg, s0, x, score, jax.random.PRNGKey(2))
    assert bool(s.fitted) and abs(float(s.kept) - float(jnp.mean(score > 0))) < 1e-6
    assert float(s.loss) < 0.3 * float(short.loss)  # reconstruction improves
    d = np.linalg.norm(np.asarray(s.goals)[:, None] - np.asarray(centres)[None], axis=-1)  # (K, 4)
    assert np.all(d[:, :3].min(0) < 0.15), d  # every preferred centre has a goal near it
    assert np.all(d[:, 3] > 0.5), d  # the low-scored cluster has none


def test_cdp_reward_switches_phase():
    compose = get_method("cdp").compose
    parts = {"explore": jnp.array([1.0, 2.0]), "pref": jnp.array([0.5, -0.5]), "goal": jnp.array([-0.3, -4.0]),
             "pref_weight": jnp.asarray(2.0), "goal_phase": jnp.asarray(False)}
    np.testing.assert_allclose(compose(parts, jnp.zeros(2)), [2.0, 1.0])
    np.testing.assert_allclose(compose({**parts, "goal_phase": jnp.asarray(True)}, jnp.zeros(2)), [-0.3, -4.0])
    goals = jnp.array([[0.0, 0.0], [1.0, 1.0]])
    np.testing.assert_allclose(cdp.goal_reward(goals, jnp.array([[1.0, 0.0], [1.0, 0.5]]), jnp.array([0, 1])),
                               [-1.0, -0.25])


def test_cdp_config_checks():
    cfg = make_config("nav2d", "cdp", "quick")
    f = cfg.feedback
    assert f.start + (f.sessions - 1) * f.frequency < cfg.options.switch < cfg.steps
    assert cfg.feedback.budget == make_config("nav2d", "hasd", "quick").feedback.budget  # same labels as HaSD
    with pytest.raises(ConfigError, match="before cdp.switch"):
        make_config("nav2d", "cdp", "quick", **{"cdp.switch": 20_000})
    with pytest.raises(ConfigError, match="cdp.beta"):
        make_config("nav2d", "cdp", "quick", **{"cdp.beta": 1.5})
    with pytest.raises(ConfigError, match="unknown option cdp.nope"):
        make_config("nav2d", "cdp", "quick", **{"cdp.nope": 1})


def _rollout_xy(trainer, actor, z, key, random: bool) -> np.ndarray:
    """Positions (n, T) of one episode per skill with sampled policy actions, or uniform random ones.

    Sampled rather than mean actions: Nav2D's heading theta = pi (a0 + 1) wraps at a0 = +-1 (east), and a
    policy may hold east with a wide Gaussian whose saturated samples all point east while its mean
    points west; mean-action rollouts would misreport such a skill.
    """
    env = trainer.env

    def one(k, zi):
        def body(s, kk):
            a = (jax.random.uniform(kk, (env.action_size,), minval=-1, maxval=1) if random else
                 tqc.act(trainer.sac_m, actor, trainer.policy_obs(s.obs, zi, jnp.zeros(())), kk))
            s = env.step(s, a)
            return s, s.info["pos"]

        return jax.lax.scan(body, env.reset(k), jax.random.split(jax.random.fold_in(k, 1), trainer.horizon))[1]

    return np.asarray(jax.vmap(one)(jax.random.split(key, z.shape[0]), z))


def test_cdp_trains_through_the_switch_and_reaches_its_goals():
    cfg = make_config("nav2d", "cdp", "quick", steps=9000, num_envs=8, chunk=2000, buffer_size=20_000,
                      **{"sac.hidden": (32, 32), "feedback.hidden": (32, 32), "sac.batch_size": 64,
                         "sac.learning_starts": 800, "feedback.start": 400, "feedback.frequency": 300,
                         "feedback.sessions": 4, "feedback.queries": 16, "feedback.max_epochs": 10,
                         "feedback.segment": 10, "cdp.switch": 2000, "cdp.codes": 4, "cdp.fit_steps": 200,
                         "cdp.fit_samples": 4000})
    trainer, states, logs = loop.train(cfg)
    for k in ("critic_loss", "policy_reward", "goal_reward", "vq_loss"):
        assert np.isfinite(logs[-1][k][0]), k
    assert bool(states.extra.fitted[0]) and np.all(np.isfinite(np.asarray(states.extra.goals)))
    assert int(states.reward.sessions[0]) == 4
    # the last chunk is all phase 2: the policy reward is the goal reward
    np.testing.assert_allclose(logs[-1]["policy_reward"][0], logs[-1]["goal_reward"][0], rtol=1e-5)
    actor = jax.tree.map(lambda x: x[0], states.sac.actor)
    z = jax.random.normal(jax.random.PRNGKey(5), (64, 2))
    goals = np.asarray(states.extra.goals[0])[np.asarray(cdp.code_index(z, 4))][:, None]
    tail = slice(-25, None)  # the last third of the episode
    d_policy = np.linalg.norm(_rollout_xy(trainer, actor, z, jax.random.PRNGKey(6), False)[:, tail] - goals, axis=-1)
    d_random = np.linalg.norm(_rollout_xy(trainer, actor, z, jax.random.PRNGKey(6), True)[:, tail] - goals, axis=-1)
    assert d_policy.mean() < 0.6 * d_random.mean(), (d_policy.mean(), d_random.mean())
