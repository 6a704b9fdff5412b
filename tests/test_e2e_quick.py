"""End-to-end `quick` preset (`make train ALPHAS=0,0.2 SEEDS=2`): LSD covers far more than a random policy;
HaSD, over two seeds, keeps most of LSD's coverage while it enters hazards less; the collapse probe sees the
ground truth and LSD as their geometry says, and r_psi's preference for the safe rays. Also checks the run
directory that `make train` writes.

LSD is the alpha = 0 run of the HaSD group: its reward is LSD's exactly, and one vmapped group of the
runs costs a CPU less than separate groups (one compile). Two seeds, because one quick run's hazard rate
moves with rounding-level changes (to the TQC target, to Adam); the claims are on the mean over seeds."""
import json
import os

import jax
import numpy as np

import envs_mjx
from hasd_jax import evaluate, metrics, runner
from hasd_jax.config import make_config


def random_policy_coverage(num: int) -> int:
    env = envs_mjx.make("nav2d")
    keys = jax.random.split(jax.random.PRNGKey(0), num)

    def episode(k):
        def body(s, kk):
            s = env.step(s, jax.random.uniform(kk, (2,), minval=-1, maxval=1))
            return s, s.info["pos"]

        return jax.lax.scan(body, env.reset(k), jax.random.split(k, 75))[1]

    xy = jax.jit(jax.vmap(episode))(keys)
    return metrics.coverage_bins(np.asarray(xy), env.room)


def test_quick_lsd_and_hasd(tmp_path):
    cfg = make_config("nav2d", "hasd", "quick", alphas=(0.0, 0.2), seeds=2, curve_skills=100)
    hasd_group = runner.create_group(cfg, str(tmp_path), "e2e")
    trainer, states = runner.train_group(hasd_group, progress=False)
    res = evaluate.evaluate_group(hasd_group, trainer, states)
    lsd_runs, hasd_runs = [res[f"s{s}_a0"] for s in (0, 1)], [res[f"s{s}_a0.2"] for s in (0, 1)]
    rand = random_policy_coverage(lsd_runs[0]["num_skills"])
    print(json.dumps({"random": rand, "lsd": lsd_runs, "hasd": hasd_runs}))
    for lsd_m, hasd_m in zip(lsd_runs, hasd_runs):
        assert lsd_m["coverage"] > 3 * rand
        assert hasd_m["coverage"] > 2 * rand
        # the reward model ranks fresh buffer pairs as the teacher does, well above chance (0.5)
        assert hasd_m["rpsi_pair_agreement"] > 0.65 and hasd_m["rpsi_return_corr"] > 0.3
    mean = lambda runs, k: float(np.mean([m[k] for m in runs]))  # noqa: E731
    # diverse and safer: most of LSD's reach at a lower hazard rate. Measured under these tests' XLA flags:
    # 0.90 of LSD's coverage at 0.74 of its hazard rate; two seeds of the quick preset move the hazard
    # ratio between 0.37 and 0.74 with rounding-level changes (docs/collapse.md), so the bar is the sign
    assert mean(hasd_runs, "coverage") > 0.8 * mean(lsd_runs, "coverage")
    assert mean(hasd_runs, "hazard_rate") < 0.85 * mean(lsd_runs, "hazard_rate")
    # the collapse probe: 180 rays, 64 of them through a hazard (known geometry); the teacher rates the safe
    # rays the same and the hazard rays lower; LSD's R_DSD alone picks nearly every heading, a hazard share
    # of rays as the geometry gives; r_psi rates the safe rays above the hazard rays, and HaSD's headings
    # go through hazards less often than LSD's
    for m in lsd_runs + hasd_runs:
        assert (m["probe_rays"], m["probe_hazard_rays"]) == (180, 64)
        assert m["probe_gt_safe_range"] < 1e-3 and m["probe_gt_hazard_gap"] > 5
        assert m["probe_dsd_range"] > 1
    for m in lsd_runs:
        assert m["probe_headings"] >= 150 and 0.3 < m["probe_hazard_share"] < 0.42
    for m in hasd_runs:
        assert abs(m["probe_alpha"] - 0.2) < 1e-6 and m["probe_rpsi_hazard_gap"] > 0
    assert mean(hasd_runs, "probe_hazard_share") < 0.7 * mean(lsd_runs, "probe_hazard_share")
    # the run directory (hasd_jax/rundir.py)
    run = os.path.join(hasd_group, "s0_a0.2")
    for f in ("config.json", "metrics.jsonl", "eval/rollouts.npz", "eval/metrics.json", "plots/skills.png",
              "plots/curves.png"):
        assert os.path.isfile(os.path.join(run, f)), f
    lines = [json.loads(x) for x in open(os.path.join(run, "metrics.jsonl"))]
    assert lines[-1]["step"] == 100_000 and lines[-1]["reward_sessions"] == 6
    # the learning curve (curve_skills): every chunk's line has it, with its cumulative training seconds;
    # LSD's curve ends, like its full evaluation, far above a random policy
    lsd_lines = [json.loads(x) for x in open(os.path.join(hasd_group, "s0_a0", "metrics.jsonl"))]
    assert len(lsd_lines) == 4 and lsd_lines[-1]["step"] == 100_000  # chunks end on whole episodes
    assert all(isinstance(l["curve_coverage"], int) and 0 <= l["curve_alignment_norm"] <= 1.5 for l in lsd_lines)
    assert np.all(np.diff([l["train_s"] for l in lsd_lines]) > 0)
    # compiles are counted apart: the first chunk's, and the shorter last chunk's
    assert lsd_lines[0]["compile_s"] > 0 and np.all(np.diff([l["compile_s"] for l in lsd_lines]) >= 0)
    assert lsd_lines[-1]["curve_coverage"] > 3 * random_policy_coverage(100)
    # metrics are recomputable from rollouts.npz alone
    r = evaluate.load_rollouts(os.path.join(run, "eval", "rollouts.npz"))
    again = metrics.metrics_from_rollouts(r, envs_mjx.make("nav2d").room)
    assert again["coverage"] == hasd_runs[0]["coverage"]
    np.testing.assert_allclose(again["alignment"], hasd_runs[0]["alignment"], rtol=1e-5)
