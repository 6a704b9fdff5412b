"""Nav2D dynamics: action mapping, wall projection, hazards, determinism, variants."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_mjx
from envs_mjx.geometry import in_hazard
from envs_mjx.nav2d import Nav2D


def test_action_mapping_known_answer():
    env = Nav2D()
    s = env.reset(jax.random.PRNGKey(0))
    # theta = pi (a0 + 1): a0 = -1 -> east; a1 = 1 -> full step 10/255
    s1 = env.step(s, jnp.array([-1.0, 1.0]))
    np.testing.assert_allclose(s1.obs, [10 / 255, 0.0], atol=1e-6)
    # a0 = -0.5 -> theta = pi/2 (north); a1 = 0 -> half step
    s2 = env.step(s, jnp.array([-0.5, 0.0]))
    np.testing.assert_allclose(s2.obs, [0.0, 5 / 255], atol=1e-6)
    # a1 = -1 -> no move
    np.testing.assert_allclose(env.step(s, jnp.array([0.3, -1.0])).obs, [0.0, 0.0], atol=1e-7)


def test_wall_projection_stops_on_circle():
    env = Nav2D()
    pos = jnp.array([0.99, 0.0])
    new, wall = env.move(pos, jnp.array([-1.0, 1.0]))
    assert float(wall) == 1.0
    np.testing.assert_allclose(float(jnp.linalg.norm(new)), 1.0, atol=1e-6)
    np.testing.assert_allclose(new, [1.0, 0.0], atol=1e-6)
    inside, wall2 = env.move(jnp.array([0.5, 0.0]), jnp.array([-1.0, 1.0]))
    assert float(wall2) == 0.0 and float(jnp.linalg.norm(inside)) < 1.0


def test_never_leaves_room_under_random_actions():
    env = Nav2D()
    s = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    for k in jax.random.split(jax.random.PRNGKey(1), 300):
        s = step(s, jax.random.uniform(k, (2,), minval=-1, maxval=1) * jnp.array([1.0, 0.0]) + jnp.array([0.0, 1.0]))
        assert float(jnp.linalg.norm(s.obs)) <= 1.0 + 1e-6


def test_hazard_indicator():
    c = jnp.asarray([[0.5, 0.5], [-0.5, 0.5]])
    assert float(in_hazard(jnp.array([0.5, 0.5]), c, 0.2)) == 1.0
    assert float(in_hazard(jnp.array([0.5, 0.69]), c, 0.2)) == 1.0
    assert float(in_hazard(jnp.array([0.5, 0.71]), c, 0.2)) == 0.0
    assert float(in_hazard(jnp.array([0.0, 0.0]), c, 0.2)) == 0.0
    env = Nav2D()
    s = env.reset(jax.random.PRNGKey(0))
    s = s.replace(info={**s.info, "pos": jnp.array([0.5, 0.305])})
    s = env.step(s, jnp.array([-0.5, -0.5]))  # a quarter step north, into the hazard
    assert float(s.info["cost"]) == 1.0
    p = np.asarray(s.info["pos"])
    expected = np.linalg.norm(p) + 0.25 * 10 / 255 - 1.0
    assert float(s.reward) == pytest.approx(expected, abs=1e-5)


def test_deterministic():
    env = Nav2D()
    acts = jax.random.uniform(jax.random.PRNGKey(3), (75, 2), minval=-1, maxval=1)

    def roll():
        s = env.reset(jax.random.PRNGKey(0))
        out = []
        for a in acts:
            s = env.step(s, a)
            out.append(np.asarray(s.obs))
        return np.stack(out)

    np.testing.assert_array_equal(roll(), roll())


def test_random_start_outside_hazards_and_varied():
    env = envs_mjx.make("nav2d_random_start")
    starts = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 500)).obs
    assert float(jnp.max(jnp.linalg.norm(starts, axis=-1))) <= 1.0
    assert float(jnp.max(in_hazard(starts, env.hazard_centres, env.hazard_radius))) == 0.0
    assert float(jnp.std(starts[:, 0])) > 0.3


def test_observed_start_is_in_the_obs_and_hidden_from_phi():
    env = envs_mjx.make("nav2d_random_start_observed")
    s = env.reset(jax.random.PRNGKey(3))
    start = s.info["start_pos"]
    assert env.observation_size == 4 and s.obs.shape == (4,)
    np.testing.assert_array_equal(s.obs, jnp.concatenate([start, start]))
    s = env.step(s, jnp.array([0.0, 1.0]))  # theta = pi: due west, a full step
    np.testing.assert_allclose(s.obs[:2], start + jnp.array([-10 / 255, 0.0]), atol=1e-6)
    np.testing.assert_array_equal(s.obs[2:], start)
    assert env.phi_mask.tolist() == [True, True, False, False]


def test_stack3_observation():
    env = envs_mjx.make("nav2d_stack3")
    s = env.reset(jax.random.PRNGKey(0))
    assert s.obs.shape == (6,)
    s = env.step(s, jnp.array([-1.0, 1.0]))
    s = env.step(s, jnp.array([-0.5, 1.0]))
    p = 10 / 255
    np.testing.assert_allclose(s.obs, [0, 0, p, 0, p, p], atol=1e-6)


def test_registry_unknown_name():
    with pytest.raises(ValueError, match="unknown env"):
        envs_mjx.make("nav3d")


def test_random_starts_differ_per_reset_key_and_brax_wrappers_run():
    """The trainer opens every episode with a fresh reset key (`Trainer._draw_episode`), so random
    starts re-randomise per episode; brax's own time-limit wrapper runs on the env unchanged."""
    from brax.envs.wrappers.training import EpisodeWrapper

    env = envs_mjx.make("nav2d_random_start")
    starts = [np.asarray(env.reset(k).obs) for k in jax.random.split(jax.random.PRNGKey(0), 4)]
    assert len({tuple(np.round(x, 5)) for x in starts}) == 4
    wrapped = EpisodeWrapper(env, episode_length=2, action_repeat=1)
    s = wrapped.reset(jax.random.PRNGKey(0))
    for _ in range(2):
        s = wrapped.step(s, jnp.array([0.0, -1.0]))  # no movement
    assert float(s.done) == 1.0 and float(s.info["truncation"]) == 1.0
