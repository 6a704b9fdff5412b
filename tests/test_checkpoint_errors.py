"""A broken checkpoint is one line that says what broke and which older checkpoint still restores."""
import os
import shutil

import jax.numpy as jnp
import numpy as np
import pytest

from hasd_jax import checkpoint, cli, runner
from hasd_jax.config import make_config
from hasd_jax.errors import CheckpointError, ConfigError
from hasd_jax.rundir import RunDir



@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> str:
    cfg = make_config("nav2d", "lsd", "quick", steps=800, num_envs=4, chunk=400, buffer_size=20_000,
                      eval_skills=16, **{"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16),
                                         "sac.learning_starts": 400})
    group = runner.create_group(cfg, str(tmp_path_factory.mktemp("runs")), "ck")
    runner.train_group(group, progress=False)
    return str(group)


@pytest.fixture()
def group(trained, tmp_path) -> str:
    """A copy of the trained group, free to break."""
    return shutil.copytree(trained, str(tmp_path / "ck"))


def steps(group: str) -> list[int]:
    """The group's checkpoint steps, oldest first (chunks round to whole scan steps)."""
    return sorted(int(d) for d in os.listdir(RunDir(group).checkpoints) if d.isdigit())


def step_dir(group: str, step: int) -> str:
    return os.path.join(RunDir(group).checkpoints, str(step))


def cut_array_files(folder: str) -> None:
    """Truncate every array chunk file (those under a `d/` folder) to half its size."""
    for root, _, files in os.walk(folder):
        if os.path.basename(root) == "d":
            for f in files:
                path = os.path.join(root, f)
                with open(path, "r+b") as fh:
                    fh.truncate(os.path.getsize(path) // 2)


def garble_manifest(folder: str) -> None:
    with open(os.path.join(folder, "default", "manifest.ocdbt"), "wb") as fh:
        fh.write(b"garbage")


def test_cut_newest_checkpoint_names_the_file_and_the_intact_step(group):
    assert len(steps(group)) == checkpoint.KEEP == 2
    older, newest = steps(group)
    cut_array_files(step_dir(group, newest))
    with pytest.raises(CheckpointError) as e:
        runner.restore_group(group)
    msg = str(e.value)
    assert isinstance(e.value, ConfigError) and "\n" not in msg and len(msg) < 400, msg
    assert msg.startswith(f"broken checkpoint {step_dir(group, newest)} (tensorstore OUT_OF_RANGE in default/"), msg
    assert "is not valid for value of size" in msg and "tensorstore_spec" not in msg, msg
    assert msg.endswith(f"the checkpoint at step {older} is intact: delete the broken folder to resume from it"), msg
    shutil.rmtree(step_dir(group, newest))  # what the message says to do: the older one restores
    assert runner.restore_group(group)[3] == older


def test_cli_eval_prints_one_error_line(group, capsys):
    older, newest = steps(group)
    garble_manifest(step_dir(group, newest))
    assert cli.main(["eval", "--run", group]) == 2
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in err, err
    assert errors[0].startswith(f"error: broken checkpoint {step_dir(group, newest)} (tensorstore DATA_LOSS in "
                                "default/manifest.ocdbt: Error decoding manifest"), errors[0]
    assert f"the checkpoint at step {older} is intact" in errors[0]


def test_no_intact_older_checkpoint_says_so(group):
    older, newest = steps(group)
    cut_array_files(step_dir(group, newest))
    garble_manifest(step_dir(group, older))
    with pytest.raises(CheckpointError, match=r"is not valid for value of size \d+\); no older checkpoint is "
                                              r"intact either: train the group again with --overwrite$"):
        runner.restore_group(group)
    shutil.rmtree(step_dir(group, older))
    with pytest.raises(CheckpointError, match=r"; there is no older checkpoint: train the group again"):
        runner.restore_group(group)


def test_describe_keeps_the_cause_and_drops_the_spec():
    e = ValueError('DATA_LOSS: Error opening "zarr" driver: Error reading "a/.zarray" in OCDBT database at local '
                   'file "/x/ck/7/default/": Error decoding local file "/x/ck/7/default/manifest.ocdbt": Error '
                   'decoding manifest: Encoded length (7) is less than minimum length (16) [tensorstore_spec=\'{"'
                   + "x" * 2000 + "'}]\nsecond line")
    assert checkpoint.describe(e, "/x/ck/7") == ("tensorstore DATA_LOSS in default/manifest.ocdbt: Error decoding "
                                                 "manifest: Encoded length (7) is less than minimum length (16)")
    assert checkpoint.describe(KeyError('Item "default" was not found')) == 'KeyError: Item "default" was not found'
    assert checkpoint.describe(OSError()) == "OSError"
    long = checkpoint.describe(RuntimeError("y" * 1000))
    assert len(long) <= 200 and long.endswith("...")


def test_format_and_layout_problems_are_checkpoint_errors(tmp_path):
    states = {"params": jnp.arange(12.0).reshape(3, 4), "count": jnp.arange(2, dtype=jnp.int32)}
    checkpoint.save(str(tmp_path), 5, states)
    with pytest.raises(CheckpointError, match="another layout"):
        checkpoint.restore(str(tmp_path), {"params": jnp.zeros(12), "count": states["count"]})
    with pytest.raises(CheckpointError, match=r"broken checkpoint .*\(ValueError: leaf extra missing\); there is no "
                                              r"older checkpoint"):
        checkpoint.restore(str(tmp_path), {**states, "extra": jnp.zeros(3)})
    step, back = checkpoint.restore(str(tmp_path), states)
    assert step == 5 and np.array_equal(back["params"], states["params"])


def test_a_checkpoint_of_the_buffer_with_a_leaf_per_field_resumes(tmp_path):
    """A checkpoint whose replay buffer holds obs, action and each feature as leaves of their own
    restores into the one-row-per-step buffer, every value in its place."""
    import jax

    from hasd_jax import replay

    buf = replay.init_replay(4, 3, 2, 1, 2, {"pos": (2,), "cost": ()}, 1)
    key = iter(jax.random.split(jax.random.PRNGKey(0), 3))
    obs, action = jax.random.normal(next(key), (2, 4, 4, 2)), jax.random.normal(next(key), (2, 4, 3, 1))
    pos, cost = jax.random.normal(next(key), (2, 4, 3, 2)), jnp.arange(24.0).reshape(2, 4, 3)
    runs = jax.tree.map(lambda x: jnp.stack([x, x]), buf)  # two runs
    old = {"buf.obs": obs, "buf.action": action, "buf.feats.pos": pos, "buf.feats.cost": cost,
           **{f"buf.{k}": getattr(runs, k) for k in ("z", "alpha", "ep_return", "pred_return", "episodes")}}
    checkpoint.save(str(tmp_path), 3, old)
    state = {"buf": runs}
    with pytest.raises(CheckpointError, match="leaf buf.steps missing"):
        checkpoint.restore(str(tmp_path), state)
    step, back = checkpoint.restore(str(tmp_path), state, upgrades=[replay.checkpoint_upgrade(runs)])
    got = back["buf"]
    assert step == 3 and got.steps.shape == (2, 4, 4, 6)
    for want, have in ((obs, got.obs), (action, got.action), (pos, got.feats["pos"]), (cost, got.feats["cost"])):
        np.testing.assert_array_equal(np.asarray(have), np.asarray(want))
