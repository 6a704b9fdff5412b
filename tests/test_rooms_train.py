"""The one trainer runs an MJX room end to end: train with feedback, checkpoint, evaluate."""
import json
import os

from hasd_jax import runner
from hasd_jax.config import make_config


def test_hazard_room_point_trains_checkpoints_and_evaluates(tmp_path):
    cfg = make_config("hazard_room_point", "hasd", "quick", steps=3200, num_envs=4, chunk=1600, eval_skills=8,
                      buffer_size=20_000, **{"sac.learning_starts": 800, "feedback.start": 1600,
                                             "feedback.frequency": 800, "feedback.sessions": 2,
                                             "feedback.queries": 8, "sac.hidden": (32, 32),
                                             "skill.phi_hidden": (32, 32), "feedback.hidden": (32, 32)})
    group = runner.create_group(cfg, str(tmp_path), "room")
    trainer, states = runner.train_group(group, progress=False)
    assert int(states.reward.sessions[0]) == 2
    assert trainer.phi_m.index == tuple(i for i, m in enumerate(trainer.env.phi_mask) if m)  # no lidar in phi
    res = runner.evaluate_checkpoint(group)  # from the checkpoint (MJX Data has zero-size leaves)
    m = res["s0_a0.2"]
    assert m["num_skills"] == 8 and m["coverage"] > 0
    run = os.path.join(group, "s0_a0.2")
    assert os.path.isfile(os.path.join(run, "plots", "skills.png"))
    assert json.load(open(os.path.join(run, "eval", "metrics.json")))["env"] == "hazard_room_point"
