"""Baselines share the loop; each differs only in its reward composition (known answers here)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hasd_jax import loop
from hasd_jax.config import SkillConfig, make_config
from hasd_jax.methods import get_method
from hasd_jax.skills import diayn, encoder


def test_compositions_known_answers():
    parts = {"dsd": jnp.array([1.0, 2.0]), "pref": jnp.array([0.5, -0.5]), "gt": jnp.array([3.0, 4.0]),
             "ep_return": jnp.array([10.0, 5.0]), "pred_return": jnp.array([1.0, 9.0]), "bonus": jnp.array([1.0, 2.0]),
             "weight": jnp.asarray(10.0), "threshold": jnp.asarray(8.0), "diayn": jnp.array([0.1, 0.2]),
             "dsd_scale": jnp.asarray(1.0)}
    a = jnp.array([0.2, 0.2])
    np.testing.assert_allclose(get_method("lsd").compose(parts, a), [1.0, 2.0])
    np.testing.assert_allclose(get_method("hasd").compose(parts, a), [1.1, 1.9])
    # skill.dsd_scale = k scales r_DSD only: alpha * r_psi + k * r_DSD
    np.testing.assert_allclose(get_method("hasd").compose({**parts, "dsd_scale": jnp.asarray(10.0)}, a), [10.1, 19.9])
    np.testing.assert_allclose(get_method("diayn").compose(parts, a), [0.1, 0.2])
    # SMERL: bonus only on the episode whose true return clears R* - eps
    np.testing.assert_allclose(get_method("smerl").compose(parts, a), [3.0 + 10.0, 4.0])
    # SMERL+PbRL: the predicted return decides, r_psi replaces r_gt
    np.testing.assert_allclose(get_method("smerl_pbrl").compose(parts, a), [0.5, -0.5 + 20.0])


def test_diayn_reward_is_log_ratio():
    cfg = SkillConfig(phi_hidden=(8,))
    m = encoder.make_phi(cfg, 2, None)
    s = diayn.init_disc(m, cfg, jax.random.PRNGKey(0))
    obs, z = jnp.ones((3, 2)), jnp.array([[0.0, 0.0], [1.0, 0.0], [0.0, -2.0]])
    mu = m.net.apply(s.params, obs)
    expected = -0.5 * np.sum((np.asarray(z) - np.asarray(mu)) ** 2, -1) + 0.5 * np.sum(np.asarray(z) ** 2, -1)
    np.testing.assert_allclose(diayn.diayn_reward(m, s.params, obs, z), expected, rtol=1e-5)
    losses = []
    for _ in range(200):
        s, met = diayn.disc_update(m, cfg, s, obs, jnp.broadcast_to(jnp.array([0.5, -0.5]), (3, 2)))
        losses.append(float(met["disc_loss"]))
    assert losses[-1] < 0.1 * losses[0]


@pytest.mark.parametrize("method", ["diayn", "smerl", "smerl_pbrl"])  # CDP: tests/test_cdp.py
def test_baselines_train_in_the_same_loop(method):
    cfg = make_config("nav2d", method, "quick", steps=1600, num_envs=4, chunk=1600, buffer_size=20_000,
                      **{"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16), "feedback.hidden": (16, 16),
                         "sac.batch_size": 32, "sac.learning_starts": 600, "feedback.start": 800,
                         "feedback.frequency": 400, "feedback.sessions": 2, "feedback.queries": 8,
                         "feedback.max_epochs": 3, "feedback.segment": 10,
                         **({"feedback.start": 200, "cdp.switch": 1200, "cdp.fit_samples": 500,
                             "cdp.fit_steps": 20} if method == "cdp" else {})})
    trainer, states, logs = loop.train(cfg)
    assert np.isfinite(logs[-1]["critic_loss"][0]) and np.isfinite(logs[-1]["policy_reward"][0])
    # a method's own state: DIAYN's discriminator, CDP's phase and codebook; none for the others
    assert (states.extra is not None) == (method in ("diayn", "cdp"))
    if method == "smerl_pbrl":
        done = np.asarray(states.buf.episodes[0]) - 4
        pred = np.asarray(states.buf.pred_return[0, :done])
        assert np.all(pred != 0.0)  # every stored episode carries its predicted return
