"""Every experiment of the paper by name: the function that runs its command line, its scales and
the files it writes under results/<name>/<scale>[_<k>k]/ (beside command.txt, the exact command);
and the two that read the committed results instead of training: `report` (docs/results.md, what
`make report` runs) and `paper_claims` (the paper's claims against them).

    python -m experiments NAME --scale smoke|quick|fast|paper [its flags]     (make experiment NAME=...)
    python -m experiments --list
"""
from __future__ import annotations

import dataclasses
import sys
from typing import Callable

from experiments import (downstream, nav2d, nav2d_collapse, nav2d_scale, paper_claims, random_start_reward, report,
                         rooms)
from experiments.common import PRESET_SCALES

Command = Callable[[list[str], str], int]  # (argv starting with the name, prog) -> exit code


@dataclasses.dataclass(frozen=True)
class Experiment:
    name: str
    run: Command  # its command line
    scales: tuple[str, ...]  # none: it reads the committed results and trains nothing
    outputs: tuple[str, ...]  # files under its results folder, command.txt aside (report: the file it writes)
    summary: str


_FIGURE = ("metrics.csv", "figure.png")
_HYPERVOLUME = _FIGURE + ("hypervolume.csv", "hypervolume.png")
_TESTBED = nav2d_collapse.TESTBED_SCALES

EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (
    Experiment("nav2d_skill_sets", nav2d.nav2d_skill_sets, PRESET_SCALES, _FIGURE,
               "the skills of every method on Nav2D"),
    Experiment("nav2d_alpha", nav2d.nav2d_alpha, PRESET_SCALES, _FIGURE,
               "alpha-HaSD's skills at each alpha of its set"),
    Experiment("nav2d_alpha_generalisation", nav2d.nav2d_alpha_generalisation, PRESET_SCALES, _FIGURE,
               "alpha-HaSD at alphas it was not trained on (interpolation, extrapolation)"),
    Experiment("nav2d_pareto", nav2d.nav2d_pareto, PRESET_SCALES, _FIGURE,
               "every method against alpha-HaSD's Pareto front"),
    Experiment("nav2d_budget", nav2d.nav2d_budget, PRESET_SCALES, _HYPERVOLUME,
               "hypervolume against the feedback budget"),
    Experiment("nav2d_query_selection", nav2d.nav2d_query_selection, PRESET_SCALES, _HYPERVOLUME,
               "uniform, disagreement and entropy query selection against the budget"),
    Experiment("nav2d_conflicting", nav2d.nav2d_conflicting, PRESET_SCALES, _FIGURE,
               "alpha-HaSD with preferences that conflict with diversity (north-east, L-shape)"),
    Experiment("nav2d_downstream", downstream.main, downstream.DOWNSTREAM_SCALES,
               ("metrics.csv", "summary.csv", "figure.png", "config.json"),
               "goal reaching with a meta-controller over each method's frozen skills (the paper's table)"),
    Experiment("nav2d_random_start_reward", random_start_reward.main, PRESET_SCALES, ("metrics.csv", "summary.csv"),
               "why r_psi learns the hazards weakly from random starts"),
    Experiment("nav2d_collapse", nav2d_collapse.main, _TESTBED,
               ("metrics.csv", "ablation.csv", "ablation.md", "figure.png", "probes.png"),
               "HaSD's skill collapse, one cause at a time, with the collapse probe"),
    Experiment("nav2d_scale", nav2d_scale.main, _TESTBED,
               ("metrics.csv", "table.csv", "table.md", "checks.csv", "figure.png", "front.png"),
               "what alpha means under each reading of the reward scale (hasd_jax/reward_scale.py)"),
    Experiment("hazard_room_pareto", rooms.hazard_room_pareto, PRESET_SCALES,
               ("metrics.csv", "hypervolume.csv", "figure.png"),
               "Hazard-Room per robot: LSD, HaSD, alpha-HaSD and SMERL+PbRL on the Pareto front"),
    Experiment("push_room_box_coverage", rooms.push_room_box_coverage, PRESET_SCALES,
               ("metrics.csv", "box_coverage.csv", "figure.png"),
               "Push-Room per robot: the box coverage of LSD's and HaSD's skills"),
    Experiment("report", report.main, (), ("docs/results.md",),
               "docs/results.md from the committed results/*/*/ (make report; --check, --manifest FOLDER)"),
    Experiment("paper_claims", paper_claims.main, (), (), "the paper's claims against the committed results, as a table"),
)}


def listing() -> str:
    """One line per experiment: its name, scales and summary."""
    width = max(map(len, EXPERIMENTS))
    return "\n".join(f"{e.name:<{width}}  {'|'.join(e.scales) or '(reads results/)':<28}  {e.summary}"
                     for e in EXPERIMENTS.values())


def main(argv: list[str] | None = None, prog: str = "experiments") -> int:
    """Run the experiment `argv[0]` names with the rest of `argv` as its flags."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "--list"):
        print(f"usage: python -m {prog} NAME [--scale SCALE] [flags; NAME --help lists them]\n\n{listing()}")
        return 0 if argv else 2
    if argv[0] not in EXPERIMENTS:
        print(f"error: unknown experiment {argv[0]!r}; known: {', '.join(EXPERIMENTS)}", file=sys.stderr)
        return 2
    return EXPERIMENTS[argv[0]].run(argv, prog)
