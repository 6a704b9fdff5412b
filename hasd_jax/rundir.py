"""The run directory: every path of it, its config files and its metric lines, in one place.

    <out>/<env>/<method>/<name>/            a group: one vmapped set of runs (alpha x budget x seed)
      config.json                            resolved config, versions, device, the run table
      checkpoints/                           orbax, the whole vmapped state (hasd_jax/checkpoint.py)
      sharding.json                          only for a group sharded over devices (hasd_jax/sharding.py)
      labeling_live/                         TEACHER=human: the live labeling batches
      experiment_done.json                   written by experiments/ when the group trained to its end
      <run>/config.json                      this run's config (its seed, alpha and budget)
      <run>/metrics.jsonl                    one line per chunk
      <run>/episodes.jsonl                   one line per chunk: the return and cost of each episode end in it
      <run>/eval/rollouts.npz, metrics.json  (eval_sampled/ for sampled actions)
      <run>/plots/skills.png, curves.png, probe.png, frames.png
      <run>/tb/                              --logger tensorboard: the run's TensorBoard event files
      alpha/front.csv, front.png, pick_skills.png   alpha-HaSD: the policy over an alpha grid (`hasd_jax alpha`)
      <run>/labeling/                        a person's labels of the run's rollouts (hasd_jax.labeling)

No other module spells one of these names: they ask a `RunDir` (a group) or a `RunPaths` (a run).
"""
from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import json
import os
import shutil
import threading
from typing import Any, Iterator

from hasd_jax.config import TrainConfig, config_from_dict, variant_label
from hasd_jax.errors import ConfigError
from hasd_jax.methods import get_method

CONFIG = "config.json"
METRICS = "metrics.jsonl"
EPISODES = "episodes.jsonl"
EVAL, EVAL_SAMPLED = "eval", "eval_sampled"
ROLLOUTS = "rollouts.npz"
EVAL_METRICS = "metrics.json"
PLOTS = "plots"
TENSORBOARD = "tb"
ALPHA, ALPHA_FRONT, ALPHA_PICK_SKILLS = "alpha", "front", "pick_skills.png"
CHECKPOINTS = "checkpoints"
SHARDING = "sharding.json"
LABELING, LABELING_LIVE = "labeling", "labeling_live"
EXPERIMENT_DONE = "experiment_done.json"
# Metric keys renamed since metrics.jsonl files were first written: read under their names today.
RENAMED_METRICS = {"alpha_ent": "temperature"}


@contextlib.contextmanager
def atomic_write(path: str) -> Iterator[str]:
    """A temporary name beside `path` to write the file under; when the block ends it becomes `path` in
    one rename, so a reader, or a kill mid-write, never meets half a file. The name keeps `path`'s
    extension (np.savez appends .npz to any other; savefig and imageio choose the format by it) and is
    the process's and thread's own, so concurrent writers of one file never share it. On an error the
    partial file is removed and `path` is left as it was.

        with atomic_write(path) as tmp, open(tmp, "w") as f: ...
        with atomic_write(path) as tmp: np.savez(tmp, ...)
    """
    stem, ext = os.path.splitext(path)
    tmp = f"{stem}.tmp{os.getpid()}-{threading.get_ident()}{ext}"
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_json(path: str, obj: Any) -> None:
    """Write `obj` as indented JSON atomically (`atomic_write`)."""
    with atomic_write(path) as tmp, open(tmp, "w") as f:
        json.dump(obj, f, indent=2, sort_keys=True)


def run_name(cfg: TrainConfig, r: dict) -> str:
    """s<seed>, then _a<alpha> for a method with one run per alpha (HaSD), _b<budget> in a group
    with a budget axis and the variant's settings in a group with variants (_sac.critic_lr=0.001)."""
    return (f"s{r['seed']}" + (f"_a{r['alpha']:g}" if get_method(cfg.method).alpha_axis else "")
            + (f"_b{r['budget']}" if "budget" in r else "")
            + variant_label(tuple(tuple(kv) for kv in r.get("settings", ()))))


@dataclasses.dataclass(frozen=True)
class RunPaths:
    """One run's directory inside a group (or on its own, as the labeling tools take it)."""

    root: str

    @property
    def name(self) -> str:
        return os.path.basename(os.path.normpath(self.root))

    @property
    def config(self) -> str:
        return os.path.join(self.root, CONFIG)

    @property
    def metrics(self) -> str:
        return os.path.join(self.root, METRICS)

    def eval_dir(self, sampled: bool = False) -> str:
        return os.path.join(self.root, EVAL_SAMPLED if sampled else EVAL)

    def rollouts(self, sampled: bool = False) -> str:
        return os.path.join(self.eval_dir(sampled), ROLLOUTS)

    def eval_metrics(self, sampled: bool = False) -> str:
        return os.path.join(self.eval_dir(sampled), EVAL_METRICS)

    def plot(self, name: str) -> str:
        """plots/<name>.png: skills, skills_sampled, curves, probe, frames."""
        return os.path.join(self.root, PLOTS, f"{name}.png")

    @property
    def plots(self) -> str:
        return os.path.join(self.root, PLOTS)

    @property
    def tensorboard(self) -> str:
        """tb/: the run's TensorBoard event files (`--logger tensorboard`)."""
        return os.path.join(self.root, TENSORBOARD)

    @property
    def labeling(self) -> str:
        return os.path.join(self.root, LABELING)

    def has_rollouts(self) -> bool:
        return os.path.isfile(self.rollouts())

    def read_eval(self) -> dict:
        """eval/metrics.json; a missing or unreadable one is a ConfigError naming it."""
        try:
            with open(self.eval_metrics()) as f:
                return json.load(f)
        except (OSError, ValueError) as e:
            raise ConfigError(f"{self.eval_metrics()}: no readable stored evaluation ({e})") from None

    def env_name(self) -> str:
        """The env of this run, from its config.json (or its group's, one level up)."""
        for path in (self.config, os.path.join(os.path.dirname(os.path.abspath(self.root)), CONFIG)):
            if os.path.isfile(path):
                try:
                    with open(path) as f:
                        return str(json.load(f)["config"]["env"])
                except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
                    raise ConfigError(f"corrupt {path}: {type(e).__name__}") from None
        raise ConfigError(f"no {CONFIG} in {self.root} (needed for the env's room)")

    # -- metrics.jsonl: one line per chunk ----------------------------------------------------
    def append_metrics(self, rec: dict) -> None:
        """One line, flushed and synced: a kill loses at most the line being written."""
        with open(self.metrics, "a") as f:
            f.write(json.dumps(rec) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def truncate_metrics(self, last_step: int) -> None:
        """Drop the metric and episode lines logged after the checkpoint being resumed (they are
        recomputed identically)."""
        for path in (self.metrics, self.episodes):
            if not os.path.exists(path):
                continue
            keep = [rec for rec in read_metrics(path) if rec.get("step", 0) <= last_step]
            with atomic_write(path) as tmp, open(tmp, "w") as f:
                f.writelines(json.dumps(rec) + "\n" for rec in keep)

    def read_metrics(self) -> list[dict]:
        return read_metrics(self.metrics)

    @property
    def episodes(self) -> str:
        return os.path.join(self.root, EPISODES)

    def append_episodes(self, rec: dict) -> None:
        """One chunk's episode ends (their env steps, returns and costs), as one line."""
        with open(self.episodes, "a") as f:
            f.write(json.dumps(rec) + "\n")

    def read_episodes(self) -> dict[str, tuple[list, list]]:
        """{"episode_return": (env steps, values), "episode_cost": (...)} over every chunk logged."""
        out: dict[str, tuple[list, list]] = {}
        for rec in read_metrics(self.episodes):
            for key in ("episode_return", "episode_cost"):
                xs, ys = out.setdefault(key, ([], []))
                xs.extend(rec.get("env_step", []))
                ys.extend(rec.get(key, []))
        return out


def read_metrics(path: str) -> list[dict]:
    """Metric lines of a metrics.jsonl, skipping status lines and a last line cut by a kill; renamed
    keys under their names today."""
    if not os.path.exists(path):
        return []
    out = []
    with open(path) as f:
        for line in f:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if "status" not in rec:
                out.append({RENAMED_METRICS.get(k, k): v for k, v in rec.items()})
    return out


@dataclasses.dataclass(frozen=True)
class RunDir:
    """A group's run directory: its config, checkpoints, device record and runs."""

    root: str

    @classmethod
    def of(cls, path: "RunDir | str") -> "RunDir":
        return path if isinstance(path, RunDir) else cls(str(path))

    @classmethod
    def for_group(cls, out: str, cfg: TrainConfig, name: str) -> "RunDir":
        """Where a group of `cfg` named `name` lives under `out`: <out>/<env>/<method>/<name>."""
        return cls(os.path.join(out, cfg.env, cfg.method, name))

    def __fspath__(self) -> str:
        return self.root

    def __str__(self) -> str:
        return self.root

    @property
    def config(self) -> str:
        return os.path.join(self.root, CONFIG)

    @property
    def checkpoints(self) -> str:
        return os.path.join(self.root, CHECKPOINTS)

    @property
    def sharding_record(self) -> str:
        return os.path.join(self.root, SHARDING)

    @property
    def labeling_live(self) -> str:
        return os.path.join(self.root, LABELING_LIVE)

    @property
    def experiment_done(self) -> str:
        return os.path.join(self.root, EXPERIMENT_DONE)

    @property
    def alpha_dir(self) -> str:
        """alpha/: an alpha-HaSD policy evaluated over an alpha grid (`python -m hasd_jax alpha`)."""
        return os.path.join(self.root, ALPHA)

    @property
    def alpha_front_csv(self) -> str:
        return os.path.join(self.alpha_dir, ALPHA_FRONT + ".csv")

    @property
    def alpha_front_png(self) -> str:
        return os.path.join(self.alpha_dir, ALPHA_FRONT + ".png")

    @property
    def alpha_pick_skills(self) -> str:
        return os.path.join(self.alpha_dir, ALPHA_PICK_SKILLS)

    def exists(self) -> bool:
        return os.path.isfile(self.config)

    def has_checkpoints(self) -> bool:
        return os.path.isdir(self.checkpoints)

    def checkpoint_steps(self) -> list[int]:
        """The env steps of the checkpoints written, oldest first (orbax names each folder by its step)."""
        if not self.has_checkpoints():
            return []
        return sorted(int(d) for d in os.listdir(self.checkpoints) if d.isdigit())

    def run(self, name: str) -> RunPaths:
        return RunPaths(os.path.join(self.root, name))

    def runs_with_rollouts(self) -> list[str]:
        """Names of the runs here that have stored rollouts (a group given where one run is asked)."""
        if not os.path.isdir(self.root):
            return []
        return sorted(d for d in os.listdir(self.root) if self.run(d).has_rollouts())

    def runs_with_metrics(self) -> list[str]:
        """Names of the runs here that have a metrics.jsonl."""
        return sorted(d for d in os.listdir(self.root) if os.path.isfile(self.run(d).metrics))

    # -- the config -------------------------------------------------------------------------
    def load(self) -> tuple[TrainConfig, list[dict]]:
        """(config, run table) from config.json; a missing or corrupt one is one ConfigError."""
        if not os.path.isfile(self.config):
            raise ConfigError(f"no run directory at {self.root} (missing {CONFIG})")
        try:
            with open(self.config) as f:
                meta = json.load(f)
            return config_from_dict(meta["config"]), meta["runs"]
        except (json.JSONDecodeError, KeyError, TypeError) as e:
            raise ConfigError(f"corrupt {CONFIG} in {self.root}: {type(e).__name__}: {e}") from None

    def holds(self, cfg: TrainConfig) -> bool:
        """This directory is a group made with exactly `cfg` (a broken or foreign one is not)."""
        try:
            return self.load()[0] == cfg
        except Exception:
            return False

    def write(self, cfg: TrainConfig, table: list[dict], overwrite: bool = False) -> None:
        """Make the directory (replacing an old one only with `overwrite`) and write the group's and
        every run's config.json."""
        if os.path.exists(self.root):
            if not overwrite:
                raise ConfigError(f"run directory {self.root} exists; pass --resume to continue it or "
                                  "--overwrite to replace it")
            shutil.rmtree(self.root)
        os.makedirs(self.root)
        write_json(self.config, {"config": cfg.to_dict(), "runs": [dict(r, name=run_name(cfg, r)) for r in table],
                                 "versions": versions()})
        for r in table:
            run = self.run(run_name(cfg, r))
            os.makedirs(run.root)
            write_json(run.config, {"config": cfg.to_dict(), **r})

    def mark_done(self, steps: int) -> None:
        write_json(self.experiment_done, {"steps": steps})

    def is_done(self) -> bool:
        return os.path.isfile(self.experiment_done)


def new_name() -> str:
    """A group name from the time: YYYYmmdd-HHMMSS."""
    return dt.datetime.now().strftime("%Y%m%d-%H%M%S")


def versions() -> dict:
    """What a group's config.json records of the code and machine it ran on."""
    import flax
    import jax
    import optax

    return {"hasd_jax": code_version(), "jax": jax.__version__, "flax": flax.__version__,
            "optax": optax.__version__, "device": str(jax.devices()[0]), "backend": jax.default_backend()}


def code_version() -> str:
    """The package version and, in a git checkout, its commit: what a checkpoint's state layout
    belongs to."""
    import importlib.metadata
    import subprocess

    try:
        version = importlib.metadata.version("hasd-jax")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=os.path.dirname(__file__),
                                capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return f"{version}+{commit}" if commit else version
