"""benchmarks.bench_brax_sac on CPU: brax's SAC trains on Nav2D beside our rows in one process, and the
pieces it needs to run brax (the device_put_replicated replacement, the auto-reset wrapper) are exact.
Speeds are GPU numbers and live in results/bench/, never in a test."""
import json
import math

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import bench_brax_sac as bbs


def test_replicated_matches_the_removed_jax_layout():
    """One copy per device along a new leading axis, each shard (1, ...): what brax's `_unpmap` reads."""
    tree = {"a": jnp.arange(6.0).reshape(2, 3), "b": jnp.uint32(7)}
    devices = jax.local_devices()
    out = bbs._device_put_replicated(tree, devices)
    assert out["a"].shape == (len(devices), 2, 3) and out["b"].shape == (len(devices),)
    assert out["b"].dtype == jnp.uint32
    np.testing.assert_array_equal(out["a"].addressable_shards[0].data.squeeze(0), tree["a"])
    assert [s.device for s in out["a"].addressable_shards] == devices


def test_shim_only_fills_the_gap():
    had = "device_put_replicated" in vars(jax)
    with bbs.device_put_replicated_shim():
        assert callable(jax.device_put_replicated)
    assert ("device_put_replicated" in vars(jax)) == had


def test_auto_reset_restarts_the_env_state():
    """Through brax's training wrappers, the step after an episode's end moves from the start again:
    the position restarts with the observation (brax's AutoResetWrapper alone resets only obs)."""
    from brax.envs.wrappers.training import wrap

    env = wrap(bbs.brax_env(), episode_length=bbs.EPISODE)
    action = jnp.array([[-0.5, 1.0]])  # full speed, heading pi / 2 (straight up)

    def run(state, _):
        state = env.step(state, action)
        return state, (state.obs[0], state.info["pos"][0], state.done[0])

    state = env.reset(jax.random.PRNGKey(0)[None])
    _, (obs, pos, done) = jax.jit(lambda s: jax.lax.scan(run, s, None, length=bbs.EPISODE + 1))(state)
    assert float(done[bbs.EPISODE - 1]) == 1.0 and float(done[bbs.EPISODE]) == 0.0
    np.testing.assert_allclose(obs[bbs.EPISODE - 1], 0.0, atol=1e-7)  # the reset observation
    np.testing.assert_allclose(obs[bbs.EPISODE], obs[0], atol=1e-6)  # one step from the start again
    np.testing.assert_allclose(pos[bbs.EPISODE], pos[0], atol=1e-6)
    assert float(obs[bbs.EPISODE - 2][1]) > 0.5  # the episode before did move up


def test_bench_brax_sac_writes_every_row(tmp_path):
    """Tiny nets and batch (flags only a smoke run uses); one 75-step episode per timed span, and a
    learning start of one episode so our fill and timed chunks are one compiled program."""
    out = tmp_path / "brax_sac.json"
    rc = bbs.main(["--steps", "75", "--envs", "1,16", "--batch", "32", "--hidden", "32,32", "--brax-epochs", "1",
                   "--min-replay", "75", "--eval-envs", "2", "--out", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["device_kind"] == jax.devices()[0].device_kind and d["backend"] == "cpu"
    assert d["settings"]["utd"] == 4 and d["settings"]["envs"] == [1, 16] and d["settings"]["steps"] == 75
    rows = {(r["kind"], r["num_envs"]): r for r in d["rows"]}
    assert set(rows) == {(k, e) for k in ("brax_sac", "our_full", "our_bare") for e in (1, 16)}
    for (kind, e), r in rows.items():
        assert r["utd"] == 4 and r["batch_size"] == 32 and r["hidden"] == [32, 32], (kind, e)
        for k in ("env_steps_per_s", "grad_updates_per_s"):
            assert math.isfinite(r[k]) and r[k] > 0, (kind, e, k)
        # every row makes UTD updates per scan step of `num_envs` env steps
        assert math.isclose(r["grad_updates_per_s"], r["env_steps_per_s"] / e * 4, rel_tol=1e-9), (kind, e)
    for e in (1, 16):
        b = rows["brax_sac", e]
        # brax trained: its policy moved off its initial parameters, over every env step asked of it
        assert b["policy_max_abs_change"] > 0
        assert b["env_steps_trained"] == -(-75 // e) * e + 2 * 75 * e  # prefill, compile epoch, timed epoch
        assert b["final_metrics"]["training/buffer_current_size"] > 0
        for k in ("training/critic_loss", "training/actor_loss", "training/alpha"):
            assert math.isfinite(b["final_metrics"][k]), k
        assert len(b["epoch_sps"]) == 2 and b["timed_scan_steps"] == 75
    ratios = {q["num_envs"]: q for q in d["ratios"]}
    for e in (1, 16):
        assert math.isclose(ratios[e]["full_over_brax"],
                            rows["our_full", e]["env_steps_per_s"] / rows["brax_sac", e]["env_steps_per_s"])
        assert math.isclose(ratios[e]["bare_over_brax"],
                            rows["our_bare", e]["env_steps_per_s"] / rows["brax_sac", e]["env_steps_per_s"])
