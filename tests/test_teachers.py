"""Ground-truth teachers and the simulated labeller: known answers."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs_mjx import teachers
from hasd_jax.config import FeedbackConfig
from hasd_jax.preference import teacher_labels


def feats(pos, prev, start=(0.0, 0.0), cost=0.0, prev2=None):
    return {"pos": jnp.asarray(pos), "prev_pos": jnp.asarray(prev), "start_pos": jnp.asarray(start),
            "prev2_pos": jnp.asarray(prev if prev2 is None else prev2), "cost": jnp.asarray(cost),
            "wall": jnp.asarray(0.0)}


def test_nav2d_ground_truth():
    r = teachers.nav2d(feats([0.3, 0.4], [0.0, 0.4]))
    np.testing.assert_allclose(float(r), 0.5 + 0.3, atol=1e-5)
    r = teachers.nav2d(feats([0.5, 0.5], [0.5, 0.5], cost=1.0))
    np.testing.assert_allclose(float(r), np.sqrt(0.5) - 1.0, atol=1e-5)


def test_north_east():
    assert float(teachers.north_east(feats([0.3, 0.4], [0.0, 0.0]))) == pytest.approx(0.5, abs=1e-5)
    assert float(teachers.north_east(feats([-0.3, 0.4], [0.0, 0.0]))) == -1.0


def test_l_shape_right_angle_scores_one():
    right = teachers.l_shape(feats([1.0, 1.0], [1.0, 0.0], prev2=[0.0, 0.0]))
    straight = teachers.l_shape(feats([2.0, 0.0], [1.0, 0.0], prev2=[0.0, 0.0]))
    still = teachers.l_shape(feats([1.0, 0.0], [1.0, 0.0], prev2=[0.0, 0.0]))
    assert float(right) == pytest.approx(1.0, abs=1e-4)
    assert float(straight) == pytest.approx(1.0 - np.pi / 2, abs=1e-3)
    assert float(still) == pytest.approx(1.0 - np.pi / 2, abs=1e-6)


def test_labels_ties_go_to_first_segment():
    cfg = FeedbackConfig()
    label, valid = teacher_labels(jax.random.PRNGKey(0), jnp.array([1.0, 2.0, 3.0]), jnp.array([1.0, 1.0, 5.0]), cfg)
    np.testing.assert_array_equal(label, [0.0, 0.0, 1.0])
    assert bool(jnp.all(valid))


def test_labels_skip_and_equal():
    cfg = dataclasses.replace(FeedbackConfig(), skip_threshold=0.5, equal_threshold=0.2)
    r1 = jnp.array([0.1, 2.0, 2.0])
    r2 = jnp.array([0.4, 2.1, 3.0])
    label, valid = teacher_labels(jax.random.PRNGKey(0), r1, r2, cfg)
    np.testing.assert_array_equal(valid, [False, True, True])
    np.testing.assert_allclose(label[1:], [0.5, 1.0])


def test_mistake_rate():
    cfg = dataclasses.replace(FeedbackConfig(), mistake=0.2)
    n = 20_000
    label, _ = teacher_labels(jax.random.PRNGKey(1), jnp.zeros(n), jnp.ones(n), cfg)
    assert abs(float(1 - jnp.mean(label)) - 0.2) < 0.015


def test_rational_teacher_prefers_with_the_bradley_terry_probability():
    """teacher_beta: sigma2 is preferred with probability sigmoid(beta (R2 - R1)); near-ties are coin flips."""
    cfg = dataclasses.replace(FeedbackConfig(), teacher_beta=2.0)
    n = 20_000
    for gap in (0.0, 0.5, 3.0):
        label, valid = teacher_labels(jax.random.PRNGKey(2), jnp.zeros(n), jnp.full(n, gap), cfg)
        assert set(np.unique(np.asarray(label))) <= {0.0, 1.0} and bool(jnp.all(valid))
        assert float(jnp.mean(label)) == pytest.approx(1 / (1 + np.exp(-2.0 * gap)), abs=0.015)


def test_teacher_lookup():
    assert teachers.get_teacher("nav2d") is teachers.nav2d
    assert teachers.get_teacher("envs_mjx.teachers:north_east") is teachers.north_east
    with pytest.raises(ValueError, match="unknown teacher"):
        teachers.get_teacher("nope")
