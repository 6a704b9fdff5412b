"""`python -m hasd_jax alpha`: an alpha-HaSD policy over an alpha grid from its checkpoint (front.csv,
front.png, a picked alpha's skills), the pick rules on a known front, and the error for a group whose
policy does not see alpha."""
import os

import pytest

from hasd_jax import alpha_front, cli, runner
from hasd_jax.config import ConfigError, make_config
from hasd_jax.rundir import RunDir

TINY = {"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16), "feedback.hidden": (16, 16), "sac.batch_size": 32,
        "sac.learning_starts": 600, "feedback.start": 1200, "feedback.frequency": 600, "feedback.sessions": 2,
        "feedback.queries": 8, "feedback.max_epochs": 3, "feedback.segment": 10, "eval_skills": 16}


def _front():
    """coverage falls and alignment rises with alpha; hazard falls to 0.01 at alpha 0.6."""
    alphas = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    cov = [100, 95, 85, 60, 30, 10]
    ali = [0.0, 0.3, 0.6, 0.8, 0.85, 0.9]
    haz = [0.2, 0.1, 0.05, 0.01, 0.005, 0.0]
    return [{"alpha": a, "coverage": c, "alignment": y, "alignment_norm": y, "hazard_rate": h}
            for a, c, y, h in zip(alphas, cov, ali, haz)]


def test_pick_rules_on_a_known_front():
    front = _front()
    assert alpha_front.pick_alpha(front, alpha_front.parse_pick("max coverage s.t. hazard_rate <= 0.01")) == 0.6
    assert alpha_front.pick_alpha(front, alpha_front.parse_pick("max coverage s.t. hazard_rate < 0.01")) == 0.8
    assert alpha_front.pick_alpha(front, alpha_front.parse_pick(
        "min hazard_rate s.t. coverage >= 80 and alignment > 0.5")) == 0.4
    assert alpha_front.pick_alpha(front, alpha_front.parse_pick("max alignment")) == 1.0
    # scaled to the front, (85, 0.6) and (60, 0.8) lie farthest from the chord (10, 0.9)-(100, 0)
    assert alpha_front.pick_alpha(front, alpha_front.parse_pick("knee")) == 0.4
    assert alpha_front.pareto_mask(front).all()
    dominated = front + [{"alpha": 0.5, "coverage": 50, "alignment": 0.5, "alignment_norm": 0.5, "hazard_rate": 0.02}]
    assert list(alpha_front.pareto_mask(dominated)) == [True] * 6 + [False]
    with pytest.raises(ConfigError, match="no alpha of the grid"):
        alpha_front.pick_alpha(front, alpha_front.parse_pick("max coverage s.t. hazard_rate < 0"))
    for bad in ("best coverage", "max speed", "max coverage s.t. hazard_rate ~ 1"):
        with pytest.raises(ConfigError):
            alpha_front.parse_pick(bad)
    assert [alpha_front.alpha_range(a, (0.0, 0.5, 1.0)) for a in (0.5, 0.25, 1.5)] == [
        "trained", "interpolated", "extrapolated"]


def test_alpha_grid_of_a_trained_ahasd_group(tmp_path, capsys):
    cfg = make_config("nav2d", "ahasd", "quick", steps=2400, num_envs=4, chunk=1200, buffer_size=20_000, seeds=2,
                      **TINY)
    rd = runner.create_group(cfg, str(tmp_path), "g")
    runner.train_group(rd, cfg, progress=False)
    code = cli.main(["alpha", "--run", str(rd), "--alphas", "0,0.3,1,1.5", "--pick",
                     "max coverage s.t. hazard_rate <= 1"])
    assert code == 0
    out, err = capsys.readouterr()
    assert "warning: alphas 1.5 lie outside the trained range [0, 1]" in err
    rows = alpha_front.read_csv(rd.alpha_front_csv)
    assert len(rows) == 4 * 2 and list(rows[0]) == list(alpha_front.COLUMNS)
    assert sorted({(r["alpha"], r["alpha_range"]) for r in rows}) == [
        (0.0, "trained"), (0.3, "interpolated"), (1.0, "trained"), (1.5, "extrapolated")]
    assert {r["seed"] for r in rows} == {0.0, 1.0}
    assert os.path.isfile(rd.alpha_front_png) and os.path.isfile(rd.alpha_pick_skills)
    assert "picked alpha=" in out


def test_a_group_that_is_not_alpha_conditioned_is_one_error(tmp_path, capsys):
    rd = runner.create_group(make_config("nav2d", "hasd", "quick"), str(tmp_path), "h")
    assert cli.main(["alpha", "--run", str(rd)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "ahasd" in err[0]
    assert not os.path.exists(RunDir(str(rd)).alpha_dir)
