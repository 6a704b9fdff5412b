"""Wall-clock to reach a reference preset's skill quality, from learning curves (e.g. the fast preset against paper).

Each group must have been trained with `--set curve_skills=N`, so every chunk's metrics.jsonl line
carries `curve_coverage`, `curve_alignment_norm`, `train_s` (cumulative training seconds, compiles
excluded) and `compile_s` (the compiles, reported beside it). The target of a run is the reference
group's same-named run at its last line; a group reaches it at the first line whose coverage is
within `--tolerance` of the target's and whose alignment_norm is too (or above). Writes curves.csv, time_to_quality.csv and curves.png.

    python -m benchmarks.time_to_quality --groups fast=runs/nav2d/hasd/fast paper=runs/nav2d/hasd/paper \\
        --reference paper --out results/nav2d_fast_vs_paper/fast-paper_96k-72k_1s_h200
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Sequence

from experiments.common import write_csv
from hasd_jax import plots
from hasd_jax.rundir import RunDir, RunPaths

CURVE_KEYS = ("step", "train_s", "curve_coverage", "curve_alignment_norm")


def read_curve(run_dir: str) -> list[dict]:
    """The curve lines of one run (lines without curve metrics, e.g. status lines, are skipped)."""
    run = RunPaths(run_dir)
    path = run.metrics
    if not os.path.exists(path):
        raise ValueError(f"no metrics in {run_dir}")
    out = [{**{k: rec[k] for k in CURVE_KEYS}, "compile_s": rec.get("compile_s", 0.0)}
           for rec in run.read_metrics() if all(k in rec for k in CURVE_KEYS)]
    if not out:
        raise ValueError(f"{path} has no learning-curve lines: train with --set curve_skills=N")
    return out


def reached(curve: Sequence[dict], target: dict, tolerance: float) -> dict | None:
    """First line of `curve` within `tolerance` (relative) of the target's coverage and alignment."""
    for rec in curve:
        if (rec["curve_coverage"] >= (1 - tolerance) * target["curve_coverage"]
                and rec["curve_alignment_norm"] >= (1 - tolerance) * target["curve_alignment_norm"]):
            return rec
    return None


def runs_of(group: str) -> list[str]:
    return RunDir(group).runs_with_metrics()


def compare(groups: dict[str, str], reference: str, tolerance: float = 0.1) -> tuple[list[dict], list[dict]]:
    """(curve rows, time-to-quality rows) for every run present in the reference group."""
    if reference not in groups:
        raise ValueError(f"reference {reference!r} is not one of the groups {sorted(groups)}")
    curves = {g: {r: read_curve(os.path.join(path, r)) for r in runs_of(path)} for g, path in groups.items()}
    curve_rows = [{"group": g, "run": r, **rec} for g, runs in curves.items() for r, c in runs.items() for rec in c]
    ttq = []
    for run, ref_curve in curves[reference].items():
        target = ref_curve[-1]
        t_ref = reached(ref_curve, target, tolerance)
        for g, runs in curves.items():
            if run not in runs:
                continue
            hit = reached(runs[run], target, tolerance)
            ttq.append({
                "group": g, "run": run, "target_step": target["step"],
                "target_coverage": target["curve_coverage"], "target_alignment_norm": target["curve_alignment_norm"],
                "reached_step": hit["step"] if hit else None, "reached_train_s": hit["train_s"] if hit else None,
                "final_step": runs[run][-1]["step"], "final_coverage": runs[run][-1]["curve_coverage"],
                "final_alignment_norm": runs[run][-1]["curve_alignment_norm"], "final_train_s": runs[run][-1]["train_s"],
                "compile_s": runs[run][-1]["compile_s"],
                "speedup_vs_reference": (t_ref["train_s"] / hit["train_s"]) if hit and t_ref else None,
            })
    return curve_rows, ttq


def curves_figure(path: str, curve_rows: list[dict]) -> None:
    """Coverage against training seconds and against env steps, one panel pair per run."""
    import matplotlib.pyplot as plt

    runs = sorted({r["run"] for r in curve_rows})
    groups = sorted({r["group"] for r in curve_rows})
    fig, axes = plt.subplots(len(runs), 2, figsize=(8, 2.8 * len(runs)), squeeze=False)
    for i, run in enumerate(runs):
        for g in groups:
            rows = [r for r in curve_rows if r["run"] == run and r["group"] == g]
            if not rows:
                continue
            axes[i, 0].plot([r["train_s"] for r in rows], [r["curve_coverage"] for r in rows], "o-", ms=3, label=g)
            axes[i, 1].plot([r["step"] for r in rows], [r["curve_coverage"] for r in rows], "o-", ms=3, label=g)
        axes[i, 0].set_xlabel("training seconds (compiles excluded)")
        axes[i, 1].set_xlabel("env steps")
        for ax in axes[i]:
            ax.set_ylabel(f"{run}: coverage (bins)")
        axes[i, 0].legend(fontsize=8)
    fig.tight_layout()
    plots._save(fig, path)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--groups", nargs="+", required=True, help="name=group_dir ...")
    p.add_argument("--reference", required=True, help="the group whose last line is the target")
    p.add_argument("--tolerance", type=float, default=0.1)
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    try:
        groups = dict(g.split("=", 1) for g in a.groups)
    except ValueError:
        p.error("--groups takes name=group_dir pairs")
    if not (0 <= a.tolerance < 1) or math.isnan(a.tolerance):
        p.error("--tolerance must be in [0, 1)")
    try:
        curve_rows, ttq = compare(groups, a.reference, a.tolerance)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    write_csv(os.path.join(a.out, "curves.csv"), curve_rows)
    write_csv(os.path.join(a.out, "time_to_quality.csv"), ttq)
    curves_figure(os.path.join(a.out, "curves.png"), curve_rows)
    for row in ttq:
        print(json.dumps(row))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
