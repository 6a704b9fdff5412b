"""The feedback-budget grid experiments (budget, query selection) at smoke scale:
CSVs with one row per run, a hypervolume per (setting, seed), figures, and run groups shared
between experiments instead of retrained."""
import csv

from experiments import nav2d


def test_budget_then_query_selection_share_uniform_runs(smoke_experiment, smoke_groups):
    res, rows = smoke_experiment("nav2d_budget")
    hv = list(csv.DictReader(open(res / "hypervolume.csv")))
    assert {(r["method"], int(r["budget"])) for r in hv} == {(m, b) for m in ("hasd", "smerl_pbrl", "ahasd")
                                                           for b in nav2d.SMOKE_BUDGETS}
    assert all(float(r["hypervolume"]) >= 0 for r in hv)
    assert (res / "hypervolume.png").is_file() and (res / "figure.png").is_file()
    assert {int(r["budget"]) for r in rows} == set(nav2d.SMOKE_BUDGETS)
    before = set(smoke_groups())
    res, rows = smoke_experiment("nav2d_query_selection")
    new = set(smoke_groups()) - before
    assert new == {f"nav2d/hasd/hasd_{s}_b{b}" for s in ("disagreement", "entropy") for b in nav2d.SMOKE_BUDGETS}
    assert {r["selection"] for r in rows} == {"uniform", "disagreement", "entropy"}
