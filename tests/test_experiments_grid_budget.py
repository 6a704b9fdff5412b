"""The feedback-budget grid experiments (budget, query selection) at smoke scale:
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


def test_budget_then_query_selection_share_uniform_runs(tmp_path):
    res, rows = _run(tmp_path, "nav2d_budget")
    hv = list(csv.DictReader(open(res / "hypervolume.csv")))
    assert {(r["method"], int(r["budget"])) for r in hv} == {(m, b) for m in ("hasd", "smerl_pbrl", "ahasd")
                                                           for b in nav2d.SMOKE_BUDGETS}
    assert all(float(r["hypervolume"]) >= 0 for r in hv)
    assert {int(r["budget"]) for r in rows} == set(nav2d.SMOKE_BUDGETS)
    before = set(_groups(tmp_path))
    res, rows = _run(tmp_path, "nav2d_query_selection")
    new = set(_groups(tmp_path)) - before
    assert new == {f"nav2d/hasd/hasd_{s}_b{b}" for s in ("disagreement", "entropy") for b in nav2d.SMOKE_BUDGETS}
    assert {r["selection"] for r in rows} == {"uniform", "disagreement", "entropy"}
