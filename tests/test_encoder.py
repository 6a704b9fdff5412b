"""LSD phi: after training, ||dphi||^2 <= ||ds||^2 + eps on held-out transitions (dual form)."""
import jax
import jax.numpy as jnp
import numpy as np

from hasd_jax.config import SkillConfig
from hasd_jax.skills import encoder


def test_trained_phi_respects_lipschitz_constraint():
    cfg = SkillConfig(phi_hidden=(64, 64), phi_lr=1e-3, dual_lr=1e-2)
    m = encoder.make_phi(cfg, 2, None)
    s = encoder.init_phi(m, cfg, jax.random.PRNGKey(0))
    rng = np.random.default_rng(0)

    def batch(n):
        x = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        z = rng.normal(size=(n, 2)).astype(np.float32)
        d = 0.03 * z + rng.normal(size=(n, 2)).astype(np.float32) * 0.01  # moves follow the skill
        return jnp.asarray(x), jnp.asarray(x + d), jnp.asarray(z)

    step = jax.jit(lambda s, o, n, z: encoder.phi_update(m, cfg, s, o, n, z))
    rewards = []
    for _ in range(1500):
        s, met = step(s, *batch(256))
        rewards.append(float(met["skill_reward"]))
    o, n, z = batch(4000)
    dphi = m.net.apply(s.params, n) - m.net.apply(s.params, o)
    lhs = np.asarray(jnp.sum(dphi**2, -1))
    rhs = np.asarray(jnp.sum((n - o) ** 2, -1))
    viol = lhs - rhs
    assert np.mean(viol <= 2 * cfg.dual_eps + 1e-4) > 0.9  # held-out transitions satisfy the constraint
    assert np.mean(lhs) > 0.3 * np.mean(rhs)  # and phi is not collapsed to a constant
    assert np.mean(rewards[-100:]) > np.mean(rewards[:100])  # the skill reward grew


def test_mask_hides_dims_from_phi():
    cfg = SkillConfig(phi_hidden=(8,))
    m = encoder.make_phi(cfg, 4, np.array([True, True, False, False]))
    s = encoder.init_phi(m, cfg, jax.random.PRNGKey(0))
    a = jnp.array([[0.1, 0.2, 5.0, 6.0]])
    b = jnp.array([[0.1, 0.2, -5.0, 1.0]])
    np.testing.assert_allclose(encoder.skill_reward(m, s.params, a, b, jnp.ones((1, 2))), 0.0, atol=1e-6)
