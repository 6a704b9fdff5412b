"""Exact resume after SIGKILL, the NaN guard, broken checkpoints, 30+ bad configs."""
import json
import os
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hasd_jax import checkpoint, loop, runner
from hasd_jax.rundir import RunDir
from hasd_jax.overrides import parse_numbers, parse_overrides
from hasd_jax.config import ConfigError, make_config

TINY = ["--set", "sac.hidden=(16,16)", "skill.phi_hidden=(16,16)", "feedback.hidden=(16,16)", "sac.batch_size=32",
        "sac.learning_starts=400", "feedback.start=800", "feedback.frequency=800", "feedback.sessions=3",
        "feedback.queries=8", "feedback.max_epochs=3", "feedback.segment=10", "chunk=400", "buffer_size=20000",
        "eval_skills=16"]


def _train_cmd(out, name, steps=3200):
    return [sys.executable, "-m", "hasd_jax", "train", "--method", "hasd", "--steps", str(steps), "--num-envs", "4",
            "--out", str(out), "--name", name, "--no-progress", "--no-eval", *TINY]


def _final_states(group):
    rd = RunDir(group)
    cfg, _ = rd.load()
    from hasd_jax.train import make_trainer, run_inputs

    init, _ = make_trainer(cfg).jitted()
    step, states = checkpoint.restore(rd.checkpoints, jax.eval_shape(init, run_inputs(cfg)))
    return step, states


ENV = {**os.environ, "PYTHONWARNINGS": "ignore", "JAX_PLATFORMS": "cpu"}


def test_resume_after_sigkill_is_exact(tmp_path):
    ref = subprocess.run(_train_cmd(tmp_path, "ref"), env=ENV, capture_output=True, text=True, timeout=600)
    assert ref.returncode == 0, ref.stderr[-2000:]
    proc = subprocess.Popen(_train_cmd(tmp_path, "killed"), env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    ckpt = tmp_path / "nav2d" / "hasd" / "killed" / "checkpoints"
    deadline = time.time() + 500
    while time.time() < deadline:  # kill once a mid-run checkpoint (past a feedback session) exists
        if ckpt.is_dir() and any(d.isdigit() and int(d) >= 1600 for d in os.listdir(ckpt)):
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    group = tmp_path / "nav2d" / "hasd" / "killed"
    steps_done = max(int(d) for d in os.listdir(ckpt) if d.isdigit())
    assert steps_done < 3200, "the run finished before it could be killed"
    res = subprocess.run([sys.executable, "-m", "hasd_jax", "train", "--resume", str(group), "--no-progress",
                          "--no-eval"], env=ENV, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    s_ref, ref_states = _final_states(str(tmp_path / "nav2d" / "hasd" / "ref"))
    s_res, res_states = _final_states(str(group))
    assert s_ref == s_res == 3200
    for a, b in zip(jax.tree.leaves(ref_states), jax.tree.leaves(res_states)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    ref_log = [json.loads(x) for x in open(tmp_path / "nav2d/hasd/ref/s0_a0.2/metrics.jsonl")]
    res_log = [json.loads(x) for x in open(group / "s0_a0.2" / "metrics.jsonl")]
    drop = lambda rec: {k: v for k, v in rec.items() if k not in loop.WALL_CLOCK_KEYS}  # noqa: E731
    assert [drop(r) for r in ref_log] == [drop(r) for r in res_log]


def test_nan_guard_names_module_and_keeps_last_checkpoint(tmp_path):
    cmd = _train_cmd(tmp_path, "nan", steps=1600) + ["sac.critic_lr=1e38", "sac.learning_starts=800", "feedback.sessions=1"]
    p = subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=600)
    assert p.returncode == 3, p.stderr[-2000:]
    last = p.stderr.strip().splitlines()[-1]
    assert last.startswith("error: training stopped") and ("critic" in last or "actor" in last), last
    group = tmp_path / "nav2d" / "hasd" / "nan"
    steps = sorted(int(d) for d in os.listdir(group / "checkpoints") if d.isdigit())
    assert steps and max(steps) < 1600  # the good checkpoint from before the failure, nothing after
    lines = [json.loads(x) for x in open(group / "s0_a0.2" / "metrics.jsonl")]
    assert lines[-1]["status"] == "failed" and "not finite" in lines[-1]["reason"]


def test_broken_checkpoint_is_a_clear_error(tmp_path, monkeypatch):
    cfg = make_config("nav2d", "lsd", "quick", steps=800, num_envs=4, chunk=400, buffer_size=20_000,
                      **{"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16), "sac.learning_starts": 400})
    group = runner.create_group(cfg, str(tmp_path), "broken")
    runner.train_group(group, progress=False)
    for root, _, files in os.walk(os.path.join(group, "checkpoints")):
        for f in files:
            if "manifest" in f or f.endswith(".ocdbt") or "d" == os.path.basename(root):
                with open(os.path.join(root, f), "wb") as fh:
                    fh.write(b"garbage")
    p = subprocess.run([sys.executable, "-m", "hasd_jax", "eval", "--run", group], env=ENV, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines()[-1].startswith("error: broken checkpoint")
    # In process, where a late report cannot hide behind the exit: a failed restore must leave no
    # tensorstore read in flight. Orbax closed its event loop at the first failed read, and each
    # read still running then reported "Event loop is closed" from tensorstore's thread (an
    # unraisable exception, the stray traceback in stderr above) after the error line.
    late = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: late.append(repr(u.exc_value)))
    for _ in range(3):
        with pytest.raises(ConfigError, match="broken checkpoint"):
            runner.evaluate_checkpoint(group)
        time.sleep(0.2)
    assert late == []


def test_checkpoint_of_another_state_layout_is_a_clear_error(tmp_path):
    """A whole checkpoint whose leaves have other shapes or dtypes than this code's state (written by
    another version of hasd-jax) says so, naming the leaf, instead of an opaque orbax error; the
    same layout restores exactly."""
    states = {"params": jnp.arange(12.0).reshape(3, 4), "count": jnp.arange(2, dtype=jnp.int32)}
    checkpoint.save(str(tmp_path), 5, states)
    step, back = checkpoint.restore(str(tmp_path), states)
    assert step == 5 and np.array_equal(back["params"], states["params"])
    flat = {"params": jnp.zeros(12), "count": states["count"]}
    with pytest.raises(ConfigError, match=r"another layout .*leaf params: stored float32\[3, 4\], expected float32\[12\]"):
        checkpoint.restore(str(tmp_path), flat)
    with pytest.raises(ConfigError, match=r"stored int32\[2\], expected float32\[2\]"):
        checkpoint.restore(str(tmp_path), {**states, "count": jnp.zeros(2)})


def test_a_checkpoint_of_leaves_by_position_is_one_error_naming_its_format(tmp_path):
    """A checkpoint written before leaves were stored by name (format 1: leaves "0", "1", ... by position)
    is refused with one line that names the format, not restored into the wrong leaves."""
    import orbax.checkpoint as ocp

    mngr = ocp.CheckpointManager(str(tmp_path), options=ocp.CheckpointManagerOptions(create=True),
                                 item_handlers=ocp.StandardCheckpointHandler())
    mngr.save(5, args=ocp.args.StandardSave({"0": np.zeros((3, 4), np.float32), "1": np.arange(2, dtype=np.int32)}))
    mngr.wait_until_finished()
    mngr.close()
    states = {"params": jnp.zeros((3, 4)), "count": jnp.zeros(2, jnp.int32)}
    with pytest.raises(ConfigError, match=r"is in format 1 \(leaves by position\); this version of hasd-jax reads "
                                          r"format 2 \(leaves by name\)") as e:
        checkpoint.restore(str(tmp_path), states)
    assert "\n" not in str(e.value)


def test_renamed_options_load_under_their_new_names():
    """SAC's temperature options were called alpha_*: config.json files and --set overrides with the old
    names give the same config as the new names."""
    from hasd_jax.config import config_from_dict

    new = make_config("nav2d", "hasd", "quick", **{"sac.temperature_lr": 1e-3, "sac.init_log_temperature": -2.0})
    assert make_config("nav2d", "hasd", "quick", **{"sac.alpha_lr": 1e-3, "sac.init_log_alpha": -2.0}) == new
    old = new.to_dict()
    old["sac"] = {{"temperature_lr": "alpha_lr", "init_log_temperature": "init_log_alpha"}.get(k, k): v
                  for k, v in old["sac"].items()}
    assert "alpha_lr" in old["sac"] and config_from_dict(old) == new


BAD = [
    (dict(env="nav9d"), "unknown env"),
    (dict(method="sac"), "unknown method"),
    (dict(preset="large"), "unknown preset"),
    (dict(steps=0), "steps must be a positive integer"),
    (dict(steps=-5), "steps must be a positive integer"),
    (dict(steps=2.5), "steps must be a positive integer"),
    (dict(steps=True), "steps must be a positive integer"),
    (dict(num_envs=0), "num_envs must be a positive integer"),
    (dict(seeds=0), "seeds must be a positive integer"),
    (dict(seed=-1), "seed must be >= 0"),
    (dict(chunk=0), "chunk must be a positive integer"),
    (dict(eval_skills=0), "eval_skills must be a positive integer"),
    (dict(buffer_size=0), "buffer_size must be a positive integer"),
    (dict(alphas=()), "alphas must not be empty"),
    (dict(alphas=(-0.1,)), "alpha must be >= 0"),
    (dict(alphas=(float("nan"),)), "alpha must be finite"),
    (dict(alphas=(float("inf"),)), "alpha must be finite"),
    (dict(alpha_set=(1.0, -1.0)), "alpha must be >= 0"),
    (dict(steps=20_000), "feedback schedule does not fit"),
    ({"sac.utd": 0}, "sac.utd must be positive"),
    ({"sac.utd": 3}, "multiple of sac.policy_delay"),
    ({"sac.batch_size": 0}, "sac.batch_size must be positive"),
    ({"sac.gamma": 1.0}, "sac.gamma must be in (0, 1)"),
    ({"sac.tau": 0.0}, "sac.tau must be in (0, 1]"),
    ({"sac.critic_lr": 0.0}, "sac.critic_lr must be positive"),
    ({"sac.temperature_lr": -1e-3}, "sac.temperature_lr must be positive or None"),
    ({"curve_skills": -5}, "curve_skills must be an integer >= 0"),
    ({"env.integrator": "euler"}, "unknown option group 'env'"),
    ({"env": "hazard_room_ant", "env.integrator": "verlet"}, "unknown integrator 'verlet'"),
    ({"env": "hazard_room_car", "env.ls_iterations": -1}, "env.ls_iterations must be an integer >= 0"),
    ({"env": "hazard_room_car", "ls_iterations": 4}, "ls_iterations is an option of the env: set it as env.ls_iterations"),
    ({"method": "smerl", "smerl.bonus": "vae"}, "smerl.bonus must be 'dsd' or 'diayn'"),
    ({"method": "cdp", "cdp.codes": 1}, "cdp.codes must be at least 2"),
    ({"cdp.codes": 4}, "unknown option group 'cdp'"),
    ({"sac.drop_per_net": 25}, "drop_per_net"),
    ({"sac.learning_starts": -1}, "learning_starts"),
    ({"feedback.selection": "greedy"}, "unknown query selection"),
    ({"feedback.mistake": 1.5}, "feedback.mistake must be in [0, 1]"),
    ({"feedback.myopic_gamma": 0.0}, "myopic_gamma"),
    ({"feedback.queries": 0}, "feedback sizes must be positive"),
    ({"feedback.teacher": "oracle"}, "unknown teacher"),
    ({"feedback.nope": 1}, "unknown option feedback.nope"),
    ({"gpu.count": 1}, "unknown option group"),
    ({"nope": 1}, "unknown option 'nope'"),
    ({"env": "hazard_room_point", "env.unroll_substeps": "yes"}, "unroll_substeps must be true or false"),
    ({"skill.z_dim": 0}, "invalid skill settings"),
]


@pytest.mark.parametrize("overrides,message", BAD)
def test_bad_config_table(tmp_path, overrides, message):
    kw = dict(overrides)
    env, method, preset = kw.pop("env", "nav2d"), kw.pop("method", "hasd"), kw.pop("preset", "quick")
    with pytest.raises(ConfigError) as e:
        make_config(env, method, preset, **kw)
    assert message in str(e.value) and "\n" not in str(e.value)
    assert not any(tmp_path.iterdir())


def test_cli_parsers_reject_garbage():
    with pytest.raises(ConfigError):
        parse_numbers("0.1,x", "alphas")
    with pytest.raises(ConfigError):
        parse_overrides(("sac.utd",), "hasd", "nav2d")
    assert parse_numbers("0, 0.5,1", "alphas") == (0.0, 0.5, 1.0)
    assert parse_overrides(("sac.hidden=(8,8)", "feedback.teacher=nav2d"), "hasd", "nav2d") == {
        "sac.hidden": (8, 8), "feedback.teacher": "nav2d"}
    assert parse_overrides(("sac.compensate_delay=false", "sac.temperature_lr=none", "sac.hidden=32,32"), "hasd",
                           "nav2d") == {"sac.compensate_delay": False, "sac.temperature_lr": None, "sac.hidden": (32, 32)}


def test_set_of_a_flagged_field_is_one_error_line(tmp_path, capsys):
    """`--set num_envs=2` (a field with its own flag) is one error line naming the flag, rc 2."""
    from hasd_jax.cli import main

    assert main(["train", "--set", "num_envs=2", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == "error: num_envs has its own flag: pass --num-envs, not --set num_envs=..."
    assert not any(tmp_path.iterdir())
