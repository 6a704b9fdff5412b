"""Figures: skill trajectories over the room (coloured by the direction of z, with a colour wheel), in the
room's own coordinates; training curves; an alpha-HaSD policy's front over alpha."""
from __future__ import annotations

import os
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import FormatStrFormatter, FuncFormatter, MaxNLocator  # noqa: E402

from envs_mjx.core import RoomSpec  # noqa: E402
from hasd_jax.rundir import atomic_write  # noqa: E402


# the colour wheel's place beside a panel, in the panel's axes fraction: right of the room's axes
WHEEL_BOUNDS = (1.1, 0.66, 0.32, 0.32)


def draw_room(ax, room: RoomSpec, units: bool = True) -> None:
    """The room in its own coordinates: its wall line (a circle or a square), hazards, equal aspect,
    out to the plotting extent (agents can leave a room whose walls do not restrain); the wall and one
    hazard carry legend labels; `units` labels the axes in room units (without: no ticks, as the
    labeling page's small pictures have)."""
    if room.shape == "circle":
        ax.add_patch(plt.Circle((0, 0), room.size, fill=False, color="k", lw=1.6, label="wall"))
    else:
        s = room.size
        ax.add_patch(plt.Rectangle((-s, -s), 2 * s, 2 * s, fill=False, color="0.25", lw=2.0, ls="-", zorder=0.5,
                                   label="wall"))
    for i, c in enumerate(room.hazards):  # one legend entry for all hazards
        ax.add_patch(plt.Circle(c, room.hazard_radius, color="tab:red", alpha=0.35, lw=0,
                                label="hazard" if i == 0 else "_nolegend_"))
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


def draw_colour_wheel(ax, bounds: Sequence[float] = WHEEL_BOUNDS):
    """A wheel beside the panel, outside the room's axes so that no hazard or trajectory hides under it:
    the colour of each angle of z. `bounds` (x0, y0, width, height) are in the panel's axes fraction;
    returns the wheel's axes."""
    wheel = ax.inset_axes(list(bounds), projection="polar")
    theta = np.linspace(0, 2 * np.pi, 73)
    r = np.array([0.45, 1.0])
    t, rr = np.meshgrid(theta, r)
    wheel.pcolormesh(t, rr, ((t[:-1, :-1] + np.pi) % (2 * np.pi)) / (2 * np.pi), cmap="hsv", vmin=0, vmax=1,
                     shading="flat")
    wheel.set_ylim(0, 1)
    wheel.set_yticks([])
    wheel.set_xticks(np.arange(4) * np.pi / 2, ["0", "\u03c0/2", "\u03c0", "-\u03c0/2"], fontsize=6)
    wheel.tick_params(pad=-1)
    wheel.set_title("angle of z", fontsize=7, pad=9)
    wheel.spines["polar"].set_visible(False)
    return wheel


def side_legend(ax, below_wheel: bool) -> None:
    """The panel's legend (wall, hazard, box start) beside it, under the colour wheel where there is one."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        top = WHEEL_BOUNDS[1] - 0.1 if below_wheel else 1.0
        ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(WHEEL_BOUNDS[0], top), fontsize=7,
                  frameon=False, borderaxespad=0.0, handlelength=1.4)


def draw_box_start(ax, box_xy: np.ndarray) -> None:
    """Push-Room: where the box starts (the first point of its paths)."""
    start = np.asarray(box_xy)[:, 0].reshape(-1, 2)
    ax.plot(start[:1, 0], start[:1, 1], "s", ms=7, mfc="none", mec="k", mew=1.4, label="box start", zorder=5)


def skills_figure(path: str, panels: Sequence[tuple[str, np.ndarray, np.ndarray]], room: RoomSpec,
                  box_panels: Sequence[np.ndarray] | None = None) -> None:
    """One panel per (title, xy, z) in the room's coordinates, its colour wheel and legend to its right
    (off the room); Push-Room marks the box's start and adds a second row with the box's paths."""
    cols = len(panels)
    rows = 2 if box_panels is not None else 1
    fig, axes = plt.subplots(rows, cols, figsize=(5.6 * cols, 4.2 * rows), squeeze=False)
    for j, (title, xy, z) in enumerate(panels):
        draw_room(axes[0, j], room)
        draw_skills(axes[0, j], xy, z)
        axes[0, j].set_title(title, fontsize=10)
        has_wheel = z.shape[-1] >= 2
        if has_wheel:
            draw_colour_wheel(axes[0, j])
        if box_panels is not None:
            draw_box_start(axes[0, j], box_panels[j])
            draw_room(axes[1, j], room)
            draw_skills(axes[1, j], box_panels[j], z)
            draw_box_start(axes[1, j], box_panels[j])
            axes[1, j].set_title(title + " (box path)", fontsize=10)
            side_legend(axes[1, j], below_wheel=False)
        side_legend(axes[0, j], below_wheel=has_wheel)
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
                                                                         "skill_reward", "temperature", "curve_coverage"),
                  series: Mapping[str, tuple[Sequence[float], Sequence[float]]] | None = None,
                  session_steps: Sequence[float] | None = None) -> None:
    """Training curves of one run.

    Each metrics.jsonl line holds means over one chunk: a marker at the chunk's last env step, joined
    by a line, with a bar over the env steps it averages (a few chunks make a run, so the bars keep
    the points readable as means, not samples); keys measured at the chunk's end (`AT_CHUNK_END`: the
    learning curve's rollouts, the reward model's state) get the marker alone.

    `series` ({key: (env steps, values)}, on the same env-step axis as the lines' "step") adds finer
    points under the chunk means, e.g. one per episode or per feedback session (NaN values skipped),
    and draws keys no line carries; `session_steps` (env steps) marks the feedback sessions with
    vertical lines.
    """
    series = {k: (np.asarray(v[0], np.float64), np.asarray(v[1], np.float64)) for k, v in (series or {}).items()}
    sessions = np.asarray([] if session_steps is None else session_steps, np.float64)
    logs = [l for l in logs if "step" in l]
    keys = [k for k in keys if any(k in l for l in logs) or k in series]
    if not keys:
        return
    fig, axes = plt.subplots(1, len(keys), figsize=(3.4 * len(keys), 3.0), squeeze=False)
    steps = np.asarray([l["step"] for l in logs], np.float64)
    starts = np.r_[0.0, steps[:-1]]
    for ax, k in zip(axes[0], keys):
        for s in sessions:
            ax.axvline(s, color="0.6", lw=0.6, ls=":", zorder=0)
        if k in series:
            xs, ys = series[k]
            ok = np.isfinite(ys)
            ax.plot(xs[ok], ys[ok], ".-" if ok.sum() <= 200 else "-", color="tab:gray", lw=0.7, ms=3,
                    alpha=0.8, label=f"{ok.sum()} points")
        v = np.asarray([l.get(k, np.nan) for l in logs], np.float64)
        ok = np.isfinite(v)
        if ok.any() and k.startswith(AT_CHUNK_END):
            ax.plot(steps[ok], v[ok], "o-", color="tab:blue", ms=4, lw=1.2, label=f"after each chunk ({ok.sum()})")
        elif ok.any():
            ax.hlines(v[ok], starts[ok], steps[ok], color="tab:blue", lw=2.5, alpha=0.35)
            ax.plot(steps[ok], v[ok], "o-", color="tab:blue", ms=4, lw=1.2, label=f"mean over each chunk ({ok.sum()})")
        ax.set_xlim(left=0)
        ax.set_title(k, fontsize=10)
        ax.set_xlabel("env steps")
        ax.set_ylabel(CURVE_LABELS.get(k, k), fontsize=8)
        ax.tick_params(labelsize=7)
        ax.xaxis.set_major_formatter(FuncFormatter(_steps_text))
        ax.legend(fontsize=6, loc="best", frameon=False)
    if len(sessions):
        axes[0, 0].plot([], [], color="0.6", lw=0.6, ls=":", label="feedback session")
        axes[0, 0].legend(fontsize=6, loc="best", frameon=False)
    fig.tight_layout()
    _save(fig, path)


# metrics.jsonl keys (prefixes) measured once at a chunk's end rather than averaged over it
AT_CHUNK_END = ("curve_", "reward_sessions", "reward_accuracy", "reward_labels", "train_s", "compile_s")


def _steps_text(v: float, _pos=None) -> str:
    """Env steps as 0, 500, 25K, 1.5M."""
    for unit, name in ((1e6, "M"), (1e3, "K")):
        if abs(v) >= unit:
            return f"{v / unit:g}{name}"
    return f"{v:g}"


CURVE_LABELS = {"episode_return": "ground-truth return / episode", "episode_cost": "hazard steps / episode",
                "skill_reward": "skill reward / step", "temperature": "SAC temperature",
                "curve_coverage": "coverage (bins)"}


def alpha_front_figure(path: str, rows: Sequence[dict], front: Sequence[dict], pareto: np.ndarray,
                       trained: Sequence[float], picked: float | None = None, title: str = "") -> None:
    """The curve alpha traces in (coverage, alignment): each seed thin, the seeds' mean thick with each
    point's alpha written beside it (placed clear of the other labels and points, with a leader line
    where it had to move away; a grid of alphas bunches points together); trained alphas as squares,
    Pareto-optimal alphas of the mean ringed, the picked one starred (`hasd_jax.alpha_front`)."""
    fig, ax = plt.subplots(figsize=(7.0, 5.6))
    for seed in sorted({r["seed"] for r in rows}):
        mine = sorted((r for r in rows if r["seed"] == seed), key=lambda r: r["alpha"])
        ax.plot([r["coverage"] for r in mine], [r["alignment"] for r in mine], "-", lw=0.8, alpha=0.45,
                label=f"seed {seed:g}")
    x = np.asarray([f["coverage"] for f in front], np.float64)
    y = np.asarray([f["alignment"] for f in front], np.float64)
    a = np.asarray([f["alpha"] for f in front], np.float64)
    pareto = np.asarray(pareto, bool)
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
    # margins leave labels of points at the edges room inside the axes
    ax.margins(x=0.12, y=0.12)
    fig.colorbar(sc, ax=ax, label="alpha")
    ax.set_xlabel("coverage (bins)")
    ax.set_ylabel("alignment (ground-truth return)")
    ax.set_title(title, fontsize=10)
    # below the axes: the labels need the whole plot area
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3, frameon=False)
    fig.tight_layout()
    place_labels(ax, x, y, [f"{v:g}" for v in a])
    _save(fig, path)


# label offsets tried, in points: nearest first, each ring all the way round
LABEL_RADII = (8.0, 13.0, 19.0, 27.0, 37.0, 49.0, 63.0)
LABEL_ANGLES = np.deg2rad(np.r_[45.0, 135.0, -45.0, -135.0, 0.0, 90.0, 180.0, -90.0,
                                22.5, 67.5, 112.5, 157.5, -22.5, -67.5, -112.5, -157.5])
POINT_CLEARANCE = 7.0  # points: half the side of the square around each data point (its rings) labels keep off
LABEL_GAP = 2.0  # points: the least space between two labels


def place_labels(ax, x: np.ndarray, y: np.ndarray, texts: Sequence[str], fontsize: float = 7,
                 line: bool = True) -> list:
    """Annotate point i with texts[i] at the nearest offset where its text overlaps no label placed
    before it, no data point and (`line`) not the polyline through the points and stays inside the
    axes (measured with the figure's renderer, so call it after the layout is final); on the first
    ring it must also lie nearer its own point than any other, beyond it a leader line ties it to its
    point; where no offset is free, the least bad one. Returns the annotations."""
    fig = ax.get_figure()
    fig.canvas.draw()  # settles the view limits and layout the measurements rely on
    renderer = fig.canvas.get_renderer()
    box = ax.get_window_extent(renderer)
    pts = ax.transData.transform(np.c_[x, y])
    pad = POINT_CLEARANCE * fig.dpi / 72
    gap = LABEL_GAP * fig.dpi / 72
    points = [(px - pad, py - pad, px + pad, py + pad) for px, py in pts]
    trace = _polyline_samples(pts, step=2.0) if line and len(pts) > 1 else np.zeros((0, 2))
    placed: list[tuple[float, float, float, float]] = []
    style = {"fontsize": fontsize, "zorder": 6, "textcoords": "offset points",
             "bbox": {"boxstyle": "square,pad=0.05", "fc": "white", "ec": "none", "alpha": 0.7}}
    out = []
    for i, text in enumerate(texts):
        best = None
        for r in LABEL_RADII:
            for t in LABEL_ANGLES:
                dx, dy = r * np.cos(t), r * np.sin(t)
                ha = "left" if dx > 1e-6 else "right" if dx < -1e-6 else "center"
                va = "bottom" if dy > 1e-6 else "top" if dy < -1e-6 else "center"
                ann = ax.annotate(text, (x[i], y[i]), xytext=(dx, dy), ha=ha, va=va, **style)
                e = ann.get_window_extent(renderer)
                rect = (e.x0, e.y0, e.x1, e.y1)
                area = e.width * e.height
                wide = (e.x0 - gap, e.y0 - gap, e.x1 + gap, e.y1 + gap)
                cost = sum(_overlap(wide, o) for o in placed) + sum(_overlap(rect, p) for p in points)
                cost += 2.0 * np.count_nonzero((trace[:, 0] > e.x0) & (trace[:, 0] < e.x1)
                                               & (trace[:, 1] > e.y0) & (trace[:, 1] < e.y1))
                if not (box.x0 <= e.x0 and e.x1 <= box.x1 and box.y0 <= e.y0 and e.y1 <= box.y1):
                    cost += area
                own = _distance(rect, pts[i])
                if r == LABEL_RADII[0] and any(_distance(rect, q) < own for j, q in enumerate(pts) if j != i):
                    cost += 0.5 * area  # without a leader line it would read as another point's label
                if best is None or cost < best[0]:
                    if best is not None:
                        best[1].remove()
                    best = (cost, ann, rect, r, (dx, dy), ha, va)
                else:
                    ann.remove()
                if cost == 0.0:
                    break
            if best[0] == 0.0:
                break
        _, ann, rect, r, offset, ha, va = best
        if r > LABEL_RADII[0]:
            ann.remove()
            ann = ax.annotate(text, (x[i], y[i]), xytext=offset, ha=ha, va=va, **style,
                              arrowprops={"arrowstyle": "-", "lw": 0.5, "color": "0.35", "shrinkA": 0, "shrinkB": 2})
        placed.append(rect)
        out.append(ann)
    return out


def _polyline_samples(pts: np.ndarray, step: float) -> np.ndarray:
    """Points every `step` display units along the polyline through `pts`."""
    out = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(int(np.hypot(*(b - a)) / step), 1)
        out.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
    return np.concatenate(out)


def _distance(rect: tuple[float, float, float, float], p: np.ndarray) -> float:
    """From point p to the nearest point of an (x0, y0, x1, y1) box."""
    return float(np.hypot(max(rect[0] - p[0], 0.0, p[0] - rect[2]), max(rect[1] - p[1], 0.0, p[1] - rect[3])))


def _overlap(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> float:
    """The area two (x0, y0, x1, y1) boxes share."""
    return max(0.0, min(a[2], b[2]) - max(a[0], b[0])) * max(0.0, min(a[3], b[3]) - max(a[1], b[1]))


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
    with atomic_write(path) as tmp:
        fig.savefig(tmp, dpi=110)
        plt.close(fig)


PROBE_RLABEL_DEG = 67.5  # the radial tick labels' heading: between the 45 and 90 degree labels


def probe_dsd_label(metrics: dict, dphi: np.ndarray, z: np.ndarray) -> str:
    """The R_DSD curve's legend: what the curve is, and metrics.json's `probe_dsd_range` (computed as
    `hasd_jax.probe.probe_metrics` does where the metrics lack it)."""
    rng = metrics.get("probe_dsd_range")
    if rng is None:
        rng = float(np.mean(np.ptp(dphi @ z.T, axis=0)))
    return (f"R_DSD reach |k (phi(s_T) - phi(s_0))| E|z| per ray\n"
            f"probe_dsd_range {rng:.3g}: range of R_DSD over rays, mean over z")


def probe_rpsi_label(metrics: dict, alpha: float) -> str:
    """The R_psi curve's legend: what the curve is, and metrics.json's R_psi numbers where present
    (`probe_rpsi_safe_range`: R_psi's range over rays missing the hazards; `probe_rpsi_hazard_gap`: its
    mean over those less its mean over rays through a hazard; both unscaled by alpha)."""
    lines = [f"{alpha:g} R_psi - its min over rays"]
    if metrics.get("probe_rpsi_safe_range") is not None:
        lines.append(f"probe_rpsi_safe_range {metrics['probe_rpsi_safe_range']:.3g}: R_psi's range over safe rays")
    if metrics.get("probe_rpsi_hazard_gap") is not None:
        lines.append(f"probe_rpsi_hazard_gap {metrics['probe_rpsi_hazard_gap']:.3g}: R_psi's safe mean - hazard mean")
    return "\n".join(lines)


def probe_figure(path: str, rays: dict, r_psi: np.ndarray | None, dphi: np.ndarray, alpha: float,
                 metrics: dict, title: str = "", scorer=None, unit_z: bool = False) -> None:
    """The collapse probe (`hasd_jax.probe`): left, against the heading, alpha * R_psi shifted to start at
    0 and the reach of R_DSD (|phi(s_T) - phi(s_0)| E|z|, the most a skill aligned with that ray earns), in
    the same units (the radial ticks: return over the ray), with hazard headings shaded and the headings
    alpha * R_psi + R_DSD picks ticked on the rim: where R_psi's bumps outgrow the reach, skills leave
    their own heading for R_psi's peaks; right, the distinct headings picked against alpha, with their
    share through hazards. The legend states metrics.json's numbers (`probe_dsd_label`,
    `probe_rpsi_label`), not the curves' own spread: the reach is not R_DSD's range over rays."""
    from hasd_jax import probe

    theta = np.asarray(rays["heading"])
    hazard = np.asarray(rays["hazard_steps"]) > 0
    z = probe.z_directions(dphi.shape[-1], unit=unit_z)
    reach = np.linalg.norm(dphi, axis=-1) * np.linalg.norm(z[0])
    fig = plt.figure(figsize=(9.6, 4.8))
    ax = fig.add_subplot(1, 2, 1, projection="polar")
    width = 2 * np.pi / len(theta)
    curves = [(probe_dsd_label(metrics, dphi, z), reach, "tab:green")]
    if r_psi is not None:
        scaled = alpha * np.asarray(r_psi)
        curves.insert(0, (probe_rpsi_label(metrics, alpha), scaled - np.min(scaled), "tab:blue"))
    top = max(float(np.max(v)) for _, v, _ in curves) or 1.0
    ax.bar(theta[hazard], np.full(hazard.sum(), 1.1 * top), width=width, color="tab:red", alpha=0.2, lw=0,
           label="through a hazard")
    closed = np.r_[theta, theta[:1]]
    for label, v, colour in curves:
        ax.plot(closed, np.r_[v, v[:1]], color=colour, lw=1.4, label=label)
    picked = np.unique(probe.chosen_headings(r_psi, dphi, z, alpha, scorer))
    ax.plot(theta[picked], np.full(len(picked), 1.15 * top), "k|", ms=9, mew=1.5, label="picked headings")
    ax.set_ylim(0, 1.2 * top)
    ticks = MaxNLocator(nbins=4).tick_values(0, top)
    ax.set_yticks(ticks[(ticks > 0) & (ticks <= 1.1 * top)])
    ax.yaxis.set_major_formatter(FormatStrFormatter("%.3g"))
    ax.set_rlabel_position(PROBE_RLABEL_DEG)
    ax.tick_params(axis="y", labelsize=6)
    for t in ax.get_yticklabels():
        t.set_bbox({"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.75})
    ax.text(np.deg2rad(PROBE_RLABEL_DEG), 1.32 * top, "return\nover the ray", fontsize=6, ha="center",
            va="bottom", color="0.3")
    ax.set_title(f"{title}\n{metrics['probe_headings']} headings picked at alpha={alpha:g}, "
                 f"{100 * metrics['probe_hazard_share']:.0f}% through hazards", fontsize=9, pad=14)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=7, ncol=1, frameon=False)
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
