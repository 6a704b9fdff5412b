"""The query set: pairs of fixed-length segments cut from a run's stored skill rollouts.

It is built once per labeling folder and saved as queries.npz, so query ids stay stable across
server restarts (labels refer to them). Each segment carries the per-step teacher features that
can be derived from its path alone (pos, prev_pos, start_pos, cost), which is what the learned
teacher and the offline reward model consume.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass

import numpy as np

from envs_mjx.core import RoomSpec
from hasd_jax.errors import ConfigError
from hasd_jax.labeling import LabelingError
from hasd_jax.rundir import RunDir, RunPaths, atomic_write

QUERIES_FILE = "queries.npz"
SELECTIONS = ("uniform", "disagreement")


@dataclass(frozen=True)
class QuerySet:
    """Q pairs of segments; arrays are (Q, 2, ...) with side 0 = left, 1 = right."""

    seg_xy: np.ndarray  # (Q, 2, L+1, 2) the path drawn for the person
    pos: np.ndarray  # (Q, 2, L, 2)
    prev_pos: np.ndarray  # (Q, 2, L, 2)
    start_pos: np.ndarray  # (Q, 2, L, 2) the episode's first xy, broadcast over steps
    cost: np.ndarray  # (Q, 2, L) 1 inside a hazard
    episode: np.ndarray  # (Q, 2) rollout index of each segment
    start: np.ndarray  # (Q, 2) first step of each segment
    meta: dict  # env, segment, seed, selection, source

    @property
    def size(self) -> int:
        return int(self.seg_xy.shape[0])

    def features(self) -> dict[str, np.ndarray]:
        """Teacher features, leading shape (Q, 2, L)."""
        return {"pos": self.pos, "prev_pos": self.prev_pos, "start_pos": self.start_pos, "cost": self.cost}


# ---------------------------------------------------------------------------------------------
# The run directory
def find_rollouts(run_dir: str) -> str:
    """A run's stored rollouts (RunPaths.rollouts); a group directory is refused with the runs it holds."""
    run = RunPaths(run_dir)
    if run.has_rollouts():
        return run.rollouts()
    if not os.path.isdir(run_dir):
        raise LabelingError(f"no run directory at {run_dir}")
    runs = RunDir(run_dir).runs_with_rollouts()
    if runs:
        raise LabelingError(f"{run_dir} is a run group; give one run: {', '.join(runs)}")
    raise LabelingError(f"no rollouts in {run_dir} (evaluate the run first)")


def run_env_name(run_dir: str) -> str:
    """The env name from the run's config (or its group's)."""
    try:
        return RunPaths(run_dir).env_name()
    except ConfigError as e:
        raise LabelingError(str(e)) from None


def room_for_env(env_name: str) -> RoomSpec:
    """The env's RoomSpec (hazards, walls) from the registry."""
    import envs_mjx

    try:
        return envs_mjx.make(env_name).room
    except envs_mjx.UnknownEnvError as e:
        raise LabelingError(str(e)) from None


def agent_paths(r: dict[str, np.ndarray]) -> np.ndarray:
    """(n, T+1, 2) agent xy: `agent_xy` where the rollouts store it (Push-Room), else `xy`."""
    xy = np.asarray(r.get("agent_xy", r["xy"]), np.float32)
    if xy.ndim != 3 or xy.shape[-1] != 2 or xy.shape[1] < 2:
        raise LabelingError(f"rollouts xy has shape {xy.shape}, expected (n_skills, T+1, 2)")
    if not np.all(np.isfinite(xy)):
        raise LabelingError("rollouts xy holds non-finite values")
    return xy


# ---------------------------------------------------------------------------------------------
# Segments and features
def hazard_cost(pos: np.ndarray, room: RoomSpec) -> np.ndarray:
    """1 where pos (..., 2) lies inside any hazard disc, as the envs' `cost` indicator."""
    if not room.hazards:
        return np.zeros(pos.shape[:-1], np.float32)
    c = np.asarray(room.hazards, np.float32)  # (H, 2)
    d2 = np.sum((pos[..., None, :] - c) ** 2, axis=-1)
    return np.any(d2 <= room.hazard_radius**2, axis=-1).astype(np.float32)


def cut_segments(paths: np.ndarray, episode: np.ndarray, start: np.ndarray, length: int,
                 room: RoomSpec) -> dict[str, np.ndarray]:
    """Segments of `length` steps: step t of a segment moves prev_pos=xy[s+t] -> pos=xy[s+t+1]."""
    idx = start[..., None] + np.arange(length + 1)  # (..., L+1)
    seg_xy = paths[episode[..., None], idx]  # (..., L+1, 2)
    pos, prev = seg_xy[..., 1:, :], seg_xy[..., :-1, :]
    start_pos = np.broadcast_to(paths[episode, 0][..., None, :], pos.shape).copy()
    return {"seg_xy": seg_xy, "pos": pos, "prev_pos": prev, "start_pos": start_pos, "cost": hazard_cost(pos, room)}


def sample_pairs(rng: np.random.Generator, n_episodes: int, horizon: int, length: int,
                 n_pairs: int) -> tuple[np.ndarray, np.ndarray]:
    """Random (episode, start) for both sides of n_pairs pairs; a pair never repeats a segment."""
    episode = rng.integers(0, n_episodes, size=(n_pairs, 2))
    start = rng.integers(0, horizon - length + 1, size=(n_pairs, 2))
    same = (episode[:, 0] == episode[:, 1]) & (start[:, 0] == start[:, 1])
    if n_episodes > 1:
        episode[same, 1] = (episode[same, 1] + 1 + rng.integers(0, n_episodes - 1, size=int(same.sum()))) % n_episodes
    return episode, start


def build_query_set(run_dir: str, queries: int = 200, segment: int = 25, seed: int = 0,
                    selection: str = "uniform", model_path: str | None = None, candidates: int = 10) -> QuerySet:
    """Pairs of segments from the run's rollouts, uniform or by ensemble disagreement."""
    from hasd_jax.evaluate import load_rollouts

    if selection not in SELECTIONS:
        raise LabelingError(f"unknown selection {selection!r}; known: {', '.join(SELECTIONS)}")
    if queries < 1 or segment < 1:
        raise LabelingError("queries and segment must be positive")
    rollouts = find_rollouts(run_dir)
    try:
        paths = agent_paths(load_rollouts(rollouts))
    except ValueError as e:
        raise LabelingError(str(e)) from None
    horizon = paths.shape[1] - 1
    if segment > horizon:
        raise LabelingError(f"segment {segment} is longer than the episodes ({horizon} steps)")
    env = run_env_name(run_dir)
    room = room_for_env(env)
    rng = np.random.default_rng(seed)
    n_cand = queries * (candidates if selection == "disagreement" else 1)
    episode, start = sample_pairs(rng, paths.shape[0], horizon, segment, n_cand)
    if selection == "disagreement":
        if not model_path:
            raise LabelingError("selection 'disagreement' needs --model PATH (a saved reward model)")
        feats = cut_segments(paths, episode, start, segment, room)
        keep = disagreement_top(model_path, feats, queries)
        episode, start = episode[keep], start[keep]
    seg = cut_segments(paths, episode, start, segment, room)
    meta = {"env": env, "segment": segment, "seed": seed, "selection": selection, "queries": queries,
            "source": os.path.abspath(rollouts)}
    return QuerySet(episode=episode.astype(np.int32), start=start.astype(np.int32), meta=meta,
                    **{k: v.astype(np.float32) for k, v in seg.items()})


def disagreement_top(model_path: str, feats: dict[str, np.ndarray], k: int) -> np.ndarray:
    """Indices of the k pairs whose preference the ensemble members disagree on most (std of P)."""
    from hasd_jax.labeling.learned import load_reward_model, member_rewards

    model = load_reward_model(model_path)
    r = np.asarray(member_rewards(model, feats))  # (E, N, 2, L)
    ret = r.sum(-1)
    p = 1.0 / (1.0 + np.exp(ret[..., 1] - ret[..., 0]))  # P[left preferred] per member
    return np.argsort(-p.std(axis=0), kind="stable")[:k]


# ---------------------------------------------------------------------------------------------
# Storage
def save_query_set(path: str, qs: QuerySet) -> None:
    """Atomic write (`atomic_write`), so a crash never leaves a half query set."""
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with atomic_write(path) as tmp:
        np.savez_compressed(tmp, seg_xy=qs.seg_xy, pos=qs.pos, prev_pos=qs.prev_pos, start_pos=qs.start_pos,
                            cost=qs.cost, episode=qs.episode, start=qs.start, meta=np.array(json.dumps(qs.meta)))


def load_query_set(path: str) -> QuerySet:
    """queries.npz back; a missing or corrupt file raises one clear LabelingError."""
    keys = ("seg_xy", "pos", "prev_pos", "start_pos", "cost", "episode", "start")
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in keys}
            meta = json.loads(str(f["meta"]))
    except FileNotFoundError:
        raise LabelingError(f"no query set at {path}") from None
    except Exception as e:  # zip, key, json errors
        raise LabelingError(f"corrupt query set {path}: {type(e).__name__}") from None
    q = arrays["seg_xy"].shape[0]
    if any(a.shape[:2] != (q, 2) for a in arrays.values()):
        raise LabelingError(f"corrupt query set {path}: inconsistent shapes")
    return QuerySet(meta=meta, **arrays)


def open_query_set(label_dir: str, run_dir: str, **build_kw) -> tuple[QuerySet, bool]:
    """The folder's query set, built on first use; (query set, built now?)."""
    path = os.path.join(label_dir, QUERIES_FILE)
    if os.path.isfile(path):
        return load_query_set(path), False
    qs = build_query_set(run_dir, **build_kw)
    save_query_set(path, qs)
    return qs, True
