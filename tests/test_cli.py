"""Bad input gets one clear line and exit code 2, and writes nothing."""
import os
import subprocess
import sys

import pytest

CASES = [
    (["train", "--env", "nav3d"], "unknown env"),
    (["train", "--method", "ppo"], "unknown method"),
    (["train", "--alphas", "-0.5"], "alpha must be >= 0"),
    (["train", "--alphas", "a,b"], "comma-separated numbers"),
    (["train", "--alphas", "0.1,,0.2"], "an empty item"),
    (["train", "--steps", "abc"], "--steps must be an integer, got 'abc'"),
    (["train", "--logger", "wandb"], "unknown logger"),
    (["train", "--preset", "huge"], "unknown preset"),
    (["train", "--budgets", "0,40"], "budgets must be positive integers, got 0"),
    (["train", "--budgets", "40,1e2"], "budgets must be comma-separated integers"),
    (["train", "--method", "lsd", "--budgets", "40"], "budgets apply to methods with a reward model"),
    (["train", "--set", "budgets=(40,)"], "pass --budgets"),
    (["train", "--steps", "0"], "steps must be a positive integer"),
    (["train", "--steps", "20000"], "feedback schedule does not fit"),
    (["train", "--set", "feedback.selection=best"], "unknown query selection"),
    (["train", "--set", "sac.nope=1"], "unknown option sac.nope"),
    (["train", "--teacher", "nobody"], "unknown teacher"),
    (["eval", "--run", "does/not/exist"], "no run directory"),
    (["train", "--resume", "does/not/exist"], "no run directory"),
]


@pytest.mark.parametrize("args,message", CASES)
def test_bad_input_one_line_exit_2(tmp_path, args, message):
    out = tmp_path / "runs"
    if args[0] == "train" and "--resume" not in args:
        args = args + ["--out", str(out)]
    p = subprocess.run([sys.executable, "-m", "hasd_jax", *args], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert p.returncode == 2, p.stderr
    err = [line for line in p.stderr.strip().splitlines() if not line.startswith("Failed to import")]
    assert err[-1].startswith("error: ") and message in err[-1], err
    assert "Traceback" not in p.stderr
    assert not out.exists()


def test_a_usage_error_starts_with_one_error_line(tmp_path):
    p = subprocess.run([sys.executable, "-m", "hasd_jax", "train", "--envv", "x", "--out", str(tmp_path / "r")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.splitlines() == ["error: Unrecognized options: --envv, x (see python -m hasd_jax train --help)"]
    assert not (tmp_path / "r").exists()


def test_existing_run_directory_is_not_overwritten(tmp_path):
    from hasd_jax import runner
    from hasd_jax.config import ConfigError, make_config

    cfg = make_config("nav2d", "lsd", "quick")
    g = runner.create_group(cfg, str(tmp_path), "x")
    marker = os.path.join(g, "marker")
    open(marker, "w").close()
    with pytest.raises(ConfigError, match="exists"):
        runner.create_group(cfg, str(tmp_path), "x")
    assert os.path.exists(marker)
