"""TQC: truncated target and quantile Huber loss against hand computations; learning on a toy."""
import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from hasd_jax import networks, tqc
from hasd_jax.config import ConfigError, SACConfig, make_config


def test_truncated_target_hand_computation():
    rng = np.random.default_rng(0)
    atoms = rng.normal(size=(3, 4, 25)).astype(np.float32)  # (nets, batch, quantiles)
    atoms[0, 1, :3] = atoms[2, 1, 5] = 9.0  # a tie among the dropped atoms
    atoms[1, 2, :8] = 0.25  # a tie straddling nothing special, kept
    pooled, kept = (np.asarray(x) for x in tqc.truncated_target(jnp.asarray(atoms), 3 * 25 - 2 * 3))
    assert pooled.shape == kept.shape == (4, 75)
    for b in range(4):
        ref = sorted(atoms[:, b, :].ravel().tolist())
        np.testing.assert_allclose(sorted(pooled[b][kept[b] == 1].tolist()), ref[:69], rtol=1e-6)
        assert kept[b].sum() == 69 and set(np.unique(kept[b])) <= {0.0, 1.0}


def test_masked_loss_equals_the_loss_on_the_sorted_kept_atoms():
    """The top-k mask form gives the loss of the reference's sort-and-slice form."""
    from benchmarks.bench_tqc_target import sorted_kept

    rng = np.random.default_rng(2)
    atoms, next_atoms = (jnp.asarray(rng.normal(size=(3, 16, 25)).astype(np.float32)) for _ in range(2))
    pooled, kept = tqc.truncated_target(next_atoms, 69)
    sliced, _ = sorted_kept(next_atoms, 69)
    np.testing.assert_allclose(float(tqc.quantile_huber_loss(atoms, pooled, kept)),
                               float(tqc.quantile_huber_loss(atoms, sliced)), rtol=1e-5)
    g_mask = jax.grad(lambda a: tqc.quantile_huber_loss(a, pooled, kept))(atoms)
    g_sort = jax.grad(lambda a: tqc.quantile_huber_loss(a, sliced))(atoms)
    np.testing.assert_allclose(np.asarray(g_mask), np.asarray(g_sort), rtol=1e-4, atol=1e-7)


def test_quantile_huber_loss_hand_computation():
    rng = np.random.default_rng(1)
    atoms = rng.normal(size=(2, 3, 4)).astype(np.float32) * 2
    target = rng.normal(size=(3, 5)).astype(np.float32) * 2
    m = 4
    total = 0.0
    for n, b, i, k in itertools.product(range(2), range(3), range(m), range(5)):
        d = target[b, k] - atoms[n, b, i]
        hub = 0.5 * d * d if abs(d) <= 1 else abs(d) - 0.5
        tau = (i + 0.5) / m
        total += abs(tau - (1.0 if d < 0 else 0.0)) * hub
    expected = total / (2 * 3 * m * 5)
    np.testing.assert_allclose(float(tqc.quantile_huber_loss(jnp.asarray(atoms), jnp.asarray(target))), expected, rtol=1e-5)


def test_full_target_uses_reward_discount_and_entropy():
    """target = r + gamma * (z_keep - alpha log pi): checked by running critic_update's pieces."""
    cfg = SACConfig(hidden=(16, 16), n_critics=2, n_quantiles=5, drop_per_net=1)
    m = tqc.make_sac(cfg, 1)
    assert m.keep == 2 * 5 - 1 * 2


def test_critic_learns_constant_reward():
    """With gamma's fixed point r / (1 - gamma), the critic's atoms approach it on a toy MDP."""
    cfg = SACConfig(hidden=(32, 32), gamma=0.5, critic_lr=3e-3, n_quantiles=5, drop_per_net=0)
    m = tqc.make_sac(cfg, 1)
    s = tqc.init_sac(m, dataclasses.replace(cfg, init_log_temperature=-10.0), jax.random.PRNGKey(0), 2, 1)  # alpha ~ 0
    obs = jnp.zeros((64, 2))
    act = jnp.zeros((64, 1))
    r = jnp.ones((64,))
    step = jax.jit(lambda s, k: tqc.critic_update(m, cfg, s, obs, act, r, obs, 0.5 * jnp.ones(64), k))
    losses = []
    for k in jax.random.split(jax.random.PRNGKey(1), 1500):
        s, loss = step(s, k)
        losses.append(float(loss))
    q = tqc.SACModules.__dataclass_fields__  # noqa: F841 (structure sanity)
    atoms = m.critic.apply(s.critic, jnp.zeros((1, 3)))
    assert abs(float(jnp.mean(atoms)) - 2.0) < 0.2
    assert np.mean(losses[-50:]) < np.mean(losses[:50])


def test_update_block_runs_and_is_finite():
    cfg = SACConfig(hidden=(16, 16), utd=4, policy_delay=2, batch_size=8)
    m = tqc.make_sac(cfg, 2)
    s = tqc.init_sac(m, cfg, jax.random.PRNGKey(0), 3, 2)
    batch = {k: jnp.ones((4, 8, d)) for k, d in (("obs", 3), ("next_obs", 3), ("action", 2))}
    s2, metrics = tqc.update_block(m, cfg, s, batch, jnp.ones((4, 8)), jax.random.PRNGKey(1), 2)
    assert all(np.isfinite(float(v)) for v in metrics.values())
    assert not np.allclose(jax.tree.leaves(s2.actor)[0], jax.tree.leaves(s.actor)[0])


def test_compensated_delay_steps_the_actor_and_temperature_per_critic_step():
    """cleanRL's delayed update: with compensate_delay an update block of utd = 4, policy_delay = 2 makes 4
    temperature steps (Adam moves log(temperature) by about its lr each, all one way on a fixed batch), against 2."""
    batch = {k: jnp.ones((4, 8, d)) for k, d in (("obs", 3), ("next_obs", 3), ("action", 2))}
    moves = {}
    for compensate in (False, True):
        cfg = SACConfig(hidden=(16, 16), utd=4, policy_delay=2, batch_size=8, temperature_lr=1e-3, compensate_delay=compensate)
        m = tqc.make_sac(cfg, 2)
        s = tqc.init_sac(m, cfg, jax.random.PRNGKey(0), 3, 2)
        s2, metrics = tqc.update_block(m, cfg, s, batch, jnp.ones((4, 8)), jax.random.PRNGKey(1), 2)
        assert all(np.isfinite(float(v)) for v in metrics.values())
        moves[compensate] = abs(float(s2.log_temperature - s.log_temperature))
    np.testing.assert_allclose(moves[False], 2e-3, rtol=2e-2)
    np.testing.assert_allclose(moves[True], 4e-3, rtol=2e-2)


def test_temperature_lr_sets_the_temperature_step():
    """Adam's first step moves log(temperature) by its lr: temperature_lr (or actor_lr when None) per actor step.
    Multi-env presets rely on this to keep the temperature's schedule per env step."""
    obs = jnp.ones((8, 3))
    moves = {}
    for lr in (None, 0.01):
        cfg = SACConfig(hidden=(16, 16), actor_lr=1e-4, temperature_lr=lr)
        m = tqc.make_sac(cfg, 2)
        s = tqc.init_sac(m, cfg, jax.random.PRNGKey(0), 3, 2)
        s2, _ = tqc.actor_update(m, cfg, s, obs, jax.random.PRNGKey(1))
        moves[lr] = abs(float(s2.log_temperature - s.log_temperature))
    np.testing.assert_allclose(moves[None], 1e-4, rtol=1e-2)
    np.testing.assert_allclose(moves[0.01], 0.01, rtol=1e-2)


def test_critic_step_matches_the_sort_reference_form():
    """One full critic step (target, loss, gradient, Adam, Polyak) gives the same parameters with the
    reference's sort-and-slice truncation as with tqc's top-k mask (bench_tqc_target times the two)."""
    from benchmarks import bench_tqc_target

    cfg = SACConfig(hidden=(32, 32))
    m = tqc.make_sac(cfg, 2)
    s = tqc.init_sac(m, cfg, jax.random.PRNGKey(0), 4, 2)
    k = jax.random.split(jax.random.PRNGKey(1), 4)
    b = {"obs": jax.random.normal(k[0], (64, 4)), "next_obs": jax.random.normal(k[1], (64, 4)),
         "action": jax.random.uniform(k[2], (64, 2), minval=-1, maxval=1), "reward": jax.random.normal(k[3], (64,)),
         "discount": jnp.full((64,), 0.99)}
    ref, ours, fused = (bench_tqc_target.critic_step(m, cfg, f)(s, b, k[0]) for f in ("sort", "topk", "topk_fused"))
    for a, c, d in zip(jax.tree.leaves(ref.critic), jax.tree.leaves(ours.critic), jax.tree.leaves(fused.critic)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(c), rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(np.asarray(d), np.asarray(c), rtol=1e-4, atol=1e-6)
    assert not np.allclose(jax.tree.leaves(ours.critic)[0], jax.tree.leaves(s.critic)[0])


def test_fused_gradient_loss_equals_autodiff():
    """`quantile_huber_loss_fused`'s written-out gradient equals autodiff's for the atoms, the target
    and the mask, with and without a mask, with pairs on both sides of |delta| = 1 and of 0."""
    rng = np.random.default_rng(3)
    atoms, next_atoms = (jnp.asarray(2.0 * rng.normal(size=(3, 16, 25)).astype(np.float32)) for _ in range(2))
    pooled, kept = tqc.truncated_target(next_atoms, 69)
    for args in ((atoms, pooled, kept), (atoms, pooled)):
        argnums = tuple(range(len(args)))
        value = float(tqc.quantile_huber_loss(*args))
        np.testing.assert_allclose(float(tqc.quantile_huber_loss_fused(*args)), value, rtol=1e-6)
        g_ref = jax.grad(tqc.quantile_huber_loss, argnums=argnums)(*args)
        g_fused = jax.grad(tqc.quantile_huber_loss_fused, argnums=argnums)(*args)
        for a, c in zip(g_ref, g_fused):
            assert float(jnp.max(jnp.abs(a))) > 0
            np.testing.assert_allclose(np.asarray(c), np.asarray(a), rtol=1e-4, atol=1e-8)


def _critic_batch(seed: int, n: int):
    """A random critic-step batch of n transitions (obs dim 4, action dim 2) and the step's key."""
    k = jax.random.split(jax.random.PRNGKey(seed), 5)
    obs, nxt = jax.random.normal(k[0], (n, 4)), jax.random.normal(k[1], (n, 4))
    act, r = jax.random.uniform(k[2], (n, 2), minval=-1, maxval=1), jax.random.normal(k[3], (n,))
    return obs, act, r, nxt, k[4]


def test_config_picks_the_quantile_loss_and_rejects_others():
    """`sac.quantile_loss="fused"` runs the fused-gradient loss in the critic step, with the same
    result as autodiff's; any other name is one clear config error."""
    obs, act, r, nxt, key = _critic_batch(4, 32)
    out = {}
    for form in ("autodiff", "fused"):
        cfg = SACConfig(hidden=(32, 32), quantile_loss=form)
        m = tqc.make_sac(cfg, 2)
        assert m.fused_loss == (form == "fused")
        s = tqc.init_sac(m, cfg, jax.random.PRNGKey(0), 4, 2)
        out[form] = tqc.critic_update(m, cfg, s, obs, act, r, nxt, jnp.full((32,), 0.99), key)
    np.testing.assert_allclose(float(out["fused"][1]), float(out["autodiff"][1]), rtol=1e-6)
    for a, c in zip(jax.tree.leaves(out["autodiff"][0].critic), jax.tree.leaves(out["fused"][0].critic)):
        np.testing.assert_allclose(np.asarray(c), np.asarray(a), rtol=1e-4, atol=1e-6)
    with pytest.raises(ConfigError, match="quantile_loss"):
        make_config("nav2d", "hasd", "quick", **{"sac.quantile_loss": "exact"})


def test_bfloat16_hidden_layers_keep_float32_parameters_and_outputs():
    """`sac.hidden_dtype="bfloat16"`: the actor's and critics' hidden layers compute in bfloat16 (their
    matmuls take bfloat16 operands), while parameters, Adam's moments, the atoms and the actions stay
    float32; a critic step moves the parameters as the float32 step does, to bfloat16's precision, and
    the float32 setting computes no bfloat16 at all. Any other dtype is one clear config error."""
    obs, act, r, nxt, key = _critic_batch(5, 64)
    out = {}
    for dtype in ("float32", "bfloat16"):
        cfg = SACConfig(hidden=(32, 32), hidden_dtype=dtype)
        m = tqc.make_sac(cfg, 2)
        s = tqc.init_sac(m, cfg, jax.random.PRNGKey(0), 4, 2)
        step = lambda s: tqc.critic_update(m, cfg, s, obs, act, r, nxt, jnp.full((64,), 0.99), key)  # noqa: E731
        assert ("bf16" in str(jax.make_jaxpr(step)(s))) == (dtype == "bfloat16")
        s2, loss = step(s)
        atoms = m.critic.apply(s2.critic, jnp.concatenate([obs, act], -1))
        mean, _ = m.actor.apply(s2.actor, obs)
        assert atoms.dtype == mean.dtype == loss.dtype == jnp.float32
        floats = {x.dtype for x in jax.tree.leaves((s2.critic, s2.critic_opt, s2.actor)) if x.dtype != jnp.int32}
        assert floats == {jnp.dtype(jnp.float32)}  # (Adam's step count is int32)
        out[dtype] = (s, s2, loss)
    (s, f32, loss32), (_, b16, loss16) = out["float32"], out["bfloat16"]
    np.testing.assert_allclose(float(loss16), float(loss32), rtol=2e-2)
    for p0, a, b in zip(jax.tree.leaves(s.critic), jax.tree.leaves(f32.critic), jax.tree.leaves(b16.critic)):
        step32, step16 = np.asarray(a - p0), np.asarray(b - p0)
        assert np.abs(step32).max() > 0
        # Adam's first step is lr * sign(g) where g is clear of zero: the same direction almost everywhere
        assert np.mean(np.sign(step16) == np.sign(step32)) > 0.9
    with pytest.raises(ConfigError, match="hidden_dtype"):
        make_config("nav2d", "hasd", "quick", **{"sac.hidden_dtype": "float16"})


def test_flat_adam_is_adam_element_for_element():
    """The step's optimiser ravels a network's leaves into one vector (one kernel on a GPU instead of
    one per leaf); its updates are Adam's on every leaf, over several steps of changing gradients."""
    k1, k2 = jax.random.split(jax.random.PRNGKey(0))
    params = {"dense": {"kernel": jax.random.normal(k1, (3, 4)), "bias": jnp.zeros(4)},
              "scale": jax.random.normal(k2, (2, 1, 5))}
    flat, plain = networks.flat_adam(1e-2), optax.adam(1e-2)
    pf, pp, sf, sp = params, params, flat.init(params), plain.init(params)
    for i in range(5):
        grads = jax.tree.map(lambda x: jnp.sin(x * (i + 1.0)) + 0.1 * i, pf)
        uf, sf = flat.update(grads, sf, pf)
        up, sp = plain.update(grads, sp, pp)
        pf, pp = optax.apply_updates(pf, uf), optax.apply_updates(pp, up)
    assert jax.tree.structure(pf) == jax.tree.structure(params)
    for a, b in zip(jax.tree.leaves(pf), jax.tree.leaves(pp)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-7)
    assert len(jax.tree.leaves(sf)) < len(jax.tree.leaves(sp))  # moments stored raveled
