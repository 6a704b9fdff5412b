"""Coverage bins, alignment normalisation, Pareto front and hypervolume (`hasd_jax.metrics`), skill
rollouts (`hasd_jax.rollouts`) and a group's stored evaluation (`hasd_jax.evaluate`)."""
import ast
import os

import numpy as np
import pytest

from envs_mjx.core import RoomSpec
from hasd_jax import evaluate, metrics, rollouts


def _imported(module) -> set[str]:
    """The modules a source file imports, at any depth of its code."""
    tree = ast.parse(open(module.__file__).read())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return names


def test_layers():
    """Metrics sit below everything of hasd_jax (any saved rollouts can be scored without a trainer);
    rollouts need a trainer but no files or plots."""
    assert not {m for m in _imported(metrics) if m.startswith("hasd_jax")}
    assert not _imported(rollouts) & {"hasd_jax.evaluate", "hasd_jax.plots", "hasd_jax.rundir"}


def test_coverage_known_answer():
    room = RoomSpec("circle", 1.0)
    xy = np.array([[[0.01, 0.01], [0.05, 0.05], [0.15, 0.01], [-0.01, 0.0]]])
    assert metrics.coverage_bins(xy, room) == 3  # (0,0), (1,0), (-1,0)
    assert room.bins_in_room() == 316


def test_metrics_from_rollouts():
    room = RoomSpec("circle", 1.0, alignment_bounds=(0.0, 10.0))
    r = {"xy": np.zeros((2, 3, 2)), "gt_reward": np.array([[1.0, 1.0], [2.0, 2.0]]), "cost": np.array([[0, 1], [0, 0]])}
    m = metrics.metrics_from_rollouts(r, room)
    assert m["coverage"] == 1 and m["alignment"] == 3.0 and m["alignment_norm"] == pytest.approx(0.3)
    assert m["hazard_rate"] == 0.25 and m["skills_in_hazard"] == 0.5


def test_pareto_front():
    pts = [(0.1, 0.9), (0.5, 0.5), (0.4, 0.4), (0.9, 0.1), (0.5, 0.5)]
    front = metrics.pareto_front(pts)
    np.testing.assert_allclose(front, [(0.1, 0.9), (0.5, 0.5), (0.9, 0.1)])


def test_hypervolume_hand_and_reference():
    assert metrics.hypervolume_2d([(1.0, 1.0)]) == pytest.approx(1.0)
    # two points: union of [0,0.5]x[0,1] and [0,1]x[0,0.5] = 0.75
    assert metrics.hypervolume_2d([(0.5, 1.0), (1.0, 0.5)]) == pytest.approx(0.75)
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 1, (40, 2))
    # Monte-Carlo check of the exact sweep
    s = rng.uniform(0, 1, (200_000, 2))
    dominated = np.any(np.all(s[:, None, :] <= pts[None], axis=-1), axis=1)
    assert metrics.hypervolume_2d(pts) == pytest.approx(dominated.mean(), abs=5e-3)
    moocore = pytest.importorskip("moocore")
    ref = moocore.hypervolume(-pts, ref=np.array([0.0, 0.0]))
    assert metrics.hypervolume_2d(pts) == pytest.approx(ref, rel=1e-9)


def test_corrupt_rollouts_file(tmp_path):
    p = tmp_path / "rollouts.npz"
    p.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="corrupt rollouts"):
        evaluate.load_rollouts(str(p))


def _tiny_lsd():
    """A Nav2D LSD trainer with 16-wide nets and its freshly initialised actor."""
    import jax

    from hasd_jax import tqc, train
    from hasd_jax.config import make_config

    cfg = make_config("nav2d", "lsd", "quick", **{"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16)})
    trainer = train.make_trainer(cfg)
    actor = tqc.init_sac(trainer.sac_m, cfg.sac, jax.random.PRNGKey(0), trainer.policy_obs_dim, trainer.act_dim).actor
    return cfg, trainer, actor


def test_sampled_action_rollouts_differ_from_mean_and_repeat():
    """Mean-action rollouts ignore the key's action noise; sampled ones follow it, reproducibly."""
    import jax

    cfg, trainer, actor = _tiny_lsd()
    z = jax.random.normal(jax.random.PRNGKey(1), (8, cfg.skill.z_dim))
    mean = rollouts.make_rollout(trainer)
    sampled = rollouts.make_rollout(trainer, sample_actions=True)
    k1, k2 = jax.random.PRNGKey(2), jax.random.PRNGKey(3)
    roll = lambda f, k: rollouts.rollout_skills(trainer, actor, k, 8, z=z, rollout=f)["agent_xy"]  # noqa: E731
    np.testing.assert_array_equal(roll(mean, k1), roll(mean, k2))  # nav2d resets deterministically
    np.testing.assert_array_equal(roll(sampled, k1), roll(sampled, k1))
    assert not np.allclose(roll(sampled, k1), roll(sampled, k2))
    assert not np.allclose(roll(sampled, k1), roll(mean, k1))


def test_cpu_rollout_chunks_equal_one_batch(monkeypatch):
    """CPU rollouts run in chunks of CPU_ROLLOUT_BATCH (jaxlib's batched CPU Cholesky deadlocks on a
    2-thread pool at large batches); a remainder chunk included, they match one vmapped batch."""
    import jax

    cfg, trainer, actor = _tiny_lsd()
    assert rollouts.rollout_batch(1000) == (rollouts.CPU_ROLLOUT_BATCH if jax.default_backend() == "cpu" else 1000)
    z = jax.random.normal(jax.random.PRNGKey(1), (11, cfg.skill.z_dim))
    roll = lambda: rollouts.rollout_skills(trainer, actor, jax.random.PRNGKey(2), 11, z=z, rollout=rollouts.make_rollout(trainer))  # noqa: E731
    monkeypatch.setattr(rollouts, "CPU_ROLLOUT_BATCH", 4)  # 4 + 4 + 3 on CPU
    chunked = roll()
    monkeypatch.setattr(rollouts, "CPU_ROLLOUT_BATCH", 11)
    whole = roll()
    for k in ("agent_xy", "gt_reward", "cost"):
        np.testing.assert_allclose(chunked[k], whole[k], rtol=1e-5, atol=1e-6)


def test_evaluating_other_alphas_keeps_the_earlier_ones(tmp_path):
    """A group evaluated at one alpha set and then at another keeps both tables in eval/metrics.json
    (nav2d_alpha then the generalisation grid read one file), unless the checkpoint changed."""
    import json

    import jax

    from hasd_jax import runner, train
    from hasd_jax.config import make_config

    cfg = make_config("nav2d", "ahasd", "quick", steps=800, num_envs=4, chunk=400, buffer_size=4_000, eval_skills=8,
                      **{"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16), "feedback.hidden": (16, 16),
                         "feedback.start": 200, "feedback.frequency": 200, "feedback.sessions": 2})
    group = runner.create_group(cfg, str(tmp_path), "alphas")
    trainer = train.make_trainer(cfg)
    states = jax.jit(trainer.init_runs)(train.run_inputs(cfg))
    path = os.path.join(group, group.load()[1][0]["name"], "eval", "metrics.json")
    read = lambda: json.load(open(path))  # noqa: E731
    first = evaluate.evaluate_group(group, trainer, states, alphas=(0.0, 1.0))
    assert set(read()["per_alpha"]) == {"0", "1"}
    evaluate.evaluate_group(group, trainer, states, alphas=(0.5, 1.0))
    stored = read()
    assert set(stored["per_alpha"]) == {"0", "0.5", "1"}
    assert stored["per_alpha"]["0"] == next(iter(first.values()))["per_alpha"]["0"]
    stored["steps"] += 1  # as if the group had trained on: the old table is stale
    with open(path, "w") as f:
        json.dump(stored, f)
    evaluate.evaluate_group(group, trainer, states, alphas=(0.5,))
    assert set(read()["per_alpha"]) == {"0.5"}
