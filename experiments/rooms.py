"""The paper's Safety-Gymnasium experiments: `python -m experiments NAME --scale smoke|quick|fast|paper`.

- `hazard_room_pareto`: per robot, LSD, HaSD and alpha-HaSD (one point per alpha), and SMERL+PbRL on
  Point only (as the paper, "to minimise experimental workload"), as points (alignment_norm,
  coverage_norm) with the approximate front and its hypervolume per robot.
- `push_room_box_coverage`: LSD vs HaSD per robot, the box's coverage (0.1 x 0.1 bins the box
  visits in 1000 skills), mean and spread over seeds.

LSD is the alpha = 0 run of the HaSD group: r = 0 * r_psi + r_DSD is LSD's reward exactly (the
unused reward model only draws other random numbers), so LSD and HaSD train as one vmapped program,
which on a GPU costs about one run's time. Rows say `method=lsd` for it.

Each writes results/<name>/<scale>/: metrics.csv (one row per run and alpha), hypervolume.csv
(hazard_room_pareto) or box_coverage.csv (push_room_box_coverage), figure.png and command.txt.
Run groups live under <runs>/experiments/<scale>/ and are reused (experiments/common.py).
"""
from __future__ import annotations

import dataclasses
import os
import sys
from typing import Any

import numpy as np

from envs_mjx.rooms.room import ROBOTS
from experiments import common
from experiments.common import PRESET_SCALES, prepare_results, scale_config, train_eval, write_csv
from hasd_jax import metrics, plots

HASD_ALPHA = 0.2  # HaSD's fixed alpha (the paper's Nav2D value; it states none for the rooms)
# CPU-sized runs for the tests: a few thousand env steps, tiny nets, two feedback sessions.
ROOM_SMOKE = {"steps": 3200, "num_envs": 4, "chunk": 1600, "eval_skills": 8, "buffer_size": 20_000,
              "sac.learning_starts": 800, "feedback.start": 1600, "feedback.frequency": 800, "feedback.sessions": 2,
              "feedback.queries": 8, "sac.hidden": (32, 32), "skill.phi_hidden": (32, 32),
              "feedback.hidden": (32, 32)}
# Push-Room's episodes are 400 steps (1600 env steps at 4 envs) and sessions fall on episode ends.
PUSH_ROOM_SMOKE = {"steps": 4800, "feedback.frequency": 1600}


def room_config(scale: str, env: str, method: str, seeds: int, steps: int | None = None, **overrides: Any):
    """The scale's preset for one room x robot (smoke: the quick preset shrunk to ROOM_SMOKE)."""
    smoke = {**ROOM_SMOKE, **PUSH_ROOM_SMOKE} if env.startswith("push_room") else ROOM_SMOKE
    return scale_config(scale, env, method, seeds, steps, smoke=smoke, **overrides)


@dataclasses.dataclass(frozen=True)
class RoomGroups:
    """The run groups of one room experiment: each robot's, under <runs>/experiments/<scale>/."""
    out: str
    robots: tuple[str, ...]
    scale: str
    seeds: int
    steps: int | None = None

    def rows(self, tag: str, env: str, method: str, **overrides: Any) -> list[dict]:
        return train_eval(self.out, tag, room_config(self.scale, env, method, self.seeds, self.steps, **overrides))

    def lsd_and_hasd(self, env: str) -> list[dict]:
        """One HaSD group at alpha 0 and HASD_ALPHA; its alpha = 0 run is LSD (same reward), labelled so."""
        rows = self.rows("lsd_hasd", env, "hasd", alphas=(0.0, HASD_ALPHA))
        for r in rows:
            if r["method"] == "hasd" and r["alpha"] == 0.0:
                r["method"] = "lsd"
        return rows


def hazard_room_rows(g: RoomGroups) -> tuple[list[dict], list[dict]]:
    """Per robot: LSD and HaSD, alpha-HaSD, SMERL+PbRL on Point; the rows and each seed's hypervolume."""
    rows, hv_rows = [], []
    for robot in g.robots:
        env = f"hazard_room_{robot}"
        got = g.lsd_and_hasd(env) + g.rows("ahasd", env, "ahasd")
        if robot == "point":
            got += g.rows("smerl_pbrl", env, "smerl_pbrl")
        for r in got:
            r["robot"] = robot
            r["label"] = r["method"] if r["method"] != "ahasd" else f"a-HaSD {r['alpha']:g}"
        rows += got
        for seed in sorted({r["seed"] for r in got}):
            pts = [(r["alignment_norm"], r["coverage_norm"]) for r in got if r["seed"] == seed]
            hv_rows.append({"robot": robot, "seed": seed, "hypervolume": metrics.hypervolume_2d(pts)})
    return rows, hv_rows


def push_room_rows(g: RoomGroups) -> tuple[list[dict], list[dict]]:
    """Per robot: LSD and HaSD; the rows and the box coverage of each method over seeds."""
    rows, summary = [], []
    for robot in g.robots:
        got = [dict(r, robot=robot) for r in g.lsd_and_hasd(f"push_room_{robot}")]
        rows += got
        for m in ("lsd", "hasd"):
            cov = np.array([r["coverage"] for r in got if r["method"] == m], float)
            summary.append({"robot": robot, "method": m, "seeds": len(cov), "box_coverage_mean": cov.mean(),
                            "box_coverage_min": cov.min(), "box_coverage_max": cov.max()})
    return rows, summary


def pareto_panels(path: str, rows: list[dict], hv_rows: list[dict]) -> None:
    """One Pareto panel per robot: every run's point, the front over all of them, mean hypervolume."""
    import matplotlib.pyplot as plt

    robots = list(dict.fromkeys(r["robot"] for r in rows))
    fig, axes = plt.subplots(1, len(robots), figsize=(4 * len(robots), 3.6), squeeze=False)
    for ax, robot in zip(axes[0], robots):
        rr = [r for r in rows if r["robot"] == robot]
        for lab in dict.fromkeys(r["label"] for r in rr):
            pts = [(r["alignment_norm"], r["coverage_norm"]) for r in rr if r["label"] == lab]
            ax.scatter(*zip(*pts), label=str(lab), s=22)
        front = metrics.pareto_front([(r["alignment_norm"], r["coverage_norm"]) for r in rr])
        ax.plot(front[:, 0], front[:, 1], "k--", lw=1)
        hv = np.mean([h["hypervolume"] for h in hv_rows if h["robot"] == robot])
        ax.set_title(f"Hazard-Room {robot} (HV {hv:.3f} per seed)", fontsize=9)
        ax.set_xlabel("alignment (normalised)")
        ax.set_ylabel("coverage (normalised)")
        ax.legend(fontsize=6)
    fig.tight_layout()
    plots._save(fig, path)


def box_coverage_bars(path: str, summary: list[dict]) -> None:
    import matplotlib.pyplot as plt

    robots = list(dict.fromkeys(s["robot"] for s in summary))
    fig, ax = plt.subplots(figsize=(1.6 * len(robots) + 2, 3.4))
    x = np.arange(len(robots))
    for i, m in enumerate(("lsd", "hasd")):
        s = [next(v for v in summary if v["robot"] == rb and v["method"] == m) for rb in robots]
        mean = np.array([v["box_coverage_mean"] for v in s])
        err = np.array([[v["box_coverage_mean"] - v["box_coverage_min"] for v in s],
                        [v["box_coverage_max"] - v["box_coverage_mean"] for v in s]])
        ax.bar(x + (i - 0.5) * 0.38, mean, 0.38, yerr=err, capsize=3, label=m.upper() if m == "lsd" else "HaSD")
    ax.set_xticks(x, robots)
    ax.set_ylabel("box coverage (0.1 x 0.1 bins)")
    ax.set_title("Push-Room: box coverage of the skill set (min-max over seeds)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    plots._save(fig, path)


def hazard_room_pareto(argv: list[str] | None = None, prog: str = "experiments") -> int:
    groups, results = _room_command("hazard_room_pareto", argv, prog)
    rows, hv_rows = hazard_room_rows(groups)
    pareto_panels(os.path.join(results, "figure.png"), rows, hv_rows)
    write_csv(os.path.join(results, "hypervolume.csv"), hv_rows)
    return _wrote(results, rows)


def push_room_box_coverage(argv: list[str] | None = None, prog: str = "experiments") -> int:
    groups, results = _room_command("push_room_box_coverage", argv, prog)
    rows, summary = push_room_rows(groups)
    box_coverage_bars(os.path.join(results, "figure.png"), summary)
    write_csv(os.path.join(results, "box_coverage.csv"), summary)
    return _wrote(results, rows)


ROOM_COMMANDS = (hazard_room_pareto, push_room_box_coverage)


def main(argv: list[str] | None = None, prog: str = "experiments") -> int:
    """`python -m experiments.rooms NAME [flags]`: the command of NAME, one of ROOM_COMMANDS."""
    return common.module_command(argv, prog, ROOM_COMMANDS)


def _room_command(name: str, argv: list[str] | None, prog: str) -> tuple[RoomGroups, str]:
    """A room experiment's command line, the shared flags and --robots: its groups and results folder."""
    argv = common.own_argv(name, argv)
    p = common.parser(name, __doc__, prog, PRESET_SCALES,
                      steps_help="env steps per run instead of the preset's",
                      results_help="default: results/<name>/<scale>[_<k>k]")
    p.add_argument("--robots", default=None, help=f"comma-separated, default: all ({','.join(ROBOTS)}); smoke: point")
    a = p.parse_args(argv[1:])
    robots = tuple(a.robots.split(",")) if a.robots else (("point",) if a.scale == "smoke" else ROBOTS)
    bad = [r for r in robots if r not in ROBOTS]
    if bad:
        p.error(f"unknown robot {bad[0]!r}; choose from {', '.join(ROBOTS)}")
    seeds, results = prepare_results(p, a, prog, argv)
    return RoomGroups(os.path.join(a.runs, "experiments", a.scale), robots, a.scale, seeds, a.steps), results


def _wrote(results: str, rows: list[dict]) -> int:
    write_csv(os.path.join(results, "metrics.csv"), rows)
    print(f"wrote {results}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
