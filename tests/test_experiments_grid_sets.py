"""The grid experiments (skill sets, Pareto, feedback budget, query selection) at smoke scale:
CSVs with one row per run, a hypervolume per (setting, seed), figures, and run groups shared
between experiments instead of retrained."""

from experiments import nav2d


def test_skill_sets_then_pareto_reuses_the_trained_methods(smoke_experiment, smoke_groups):
    _, rows = smoke_experiment("nav2d_skill_sets")
    assert [r["method"] for r in rows] == list(nav2d.ALL_METHODS)
    before = smoke_groups()
    _, rows = smoke_experiment("nav2d_pareto")
    after = smoke_groups()
    assert set(after) - set(before) == {"nav2d/ahasd/ahasd"}  # only alpha-HaSD was trained anew
    points = [r for r in rows if r["tag"] != "all"]
    assert {r["label"] for r in points} >= set(nav2d.ALL_METHODS) | {"a-HaSD 0", "a-HaSD 1"}
    hv = float(next(r for r in rows if r["tag"] == "all")["hypervolume"])
    best = max(float(r["alignment_norm"]) * float(r["coverage_norm"]) for r in points
               if float(r["alignment_norm"]) > 0 and float(r["coverage_norm"]) > 0)
    assert best <= hv + 1e-9  # the front dominates every single point's rectangle
