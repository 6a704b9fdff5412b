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
                                                                         "skill_reward", "temperature", "curve_coverage")) -> None:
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


def probe_figure(path: str, rays: dict, r_psi: np.ndarray | None, dphi: np.ndarray, alpha: float,
                 metrics: dict, title: str = "") -> None:
    """The collapse probe (`hasd_jax.probe`): left, against the heading, alpha * R_psi shifted to start at
    0 and the reach of R_DSD (|phi(s_T) - phi(s_0)| E|z|, the most a skill aligned with that ray earns), in
    the same units, with hazard headings shaded and the headings alpha * R_psi + R_DSD picks ticked on the
    rim: where R_psi's bumps outgrow the reach, skills leave their own heading for R_psi's peaks;
    right, the distinct headings picked against alpha, with their share through hazards."""
    from hasd_jax import probe

    theta = np.asarray(rays["heading"])
    hazard = np.asarray(rays["hazard_steps"]) > 0
    z = probe.z_directions(dphi.shape[-1])
    reach = np.linalg.norm(dphi, axis=-1) * np.linalg.norm(z[0])
    fig = plt.figure(figsize=(9.0, 4.2))
    ax = fig.add_subplot(1, 2, 1, projection="polar")
    width = 2 * np.pi / len(theta)
    curves = [("R_DSD reach", reach, "tab:green")]
    if r_psi is not None:
        scaled = alpha * np.asarray(r_psi)
        curves.insert(0, (f"{alpha:g} R_psi - min", scaled - np.min(scaled), "tab:blue"))
    top = max(float(np.max(v)) for _, v, _ in curves) or 1.0
    ax.bar(theta[hazard], np.full(hazard.sum(), 1.1 * top), width=width, color="tab:red", alpha=0.2, lw=0,
           label="through a hazard")
    closed = np.r_[theta, theta[:1]]
    for label, v, colour in curves:
        ax.plot(closed, np.r_[v, v[:1]], color=colour, lw=1.4, label=f"{label} (range {np.ptp(v):.2f})")
    picked = np.unique(probe.chosen_headings(r_psi, dphi, z, alpha))
    ax.plot(theta[picked], np.full(len(picked), 1.15 * top), "k|", ms=9, mew=1.5, label="picked headings")
    ax.set_ylim(0, 1.2 * top)
    ax.set_yticklabels([])
    ax.set_title(f"{title}\n{metrics['probe_headings']} headings picked at alpha={alpha:g}, "
                 f"{100 * metrics['probe_hazard_share']:.0f}% through hazards", fontsize=9)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.06), fontsize=7, ncol=2, frameon=False)
    per = metrics["probe_per_alpha"]
    alphas = sorted(per, key=float)
    ax2 = fig.add_subplot(1, 2, 2)
    xs = np.arange(len(alphas))
    ax2.plot(xs, [per[a]["headings"] for a in alphas], "o-", color="k")
    ax2.set_xticks(xs, alphas, fontsize=8)
    ax2.set_xlabel("alpha")
    ax2.set_ylabel(f"distinct headings picked (of {len(theta)})")
    ax2.set_ylim(0, len(theta) * 1.05)
    ax3 = ax2.twinx()
    ax3.plot(xs, [100 * per[a]["hazard_share"] for a in alphas], "s--", color="tab:red")
    ax3.set_ylabel("share through hazards (%)", color="tab:red")
    ax3.set_ylim(0, 105)
    ax2.set_title("alpha * R_psi + R_DSD's best ray per z", fontsize=9)
    fig.tight_layout()
    _save(fig, path)
