"""`python -m hasd_jax render`: MuJoCo frames of the rooms on CPU (skipped, with the reason, where no offscreen
GL context can be made), and a group of an env without MuJoCo is one error."""
import os

import numpy as np
import pytest

from hasd_jax import cli, frames, plots, runner
from hasd_jax.config import make_config


def test_one_frame_of_point_in_hazard_room(tmp_path):
    import envs_mjx

    env = envs_mjx.make("hazard_room_point")
    try:
        (image,) = frames.frame_strip(env, [env.start_qpos])
    except frames.RenderUnavailable as e:
        pytest.skip(str(e))
    assert image.shape == (frames.HEIGHT, frames.WIDTH, 3) and image.dtype == np.uint8
    assert image.std() > 5  # floor, hazards, walls and the robot, not a blank frame
    path = str(tmp_path / "frames.png")
    plots.frames_figure(path, [[image, image]], ["skill 0"], ["t=0", "t=0"], hues=np.array([0.5]))
    assert os.path.getsize(path) > 1000


def test_render_of_a_nav2d_group_is_one_error(tmp_path, capsys):
    rd = runner.create_group(make_config("nav2d", "lsd", "quick"), str(tmp_path), "n")
    assert cli.main(["render", "--run", str(rd)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs a MuJoCo room" in err[0]
