import os
import tempfile
import warnings

from tests.reference import PORTABLE_XLA_FLAGS

os.environ["XLA_FLAGS"] = f"{PORTABLE_XLA_FLAGS} {os.environ.get('XLA_FLAGS', '--xla_cpu_multi_thread_eigen=true')}"
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Many tests compile the same programs (the smoke experiments share configs; every Nav2D group has the
# same evaluation rollout): XLA's persistent cache lets the second compile load the first one's
# executable. Keyed by program, flags and versions, so it never changes a result; subprocesses
# (the SIGKILL resume test) inherit it through these variables.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR",
                      os.path.join(tempfile.gettempdir(), f"hasd-jax-test-xla-cache-{os.getuid()}"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "1")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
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
