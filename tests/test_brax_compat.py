"""Our envs are brax Envs: brax's own PPO trains on nav2d for a few iterations."""
import numpy as np


def _shim_device_put_replicated(monkeypatch):
    """brax 0.14.2's PPO still calls jax.device_put_replicated, which JAX 0.10 removed; give it the
    documented drop-in (stack one copy per device, then device_put). Our envs need no shim."""
    import jax
    import jax.numpy as jnp

    def replicated(x, devices):
        return jax.device_put(jax.tree.map(lambda a: jnp.stack([a] * len(devices)), x))

    monkeypatch.setattr(jax, "device_put_replicated", replicated, raising=False)


def test_brax_ppo_runs_on_nav2d(monkeypatch):
    from brax.training.agents.ppo import train as ppo

    _shim_device_put_replicated(monkeypatch)

    import envs_mjx

    env = envs_mjx.make("nav2d")
    progress = []
    make_policy, params, metrics = ppo.train(
        environment=env, num_timesteps=2_000, episode_length=75, num_envs=8, batch_size=8, num_minibatches=2,
        unroll_length=5, num_updates_per_batch=1, num_evals=2, learning_rate=3e-4, seed=0,
        progress_fn=lambda step, m: progress.append((step, m)),
        network_factory=lambda *a, **k: __import__("brax.training.agents.ppo.networks", fromlist=["x"]).make_ppo_networks(
            *a, **k, policy_hidden_layer_sizes=(16,), value_hidden_layer_sizes=(16,)),
    )
    assert progress and np.isfinite(float(progress[-1][1]["eval/episode_reward"]))
