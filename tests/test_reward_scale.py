"""Each `scale.mode` on a known answer (hasd_jax/reward_scale.py), and a short group per mode."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hasd_jax import loop, replay, reward_scale
from hasd_jax.config import ConfigError, make_config
from hasd_jax.skills import encoder

TINY = {"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16), "feedback.hidden": (16, 16), "sac.batch_size": 32,
        "sac.learning_starts": 600, "feedback.start": 1200, "feedback.frequency": 600, "feedback.sessions": 2,
        "feedback.queries": 8, "feedback.max_epochs": 3, "feedback.segment": 10, "eval_skills": 8}


def _cfg(**kw):
    return make_config("nav2d", "hasd", "quick", steps=2400, num_envs=4, chunk=1200, buffer_size=20_000,
                       **{**TINY, **kw})


def _state(psi, dsd_batches=(), momentum=0.9):
    s = reward_scale.observe_psi(reward_scale.init_state(), jnp.asarray(psi, jnp.float32)[None],
                                 jnp.ones((1,), bool))
    for b in dsd_batches:
        s = reward_scale.observe_dsd(s, jnp.asarray(b, jnp.float32), momentum)
    return s


def test_raw_and_metra_are_the_literal_equation():
    r_psi, r_dsd = jnp.asarray([1.0, -0.5]), jnp.asarray([0.04, -0.02])
    for mode in ("raw", "metra"):
        got = reward_scale.combine(mode, None, r_psi, r_dsd, jnp.float32(0.2), jnp.float32(2.0), 0.7, 0.99)
        np.testing.assert_allclose(got, 0.2 * r_psi + 2.0 * r_dsd, rtol=1e-6)


def test_threshold_costs_nothing_above_tau_and_penalises_below():
    """r~ = (r - min) / (max - min) over the buffer: 0, 0.5, 0.8, 1 for r = -1, 0, 0.6, 1; with tau 0.7
    only r~ < 0.7 is penalised, by alpha (r~ - tau)."""
    s = _state([-1.0, 0.0, 0.6, 1.0])
    r_psi = jnp.asarray([-1.0, 0.0, 0.6, 1.0])
    r_dsd = jnp.asarray([0.03, 0.03, 0.03, 0.03])
    got = np.asarray(reward_scale.combine("threshold", s, r_psi, r_dsd, jnp.float32(0.5), jnp.float32(1.0), 0.7, 0.99))
    np.testing.assert_allclose(got, [0.03 + 0.5 * (0.0 - 0.7), 0.03 + 0.5 * (0.5 - 0.7), 0.03, 0.03], atol=1e-6)
    # alpha = 0 is LSD's reward, exactly
    zero = reward_scale.combine("threshold", s, r_psi, r_dsd, jnp.float32(0.0), jnp.float32(1.0), 0.7, 0.99)
    np.testing.assert_array_equal(np.asarray(zero), np.asarray(r_dsd))


def test_normalised_terms_have_unit_std_on_a_fixed_batch():
    """With r_psi's std taken over the buffer and r_DSD's running estimate fed the same batch over and
    over, both terms of the reward have standard deviation 1 (up to the bias correction's rounding)."""
    key = jax.random.PRNGKey(0)
    r_psi = 3.0 * jax.random.normal(key, (4096,)) + 1.0
    r_dsd = 0.04 * jax.random.normal(jax.random.fold_in(key, 1), (4096,)) + 0.01
    s = _state(r_psi, [r_dsd] * 50)
    psi_term = reward_scale.combine("normalised", s, r_psi, jnp.zeros_like(r_dsd), jnp.float32(1.0), jnp.float32(1.0),
                                    0.7, 0.9)
    dsd_term = reward_scale.combine("normalised", s, jnp.zeros_like(r_psi), r_dsd, jnp.float32(1.0), jnp.float32(1.0),
                                    0.7, 0.9)
    assert float(jnp.std(psi_term)) == pytest.approx(1.0, rel=1e-4)
    assert float(jnp.std(dsd_term)) == pytest.approx(1.0, rel=1e-4)
    # the running estimate follows a changed batch: its bias-corrected std after one batch is that batch's
    one = _state(r_psi, [2.0 * r_dsd], momentum=0.99)
    assert float(reward_scale.dsd_std(one, 0.99)) == pytest.approx(float(jnp.std(2.0 * r_dsd)), rel=1e-3)


def test_gate_scales_only_the_gains():
    """g = 1 - alpha (1 - clip(r~, 0, 1)): a transition r_psi rates lowest keeps 1 - alpha of a positive
    r_DSD and all of a negative one; alpha = 0 is LSD's reward."""
    s = _state([0.0, 1.0])
    r_psi = jnp.asarray([0.0, 0.0, 1.0, 0.5])
    r_dsd = jnp.asarray([0.04, -0.04, 0.04, 0.04])
    got = np.asarray(reward_scale.combine("gate", s, r_psi, r_dsd, jnp.float32(1.0), jnp.float32(1.0), 0.7, 0.99))
    np.testing.assert_allclose(got, [0.0, -0.04, 0.04, 0.02], atol=1e-7)
    half = np.asarray(reward_scale.combine("gate", s, r_psi, r_dsd, jnp.float32(0.5), jnp.float32(1.0), 0.7, 0.99))
    np.testing.assert_allclose(half, [0.02, -0.04, 0.04, 0.03], atol=1e-7)
    zero = reward_scale.combine("gate", s, r_psi, r_dsd, jnp.float32(0.0), jnp.float32(1.0), 0.7, 0.99)
    np.testing.assert_array_equal(np.asarray(zero), np.asarray(r_dsd))


def test_observe_psi_reads_completed_episodes_only():
    pref = jnp.asarray([[1.0, 2.0], [100.0, -100.0], [3.0, 5.0]])
    s = reward_scale.observe_psi(reward_scale.init_state(), pref, jnp.asarray([True, False, True]))
    assert (float(s.psi_min), float(s.psi_max)) == (1.0, 5.0)
    assert float(s.psi_std) == pytest.approx(float(np.std([1.0, 2.0, 3.0, 5.0])), rel=1e-6)


def test_metra_keeps_phi_steps_within_one_and_unit_skills():
    """Under METRA's distance phi is pushed to mean_d(dphi_d^2) <= 1 per step whatever the step length:
    trained on Nav2D-sized steps it grows far past the Euclidean bound and stays within 1."""
    from hasd_jax.config import SkillConfig

    cfg = SkillConfig(phi_hidden=(32, 32), phi_lr=1e-3)
    key = jax.random.PRNGKey(0)
    obs = jax.random.uniform(key, (512, 2), minval=-1, maxval=1)
    step = 0.04 * jax.random.normal(jax.random.fold_in(key, 1), (512, 2))
    z = reward_scale.sample_z("metra", jax.random.fold_in(key, 2), (512, 2))
    np.testing.assert_allclose(np.linalg.norm(np.asarray(z), axis=-1), 1.0, rtol=1e-5)
    out = {}
    for one in (False, True):
        m = encoder.make_phi(cfg, 2, None, distance_one=one)
        s = encoder.init_phi(m, cfg, key)
        update = jax.jit(lambda s: encoder.phi_update(m, cfg, s, obs, obs + step, z)[0])
        for _ in range(400):
            s = update(s)
        dphi = m.net.apply(s.params, obs + step) - m.net.apply(s.params, obs)
        out[one] = np.mean(np.asarray(dphi) ** 2, -1)
    assert np.quantile(out[True], 0.95) <= 1.05  # within the constraint (the dual's slack aside)
    assert np.mean(out[True]) > 100 * np.mean(out[False])  # r_DSD is O(1) per step, not O(|s' - s|)


@pytest.mark.parametrize("mode", reward_scale.MODES)
def test_every_mode_trains_a_group_and_keeps_its_statistics(mode):
    trainer, states, logs = loop.train(_cfg(**{"scale.mode": mode}))
    assert trainer.scale_mode == mode
    assert np.isfinite(logs[-1]["policy_reward"]).all()
    assert int(states.scale.psi_std[0] > 0) == 1
    # a relabelled state's r_psi statistics are those of its stored r_psi over completed episodes
    states = jax.jit(jax.vmap(trainer.relabelled))(states)
    s = jax.device_get(states.scale)
    mask = np.asarray(replay.complete_mask(jax.tree.map(lambda x: x[0], states.buf)))
    pref = np.asarray(states.pref[0])[mask]
    assert float(s.psi_min[0]) == pytest.approx(pref.min(), abs=1e-6)
    assert float(s.psi_max[0]) == pytest.approx(pref.max(), abs=1e-6)
    assert (int(s.dsd_updates[0]) > 0) == (mode == "normalised")
    if mode == "metra":
        z = np.asarray(states.buf.z[0])[mask]
        np.testing.assert_allclose(np.linalg.norm(z, axis=-1), 1.0, rtol=1e-5)


def test_scale_mode_checks():
    with pytest.raises(ConfigError, match="scale.mode must be one of"):
        _cfg(**{"scale.mode": "loud"})
    with pytest.raises(ConfigError, match="does not apply to lsd"):
        make_config("nav2d", "lsd", "quick", **{"scale.mode": "normalised"})
    with pytest.raises(ConfigError, match="scale.momentum must be in"):
        _cfg(**{"scale.momentum": 1.0})



@pytest.mark.parametrize("preset", ["quick", "paper", "fast"])
def test_every_method_defaults_to_the_literal_equation(preset):
    """`raw` in every preset and env family (docs/fidelity.md: no reading met every bar at both presets);
    another reading is one --set away, threshold at tau 0.5."""
    for env in ("nav2d", "hazard_room_point"):
        for method in ("hasd", "ahasd", "lsd", "smerl_pbrl", "cdp"):
            assert make_config(env, method, preset).scale.mode == "raw"
        cfg = make_config(env, "ahasd", preset, **{"scale.mode": "threshold"})
        assert (cfg.scale.mode, cfg.scale.threshold) == ("threshold", 0.5)


def test_nav2d_scale_sweeps_one_modes_groups(tmp_path):
    """`nav2d_scale --sweep raw:skill.dsd_scale=1,5`: the raw mode's group trains both weights as per-run
    variants beside LSD's reference; each is a row of the table and of the fidelity checks, and the
    heavier skill reward reaches further (smoke scale: 240 bins against 38, measured)."""
    import csv

    from experiments import nav2d_scale

    res = tmp_path / "res"
    argv = ["nav2d_scale", "--scale", "smoke", "--seeds", "1", "--modes", "raw", "--alphas", "0.2", "--no-ahasd",
            "--direction-alphas=", "--sweep", "raw:skill.dsd_scale=1,5", "--results", str(res),
            "--runs", str(tmp_path / "runs")]
    assert nav2d_scale.main(argv) == 0
    table = {(r["mode"], r["method"]): r for r in csv.DictReader(open(res / "table.csv"))}
    assert set(table) == {("lsd", "lsd"), ("raw skill.dsd_scale=1", "hasd"), ("raw skill.dsd_scale=5", "hasd")}
    assert float(table[("lsd", "lsd")]["coverage_vs_lsd"]) == 1.0
    # a swept mode trains a group of its own name: the same command without the sweep keeps its group
    assert {r["tag"] for r in csv.DictReader(open(res / "metrics.csv"))} == {"scale_lsd",
                                                                             "scale_raw_hasd_skill.dsd_scale=1,5"}
    cov = {k[0]: float(r["coverage"]) for k, r in table.items()}
    assert cov["raw skill.dsd_scale=5"] > cov["raw skill.dsd_scale=1"]
    assert [r["mode"] for r in csv.DictReader(open(res / "checks.csv"))] == ["raw skill.dsd_scale=1",
                                                                             "raw skill.dsd_scale=5"]
    # a process that reads some kinds of group (processes sharing a GPU each train some) has their rows
    # alone; the kinds named per mode ('raw:hasd') give back the whole table from the stored evaluations
    part, whole = tmp_path / "part", tmp_path / "whole"
    assert nav2d_scale.main(argv[:-4] + ["--groups", "hasd", "--stored-evals", "--results", str(part),
                                         "--runs", str(tmp_path / "runs")]) == 0
    assert {r["method"] for r in csv.DictReader(open(part / "table.csv"))} == {"hasd"}
    assert nav2d_scale.main(argv[:-4] + ["--groups", "lsd,raw:hasd", "--stored-evals", "--results", str(whole),
                                         "--runs", str(tmp_path / "runs")]) == 0
    assert (whole / "table.csv").read_text() == (res / "table.csv").read_text()
    # a mode-prefixed sweep or group of a mode the command does not train is one error, before anything
    # is written
    for item in (["--sweep", "gate:skill.dsd_scale=1"], ["--groups", "gate:hasd"], ["--groups", "lsd,probe"]):
        with pytest.raises(SystemExit) as bad:
            nav2d_scale.main(argv[:-4] + item + ["--results", str(tmp_path / "bad"), "--runs", str(tmp_path / "runs")])
        assert bad.value.code == 2 and not (tmp_path / "bad").exists()
