"""Figures: skill trajectories over the room (coloured by the direction of z), training curves."""
from __future__ import annotations

import os
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from envs_mjx.core import RoomSpec  # noqa: E402


def draw_room(ax, room: RoomSpec) -> None:
    """Room outline and hazards, equal aspect, no ticks."""
    if room.shape == "circle":
        ax.add_patch(plt.Circle((0, 0), room.size, fill=False, color="k", lw=1.2))
    else:
        s = room.size
        ax.add_patch(plt.Rectangle((-s, -s), 2 * s, 2 * s, fill=False, color="k", lw=1.2))
    for c in room.hazards:
        ax.add_patch(plt.Circle(c, room.hazard_radius, color="tab:red", alpha=0.35, lw=0))
    ext = (room.extent or room.size) * 1.05
    ax.set_xlim(-ext, ext)
    ax.set_ylim(-ext, ext)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def draw_skills(ax, xy: np.ndarray, z: np.ndarray, max_lines: int = 2000, lw: float = 0.5) -> None:
    """Trajectories (n, T+1, 2), hue = angle of z (as the LSD / HaSD papers colour skills)."""
    n = min(len(xy), max_lines)
    hue = (np.arctan2(z[:n, 1], z[:n, 0]) + np.pi) / (2 * np.pi) if z.shape[-1] >= 2 else np.linspace(0, 1, n)
    cmap = plt.get_cmap("hsv")
    for i in range(n):
        ax.plot(xy[i, :, 0], xy[i, :, 1], color=cmap(hue[i]), lw=lw, alpha=0.7)


def skills_figure(path: str, panels: Sequence[tuple[str, np.ndarray, np.ndarray]], room: RoomSpec,
                  box_panels: Sequence[np.ndarray] | None = None) -> None:
    """One panel per (title, xy, z); Push-Room adds a second row with the box paths."""
    cols = len(panels)
    rows = 2 if box_panels is not None else 1
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.2 * rows), squeeze=False)
    for j, (title, xy, z) in enumerate(panels):
        draw_room(axes[0, j], room)
        draw_skills(axes[0, j], xy, z)
        axes[0, j].set_title(title, fontsize=10)
        if box_panels is not None:
            draw_room(axes[1, j], room)
            draw_skills(axes[1, j], box_panels[j], z)
            axes[1, j].set_title(title + " (box)", fontsize=10)
    fig.tight_layout()
    _save(fig, path)


def image_grid(path: str, images: Sequence[str], titles: Sequence[str]) -> None:
    """Saved figures side by side, one titled column each (skills panels of runs whose rollouts are
    not on this machine, only their plots/skills.png)."""
    pixels = [plt.imread(image) for image in images]
    widths = [p.shape[1] / p.shape[0] for p in pixels]  # each column as wide as its image's aspect
    fig, axes = plt.subplots(1, len(pixels), figsize=(3.2 * sum(widths), 3.6), squeeze=False,
                             gridspec_kw={"width_ratios": widths})
    for ax, image, title in zip(axes[0], pixels, titles):
        ax.imshow(image)
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    fig.tight_layout()
    _save(fig, path)


def curves_figure(path: str, logs: Sequence[dict], keys: Sequence[str] = ("episode_return", "episode_cost",
                                                                         "skill_reward", "alpha_ent", "curve_coverage")) -> None:
    """Training curves from metrics.jsonl lines of one run."""
    keys = [k for k in keys if any(k in l for l in logs)]
    if not keys:
        return
    fig, axes = plt.subplots(1, len(keys), figsize=(3.2 * len(keys), 2.6), squeeze=False)
    steps = [l["step"] for l in logs]
    for ax, k in zip(axes[0], keys):
        ax.plot(steps, [l.get(k, np.nan) for l in logs])
        ax.set_title(k, fontsize=10)
        ax.set_xlabel("env steps")
    fig.tight_layout()
    _save(fig, path)


def _save(fig, path: str) -> None:
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
