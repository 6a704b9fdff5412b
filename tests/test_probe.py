"""The collapse probe on known answers: straight Nav2D rays, a reward that prefers one heading, a flat one."""
import json
import os

import jax
import numpy as np
import pytest

import envs_mjx
from hasd_jax import probe


@pytest.fixture(scope="module")
def rays():
    return probe.cast_rays(envs_mjx.make("nav2d"))


def identity_phi(rays):
    """phi(s) = s: phi(s_T) - phi(s_0) of each ray is its end point (the room's radius away)."""
    return rays["pos"][:, -1] - rays["pos"][:, 0]


def test_rays_are_straight_full_speed_and_rated_the_same_where_safe(rays):
    ends = rays["pos"][:, -1]
    np.testing.assert_allclose(np.linalg.norm(ends, axis=-1), 1.0, atol=1e-5)  # every ray ends at the wall
    np.testing.assert_allclose(np.arctan2(ends[:, 1], ends[:, 0]) % (2 * np.pi), rays["heading"], atol=1e-4)
    hazard = rays["hazard_steps"] > 0
    # the four hazard discs of radius 0.2 centred 0.71 out span 2 asin(0.2 / 0.71) = 33 degrees each
    assert 60 <= hazard.sum() <= 70
    safe = rays["gt_return"][~hazard]
    assert np.ptp(safe) < 1e-4  # the teacher rates every safe ray the same
    assert rays["gt_return"][hazard].max() < safe.min() - 1.0


def test_a_reward_for_one_safe_heading_picks_only_it(rays):
    dphi = identity_phi(rays)
    r_psi = np.where(np.arange(len(dphi)) == 10, 5.0, 0.0)  # heading 20 degrees: safe
    m = probe.probe_metrics(rays, r_psi, dphi, alpha=1.0)
    assert m["probe_headings"] == 1 and m["probe_hazard_share"] == 0.0
    assert m["probe_rpsi_safe_range"] == pytest.approx(5.0)
    # at alpha = 0 the same models keep every heading, a third of them through hazards
    assert m["probe_per_alpha"]["0"]["headings"] == 180
    assert m["probe_per_alpha"]["0"]["hazard_share"] == pytest.approx(np.mean(rays["hazard_steps"] > 0), abs=0.02)


def test_a_flat_reward_keeps_nearly_every_heading_and_a_hazard_penalty_only_removes_hazards(rays):
    dphi = identity_phi(rays)
    hazard = rays["hazard_steps"] > 0
    flat = probe.probe_metrics(rays, np.zeros(len(dphi)), dphi, alpha=0.2)
    assert flat["probe_headings"] >= 170 and flat["probe_rpsi_safe_range"] == 0.0
    penalty = probe.probe_metrics(rays, -10.0 * hazard, dphi, alpha=0.2)
    assert penalty["probe_hazard_share"] == 0.0
    assert penalty["probe_headings"] >= 0.9 * (~hazard).sum()
    assert penalty["probe_rpsi_hazard_gap"] == pytest.approx(10.0) and penalty["probe_rpsi_safe_range"] == 0.0
    # R_DSD's range over headings for |z| = E|z| and |phi(s_T) - phi(s_0)| = 1: twice the norm
    assert penalty["probe_dsd_range"] == pytest.approx(2 * np.linalg.norm(probe.z_directions(2)[0]), rel=1e-3)


def test_evaluation_writes_the_probe(tmp_path):
    """A trained (tiny) HaSD group's evaluation carries the probe in eval/metrics.json and plots/probe.png;
    a method without phi (DIAYN) has none."""
    from hasd_jax import evaluate, runner, train
    from hasd_jax.config import make_config

    small = {"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16), "feedback.hidden": (16, 16),
             "feedback.start": 300, "feedback.frequency": 300, "feedback.sessions": 2, "feedback.queries": 8}
    cfg = make_config("nav2d", "hasd", "quick", steps=1200, num_envs=4, chunk=600, buffer_size=4_000, eval_skills=8,
                      alphas=(0.2,), **small)
    group = runner.create_group(cfg, str(tmp_path), "probe")
    trainer, states = runner.train_group(group, progress=False)
    res = evaluate.evaluate_group(group, trainer, states)["s0_a0.2"]
    stored = json.load(open(os.path.join(group, "s0_a0.2", "eval", "metrics.json")))
    for k in ("probe_headings", "probe_hazard_share", "probe_rpsi_safe_range", "probe_rpsi_hazard_gap",
              "probe_dsd_range"):
        assert np.isfinite(stored[k]) and stored[k] == res[k], k
    assert stored["probe_alpha"] == 0.2 and set(stored["probe_per_alpha"]) >= {"0", "0.2", "1"}
    assert 1 <= stored["probe_headings"] <= 180
    assert os.path.isfile(os.path.join(group, "s0_a0.2", "plots", "probe.png"))

    diayn = make_config("nav2d", "diayn", "quick", steps=600, num_envs=4, chunk=600, buffer_size=4_000, eval_skills=8,
                        **{k: v for k, v in small.items() if not k.startswith("feedback")})
    trainer = train.make_trainer(diayn)
    assert evaluate.probe_runs(trainer, None, []) is None
