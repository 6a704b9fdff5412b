"""Replay buffer: [episode, t] layout, segments never cross episodes, ring overwrite."""
import jax
import jax.numpy as jnp
import numpy as np

from hasd_jax import replay


def _filled(capacity=6, horizon=10, envs=2, episodes=5):
    buf = replay.init_replay(capacity, horizon, 2, 1, 2, {"pos": (2,)}, envs)
    count = 0
    for e in range(episodes):
        ids = jnp.asarray([count + i for i in range(envs)], jnp.float32)
        buf = replay.start_episodes(buf, jnp.stack([ids, jnp.zeros(envs)], -1), jnp.zeros((envs, 2)), jnp.zeros(envs))
        for t in range(horizon):
            obs = jnp.stack([ids, jnp.full(envs, t + 1.0)], -1)  # (episode id, t + 1)
            buf = replay.add_step(buf, jnp.asarray(t), jnp.zeros((envs, 1)), obs, {"pos": obs})
        count += envs
    return buf


def test_segments_never_cross_episodes():
    buf = _filled()
    seg = replay.sample_segments(buf, jax.random.PRNGKey(0), 500, 4, recent=100)
    obs = np.asarray(seg["obs"])
    assert np.all(obs[:, :, 0] == obs[:, :1, 0])  # one episode id per segment
    assert np.all(np.diff(obs[:, :, 1], axis=1) == 1)  # consecutive steps
    # the in-progress episodes (the last batch started) are never sampled
    in_progress = {8.0, 9.0}
    assert not set(np.unique(obs[:, 0, 0]).tolist()) & in_progress


def test_transitions_pair_obs_with_next_obs():
    buf = _filled()
    tr = replay.sample_transitions(buf, jax.random.PRNGKey(1), (300,))
    o, n = np.asarray(tr["obs"]), np.asarray(tr["next_obs"])
    assert np.all(o[:, 0] == n[:, 0]) and np.all(n[:, 1] - o[:, 1] == 1)


def test_ring_overwrites_oldest():
    buf = _filled(capacity=6, episodes=5)  # 10 episodes into 6 slots
    assert int(replay.num_complete(buf)) == 4
    ids = sorted(set(np.asarray(buf.obs[:, 0, 0]).tolist()))
    assert ids == [4.0, 5.0, 6.0, 7.0, 8.0, 9.0]


def test_maybe_turn_over_is_noop_when_not_now():
    buf = _filled()
    same = replay.maybe_turn_over(buf, jnp.asarray(False), jnp.ones(2), jnp.ones((2, 2)), jnp.ones((2, 2)), jnp.ones(2))
    for a, b in zip(jax.tree.leaves(buf), jax.tree.leaves(same)):
        np.testing.assert_array_equal(a, b)
    new = replay.maybe_turn_over(buf, jnp.asarray(True), jnp.ones(2) * 7, jnp.ones((2, 2)), jnp.ones((2, 2)), jnp.ones(2))
    assert int(new.episodes) == int(buf.episodes) + 2


def test_fields_read_back_from_one_row_per_step():
    """Each step's next observation, action and features share one row of `steps`; the views give each
    back in its own shape, and a transition's fields come from the same step."""
    buf = replay.init_replay(4, 3, 2, 1, 2, {"pos": (2,), "cost": ()}, 1)
    assert buf.steps.shape == (4, 4, 2 + 1 + 2 + 1)
    buf = replay.start_episodes(buf, jnp.asarray([[9.0, 8.0]]), jnp.zeros((1, 2)), jnp.zeros(1))
    for t in range(3):
        buf = replay.add_step(buf, jnp.asarray(t), jnp.asarray([[t + 0.5]]), jnp.asarray([[t + 1.0, -(t + 1.0)]]),
                              {"pos": jnp.asarray([[10.0 + t, 20.0 + t]]), "cost": jnp.asarray([t * 1.0])})
    np.testing.assert_array_equal(buf.obs[0], [[9, 8], [1, -1], [2, -2], [3, -3]])
    np.testing.assert_array_equal(buf.action[0, :, 0], [0.5, 1.5, 2.5])
    np.testing.assert_array_equal(buf.feats["pos"][0], [[10, 20], [11, 21], [12, 22]])
    assert buf.feats["cost"].shape == (4, 3)
    np.testing.assert_array_equal(buf.feats["cost"][0], [0, 1, 2])
    buf = buf.replace(episodes=jnp.asarray(2, jnp.int32))  # the episode complete
    tr = replay.sample_transitions(buf, jax.random.PRNGKey(0), (50,))
    t = np.asarray(tr["t"])
    np.testing.assert_array_equal(tr["action"][:, 0], t + 0.5)
    np.testing.assert_array_equal(tr["feats"]["pos"][:, 0], 10.0 + t)
    np.testing.assert_array_equal(tr["next_obs"][:, 0], t + 1.0)
    seg = replay.sample_segments(buf, jax.random.PRNGKey(1), 8, 2, recent=1)
    u = np.asarray(seg["start"])[:, None] + np.arange(2)
    np.testing.assert_array_equal(seg["feats"]["cost"], u)
    np.testing.assert_array_equal(seg["obs"][..., 0], np.where(u == 0, 9.0, u))
