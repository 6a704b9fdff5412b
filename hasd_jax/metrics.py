"""Pure skill metrics of arrays: coverage and alignment of rolled-out skills, the Pareto front and
its hypervolume.

Nothing here trains, rolls out, reads or writes files, or plots: every function takes arrays (and an
env's RoomSpec) and returns numbers, so any saved `rollouts.npz` can be scored again. It sits at the
bottom of the import graph (numpy only); `hasd_jax.rollouts` makes the arrays and
`hasd_jax.evaluate` scores a trained group with these.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

if TYPE_CHECKING:
    from envs_mjx.core import RoomSpec


def coverage_bins(xy: np.ndarray, room: RoomSpec) -> int:
    """Distinct bin_size x bin_size bins visited by any skill at any step."""
    pts = np.asarray(xy, np.float64).reshape(-1, 2)
    cells = np.floor(pts / room.bin_size).astype(np.int64)
    return int(len(np.unique(cells, axis=0)))


def metrics_from_rollouts(r: dict[str, np.ndarray], room: RoomSpec) -> dict[str, float]:
    """coverage, coverage_norm, alignment (mean GT return), alignment_norm, hazard_rate."""
    cov = coverage_bins(r["xy"], room)
    ret = np.asarray(r["gt_reward"], np.float64).sum(-1)
    lo, hi = room.alignment_bounds
    out = {
        "coverage": cov,
        "coverage_norm": cov / room.bins_in_room(),
        "alignment": float(ret.mean()),
        "alignment_norm": float((ret.mean() - lo) / (hi - lo)),
        "alignment_std": float(ret.std()),
        "hazard_rate": float(np.asarray(r["cost"]).mean()),
        "skills_in_hazard": float((np.asarray(r["cost"]).sum(-1) > 0).mean()),
        "num_skills": int(ret.shape[0]),
    }
    if "agent_xy" in r and room.coverage_key == "box":
        out["agent_coverage"] = coverage_bins(r["agent_xy"], room)
    return out


# -------------------------------------------------------------------------------------------
# Pareto front and hypervolume (maximisation of both objectives)
def pareto_mask(points: Sequence[Sequence[float]]) -> np.ndarray:
    """Which points no other point dominates."""
    p = np.asarray(points, np.float64).reshape(-1, 2)
    return np.asarray([not np.any(np.all(p >= q, axis=1) & np.any(p > q, axis=1)) for q in p], bool)


def pareto_front(points: Sequence[Sequence[float]]) -> np.ndarray:
    """Non-dominated points, sorted by the first objective."""
    p = np.asarray(points, np.float64).reshape(-1, 2)
    front = np.unique(p[pareto_mask(p)], axis=0)
    return front[np.argsort(front[:, 0])]


def hypervolume_2d(points: Sequence[Sequence[float]], reference: tuple[float, float] = (0.0, 0.0)) -> float:
    """Exact 2-D hypervolume dominated by `points` above `reference` (both maximised)."""
    p = np.asarray(points, np.float64).reshape(-1, 2)
    p = p[np.all(p > np.asarray(reference), axis=1)]
    if len(p) == 0:
        return 0.0
    front = pareto_front(p)  # ascending x => descending y
    # sweep from the largest x down: each point adds a rectangle to the previous y level
    hv, prev_y = 0.0, reference[1]
    for x, y in front[::-1]:
        if y > prev_y:
            hv += (x - reference[0]) * (y - prev_y)
            prev_y = y
    return float(hv)
