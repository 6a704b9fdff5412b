"""Bad input on the command line: one `error:` line on stderr, exit code 2, and nothing written."""
import pytest

from hasd_jax.cli import main

# (argv after `train` or the subcommand, the start of the one line)
TRAIN = [
    (["--set", "sac.critic_lr=banana"], "error: sac.critic_lr must be a number, got 'banana'"),
    (["--set", "sac.utd=abc"], "error: sac.utd must be an integer, got 'abc'"),
    (["--set", "sac.critic_lr=nan"], "error: sac.critic_lr must be a finite number, got 'nan'"),
    (["--set", "feedback.queries=1.5"], "error: feedback.queries must be an integer, got '1.5'"),
    (["--set", "sac.compensate_delay=maybe"], "error: sac.compensate_delay must be true or false"),
    (["--set", "sac.hidden=64,x"], "error: sac.hidden must be an integer, got 'x'"),
    (["--set", "sac.nope=1"], "error: unknown option sac.nope"),
    (["--set", "gpu.count=1"], "error: unknown option group 'gpu'"),
    (["--set", "env.ls_iterations=8"], "error: unknown option group 'env'"),
    (["--set", "cdp.codes=4"], "error: unknown option group 'cdp'"),
    (["--set", "num_envs=2"], "error: num_envs has its own flag"),
    (["--set", "scale.mode=loud"], "error: scale.mode must be one of"),
    (["--set", "sac.utd"], "error: override 'sac.utd' must look like group.name=value"),
    (["--env", "nav3d"], "error: unknown env 'nav3d'"),
    (["--method", "ppo"], "error: unknown method 'ppo'"),
    (["--preset", "huge"], "error: unknown preset 'huge'"),
    (["--teacher", "oracle"], "error: unknown teacher 'oracle'"),
    (["--alphas", "0.1,,0.2"], "error: alphas must be comma-separated numbers"),
    (["--alphas", "-0.2"], "error: alpha must be >= 0"),
    (["--method", "lsd", "--budgets", "40"], "error: budgets apply to methods with a reward model"),
    (["--budgets", "40,x"], "error: budgets must be comma-separated integers"),
    (["--steps", "abc"], "error: --steps must be an integer, got 'abc'"),
    (["--seeds", "0"], "error: seeds must be a positive integer"),
    (["--steps", "20000"], "error: feedback schedule does not fit"),
    (["--sweep", "sac.hidden=32,64"], "error: sac.hidden changes shapes or code paths"),
    (["--sweep", "sac.critic_lr="], "error: sweep sac.critic_lr has no values"),
    (["--sweep", "sac.critic_lr=1e-3,-1e-3"], "error: variant sac.critic_lr=-0.001: sac.critic_lr must be positive"),
    (["--logger", "wandb"], "error: unknown logger 'wandb'"),
    (["--nope"], "error: Unrecognized options: --nope"),
    (["--resume", "no/such/group"], "error: "),
]
OTHER = [
    (["eval", "--run", "no/such/group"], "error: "),
    (["alpha", "--run", "no/such/group"], "error: "),
    (["render", "--run", "no/such/group", "--format", "avi"], "error: --format must be png, mp4 or gif"),
    (["render", "--run", "no/such/group", "--skills", "0"], "error: --skills and --frames must be positive"),
]


@pytest.mark.parametrize("argv,line", [(["train", *a], l) for a, l in TRAIN] + OTHER)
def test_bad_input_is_one_line_exit_2_nothing_written(argv, line, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = ["--out", str(tmp_path / "runs")] if argv[0] == "train" else []
    assert main(argv + out) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(line), err
    assert not any(tmp_path.iterdir())
