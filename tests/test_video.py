"""`python -m hasd_jax render --format mp4|gif`: skill videos of a trained Nav2D group (matplotlib) and of a
Hazard-Room Point group (MuJoCo offscreen GL, skipped with the reason where none can be made), read back
with imageio: every drawn step is one frame, of the size the writer promises."""
import os
import warnings

import numpy as np
import pytest

from hasd_jax import checkpoint, cli, runner, video
from hasd_jax.config import ConfigError, make_config
from hasd_jax.train import run_inputs

iio = pytest.importorskip("imageio.v2")
pytest.importorskip("imageio_ffmpeg")

TINY = {"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16), "sac.batch_size": 32, "sac.learning_starts": 300}


def read(path: str) -> np.ndarray:
    """Every frame of a video as (frames, H, W, 3)."""
    with warnings.catch_warnings():  # JAX's warning on the fork that starts ffmpeg, which execs at once
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
        frames = np.stack(iio.mimread(path, memtest=False))
    return frames[..., :3]


@pytest.fixture(scope="module")
def nav2d_group(tmp_path_factory):
    cfg = make_config("nav2d", "lsd", "quick", steps=1200, num_envs=4, chunk=1200, eval_skills=4, buffer_size=5000,
                      **TINY)
    rd = runner.create_group(cfg, str(tmp_path_factory.mktemp("video")), "nav")
    runner.train_group(rd, progress=False)
    return rd


def test_nav2d_skills_as_mp4_and_gif(nav2d_group, capsys):
    T = 75  # Nav2D's episode
    assert cli.main(["render", "--run", str(nav2d_group), "--format", "mp4", "--skills", "3"]) == 0
    mp4 = os.path.join(str(nav2d_group), "s0", "plots", "skills.mp4")
    assert capsys.readouterr().out.strip() == f"video: {mp4}"
    frames = read(mp4)
    width, height = video.NAV2D_SIZE
    assert frames.shape == (T + 1, height, width, 3)
    assert frames[0].std() > 5 and np.abs(frames[-1].astype(int) - frames[0]).mean() > 0.1  # paths grow

    (gif,) = video.render_videos(nav2d_group, skills=3, fmt="gif", every=5, fps=10)
    assert gif.endswith(os.path.join("s0", "plots", "skills.gif"))
    assert read(gif).shape == (T // 5 + 1, height, width, 3)
    assert not [f for f in os.listdir(os.path.dirname(gif)) if ".tmp" in f]


def test_bad_format_and_png_of_nav2d_are_one_error(nav2d_group, capsys):
    assert cli.main(["render", "--run", str(nav2d_group), "--format", "avi"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--format must be png, mp4 or gif" in err[0]
    assert cli.main(["render", "--run", str(nav2d_group)]) == 2  # the frames strip stays rooms only
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs a MuJoCo room" in err[0]
    with pytest.raises(ConfigError, match="every must be a positive"):
        video.render_videos(nav2d_group, every=0)


def test_hazard_room_point_clips_and_grid(tmp_path):
    """The group's initial policy, checkpointed without training: rendering does not care how good it is."""
    from hasd_jax import frames

    cfg = make_config("hazard_room_point", "lsd", "quick", steps=3200, num_envs=2, chunk=1600, eval_skills=4,
                      buffer_size=2000, **{"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16)})
    rd = runner.create_group(cfg, str(tmp_path), "room")
    init, _ = runner.make_trainer(cfg, None).jitted()
    checkpoint.save(rd.checkpoints, 0, init(run_inputs(cfg)))
    try:
        paths = video.render_videos(rd, skills=3, fmt="mp4", every=10)
    except frames.RenderUnavailable as e:
        pytest.skip(str(e))
    plots = os.path.join(str(rd), "s0", "plots")
    assert paths == [os.path.join(plots, name) for name in ("skill_0.mp4", "skill_1.mp4", "skill_2.mp4", "skills.mp4")]
    count = 200 // 10 + 1  # Hazard-Room's 200 steps, every 10th and the first
    for path in paths[:3]:
        clip = read(path)
        assert clip.shape == (count, video.HEIGHT, video.WIDTH, 3)
        assert clip[0].std() > 5  # floor, hazards and the robot, not a blank frame
    assert read(paths[3]).shape == (count, video.HEIGHT, 3 * video.WIDTH, 3)  # three skills side by side


def test_tile_fills_short_rows_with_black():
    a = np.full((2, 3, 3), 255, np.uint8)
    grid = video.tile([a] * 5, columns=4)
    assert grid.shape == (4, 12, 3) and grid[2:, 3:].max() == 0 and grid[2:, :3].min() == 255


@pytest.mark.parametrize("missing,fmt", [("imageio", "gif"), ("imageio_ffmpeg", "mp4")])
def test_a_missing_writer_is_one_error_naming_the_extra(monkeypatch, missing, fmt):
    import sys

    monkeypatch.setitem(sys.modules, missing, None)  # import of it raises ImportError
    with pytest.raises(ConfigError, match=r"pip install -e \.\[video\]") as e:
        video.check_writer(fmt)
    assert "\n" not in str(e.value)
