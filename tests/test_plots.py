"""The figures stay legible: the colour wheel and legends off the room, alpha labels apart, the probe's
radial ticks and metrics.json's numbers in its legend, the curves' chunk means and finer series."""
import itertools
import os

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.text import Annotation, Text

import envs_mjx
from envs_mjx.core import RoomSpec
from hasd_jax import plots, probe


@pytest.fixture
def saved(monkeypatch):
    """Every figure `plots` saves, with a renderer to measure it (pyplot's canvas goes with the close)."""
    figs = []
    save = plots._save

    def keep(fig, path):
        figs.append(fig)
        save(fig, path)
        FigureCanvasAgg(fig)

    monkeypatch.setattr(plots, "_save", keep)
    return figs


def extent(artist, fig):
    """The artist's box in display units (as drawn); of an annotation, its text's alone (no leader line)."""
    if isinstance(artist, Annotation):
        return Text.get_window_extent(artist, fig.canvas.get_renderer())
    return artist.get_window_extent(fig.canvas.get_renderer())


def tight(artist, fig):
    """The artist's box with its tick labels and title."""
    return artist.get_tightbbox(fig.canvas.get_renderer())


def overlaps(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def skills(n=60, t=20, z_dim=2, seed=0):
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(n, z_dim))
    u = z[:, :2] if z_dim >= 2 else np.c_[np.cos(np.arange(n)), np.sin(np.arange(n))]
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    return np.linspace(0, 0.95, t + 1)[None, :, None] * u[:, None, :], z


def legend_texts(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_colour_wheel_and_legend_sit_beside_the_room(tmp_path, saved):
    room = envs_mjx.make("nav2d").room
    xy, z = skills()
    path = str(tmp_path / "skills.png")
    plots.skills_figure(path, [("a", xy, z), ("b", xy, z)], room)
    assert os.path.getsize(path) > 0
    fig = saved[-1]
    fig.canvas.draw()
    figure = fig.bbox
    rooms = fig.axes
    assert len(rooms) == 2
    for ax in rooms:
        (wheel,) = ax.child_axes
        assert wheel.name == "polar"
        legend = ax.get_legend()
        for box in (tight(wheel, fig), extent(legend, fig)):
            assert not any(overlaps(box, extent(r, fig)) for r in rooms)  # off every room's axes
            assert figure.x0 <= box.x0 and box.x1 <= figure.x1 and figure.y0 <= box.y0 and box.y1 <= figure.y1
        assert not overlaps(tight(wheel, fig), extent(legend, fig))
        assert legend_texts(ax) == ["wall", "hazard"]


def test_push_room_panels_name_the_hazard_wall_and_box_start(tmp_path, saved):
    room = RoomSpec(shape="square", size=2.0, hazards=((1.0, 1.0), (-1.0, -1.0)), hazard_radius=0.4, extent=2.5)
    xy, z = skills()
    plots.skills_figure(str(tmp_path / "push.png"), [("a", 2 * xy, z)], room, [xy + 0.3])
    fig = saved[-1]
    fig.canvas.draw()
    top, bottom = fig.axes
    for ax in (top, bottom):
        assert legend_texts(ax) == ["wall", "hazard", "box start"]
        assert not overlaps(extent(ax.get_legend(), fig), extent(top, fig))
        assert not overlaps(extent(ax.get_legend(), fig), extent(bottom, fig))


def test_one_dim_skills_have_no_wheel_but_a_legend(tmp_path, saved):
    xy, z = skills(z_dim=1)
    plots.skills_figure(str(tmp_path / "z1.png"), [("a", xy, z)], envs_mjx.make("nav2d").room)
    (ax,) = saved[-1].axes
    assert ax.child_axes == []
    assert legend_texts(ax) == ["wall", "hazard"]


def bunched_front():
    """21 alphas whose high end (0.55 and up) lands almost on one spot, as a saturated policy gives."""
    rng = np.random.default_rng(0)
    front = []
    for a in (round(0.05 * i, 2) for i in range(21)):
        if a < 0.55:
            x, y = 200 - 60 * a, 50 + 10 * a
        else:
            x, y = 167 + 3 * (a - 0.55) + rng.normal(0, 0.15), 55.5 + 2 * (a - 0.55)
        front.append({"alpha": a, "coverage": x, "alignment": y})
    return front


def test_alpha_labels_do_not_overlap(tmp_path, saved):
    front = bunched_front()
    rows = [dict(f, seed=s) for s in (0, 1) for f in front]
    path = str(tmp_path / "front.png")
    plots.alpha_front_figure(path, rows, front, np.ones(len(front), bool), (0.0, 0.5, 1.0), picked=0.7, title="t")
    assert os.path.getsize(path) > 0
    fig = saved[-1]
    fig.canvas.draw()
    ax = fig.axes[0]
    labels = [t for t in ax.texts if t.get_text() != ""]
    assert sorted(t.get_text() for t in labels) == sorted(f"{f['alpha']:g}" for f in front)
    boxes = [extent(t, fig) for t in labels]
    inside = extent(ax, fig)
    for b in boxes:
        assert inside.x0 <= b.x0 and b.x1 <= inside.x1 and inside.y0 <= b.y0 and b.y1 <= inside.y1
    clashes = [(p.get_text(), q.get_text()) for (p, a), (q, b) in itertools.combinations(zip(labels, boxes), 2)
               if overlaps(a, b)]
    assert clashes == []
    assert not any(overlaps(extent(ax.get_legend(), fig), b) for b in boxes)


def test_place_labels_keeps_a_label_off_other_points():
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    x = np.array([0.0, 1.0, 2.0, 3.0])
    ax.plot(x, x, "o")
    anns = plots.place_labels(ax, x, x, ["a", "b", "c", "d"])
    fig.canvas.draw()
    pad = plots.POINT_CLEARANCE * fig.dpi / 72
    pts = ax.transData.transform(np.c_[x, x])
    for ann in anns:
        b = extent(ann, fig)
        for px, py in pts:
            assert not (b.x0 < px + pad and px - pad < b.x1 and b.y0 < py + pad and py - pad < b.y1)
    plt.close(fig)


def probe_inputs(heads=72):
    """Rays around a Nav2D-like room: four hazard wedges, an R_psi with one peak, a phi stretched along x."""
    theta = np.arange(heads) * 2 * np.pi / heads
    hazard = (np.abs(((theta - np.pi / 4) % (np.pi / 2)) - np.pi / 4) > np.pi / 4 - 0.3).astype(np.float32)
    rays = {"heading": theta, "hazard_steps": 5 * hazard, "gt_return": 40 - 8 * hazard}
    r_psi = 10 + 6 * np.cos(theta) - 3 * hazard
    dphi = np.c_[0.9 * np.cos(theta), 0.3 * np.sin(theta)]
    return rays, r_psi, dphi


def test_probe_states_the_metrics_and_radial_ticks(tmp_path, saved):
    rays, r_psi, dphi = probe_inputs()
    metrics = probe.probe_metrics(rays, r_psi, dphi, 0.2)
    path = str(tmp_path / "probe.png")
    plots.probe_figure(path, rays, r_psi, dphi, 0.2, metrics, title="t")
    assert os.path.getsize(path) > 0
    fig = saved[-1]
    fig.canvas.draw()
    polar = next(a for a in fig.axes if a.name == "polar")
    text = "\n".join(legend_texts(polar))
    for key in ("probe_dsd_range", "probe_rpsi_safe_range", "probe_rpsi_hazard_gap"):
        assert f"{key} {metrics[key]:.3g}" in text
    reach = np.linalg.norm(dphi, axis=-1) * np.linalg.norm(probe.z_directions(2)[0])
    assert f"{np.ptp(reach):.3g}" not in text  # the curve's own spread is not the metric
    ticks = [t.get_text() for t in polar.get_yticklabels() if t.get_text()]
    assert len(ticks) >= 2
    values = [float(t.replace("\u2212", "-")) for t in ticks]
    top = max(np.max(0.2 * r_psi - np.min(0.2 * r_psi)), np.max(reach))
    assert all(0 < v <= 1.1 * top for v in values)  # in the plotted units


def test_probe_without_a_reward_model(tmp_path, saved):
    rays, _, dphi = probe_inputs()
    metrics = probe.probe_metrics(rays, None, dphi, 0.0)
    plots.probe_figure(str(tmp_path / "probe.png"), rays, None, dphi, 0.0, metrics)
    polar = next(a for a in saved[-1].axes if a.name == "polar")
    text = "\n".join(legend_texts(polar))
    assert f"probe_dsd_range {metrics['probe_dsd_range']:.3g}" in text
    assert "R_psi" not in text


def chunk_logs():
    logs = [{"step": s, "episode_return": 10.0 + s / 1e4, "temperature": 0.01, "curve_coverage": 100 + s / 1e3}
            for s in (25_000, 50_000, 75_000, 100_000)]
    logs[0]["skill_reward"] = float("nan")
    for l in logs[1:]:
        l["skill_reward"] = 0.002
    return logs


def test_curves_mark_chunk_means_over_their_span(tmp_path, saved):
    path = str(tmp_path / "curves.png")
    plots.curves_figure(path, chunk_logs())
    assert os.path.getsize(path) > 0
    axes = {a.get_title(): a for a in saved[-1].axes}
    assert set(axes) == {"episode_return", "skill_reward", "temperature", "curve_coverage"}
    (line,) = [l for l in axes["episode_return"].get_lines() if l.get_marker() == "o"]
    np.testing.assert_array_equal(line.get_xdata(), [25_000, 50_000, 75_000, 100_000])
    (bars,) = [c for c in axes["episode_return"].collections if isinstance(c, LineCollection)]
    np.testing.assert_allclose([s[0][0] for s in bars.get_segments()], [0, 25_000, 50_000, 75_000])
    (line,) = axes["skill_reward"].get_lines()
    assert len(line.get_xdata()) == 3  # the chunk without updates left out
    assert not any(isinstance(c, LineCollection) for c in axes["curve_coverage"].collections)  # measured at the end
    assert axes["episode_return"].get_xlim()[0] == 0
    assert plots._steps_text(100_000) == "100K" and plots._steps_text(1_500_000) == "1.5M"


def test_curves_take_finer_series_and_sessions(tmp_path, saved):
    episodes = np.arange(1, 501) * 200
    returns = 10 + episodes / 1e4
    sessions = np.arange(10_000, 100_001, 10_000)
    plots.curves_figure(str(tmp_path / "curves.png"), chunk_logs(), keys=("episode_return", "reward_accuracy"),
                        series={"episode_return": (episodes, returns),
                                "reward_accuracy": (sessions, np.linspace(0.6, 0.9, len(sessions)))},
                        session_steps=sessions)
    axes = {a.get_title(): a for a in saved[-1].axes}
    assert set(axes) == {"episode_return", "reward_accuracy"}  # a key only a series carries is drawn too
    fine = [l for l in axes["episode_return"].get_lines() if len(l.get_xdata()) == len(episodes)]
    assert len(fine) == 1
    vertical = [l for l in axes["reward_accuracy"].get_lines()
                if len(l.get_xdata()) == 2 and l.get_xdata()[0] == l.get_xdata()[1]]
    assert len(vertical) == len(sessions)
    assert "feedback session" in legend_texts(axes["episode_return"])
