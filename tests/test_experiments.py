"""The paper's experiments run end to end at smoke scale and write CSV, figure and command."""
import csv
import os

import pytest

from experiments import nav2d


@pytest.mark.parametrize("name", ["nav2d_alpha", "nav2d_alpha_generalisation", "nav2d_conflicting"])
def test_experiment_smoke(tmp_path, name):
    res = tmp_path / "results"
    assert nav2d.main([name, "--scale", "smoke", "--results", str(res), "--runs", str(tmp_path / "runs")]) == 0
    for f in ("metrics.csv", "figure.png", "command.txt"):
        assert os.path.isfile(res / f), f
    rows = list(csv.DictReader(open(res / "metrics.csv")))
    alphas = {float(r["alpha"]) for r in rows}
    if name == "nav2d_alpha":
        assert alphas == {0.0, 0.1, 0.2, 0.5, 1.0}
    elif name == "nav2d_alpha_generalisation":
        assert {r["kind"] for r in rows} == {"seen", "interpolation", "extrapolation"} and -1.0 in alphas
    else:
        assert {r["preference"] for r in rows} == {"nav2d_north_east", "nav2d_stack3"}
    assert all(0 <= float(r["coverage_norm"]) <= 1.2 for r in rows)


def test_unknown_experiment_is_rejected():
    with pytest.raises(SystemExit):
        nav2d.main(["nav2d_everything"])
