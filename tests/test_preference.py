"""Bradley-Terry loss, query selection and reward-model training."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hasd_jax import preference
from hasd_jax.config import FeedbackConfig


def test_bt_loss_hand_made_pair():
    # returns 1.0 vs 3.0; P[sigma2 > sigma1] = e^3 / (e^1 + e^3)
    logits = preference.bt_logits(jnp.array(1.0), jnp.array(3.0))
    p2 = np.exp(3) / (np.exp(1) + np.exp(3))
    assert float(preference.bt_loss(logits, jnp.array(1.0))) == pytest.approx(-np.log(p2), rel=1e-5)
    assert float(preference.bt_loss(logits, jnp.array(0.0))) == pytest.approx(-np.log(1 - p2), rel=1e-5)
    half = -0.5 * np.log(p2) - 0.5 * np.log(1 - p2)
    assert float(preference.bt_loss(logits, jnp.array(0.5))) == pytest.approx(half, rel=1e-5)


def _modules(**kw):
    cfg = dataclasses.replace(FeedbackConfig(), hidden=(32, 32), segment=5, queries=64, sessions=4, batch_size=32,
                              max_epochs=60, **kw)
    return preference.make_reward(cfg, lambda f: f["pos"][..., 0])


def test_reward_model_learns_synthetic_preferences():
    """True reward = x coordinate; after training, the model ranks held-out pairs correctly."""
    m = _modules()
    s = preference.init_reward(m, m.cfg, jax.random.PRNGKey(0), 3)
    rng = np.random.default_rng(0)
    seg = rng.uniform(-1, 1, size=(256, 2, 5, 3)).astype(np.float32)
    ret = seg[..., 0].sum(-1)
    label = (ret[:, 0] < ret[:, 1]).astype(np.float32)
    data = preference.add_labels(s.data, jnp.asarray(seg), jnp.asarray(label), jnp.ones(256, bool))
    params, _, acc, epochs = jax.jit(lambda p, o, d, k: preference.train_reward(m, m.cfg, p, o, d, k))(
        s.params, s.opt, data, jax.random.PRNGKey(1))
    assert float(acc) > 0.9 and int(epochs) >= 1
    test = rng.uniform(-1, 1, size=(200, 2, 5, 3)).astype(np.float32)
    tret = test[..., 0].sum(-1)
    pred = np.asarray(preference.segment_returns(m, params, jnp.asarray(test), per_member=False)).mean(0)
    held_out = np.mean((pred[:, 1] > pred[:, 0]) == (tret[:, 1] > tret[:, 0]))
    assert held_out > 0.85


def test_add_labels_respects_capacity():
    m = _modules()
    s = preference.init_reward(m, m.cfg, jax.random.PRNGKey(0), 3)
    seg = jnp.ones((200, 2, 5, 3))
    d = preference.add_labels(s.data, seg, jnp.ones(200), jnp.ones(200, bool))  # capacity 256
    d = preference.add_labels(d, seg, jnp.ones(200), jnp.ones(200, bool))
    assert int(d.valid.sum()) == 256 and int(d.count) == 400


def test_disagreement_selection_prefers_uncertain_pairs():
    m = _modules(selection="disagreement", candidates=2)
    s = preference.init_reward(m, m.cfg, jax.random.PRNGKey(0), 3)
    x = jax.random.normal(jax.random.PRNGKey(2), (128, 2, 5, 3))
    idx = preference.select_queries(m, s.params, jax.random.PRNGKey(3), x, jnp.array(False))
    rets = preference.segment_returns(m, s.params, x, per_member=False)
    std = np.asarray(jnp.std(jax.nn.softmax(rets, -1)[..., 0], axis=0))
    chosen, rest = std[np.asarray(idx)], np.delete(std, np.asarray(idx))
    assert chosen.min() >= rest.max() - 1e-7
    first = preference.select_queries(m, s.params, jax.random.PRNGKey(3), x, jnp.array(True))
    assert set(np.asarray(first).tolist()) != set(np.asarray(idx).tolist())  # first session: uniform


def test_pair_agreement_known_answers():
    """r_psi = w * obs[0] against a teacher that scores the same obs[0]: every pair ordered as the
    teacher orders it (w > 0), or every pair reversed (w < 0); ties left out."""
    from types import SimpleNamespace

    from hasd_jax import replay

    C, T = 6, 30
    buf = replay.init_replay(C, T, obs_dim=2, act_dim=1, z_dim=2, feat_shapes={"v": ()}, num_envs=1)
    obs = jax.random.normal(jax.random.PRNGKey(0), (C, T + 1, 2))
    buf = replay.with_episodes(buf, obs, jnp.zeros((C, T, 1)), {"v": obs[:, :-1, 0]})
    buf = buf.replace(episodes=jnp.asarray(C, jnp.int32))

    class Linear:  # the ensemble's interface: (E, ..., 1) per-member rewards
        def apply(self, w, x):
            return (w * x[..., :1])[None]

    m = SimpleNamespace(net=Linear(), cfg=FeedbackConfig(segment=5, query_window=0))
    teacher = lambda f: f["v"]  # noqa: E731
    up = preference.pair_agreement(m, m.cfg, 1.0, buf, jax.random.PRNGKey(1), teacher, pairs=256)
    down = preference.pair_agreement(m, m.cfg, -1.0, buf, jax.random.PRNGKey(1), teacher, pairs=256)
    assert float(up["rpsi_pair_agreement"]) == 1.0 and float(up["rpsi_return_corr"]) == pytest.approx(1.0, abs=1e-5)
    assert float(down["rpsi_pair_agreement"]) == 0.0
    assert float(down["rpsi_return_corr"]) == pytest.approx(-1.0, abs=1e-5)
    # a constant r_psi ties every pair: half credit each, chance level
    flat = preference.pair_agreement(m, m.cfg, 0.0, buf, jax.random.PRNGKey(1), teacher, pairs=256)
    assert float(flat["rpsi_pair_agreement"]) == 0.5
