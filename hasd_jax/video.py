"""Skill videos of a group (`python -m hasd_jax render --format mp4|gif`): each run's policy rolls out a
few skills from the group's last checkpoint (the same z as the frames strip, plots/frames.png), and
every step of the episode becomes a frame, so a skill's motion reads as the policy plays it.

- MuJoCo rooms (hazard_room_<robot>, push_room_<robot>): per run, one clip per skill,
  plots/skill_<k>.<fmt>, from a camera that follows the robot close enough to see its gait (the
  room's hazards, wall line and the path so far in the skill's colour stay in view), and
  plots/skills.<fmt>: those clips tiled side by side, up to four a row, to compare the skills at a
  glance. Frames are drawn by `hasd_jax.frames`' offscreen renderer.
- Nav2D (no MuJoCo model): per run, plots/skills.<fmt>, the room and its hazards drawn as in
  plots/skills.png, with every skill's path growing over the episode.

MP4 goes through imageio-ffmpeg (H.264, yuv420p, sides a multiple of 16 so no player rescales),
GIF through Pillow; both are the optional extra `video` (`pip install -e .[video]`).
"""
from __future__ import annotations

import os
import warnings
from typing import Any, Iterable, Iterator, Sequence

import numpy as np

from hasd_jax.errors import ConfigError
from hasd_jax.rundir import RunDir, atomic_write

FORMATS = ("mp4", "gif")
WIDTH, HEIGHT = 320, 240  # one room clip (sides a multiple of 16 for H.264)
NAV2D_SIZE = (640, 480)  # the Nav2D clip: the room and, to its right, the colour wheel and legend
GRID_COLUMNS = 4
FPS = {"room": 30.0, "nav2d": 15.0}  # 200-step rooms and 75-step Nav2D both play in about 5-7 s
TRAIL_EVERY = 2  # room steps per segment of the path drawn behind the robot
INSTALL = "pip install -e .[video]"


def _imageio() -> Any:
    """imageio, or one ConfigError naming the extra that brings it."""
    try:
        import imageio
        import imageio.v2  # noqa: F401
        import imageio.v3  # noqa: F401
    except ImportError:
        raise ConfigError(f"skill videos need imageio: {INSTALL}") from None
    return imageio


def check_writer(fmt: str) -> None:
    """One ConfigError before any rollout where `fmt` is unknown or its writer is not installed."""
    if fmt not in FORMATS:
        raise ConfigError(f"video format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    _imageio()
    if fmt == "mp4":
        try:
            import imageio_ffmpeg

            imageio_ffmpeg.get_ffmpeg_exe()
        except (ImportError, RuntimeError):
            raise ConfigError(f"MP4 videos need imageio-ffmpeg: {INSTALL}") from None


def write_video(path: str, frames: Iterable[np.ndarray], fps: float) -> str:
    """Write RGB uint8 frames (H, W, 3) as an MP4 or a looping GIF, by `path`'s extension; the file
    appears whole (`atomic_write`), so a reader never meets half a video."""
    fmt = os.path.splitext(path)[1].lstrip(".").lower()
    check_writer(fmt)
    imageio = _imageio()
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with atomic_write(path) as tmp:
        if fmt == "mp4":
            with warnings.catch_warnings():
                # ffmpeg runs in a forked child that execs at once, which JAX's fork warning does not concern
                warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
                writer = imageio.v2.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                               pixelformat="yuv420p", quality=8, macro_block_size=16,
                                               ffmpeg_log_level="error")
                try:
                    for frame in frames:
                        writer.append_data(np.ascontiguousarray(frame[..., :3], np.uint8))
                finally:
                    writer.close()
        else:
            stack = np.stack([np.asarray(f[..., :3], np.uint8) for f in frames])
            imageio.v3.imwrite(tmp, stack, extension=".gif", plugin="pillow", duration=round(1000 / fps), loop=0)
    return path


def frame_steps(horizon: int, every: int = 1) -> np.ndarray:
    """The episode steps drawn as frames: 0, every, 2 every, ... up to `horizon` (T + 1 at every=1)."""
    if every < 1:
        raise ConfigError(f"every must be a positive number of steps, got {every}")
    return np.arange(0, horizon + 1, every)


def hue_rgb(hue: float) -> tuple[int, int, int]:
    """A skill's colour as 0..255 RGB, the one plots/skills.png draws it in."""
    import matplotlib

    r, g, b, _ = matplotlib.colormaps["hsv"](float(hue))
    return int(255 * r), int(255 * g), int(255 * b)


def label(frame: np.ndarray, text: str, colour: tuple[int, int, int]) -> np.ndarray:
    """`frame` with `text` in its top-left corner over a dark band, a swatch in the skill's colour
    beside it (each frame's step is in the text, so no two frames are alike and GIF keeps them all)."""
    from PIL import Image, ImageDraw, ImageFont

    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    try:
        font = ImageFont.load_default(size=max(10, frame.shape[0] // 18))
    except TypeError:  # a Pillow without the scalable default font
        font = ImageFont.load_default()
    left, top, right, bottom = draw.textbbox((0, 0), text, font=font)
    h = bottom + 6
    draw.rectangle((0, 0, right + h + 10, h), fill=(20, 20, 20))
    draw.rectangle((4, 3, h - 3, h - 3), fill=colour)
    draw.text((h + 2, 3 - top // 2), text, fill=(240, 240, 240), font=font)
    return np.asarray(image)


def tile(frames: Sequence[np.ndarray], columns: int = GRID_COLUMNS) -> np.ndarray:
    """Equal-sized frames in rows of `columns` (fewer where there are fewer), black where a row is short."""
    cols = min(columns, len(frames))
    rows = -(-len(frames) // cols)
    h, w, c = frames[0].shape
    out = np.zeros((rows * h, cols * w, c), np.uint8)
    for k, f in enumerate(frames):
        r, q = divmod(k, cols)
        out[r * h:(r + 1) * h, q * w:(q + 1) * w] = f
    return out


# -------------------------------------------------------------------------------------------------
# MuJoCo rooms
def robot_radius(env: Any) -> float:
    """How far the robot's geoms reach from its root body in the xy plane at the start (0.19 Point
    .. 0.32 Racecar): the follow camera's distance scales with it, so every robot fills its clip alike."""
    import mujoco

    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(env.start_qpos)
    mujoco.mj_forward(m, d)
    agent = m.body("agent").id
    mine = [g for g in range(m.ngeom) if m.body_rootid[m.geom_bodyid[g]] == agent]
    return float(max(np.linalg.norm(d.geom_xpos[g, :2] - d.xpos[agent, :2]) + m.geom_rbound[g] for g in mine))


def follow_camera(env: Any, xy: np.ndarray, radius: float) -> Any:
    """`frames.top_camera` moved over the robot at `xy`, tilted and near enough that the robot is a
    few dozen pixels across and the hazards beside it stay in view."""
    from hasd_jax import frames

    cam = frames.top_camera(env.room.extent or env.room.size)
    cam.lookat[:] = (float(xy[0]), float(xy[1]), 0.0)
    cam.distance = float(np.clip(11.0 * radius, 2.0, 3.5))
    cam.elevation = -55.0
    return cam


def add_trail(scene: Any, points: np.ndarray, rgba: np.ndarray) -> None:
    """The path so far as thin capsules on the floor, so a clip that follows the robot still shows
    where it went."""
    import mujoco

    for a, b in zip(points[:-1], points[1:]):
        if scene.ngeom >= scene.maxgeom:
            return
        if np.allclose(a, b):
            continue
        g = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_CAPSULE, 0.012, np.array([a[0], a[1], 0.015]),
                             np.array([b[0], b[1], 0.015]))
        scene.ngeom += 1


def room_clip(env: Any, renderer: Any, qpos: np.ndarray, steps: np.ndarray, hue: float, title: str) -> list[np.ndarray]:
    """One skill's frames (HEIGHT, WIDTH, 3) at `steps` of its configurations `qpos` (T + 1, nq)."""
    import mujoco

    from hasd_jax import frames

    m = env.mj_model
    d = mujoco.MjData(m)
    agent = m.body("agent").id
    radius = robot_radius(env)
    colour = hue_rgb(hue)
    rgba = np.array([*(c / 255 for c in colour), 0.9], np.float32)
    path = []
    for t in range(qpos.shape[0]):
        d.qpos[:] = qpos[t]
        mujoco.mj_kinematics(m, d)
        path.append(d.xpos[agent, :2].copy())
    path = np.asarray(path)
    out = []
    for t in steps:
        d.qpos[:] = qpos[t]
        mujoco.mj_forward(m, d)
        renderer.update_scene(d, camera=follow_camera(env, path[t], radius))
        if env.room.shape == "square":
            frames.add_walls(renderer.scene, env.room.size)
        add_trail(renderer.scene, path[:t + 1:TRAIL_EVERY].tolist() + [path[t]], rgba)
        out.append(label(renderer.render().copy(), f"{title} t={t}", colour))
    return out


def room_videos(trainer: Any, actor: Any, z: np.ndarray, alpha: float, run_dir: Any, fmt: str, fps: float,
                every: int = 1) -> list[str]:
    """plots/skill_<k>.<fmt> per skill and plots/skills.<fmt> (all skills tiled) of one room run."""
    from hasd_jax import frames, plots

    env = trainer.env
    qpos = frames.skill_qpos(trainer, actor, z, alpha)
    steps = frame_steps(qpos.shape[1] - 1, every)
    hues = plots.skill_hue(np.asarray(z))
    renderer = frames.offscreen_renderer(env.mj_model, HEIGHT, WIDTH)
    try:
        clips = [room_clip(env, renderer, qpos[k], steps, hues[k], f"skill {k}") for k in range(len(z))]
    finally:
        renderer.close()
    paths = [write_video(os.path.join(run_dir.plots, f"skill_{k}.{fmt}"), clip, fps) for k, clip in enumerate(clips)]
    grid = (tile([clip[j] for clip in clips]) for j in range(len(steps)))
    paths.append(write_video(os.path.join(run_dir.plots, f"skills.{fmt}"), grid, fps))
    return paths


# -------------------------------------------------------------------------------------------------
# Nav2D (and any env without a MuJoCo model)
def path_frames(room: Any, xy: np.ndarray, z: np.ndarray, steps: np.ndarray, title: str,
                size: tuple[int, int] = NAV2D_SIZE) -> Iterator[np.ndarray]:
    """Frames (height, width, 3) of the room with each skill's path (n, T + 1, 2) drawn up to each of
    `steps`, its current point ringed; room, colours, wheel and legend as in plots/skills.png."""
    from hasd_jax import plots

    import matplotlib.pyplot as plt

    width, height = size
    fig = plt.figure(figsize=(width / 100, height / 100), dpi=100)
    try:
        ax = fig.add_subplot(1, 1, 1)
        plots.draw_room(ax, room)
        plots.draw_skills(ax, xy[:, :1], z, lw=1.4)
        lines = ax.lines[-len(xy):]
        cmap = plt.get_cmap("hsv")
        heads = ax.scatter(xy[:, 0, 0], xy[:, 0, 1], s=24, c=[cmap(h) for h in plots.skill_hue(z)],
                           edgecolors="k", linewidths=0.6, zorder=4)
        wheel = z.shape[-1] >= 2
        if wheel:
            plots.draw_colour_wheel(ax)
        plots.side_legend(ax, below_wheel=wheel)
        T = xy.shape[1] - 1
        ax.set_title(f"{title}  t={T}/{T}", fontsize=10)
        fig.tight_layout()  # once, at the widest title: the axes keep their place in every frame
        for t in steps:
            for line, path in zip(lines, xy):
                line.set_data(path[:t + 1, 0], path[:t + 1, 1])
            heads.set_offsets(xy[:, t])
            ax.set_title(f"{title}  t={t}/{T}", fontsize=10)
            fig.canvas.draw()
            yield np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    finally:
        plt.close(fig)


def path_video(trainer: Any, actor: Any, key: Any, z: np.ndarray, alpha: float, run_dir: Any, fmt: str,
               fps: float, title: str, every: int = 1) -> list[str]:
    """plots/skills.<fmt> of one run of an env without a MuJoCo model: all skills in one clip."""
    from hasd_jax import rollouts

    rolled = rollouts.rollout_skills(trainer, actor, key, len(z), alpha=alpha, z=z)
    xy = np.asarray(rolled["agent_xy"])
    steps = frame_steps(xy.shape[1] - 1, every)
    frames = path_frames(trainer.env.room, xy, np.asarray(z), steps, title)
    return [write_video(os.path.join(run_dir.plots, f"skills.{fmt}"), frames, fps)]


def render_videos(group: RunDir | str, skills: int = 4, fmt: str = "mp4", alpha: float | None = None,
                  fps: float | None = None, every: int = 1, teacher: Any = None) -> list[str]:
    """Skill videos of every run of a group from its last checkpoint; returns the paths written.

    Rooms: plots/skill_<k>.<fmt> per skill and plots/skills.<fmt> (tiled); other envs (Nav2D):
    plots/skills.<fmt>. `every` draws every n-th step (1: all T + 1), `fps` defaults to 30 for the
    rooms and 15 for Nav2D, and `alpha` to the one the run's probe uses (as `frames.render_group`)."""
    import jax

    import envs_mjx
    from hasd_jax import evaluate, rollouts, runner

    check_writer(fmt)  # fails before the checkpoint is read
    if skills < 1:
        raise ConfigError(f"skills must be positive, got {skills}")
    if every < 1:
        raise ConfigError(f"every must be a positive number of steps, got {every}")
    if fps is not None and not fps > 0:
        raise ConfigError(f"fps must be positive, got {fps}")
    rd = RunDir.of(group)
    cfg, _ = rd.load()
    room = hasattr(envs_mjx.make(cfg.env, **cfg.env_kwargs()), "mj_model")
    fps = float(fps or FPS["room" if room else "nav2d"])
    _, table, trainer, _, states = runner.load_trained(rd, teacher)
    actors = rollouts.host_actors(states)
    paths = []
    for i, r in enumerate(table):
        a = float(alpha) if alpha is not None else evaluate.probe_alpha(trainer, r)
        key = rollouts.eval_key(r["seed"])
        z = np.asarray(trainer.sample_z(key, (skills, cfg.skill.z_dim)))
        actor = jax.tree.map(lambda x: x[i], actors)
        run_dir = rd.run(r["name"])
        if room:
            paths += room_videos(trainer, actor, z, a, run_dir, fmt, fps, every)
        else:
            title = f"{cfg.env} {cfg.method} {r['name']} alpha={a:g}"
            paths += path_video(trainer, actor, key, z, a, run_dir, fmt, fps, title, every)
    return paths
