"""The feedback-budget grid experiments (budget, query selection) at smoke scale:
CSVs with one row per run, a hypervolume per (setting, seed), figures, and run groups shared
between experiments instead of retrained."""
import csv

from experiments import nav2d


def test_budget_then_query_selection_share_uniform_runs(smoke_experiment, smoke_groups, tmp_path):
    res, rows = smoke_experiment("nav2d_budget")
    # the whole grid in one vmapped group per method
    assert set(smoke_groups()) == {f"nav2d/{m}/{m}_uniform_b40-160" for m in ("hasd", "smerl_pbrl", "ahasd")}
    hv = list(csv.DictReader(open(res / "hypervolume.csv")))
    assert {(r["method"], int(r["budget"])) for r in hv} == {(m, b) for m in ("hasd", "smerl_pbrl", "ahasd")
                                                           for b in nav2d.SMOKE_BUDGETS}
    assert all(float(r["hypervolume"]) >= 0 for r in hv)
    assert (res / "hypervolume.png").is_file() and (res / "figure.png").is_file()
    assert {int(r["budget"]) for r in rows} == set(nav2d.SMOKE_BUDGETS)
    # the groups' stored evaluations give the same table, budgets included, without training
    stored = tmp_path / "stored"
    assert nav2d.main(["nav2d_budget", "--scale", "smoke", "--results", str(stored), "--runs", str(tmp_path / "runs"),
                       "--stored-evals"]) == 0
    assert list(csv.DictReader(open(stored / "metrics.csv"))) == rows
    assert list(csv.DictReader(open(stored / "hypervolume.csv"))) == hv
    before = set(smoke_groups())
    res, rows = smoke_experiment("nav2d_query_selection")
    new = set(smoke_groups()) - before
    # one group per selection rule with both budgets on its run axis; the uniform one is nav2d_budget's
    assert new == {f"nav2d/hasd/hasd_{s}_b40-160" for s in ("disagreement", "entropy")}
    assert {r["selection"] for r in rows} == {"uniform", "disagreement", "entropy"}
    assert {(r["selection"], int(r["budget"])) for r in rows} == {(s, b) for s in ("uniform", "disagreement", "entropy")
                                                                  for b in nav2d.SMOKE_BUDGETS}
    assert all(r["run"].endswith(f"_b{r['budget']}") for r in rows)
