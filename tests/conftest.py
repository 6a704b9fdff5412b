import os
import warnings

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=true")
os.environ.setdefault("JAX_PLATFORMS", "cpu")
warnings.filterwarnings("ignore")


import csv  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture
def smoke_experiment(tmp_path):
    """Run one experiment at smoke scale into tmp_path; returns (results dir, metrics.csv rows)."""
    from experiments import nav2d

    def run(name):
        res = tmp_path / name
        assert nav2d.main([name, "--scale", "smoke", "--results", str(res), "--runs", str(tmp_path / "runs")]) == 0
        for f in ("metrics.csv", "figure.png", "command.txt"):
            assert os.path.isfile(res / f), f
        return res, list(csv.DictReader(open(res / "metrics.csv")))

    return run


@pytest.fixture
def smoke_groups(tmp_path):
    """The run groups the smoke experiments trained so far (env/method/tag), sorted."""
    def groups():
        root = tmp_path / "runs" / "experiments" / "smoke"
        return sorted(str(p.parent.relative_to(root)) for p in root.glob("*/*/*/config.json"))

    return groups
