"""The feedback budget as a vmapped run axis (TrainConfig.budgets): each run asks its own queries per
session, draws and selects what a run of its own with that budget would, stores only its labels;
a group without the axis is the group it always was."""
import dataclasses
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hasd_jax import checkpoint, evaluate, loop, preference, replay, rundir, runner, train
from hasd_jax.config import ConfigError, FeedbackConfig, make_config

TINY = {"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16), "feedback.hidden": (16, 16), "sac.batch_size": 32,
        "sac.learning_starts": 600, "feedback.start": 1200, "feedback.frequency": 600, "feedback.sessions": 2,
        "feedback.queries": 8, "feedback.max_epochs": 3, "feedback.segment": 10, "eval_skills": 8}


def _cfg(**kw):
    return make_config("nav2d", "hasd", "quick", steps=2400, num_envs=4, chunk=1200, buffer_size=20_000, **{**TINY, **kw})


# ---------------------------------------------------------------------------------------------
# Config and run table
def test_run_table_is_alpha_budget_seed_and_names_carry_the_budget():
    cfg = _cfg(alphas=(0.0, 0.2), budgets=(6, 16), seeds=2)
    table = train.run_table(cfg)
    assert [(r["alpha"], r["budget"], r["seed"]) for r in table] == [
        (a, b, s) for a in (0.0, 0.2) for b in (6, 16) for s in (0, 1)]
    assert cfg.num_runs == 8
    assert [rundir.run_name(cfg, r) for r in table[:3]] == ["s0_a0_b6", "s1_a0_b6", "s0_a0_b16"]
    inputs = train.run_inputs(cfg)
    assert inputs.queries.tolist() == [3, 3, 8, 8] * 2  # max(1, budget // sessions)
    # runs of one seed share its key, whatever their budget: each is the run that seed gives alone
    np.testing.assert_array_equal(inputs.key[0], inputs.key[2])
    assert cfg.group_feedback.queries == 8 and cfg.group_feedback.budget == 16  # shapes of the largest run
    # a budget below the session count still asks one query per session
    assert train.run_inputs(_cfg(budgets=(1, 16))).queries.tolist() == [1, 8]


def test_a_group_without_budgets_keeps_its_table_and_names():
    cfg = _cfg(seeds=2)
    assert cfg.budgets == () and cfg.run_budgets == (16,) and cfg.group_feedback is cfg.feedback
    assert train.run_table(cfg) == [{"seed": 0, "alpha": 0.2}, {"seed": 1, "alpha": 0.2}]
    assert [rundir.run_name(cfg, r) for r in train.run_table(cfg)] == ["s0_a0.2", "s1_a0.2"]
    assert train.run_inputs(cfg).queries.tolist() == [8, 8]
    lsd = make_config("nav2d", "lsd", "quick")
    assert [rundir.run_name(lsd, r) for r in train.run_table(lsd)] == ["s0"]


@pytest.mark.parametrize("kw,message", [
    (dict(budgets=(0, 40)), "budgets must be positive integers, got 0"),
    (dict(budgets=(-40,)), "budgets must be positive integers, got -40"),
    (dict(budgets=(40.5,)), "budgets must be positive integers, got 40.5"),
    (dict(budgets=(40, 40)), "budgets must be distinct"),
    (dict(budgets=40), "budgets must be a tuple of integers"),
    (dict(method="lsd", budgets=(40,)), "budgets apply to methods with a reward model"),
    (dict(method="diayn", budgets=(40,)), "diayn has none"),
    (dict(budgets=(40,), **{"feedback.teacher": "human"}), "budgets need a simulated teacher"),
])
def test_bad_budgets_are_one_config_error(kw, message):
    kw = dict(kw)
    method = kw.pop("method", "hasd")
    with pytest.raises(ConfigError, match=message) as e:
        make_config("nav2d", method, "quick", **kw)
    assert "\n" not in str(e.value)


# ---------------------------------------------------------------------------------------------
# Selection: a run asking q of a group's Q per session picks what a config of queries = q picks
def _modules(**kw):
    cfg = dataclasses.replace(FeedbackConfig(), hidden=(32, 32), segment=5, queries=16, sessions=4, batch_size=32,
                              max_epochs=5, candidates=3, **kw)
    return preference.make_reward(cfg, lambda f: f["pos"][..., 0])


def _of_q(m, q):
    """The same modules built for `q` queries per session (a run of its own with that budget)."""
    return preference.make_reward(dataclasses.replace(m.cfg, queries=q), m.teacher)


@pytest.mark.parametrize("selection", ["uniform", "disagreement", "entropy"])
@pytest.mark.parametrize("first", [True, False])
def test_select_queries_with_a_run_count_equals_a_config_of_that_count(selection, first):
    m = _modules(selection=selection)
    q = 5
    params = preference.init_reward(m, m.cfg, jax.random.PRNGKey(0), 3).params
    n = preference.pool_size(m.cfg, m.cfg.queries)
    x = jax.random.normal(jax.random.PRNGKey(2), (n, 2, 5, 3))
    key, first = jax.random.PRNGKey(3), jnp.asarray(first)
    group = preference.select_queries(m, params, key, x, first, jnp.int32(q))
    alone = preference.select_queries(_of_q(m, q), params, key, x[:preference.pool_size(m.cfg, q)], first)
    assert group.shape == (m.cfg.queries,) and alone.shape == (q,)
    np.testing.assert_array_equal(np.asarray(group[:q]), np.asarray(alone))
    # with the group's own count nothing is masked: the selection of the config itself
    np.testing.assert_array_equal(np.asarray(preference.select_queries(m, params, key, x, first, jnp.int32(16))),
                                  np.asarray(preference.select_queries(m, params, key, x, first)))


def _buffer(episodes=12, horizon=30):
    buf = replay.init_replay(episodes, horizon, obs_dim=2, act_dim=1, z_dim=2, feat_shapes={"pos": (2,)}, num_envs=1)
    k1, k2 = jax.random.split(jax.random.PRNGKey(4))
    obs = jax.random.normal(k1, (episodes, horizon + 1, 2))
    buf = replay.with_episodes(buf, obs, jax.random.normal(k2, (episodes, horizon, 1)), {"pos": obs[:, 1:]})
    return buf.replace(episodes=jnp.asarray(episodes, jnp.int32))


@pytest.mark.parametrize("selection", ["uniform", "disagreement"])
def test_propose_queries_with_a_run_count_asks_what_a_run_of_its_own_asks(selection):
    """Same buffer, same key: the first q pairs (segments and teacher features) are the pairs a
    session of a config with queries = q proposes, on the first session and after it."""
    m = _modules(selection=selection)
    q = 5
    buf = _buffer()
    s = preference.init_reward(m, m.cfg, jax.random.PRNGKey(0), 3)
    for sessions in (0, 1):
        st = s.replace(sessions=jnp.int32(sessions))
        x, feats = preference.propose_queries(m, m.cfg, st, buf, jax.random.PRNGKey(5), jnp.int32(q))
        x_q, feats_q = preference.propose_queries(_of_q(m, q), m.cfg, st, buf, jax.random.PRNGKey(5))
        assert x.shape[0] == m.cfg.queries and x_q.shape[0] == q
        np.testing.assert_array_equal(np.asarray(x[:q]), np.asarray(x_q))
        np.testing.assert_array_equal(np.asarray(feats["pos"][:q]), np.asarray(feats_q["pos"]))


def test_feedback_session_at_the_group_count_is_the_session_without_one():
    """queries = cfg.queries (every run of a group without a budget axis) is the old session bit for bit."""
    m = _modules(selection="disagreement")
    buf = _buffer()
    s = preference.init_reward(m, m.cfg, jax.random.PRNGKey(0), 3).replace(sessions=jnp.int32(1))
    fn = jax.jit(lambda s, q: preference.feedback_session(m, m.cfg, s, buf, jax.random.PRNGKey(6), q))
    old = jax.jit(lambda s: preference.feedback_session(m, m.cfg, s, buf, jax.random.PRNGKey(6)))(s)
    for a, b in zip(jax.tree.leaves(old), jax.tree.leaves(fn(s, jnp.int32(m.cfg.queries)))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_add_labels_keeps_only_the_asked_pairs_and_skips_count():
    m = _modules()
    data = preference.init_reward(m, m.cfg, jax.random.PRNGKey(0), 3).data  # capacity 64
    seg = jnp.ones((16, 2, 5, 3))
    valid = jnp.arange(16) != 1  # the teacher skipped pair 1: it counts against the budget all the same
    d = preference.add_labels(data, seg, jnp.ones(16), valid, jnp.int32(5))
    assert int(d.count) == 5 and np.asarray(d.valid).nonzero()[0].tolist() == [0, 2, 3, 4]
    d = preference.add_labels(d, 2 * seg, jnp.zeros(16), jnp.ones(16, bool), jnp.int32(5))  # the next session
    assert int(d.count) == 10 and np.asarray(d.valid).nonzero()[0].tolist() == [0, 2, 3, 4, 5, 6, 7, 8, 9]
    assert float(d.seg[5].max()) == 2.0  # the first session's unasked rows 5.. were overwritten


# ---------------------------------------------------------------------------------------------
# A two-budget group, trained
def test_two_budget_group_gives_each_run_its_own_labels(tmp_path):
    """Budgets 6 and 16 over 2 sessions: the small run asks 3 per session and holds exactly 6 labels,
    the first session's being the very pairs and labels a separate run with 3 queries per session
    asks; what lies in its unused dataset rows (e.g. the big run's labels) never reaches its reward
    model; its run directory and evaluation carry its budget."""
    cfg = _cfg(budgets=(6, 16))
    group = runner.create_group(cfg, str(tmp_path), "budgets")
    trainer, states = runner.train_group(group, progress=False)
    runs = group.load()[1]
    assert [r["name"] for r in runs] == ["s0_a0.2_b6", "s0_a0.2_b16"]
    data = jax.device_get(states.reward.data)
    assert np.asarray(states.run_queries).tolist() == [3, 8]
    assert data.count.tolist() == [6, 16] and data.valid.sum(-1).tolist() == [6, 16]
    assert not data.valid[0, 6:].any()  # nothing past its own budget
    for r, budget in zip(runs, (6, 16)):
        lines = group.run(r["name"]).read_metrics()
        assert lines[-1]["reward_labels"] == budget and lines[-1]["reward_sessions"] == 2
        with open(os.path.join(group, r["name"], "config.json")) as f:
            assert json.load(f)["budget"] == budget
    res = evaluate.evaluate_group(group, trainer, states)
    assert [res[r["name"]]["budget"] for r in runs] == [6, 16]

    # A separate run with 3 queries per session (two runs, so the vmapped shapes match) asks the same
    # first session: identical segments, labels and validity in rows 0..2.
    _, alone, _ = loop.train(_cfg(seeds=2, **{"feedback.queries": 3}))
    first = jax.device_get(alone.reward.data)
    assert np.abs(data.seg[0, :3]).sum() > 0 and not np.array_equal(data.seg[0, :3], data.seg[1, :3])
    np.testing.assert_array_equal(data.seg[0, :3], first.seg[0, :3])
    np.testing.assert_array_equal(data.label[0, :3], first.label[0, :3])
    assert first.count[0] == 6

    # Retraining the small run's model on its dataset with the big run's labels in its unused rows
    # gives the same parameters bit for bit: they are masked out.
    small = jax.tree.map(lambda x: x[0], states.reward)
    big = jax.tree.map(lambda x: x[1], states.reward.data)
    mixed = small.data.replace(seg=small.data.seg.at[6:].set(big.seg[6:]),
                               label=small.data.label.at[6:].set(big.label[6:]))
    fit = jax.jit(lambda d: preference.train_reward(trainer.rew_m, trainer.rew_m.cfg, small.params, small.opt, d, jax.random.PRNGKey(7)))
    for a, b in zip(jax.tree.leaves(fit(small.data)), jax.tree.leaves(fit(mixed))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_one_budget_at_the_presets_budget_is_the_group_without_the_axis():
    """budgets = (queries x sessions,) builds the same modules and the same run: bit for bit."""
    _, plain, logs = loop.train(_cfg())
    cfg = _cfg(budgets=(16,))
    assert cfg.group_feedback == _cfg().feedback
    _, axis, logs_axis = loop.train(cfg)
    assert logs == logs_axis
    for a, b in zip(jax.tree.leaves(plain), jax.tree.leaves(axis)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_a_checkpoint_from_before_the_budget_axis_restores(tmp_path):
    """Checkpoints written before RunState.run_queries existed lack that last leaf: it comes back
    from the run table, and every other leaf as saved."""
    cfg = make_config("nav2d", "lsd", "quick", steps=800, num_envs=4, chunk=400, buffer_size=20_000,
                      **{"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16), "sac.learning_starts": 400})
    group = runner.create_group(cfg, str(tmp_path), "old")
    _, states, _ = loop.train(cfg)
    checkpoint.save(group.checkpoints, cfg.steps, states.replace(run_queries=None))  # the old state's leaves
    _, _, _, step, restored = runner.restore_group(group)
    assert step == cfg.steps and np.asarray(restored.run_queries).tolist() == [cfg.feedback.queries]
    for a, b in zip(jax.tree.leaves(states), jax.tree.leaves(restored)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
