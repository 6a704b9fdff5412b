"""Figures: skill trajectories over the room (coloured by the direction of z, with a colour wheel), in the
room's own coordinates; training curves; an alpha-HaSD policy's front over alpha."""
from __future__ import annotations

import os
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from envs_mjx.core import RoomSpec  # noqa: E402


def draw_room(ax, room: RoomSpec, units: bool = True) -> None:
    """The room in its own coordinates: its wall line (a circle or a square), hazards, equal aspect,
    out to the plotting extent (agents can leave a room whose walls do not restrain); `units` labels
    the axes in room units (without: no ticks, as the labeling page's small pictures have)."""
    if room.shape == "circle":
        ax.add_patch(plt.Circle((0, 0), room.size, fill=False, color="k", lw=1.6))
    else:
        s = room.size
        ax.add_patch(plt.Rectangle((-s, -s), 2 * s, 2 * s, fill=False, color="0.25", lw=2.0, ls="-", zorder=0.5))
    for c in room.hazards:
        ax.add_patch(plt.Circle(c, room.hazard_radius, color="tab:red", alpha=0.35, lw=0))
    ext = (room.extent or room.size) * 1.05
    ax.set_xlim(-ext, ext)
    ax.set_ylim(-ext, ext)
    ax.set_aspect("equal")
    if not units:
        ax.set_xticks([])
        ax.set_yticks([])
        return
    ax.tick_params(labelsize=7)
    ax.set_xlabel("x", fontsize=8, labelpad=1)
    ax.set_ylabel("y", fontsize=8, labelpad=1)


def skill_hue(z: np.ndarray) -> np.ndarray:
    """The hue of each skill: the angle of z's first two dims, 0..1 from -pi (as the LSD / HaSD papers
    colour skills); skills of a one-dim z spread evenly."""
    if z.shape[-1] >= 2:
        return (np.arctan2(z[:, 1], z[:, 0]) + np.pi) / (2 * np.pi)
    return np.linspace(0, 1, len(z))


def draw_skills(ax, xy: np.ndarray, z: np.ndarray, max_lines: int = 2000, lw: float = 0.5) -> None:
    """Trajectories (n, T+1, 2), hue = angle of z (`skill_hue`)."""
    n = min(len(xy), max_lines)
    hue = skill_hue(z[:n])
    cmap = plt.get_cmap("hsv")
    for i in range(n):
        ax.plot(xy[i, :, 0], xy[i, :, 1], color=cmap(hue[i]), lw=lw, alpha=0.7)


def draw_colour_wheel(ax) -> None:
    """A small wheel in the panel's corner: the colour of each angle of z."""
    wheel = ax.inset_axes([0.74, 0.74, 0.24, 0.24], projection="polar")
    theta = np.linspace(0, 2 * np.pi, 73)
    r = np.array([0.45, 1.0])
    t, rr = np.meshgrid(theta, r)
    wheel.pcolormesh(t, rr, ((t[:-1, :-1] + np.pi) % (2 * np.pi)) / (2 * np.pi), cmap="hsv", vmin=0, vmax=1,
                     shading="flat")
    wheel.set_ylim(0, 1)
    wheel.set_yticks([])
    wheel.set_xticks(np.arange(4) * np.pi / 2, ["0", "", "\u03c0", ""], fontsize=5)
    wheel.tick_params(pad=-3)
    wheel.set_title("angle of z", fontsize=5, pad=1)
    wheel.spines["polar"].set_visible(False)


def draw_box_start(ax, box_xy: np.ndarray) -> None:
    """Push-Room: where the box starts (the first point of its paths)."""
    start = np.asarray(box_xy)[:, 0].reshape(-1, 2)
    ax.plot(start[:1, 0], start[:1, 1], "s", ms=7, mfc="none", mec="k", mew=1.4, label="box start", zorder=5)


def skills_figure(path: str, panels: Sequence[tuple[str, np.ndarray, np.ndarray]], room: RoomSpec,
                  box_panels: Sequence[np.ndarray] | None = None) -> None:
    """One panel per (title, xy, z) in the room's coordinates; Push-Room marks the box's start and adds
    a second row with the box's paths."""
    cols = len(panels)
    rows = 2 if box_panels is not None else 1
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.2 * rows), squeeze=False)
    for j, (title, xy, z) in enumerate(panels):
        draw_room(axes[0, j], room)
        draw_skills(axes[0, j], xy, z)
        axes[0, j].set_title(title, fontsize=10)
        if z.shape[-1] >= 2:
            draw_colour_wheel(axes[0, j])
        if box_panels is not None:
            draw_box_start(axes[0, j], box_panels[j])
            draw_room(axes[1, j], room)
            draw_skills(axes[1, j], box_panels[j], z)
            draw_box_start(axes[1, j], box_panels[j])
            axes[1, j].set_title(title + " (box path)", fontsize=10)
            axes[1, j].legend(loc="lower left", fontsize=7, frameon=False)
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
    fig, axes = plt.subplots(1, len(keys), figsize=(3.4 * len(keys), 2.8), squeeze=False)
    steps = [l["step"] for l in logs]
    for ax, k in zip(axes[0], keys):
        ax.plot(steps, [l.get(k, np.nan) for l in logs], "o-" if len(steps) <= 20 else "-", ms=3)
        ax.set_title(k, fontsize=10)
        ax.set_xlabel("env steps")
        ax.set_ylabel(CURVE_LABELS.get(k, k), fontsize=8)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    _save(fig, path)


CURVE_LABELS = {"episode_return": "ground-truth return / episode", "episode_cost": "hazard steps / episode",
                "skill_reward": "skill reward / step", "temperature": "SAC temperature",
                "curve_coverage": "coverage (bins)"}


def alpha_front_figure(path: str, rows: Sequence[dict], front: Sequence[dict], pareto: np.ndarray,
                       trained: Sequence[float], picked: float | None = None, title: str = "") -> None:
    """The curve alpha traces in (coverage, alignment): each seed thin, the seeds' mean thick with its
    alphas written beside it; trained alphas as squares, Pareto-optimal alphas of the mean ringed, the
    picked one starred (`hasd_jax.alpha_front`)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    for seed in sorted({r["seed"] for r in rows}):
        mine = sorted((r for r in rows if r["seed"] == seed), key=lambda r: r["alpha"])
        ax.plot([r["coverage"] for r in mine], [r["alignment"] for r in mine], "-", lw=0.8, alpha=0.45,
                label=f"seed {seed:g}")
    x = np.asarray([f["coverage"] for f in front])
    y = np.asarray([f["alignment"] for f in front])
    a = np.asarray([f["alpha"] for f in front])
    ax.plot(x, y, "k-", lw=1.8, label="mean over seeds")
    sc = ax.scatter(x, y, c=a, cmap="viridis", s=22, zorder=3)
    is_trained = np.asarray([any(abs(v - t) < 1e-9 for t in trained) for v in a], bool)
    ax.scatter(x[is_trained], y[is_trained], marker="s", s=70, facecolors="none", edgecolors="k", lw=1.2,
               zorder=4, label="trained alpha")
    ax.scatter(x[pareto], y[pareto], marker="o", s=140, facecolors="none", edgecolors="tab:orange", lw=1.6,
               zorder=4, label="Pareto-optimal")
    if picked is not None:
        k = int(np.argmin(np.abs(a - picked)))
        ax.scatter(x[k:k + 1], y[k:k + 1], marker="*", s=260, color="tab:red", zorder=5, label=f"picked {picked:g}")
    for xi, yi, ai in zip(x, y, a):
        ax.annotate(f"{ai:g}", (xi, yi), textcoords="offset points", xytext=(4, 4), fontsize=7)
    fig.colorbar(sc, ax=ax, label="alpha")
    ax.set_xlabel("coverage (bins)")
    ax.set_ylabel("alignment (ground-truth return)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    _save(fig, path)


def frames_figure(path: str, images: Sequence[Sequence[np.ndarray]], rows: Sequence[str], cols: Sequence[str],
                  title: str = "", hues: np.ndarray | None = None) -> None:
    """Rendered frames in a grid: one row per skill (labelled, in its skill colour), one column per step."""
    n, m = len(images), len(images[0])
    h, w = images[0][0].shape[:2]
    fig, axes = plt.subplots(n, m, figsize=(1.9 * m * w / h, 1.9 * n + 0.5), squeeze=False)
    cmap = plt.get_cmap("hsv")
    for i in range(n):
        for j in range(m):
            ax = axes[i, j]
            ax.imshow(images[i][j])
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(cols[j], fontsize=8)
            if j == 0:
                ax.set_ylabel(rows[i], fontsize=7, color=cmap(hues[i]) if hues is not None else "k")
    fig.suptitle(title, fontsize=10)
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
