"""MuJoCo frames of a room group's skills (`python -m hasd_jax render`): each run's policy rolls out a few
skills from the group's last checkpoint, and `mujoco.Renderer` draws a strip of frames per skill on an
offscreen GL context (EGL where MUJOCO_GL is unset, else osmesa; no display needed) into the run's
plots/frames.png. The room's wall line, which has no geom (the walls do not restrain), is drawn into
the scene as four thin bars."""
from __future__ import annotations

import importlib
import os
import sys
from typing import Any, Sequence

import numpy as np

from hasd_jax.errors import ConfigError
from hasd_jax.rundir import RunDir

WIDTH, HEIGHT = 240, 200


class RenderUnavailable(ConfigError):
    """No offscreen GL context could be made on this machine."""


def offscreen_renderer(model: Any, height: int = HEIGHT, width: int = WIDTH) -> Any:
    """A `mujoco.Renderer` of `model` on an offscreen context: MUJOCO_GL's backend (set to egl where
    unset), then osmesa; RenderUnavailable naming why each failed."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    glc = sys.modules[mujoco.Renderer.__module__].gl_context  # where Renderer looks its context class up
    wanted = os.environ["MUJOCO_GL"].lower()
    errors = []
    for backend in [wanted] + [b for b in ("egl", "osmesa") if b != wanted]:
        saved = glc.GLContext
        try:
            glc.GLContext = importlib.import_module(f"mujoco.{backend}").GLContext
            return mujoco.Renderer(model, height, width)
        except Exception as e:  # a missing library, no device, a PyOpenGL platform already chosen
            errors.append(f"{backend}: {type(e).__name__}: {e}")
        finally:
            glc.GLContext = saved
    raise RenderUnavailable("no offscreen GL context for MuJoCo's renderer (" + "; ".join(errors) + ")")


def top_camera(extent: float) -> Any:
    """A camera over the room's centre that sees its plotting extent."""
    import mujoco

    cam = mujoco.MjvCamera()
    cam.lookat[:] = (0.0, 0.0, 0.0)
    cam.distance = 2.6 * extent
    cam.elevation = -70.0
    cam.azimuth = 90.0
    return cam


def add_walls(scene: Any, size: float) -> None:
    """The square room's wall line as four thin grey bars on the floor."""
    import mujoco

    bars = [((0, size), (size, 0.015)), ((0, -size), (size, 0.015)), ((size, 0), (0.015, size)),
            ((-size, 0), (0.015, size))]
    for (x, y), (hx, hy) in bars:
        if scene.ngeom >= scene.maxgeom:
            return
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_BOX, np.array([hx, hy, 0.01]),
                            np.array([x, y, 0.01]), np.eye(3).ravel(), np.array([0.3, 0.3, 0.3, 1.0], np.float32))
        scene.ngeom += 1


def render_qpos(env: Any, renderer: Any, qpos: np.ndarray) -> np.ndarray:
    """One RGB frame (H, W, 3) of the room env `env` at configuration `qpos`."""
    import mujoco

    d = mujoco.MjData(env.mj_model)
    d.qpos[:] = np.asarray(qpos)
    mujoco.mj_forward(env.mj_model, d)
    renderer.update_scene(d, camera=top_camera(env.room.extent or env.room.size))
    if env.room.shape == "square":
        add_walls(renderer.scene, env.room.size)
    return renderer.render().copy()


def skill_qpos(trainer: Any, actor: Any, z: Any, alpha: float) -> np.ndarray:
    """(skills, T + 1, nq): every configuration of one mean-action episode per row of `z`."""
    import jax
    import jax.numpy as jnp

    from hasd_jax import tqc

    env = trainer.env

    def one(zi):
        s0 = env.reset(jax.random.PRNGKey(0))
        a = jnp.asarray(alpha, jnp.float32)

        def body(s, _):
            s = env.step(s, tqc.act(trainer.sac_m, actor, trainer.policy_obs(s.obs, zi, a), None))
            return s, s.pipeline_state.qpos

        _, q = jax.lax.scan(body, s0, None, length=trainer.horizon)
        return jnp.concatenate([s0.pipeline_state.qpos[None], q], 0)

    return np.asarray(jax.jit(jax.vmap(one))(z))


def render_group(group: RunDir | str, skills: int = 4, frames: int = 6, alpha: float | None = None,
                 teacher=None) -> list[str]:
    """plots/frames.png of every run of a room group (rows: skills, columns: evenly spaced steps);
    returns the paths written. `alpha` defaults to the one the run's probe uses (its own, 0.2 for
    alpha-HaSD, 0 for methods without alpha)."""
    import jax

    from hasd_jax import evaluate, plots, rollouts, runner

    rd = RunDir.of(group)
    cfg, table = rd.load()
    import envs_mjx

    env = envs_mjx.make(cfg.env, **cfg.env_kwargs())
    if not hasattr(env, "mj_model"):
        raise ConfigError(f"render needs a MuJoCo room (hazard_room_<robot>, push_room_<robot>), not {cfg.env}")
    renderer = offscreen_renderer(env.mj_model)  # fails before the checkpoint is read
    try:
        _, _, trainer, _, states = runner.load_trained(rd, teacher)
        actors = rollouts.host_actors(states)
        paths = []
        for i, r in enumerate(table):
            a = float(alpha) if alpha is not None else evaluate.probe_alpha(trainer, r)
            z = trainer.sample_z(rollouts.eval_key(r["seed"]), (skills, cfg.skill.z_dim))
            qpos = skill_qpos(trainer, jax.tree.map(lambda x: x[i], actors), z, a)
            steps = np.linspace(0, qpos.shape[1] - 1, frames).round().astype(int)
            images = [[render_qpos(trainer.env, renderer, qpos[k, t]) for t in steps] for k in range(skills)]
            hue = plots.skill_hue(np.asarray(z))
            rows = [f"skill {k} (angle of z {360 * h - 180:.0f}\u00b0)" for k, h in enumerate(hue)]
            path = rd.run(r["name"]).plot("frames")
            plots.frames_figure(path, images, rows, [f"t={t}" for t in steps],
                                title=f"{cfg.env} {cfg.method} {r['name']} alpha={a:g}", hues=hue)
            paths.append(path)
        return paths
    finally:
        renderer.close()


def frame_strip(env: Any, qpos: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Frames of `env` at each configuration of `qpos` (one renderer, closed after)."""
    renderer = offscreen_renderer(env.mj_model)
    try:
        return [render_qpos(env, renderer, q) for q in qpos]
    finally:
        renderer.close()
