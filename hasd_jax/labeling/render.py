"""Segment images: the path over the room with its hazards, as the paper showed them to people."""
from __future__ import annotations

import os
import threading

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from envs_mjx.core import RoomSpec  # noqa: E402
from hasd_jax.plots import draw_room  # noqa: E402
from hasd_jax.rundir import atomic_write  # noqa: E402

_LOCK = threading.Lock()  # Agg is not re-entrant across threads for shared font caches
COLOR = {"left": "tab:blue", "right": "tab:orange"}


def render_segment(path: str, seg_xy: np.ndarray, start_pos: np.ndarray, room: RoomSpec, side: str,
                   size_in: float = 3.2, dpi: int = 100) -> None:
    """One PNG: the segment (circle = its start, triangle = its end), x = the episode's start.

    Uses a bare Figure (no pyplot state), written with `atomic_write` (a temporary name of the
    thread's own, then renamed), so concurrent requests for the same image never see a half-written file.
    """
    fig = Figure(figsize=(size_in, size_in), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.02, 0.02, 0.96, 0.96))
    draw_room(ax, room, units=False)
    ax.set_frame_on(False)
    c = COLOR.get(side, "tab:blue")
    ax.plot(seg_xy[:, 0], seg_xy[:, 1], color=c, lw=2.2, solid_capstyle="round")
    ax.plot(seg_xy[0, 0], seg_xy[0, 1], "o", color=c, ms=7, mec="k", mew=0.8)
    d = seg_xy[-1] - seg_xy[-2]
    ang = np.degrees(np.arctan2(d[1], d[0])) - 90.0 if np.hypot(*d) > 1e-9 else 0.0
    ax.plot(seg_xy[-1, 0], seg_xy[-1, 1], marker=(3, 0, ang), color=c, ms=10, mec="k", mew=0.8)
    ax.plot(start_pos[0], start_pos[1], "x", color="k", ms=8, mew=2)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with atomic_write(path) as tmp, _LOCK:
        fig.savefig(tmp, dpi=dpi)
