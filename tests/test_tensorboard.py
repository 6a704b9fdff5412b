"""--logger tensorboard: each run's tb/ holds metrics.jsonl's scalars at their steps and the evaluation's
numbers and figures; the progress bar's per-episode callback leaves the run's numbers as they are."""
import math

import jax
import numpy as np
import pytest

from hasd_jax import cli, train
from hasd_jax.config import make_config
from hasd_jax.rundir import RunDir

TINY = ["sac.hidden=(16,16)", "skill.phi_hidden=(16,16)", "feedback.hidden=(16,16)", "sac.batch_size=32",
        "sac.learning_starts=600", "feedback.start=1200", "feedback.frequency=600", "feedback.sessions=2",
        "feedback.queries=8", "feedback.max_epochs=3", "feedback.segment=10", "chunk=600", "buffer_size=20000",
        "eval_skills=16"]


def test_tensorboard_logger_writes_the_metrics_lines_and_figures(tmp_path, capsys):
    ea = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    code = cli.main(["train", "--steps", "2400", "--num-envs", "4", "--seeds", "2", "--out", str(tmp_path),
                     "--name", "g", "--logger", "tensorboard", "--no-progress", "--set", *TINY])
    assert code == 0
    out = capsys.readouterr().out
    rd = RunDir(str(tmp_path / "nav2d" / "hasd" / "g"))
    assert f"run directory: {rd}" in out
    runs = [r["name"] for r in rd.load()[1]]
    assert len(runs) == 2
    for name in runs:
        run = rd.run(name)
        assert f"plots: {run.plots}" in out
        acc = ea.EventAccumulator(run.tensorboard, size_guidance={ea.SCALARS: 0, ea.IMAGES: 0})
        acc.Reload()
        lines = run.read_metrics()
        assert [l["step"] for l in lines] == [600, 1200, 1800, 2400]
        for key in ("critic_loss", "episode_return", "sps", "train_s", "reward_accuracy"):
            want = [(l["step"], l[key]) for l in lines if key in l and math.isfinite(l[key])]
            got = [(e.step, e.value) for e in acc.Scalars(key)]
            assert [s for s, _ in got] == [s for s, _ in want], key
            np.testing.assert_allclose([v for _, v in got], [v for _, v in want], rtol=1e-6)
        assert {"skills", "curves", "probe"} <= set(acc.Tags()["images"])
        # the evaluation's numbers, at the run's last step, as eval/ scalars
        ev = run.read_eval()
        for key in ("coverage", "alignment_norm", "hazard_rate"):
            (e,) = acc.Scalars(f"eval/{key}")
            assert e.step == 2400 and e.value == pytest.approx(ev[key], rel=1e-6)


def test_bad_logger_is_one_error_line(tmp_path, capsys):
    assert cli.main(["train", "--logger", "wandb", "--out", str(tmp_path / "r")]) == 2
    assert capsys.readouterr().err.strip() == "error: unknown logger 'wandb'; choose from jsonl, tensorboard"
    assert not (tmp_path / "r").exists()


def test_the_progress_callback_changes_no_number():
    cfg = make_config("nav2d", "lsd", "quick", steps=1200, num_envs=4, chunk=1200, buffer_size=20_000,
                      **{"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16), "sac.batch_size": 32,
                         "sac.learning_starts": 300})
    plain = train.make_trainer(cfg)
    ticks = []
    ticked = plain.with_progress(lambda step: ticks.append(int(step)))
    inputs = train.run_inputs(cfg)
    n = 4 * plain.horizon
    results = []
    for trainer in (plain, ticked):
        init, chunk = trainer.jitted()
        results.append(jax.device_get(chunk(init(inputs), 0, n)))
    jax.effects_barrier()
    assert sorted(ticks) == [plain.horizon * k for k in range(1, 5)]
    for x, y in zip(jax.tree.leaves(results[0]), jax.tree.leaves(results[1])):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
