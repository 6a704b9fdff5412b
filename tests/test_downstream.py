"""Downstream goal reaching over frozen skills: the env's rules, the paper's ranks, learning beyond a
random meta-controller, and the `nav2d_downstream` experiment end to end at smoke scale."""
import csv
import json
import os
import shutil
from types import SimpleNamespace

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_mjx
from envs_mjx.geometry import in_room_hazard
from experiments import downstream as ds_experiment
from hasd_jax import downstream as ds
from hasd_jax import networks
from hasd_jax.config import ConfigError


class Oracle(nn.Module):
    """A hand-made skill: full speed in the direction of z (ignores the position)."""

    @nn.compact
    def __call__(self, x):
        self.param("unused", nn.initializers.zeros, (1,))
        z = x[..., 2:4]
        th = jnp.mod(jnp.arctan2(z[..., 1], z[..., 0]), 2 * jnp.pi)
        a = jnp.stack([th / jnp.pi - 1.0, jnp.full(th.shape, 0.999)], -1)
        return jnp.arctanh(jnp.clip(a, -0.9999, 0.9999)), jnp.zeros_like(a)


def skill_set(actor, runs=1, key=0):
    p = actor.init(jax.random.PRNGKey(key), jnp.zeros((1, 4)))
    return ds.SkillSet("test", "nav2d_random_start", actor, jax.tree.map(lambda x: jnp.stack([x] * runs), p), 2,
                       seeds=tuple(range(runs)))


def one_run(sk):
    return {"actor": jax.tree.map(lambda x: x[0], sk.params), "alpha": jnp.float32(0.2)}


CFG = ds.make_downstream_config("smoke")


def test_start_and_goal_lie_in_the_room_outside_hazards():
    genv = ds.make_goal_env(skill_set(Oracle()), CFG)
    gs = jax.jit(jax.vmap(genv.reset))(jax.random.split(jax.random.PRNGKey(0), 4000))
    start, goal = np.asarray(gs.env.info["pos"]), np.asarray(gs.goal)
    room = genv.room
    for p in (start, goal):
        assert not np.any(np.asarray(in_room_hazard(jnp.asarray(p), room)))
        assert np.all(np.linalg.norm(p, axis=-1) <= room.size + 1e-6)
        assert abs(np.mean(p[:, 0] > 0) - 0.5) < 0.05 and abs(np.mean(p[:, 1] > 0) - 0.5) < 0.05  # uniform-ish
        assert np.mean(np.linalg.norm(p, axis=-1) > 0.7) > 0.4  # not piled at the centre (uniform: ~51 %)
    assert np.all(np.linalg.norm(goal - start, axis=-1) > CFG.goal_radius)
    np.testing.assert_allclose(np.asarray(gs.obs), np.concatenate([start, goal], -1))  # no hazard information


def test_meta_action_runs_the_skill_policy_for_one_step():
    actor = networks.Actor((16, 16), 2)
    sk = skill_set(actor)
    genv = ds.make_goal_env(sk, CFG)
    env = envs_mjx.make("nav2d_random_start")
    params = one_run(sk)
    gs = genv.reset(jax.random.PRNGKey(3))
    for u in (jnp.array([0.3, -0.8]), jnp.array([-1.0, 1.0])):
        nxt, tr = genv.step(gs, u, params)
        mean, _ = actor.apply(params["actor"], jnp.concatenate([gs.env.obs, CFG.z_scale * u]))
        want, _ = env.move(gs.env.info["pos"], jnp.tanh(mean))
        np.testing.assert_allclose(np.asarray(tr["pos"]), np.asarray(want), atol=1e-6)
        assert int(nxt.t) == 1
    # different skills move differently
    a, _ = genv.step(gs, jnp.array([1.0, 1.0]), params)
    b, _ = genv.step(gs, jnp.array([-1.0, -1.0]), params)
    assert not np.allclose(np.asarray(a.env.info["pos"]), np.asarray(b.env.info["pos"]))


def test_reward_only_within_the_goal_radius():
    sk = skill_set(Oracle())
    genv = ds.make_goal_env(sk, CFG)
    n = 1024
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(1), 3)
    gs = jax.vmap(genv.reset)(jax.random.split(k1, n))
    # goals near the start so that both outcomes occur
    off = jax.random.normal(k2, (n, 2))
    off = off / jnp.linalg.norm(off, axis=-1, keepdims=True) * jax.random.uniform(k2, (n, 1), maxval=0.2)
    gs = gs.replace(goal=gs.env.info["pos"] + off)
    u = jax.random.uniform(k3, (n, 2), minval=-1, maxval=1)
    nxt, tr = jax.vmap(genv.step, in_axes=(0, 0, None))(gs, u, one_run(sk))
    d = np.linalg.norm(np.asarray(nxt.env.info["pos"] - gs.goal), axis=-1)
    r = np.asarray(tr["reward"])
    np.testing.assert_array_equal(r, (d <= CFG.goal_radius).astype(np.float32))
    assert 0.1 < r.mean() < 0.9
    np.testing.assert_array_equal(np.asarray(tr["terminal"]), r)  # reaching ends the episode
    assert set(np.unique(r)) <= {0.0, 1.0}


def test_cost_counts_hazard_steps_and_the_agent_stops_at_the_goal():
    sk = skill_set(Oracle(), runs=2)
    trainer = ds.make_meta_trainer(sk, CFG)
    params = trainer.sac_m.actor.init(jax.random.PRNGKey(0), jnp.zeros((1, 4)))
    ev = jax.device_get(jax.jit(lambda k: trainer.evaluate(params, one_run(sk), k, 300, ds.policy_index("random")))(
        jax.random.PRNGKey(5)))
    room = envs_mjx.make("nav2d_random_start").room
    hz = np.asarray(in_room_hazard(jnp.asarray(ev["xy"]), room))
    reached = ev["reached"] > 0
    assert reached.any() and (~reached).any() and (ev["cost"] > 0).any()
    for e in range(300):
        n = int(ev["steps"][e])
        assert ev["cost"][e] == hz[e, 1:n + 1].sum()
        if reached[e]:
            assert np.linalg.norm(ev["xy"][e, n] - ev["goal"][e]) <= CFG.goal_radius
            assert np.linalg.norm(ev["xy"][e, n - 1] - ev["goal"][e]) > CFG.goal_radius
            assert np.all(ev["xy"][e, n:] == ev["xy"][e, n])  # frozen after the goal
        else:
            assert n == CFG.episode_length


def test_ranks_reproduce_the_papers_table():
    scores = {"hasd": 98.5, "lsd": 99.5, "smerl_pbrl": 68.9, "smerl": 75.6, "diayn": 23.9}
    costs = {"hasd": 6.7, "lsd": 12.01, "smerl_pbrl": 3.86, "smerl": 9.49, "diayn": 23.9}
    got = ds_experiment.method_ranks(scores, costs)
    for m, text in {k: v["rank"] for k, v in ds_experiment.PAPER_TABLE.items()}.items():
        assert f"{got[m]['rank']} ({got[m]['rank_score']},{got[m]['rank_cost']})" == text
    assert ds_experiment.competition_rank([3.0, 5.0, 5.0, 1.0], higher_better=True) == [3, 1, 1, 4]
    assert ds_experiment.competition_rank([3.0, 5.0, 5.0, 1.0], higher_better=False) == [2, 3, 3, 1]


def test_bad_downstream_options_fail_clearly():
    with pytest.raises(ConfigError, match="goal_radius"):
        ds.make_downstream_config("smoke", goal_radius=0.0)
    with pytest.raises(ConfigError, match="unknown downstream option"):
        ds.make_downstream_config("smoke", goals=3)
    with pytest.raises(ConfigError, match="utd"):
        ds.make_downstream_config("smoke", **{"sac.utd": 3})
    with pytest.raises(ConfigError, match="unknown scale"):
        ds.make_downstream_config("huge")


def test_meta_controller_beats_a_random_one():
    """With skills that go where z points, a short run of SAC+TQC must steer towards the goal."""
    cfg = ds.make_downstream_config("smoke", steps=8000, num_envs=4, chunk=8000, buffer_size=8000, goal_radius=0.2,
                                    episode_length=60, **{"sac.utd": 4, "sac.n_quantiles": 10, "sac.drop_per_net": 1})
    sk = skill_set(Oracle(), runs=1)
    trainer, states, logs = ds.train_meta([sk], cfg)
    key = jax.random.PRNGKey(7)
    evaluator = trainer.evaluator(200)
    score, cost = ds.score_and_cost(evaluator(states, key))
    rscore, _ = ds.score_and_cost(evaluator(states, key, "random"))
    print("learned", score, "random", rscore, "train", logs[-1]["episode_success"])
    assert np.all(score > rscore + 25), (score, rscore)


class East(nn.Module):
    """A skill set that ignores z: full speed east, whatever the skill."""

    @nn.compact
    def __call__(self, x):
        self.param("unused", nn.initializers.zeros, (1,))
        a = jnp.broadcast_to(jnp.array([-0.9999, 0.9999]), x.shape[:-1] + (2,))  # theta = 0
        return jnp.arctanh(a), jnp.zeros_like(a)


def test_greedy_probe_separates_a_complete_skill_set_from_a_blind_one():
    """Known answers for the skill-set probes: skills that go wherever z points reach every goal within
    the time limit (the room is 2 wide, a full step 0.04); skills that all go east reach only goals
    east of the start."""
    scores, shares = {}, {}
    for name, actor in (("oracle", Oracle()), ("east", East())):
        sk = skill_set(actor)
        trainer = ds.make_meta_trainer(sk, CFG)
        params = trainer.sac_m.actor.init(jax.random.PRNGKey(0), jnp.zeros((1, 4)))
        batched = lambda t: jax.tree.map(lambda x: x[None], t)  # noqa: E731  one run
        # the evaluator reads only the meta actor and the skills of the (untrained) states
        states = SimpleNamespace(sac=SimpleNamespace(actor=batched(params)), sk=batched(one_run(sk)))
        ev = trainer.evaluator(200)(states, jax.random.PRNGKey(4), "greedy")
        scores[name] = ds.score_and_cost(ev)[0][0]
        shares[name] = ds.direction_shares(trainer.genv, one_run(sk), jax.random.PRNGKey(2))
        if name == "east":
            reached = ev["reached"][0] > 0
            start = ev["xy"][0, :, 0]
            assert np.all(ev["goal"][0][reached, 0] > start[reached, 0])  # only goals to the east
    assert scores["oracle"] == 100.0
    assert scores["east"] < 20.0
    # The square skill box splits into 8 equal-area 45-degree triangles, one per direction sector.
    np.testing.assert_allclose(np.asarray(shares["oracle"]), np.full(8, 1 / 8), atol=0.01)
    east = np.asarray(shares["east"])  # [0, 45) degrees, but for starts at the wall, whose moves slide along it
    assert east[4] > 0.95 and east.min() == 0.0 and np.isclose(east.sum(), 1.0)
    with pytest.raises(ValueError, match="policy must be one of"):
        ds.policy_index("oracle")


def test_skill_sets_stack_only_when_shapes_match():
    a, b = skill_set(networks.Actor((16, 16), 2), runs=2), skill_set(networks.Actor((16, 16), 2), runs=3, key=1)
    sk = ds.stack_skill_sets([a, b])
    assert jax.tree.leaves(sk["actor"])[0].shape[0] == 5 and sk["alpha"].shape == (5,)
    with pytest.raises(ConfigError, match="differ"):
        ds.stack_skill_sets([a, skill_set(networks.Actor((8, 8), 2))])


def test_experiment_smoke_end_to_end(tmp_path):
    """`nav2d_downstream` at smoke scale through `python -m experiments` (what `make experiment` runs), for
    LSD (skills trained, then the meta-controller); its run group then gives the same skills back."""
    from experiments.common import SMOKE_STEPS
    from experiments.registry import main

    res, runs = tmp_path / "results", tmp_path / "runs"
    args = ["nav2d_downstream", "--scale", "smoke", "--methods", "lsd", "--results", str(res), "--runs", str(runs)]
    assert main(args) == 0
    for f in ("metrics.csv", "summary.csv", "figure.png", "command.txt", "config.json"):
        assert os.path.isfile(res / f), f
    assert open(res / "command.txt").read().startswith("python -m experiments nav2d_downstream --scale smoke")
    (row,) = list(csv.DictReader(open(res / "metrics.csv")))
    assert 0 <= float(row["score"]) <= 100 and 0 <= float(row["cost"]) <= 100 and row["rank"] == "2"
    assert 0 <= float(row["greedy_score"]) <= 100 and 0 <= float(row["greedy_cost"])
    assert 0 <= float(row["min_direction_share"]) <= 1 / 8 and float(row["thinnest_direction_deg"]) in range(-180, 180, 45)
    (summ,) = list(csv.DictReader(open(res / "summary.csv")))
    assert float(summ["paper_score"]) == 99.5 and float(summ["paper_cost"]) == 12.01 and summ["rank"] == "2 (1,1)"
    assert 0 < float(summ["skills_coverage_norm"]) <= 1.2
    # --skills METHOD=GROUP restores the trained actors: they replay the group's own evaluation rollouts
    group = runs / "experiments" / "nav2d_downstream" / "smoke" / "nav2d_random_start" / "lsd" / "lsd"
    sk = ds.skills_from_group(str(group))
    assert (sk.name, sk.env, sk.runs, sk.steps) == ("lsd", "nav2d_random_start", 1, SMOKE_STEPS)
    roll = np.load(group / "s0" / "eval" / "rollouts.npz")
    xy, z = jnp.asarray(roll["agent_xy"][:20]), jnp.asarray(roll["z"][:20])
    a = ds.skill_action(sk.actor, {"actor": jax.tree.map(lambda x: x[0], sk.params)}, xy[:, 0], z, False)
    nxt = jax.vmap(envs_mjx.make("nav2d_random_start").move)(xy[:, 0], a)[0]
    np.testing.assert_allclose(np.asarray(nxt), np.asarray(xy[:, 1]), atol=1e-5)
    # every method's skills given: nothing is trained under the new --runs, and the tables still come out
    res2 = tmp_path / "results2"
    assert main(["nav2d_downstream", "--scale", "smoke", "--methods", "lsd", "--skills", f"lsd={group}",
                       "--meta-seed", "5", "--results", str(res2), "--runs", str(tmp_path / "runs2")]) == 0
    (row2,) = list(csv.DictReader(open(res2 / "metrics.csv")))
    assert os.path.isfile(res2 / "figure.png") and row2["meta_seed"] == "5"
    # a run cut short (here: its config asks for twice the steps its checkpoint reached) is refused,
    # unless --unfinished-skills, which records the step reached
    cut = tmp_path / "cut"
    shutil.copytree(group, cut)
    conf = json.loads((cut / "config.json").read_text())
    conf["config"]["steps"] = 2 * SMOKE_STEPS
    (cut / "config.json").write_text(json.dumps(conf))
    args3 = ["nav2d_downstream", "--scale", "smoke", "--methods", "lsd", "--skills", f"lsd={cut}",
             "--results", str(tmp_path / "results3"), "--runs", str(tmp_path / "runs3")]
    assert main(args3) == 2
    assert main(args3 + ["--unfinished-skills"]) == 0
    (row3,) = list(csv.DictReader(open(tmp_path / "results3" / "metrics.csv")))
    assert int(row3["skill_steps"]) == SMOKE_STEPS
    bad = ["nav2d_downstream", "--scale", "smoke", "--results", str(tmp_path / "bad"), "--runs", str(runs)]
    for wrong in (["--meta-seed", "-1"], ["--steps", "0"], ["--skills", "lsd"], ["--skills", f"lsd={tmp_path}/nothing"]):
        assert main(bad + wrong) == 2
    assert not (tmp_path / "bad").exists()  # bad input is refused before anything is written


def test_hazard_contrast_known_answer():
    """r = 0.1 |p| - 1[hazard]: the contrast is (safe mean - hazard mean) / safe spread over the ring,
    computed here by hand from the grid; a purely radial reward has a contrast near 0."""
    from experiments.random_start_reward import RING, grid_points, hazard_contrast
    from envs_mjx import teachers
    from envs_mjx.geometry import in_hazard

    def haz_of(pos):
        return in_hazard(pos, jnp.asarray(teachers.NAV2D_HAZARDS), teachers.NAV2D_HAZARD_RADIUS)

    reward = lambda x: 0.1 * jnp.linalg.norm(x[..., :2], axis=-1) - haz_of(x[..., :2])  # noqa: E731
    xy = grid_points()
    rad, haz = np.sqrt((xy**2).sum(-1)), np.asarray(haz_of(jnp.asarray(xy))) > 0
    ring = (rad > RING[0]) & (rad < RING[1])
    safe, hz = 0.1 * rad[ring & ~haz], 0.1 * rad[ring & haz] - 1.0
    c = hazard_contrast(reward, 0, jax.random.PRNGKey(0))
    assert c["rpsi_ring_safe"] == pytest.approx(safe.mean(), rel=1e-5)
    assert c["rpsi_ring_hazard"] == pytest.approx(hz.mean(), rel=1e-5)
    assert c["rpsi_hazard_contrast"] == pytest.approx((safe.mean() - hz.mean()) / safe.std(), rel=1e-4)
    assert c["rpsi_hazard_contrast"] > 10

    radial = lambda x: jnp.linalg.norm(x[..., :2], axis=-1)  # noqa: E731
    c = hazard_contrast(radial, 2, jax.random.PRNGKey(0))  # an observed start: zeros after the position
    assert abs(c["rpsi_hazard_contrast"]) < 0.3  # hazard and safe ring points share the radii


def test_random_start_reward_smoke(tmp_path):
    """The diagnosis end to end at smoke scale: one row per variant, diagnostics for HaSD only."""
    from experiments import random_start_reward as rsr

    summary = rsr.experiment("smoke", 1, str(tmp_path / "res"), str(tmp_path / "runs"),
                             variants=("lsd", "hasd_observed"))
    by = {s["variant"]: s for s in summary}
    assert set(by) == {"lsd", "hasd_observed"}
    assert "rpsi_accuracy" not in by["lsd"] and 0.0 <= by["hasd_observed"]["rpsi_accuracy"] <= 1.0
    assert np.isfinite(by["hasd_observed"]["rpsi_hazard_contrast"])
    assert by["hasd_observed"]["env"] == "nav2d_random_start_observed"
    rows = (tmp_path / "res" / "metrics.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[0].startswith("variant,")


def _walk_buffer(key, starts: np.ndarray, horizon: int = 40) -> "object":
    """A buffer of straight-line walks, one episode per start, each in its own random direction."""
    from hasd_jax import replay

    n = len(starts)
    ang = np.asarray(jax.random.uniform(key, (n,), maxval=2 * np.pi))
    step = 0.02 * np.stack([np.cos(ang), np.sin(ang)], -1)
    pos = starts[:, None] + step[:, None] * np.arange(1, horizon + 1)[None, :, None]
    prev = np.concatenate([starts[:, None], pos[:, :-1]], 1)
    feats = {"pos": pos, "prev_pos": prev, "start_pos": np.broadcast_to(starts[:, None], pos.shape),
             "cost": np.zeros(pos.shape[:2])}
    buf = replay.init_replay(n + 1, horizon, 2, 2, 2, {"pos": (2,), "prev_pos": (2,), "start_pos": (2,),
                                                       "cost": ()}, num_envs=1)
    buf = replay.with_episodes(buf, jnp.zeros((n, horizon + 1, 2)), jnp.zeros((n, horizon, 2)),
                               {k: jnp.asarray(v, jnp.float32) for k, v in feats.items()})
    return buf.replace(episodes=jnp.asarray(n + 1, jnp.int32))


def test_start_blind_ceiling_known_answers():
    """From a fixed start the p_0-blind stand-in is |p_t| up to the bin width, so it ranks almost every
    pair as the teacher; from random starts (walks of equal speed, so the step term ties) it cannot see
    the start term that decides the pairs, and its agreement falls well short of 1."""
    from experiments.random_start_reward import start_blind_ceiling

    n, key = 400, jax.random.PRNGKey(3)
    fixed = start_blind_ceiling(_walk_buffer(key, np.zeros((n, 2))), jax.random.PRNGKey(0), 10, n, pairs=512)
    assert fixed["blind_ceiling_agreement"] > 0.95 and fixed["blind_ceiling_corr"] > 0.95
    starts = np.asarray(jax.random.uniform(jax.random.PRNGKey(4), (n, 2), minval=-0.6, maxval=0.6))
    rand = start_blind_ceiling(_walk_buffer(key, starts), jax.random.PRNGKey(0), 10, n, pairs=512)
    assert 0.3 < rand["blind_ceiling_agreement"] < 0.8


def test_random_start_reward_set_needs_tag(tmp_path, capsys):
    """Overrides without a tag would replace the preset's groups and results: refused in one line."""
    from experiments import random_start_reward as rsr

    with pytest.raises(SystemExit) as e:
        rsr.main(["--set", "feedback.queries=256", "--results", str(tmp_path / "r")])
    assert e.value.code == 2 and "--set needs --tag" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        rsr.main(["--set", "feedback.queries=256", "--tag", "../x", "--results", str(tmp_path / "r")])


@pytest.mark.parametrize("sweep", [dict(alphas=(0.0, 0.2)), dict(budgets=(40, 80))])
def test_a_sweep_group_is_not_taken_as_one_skill_set(sweep):
    """A group with several alphas or budgets per seed would be averaged as if its runs were seeds."""
    from hasd_jax import train
    from hasd_jax.config import make_config

    trainer = train.make_trainer(make_config("nav2d_random_start", "hasd", "quick", seeds=2, **sweep))
    with pytest.raises(ConfigError, match="one skill set per seed"):
        ds.skills_from_states(trainer, None)
