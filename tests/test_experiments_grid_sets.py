"""The grid experiments (skill sets, Pareto, feedback budget, query selection) at smoke scale:
CSVs with one row per run, a hypervolume per (setting, seed), figures, and run groups shared
between experiments instead of retrained."""
import csv
import os

from experiments import nav2d


def _run(tmp_path, name):
    res = tmp_path / name
    assert nav2d.main([name, "--scale", "smoke", "--results", str(res), "--runs", str(tmp_path / "runs")]) == 0
    for f in ("metrics.csv", "figure.png", "command.txt"):
        assert os.path.isfile(res / f), f
    return res, list(csv.DictReader(open(res / "metrics.csv")))


def _groups(tmp_path):
    root = tmp_path / "runs" / "experiments" / "smoke"
    return sorted(str(p.parent.relative_to(root)) for p in root.glob("*/*/*/config.json"))


def test_skill_sets_then_pareto_reuses_the_trained_methods(tmp_path):
    _, rows = _run(tmp_path, "nav2d_skill_sets")
    assert [r["method"] for r in rows] == list(nav2d.ALL_METHODS)
    before = _groups(tmp_path)
    _, rows = _run(tmp_path, "nav2d_pareto")
    after = _groups(tmp_path)
    assert set(after) - set(before) == {"nav2d/ahasd/ahasd"}  # only alpha-HaSD was trained anew
    points = [r for r in rows if r["tag"] != "all"]
    assert {r["label"] for r in points} >= set(nav2d.ALL_METHODS) | {"a-HaSD 0", "a-HaSD 1"}
    hv = float(next(r for r in rows if r["tag"] == "all")["hypervolume"])
    best = max(float(r["alignment_norm"]) * float(r["coverage_norm"]) for r in points
               if float(r["alignment_norm"]) > 0 and float(r["coverage_norm"]) > 0)
    assert best <= hv + 1e-9  # the front dominates every single point's rectangle
