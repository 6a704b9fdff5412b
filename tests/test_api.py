"""The Python API (hasd_jax/api.py): the README's example runs as written on a group the CLI made, and
a run's pi, phi and rollouts have the shapes and values they promise."""
import os
import re
import subprocess
import sys

import envs_mjx
import jax
import numpy as np
import pytest

from hasd_jax import api, cli

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
TINY = ["sac.hidden=16,16", "skill.phi_hidden=16,16", "feedback.hidden=16,16", "sac.batch_size=32",
        "sac.learning_starts=600", "feedback.start=1200", "feedback.frequency=600", "feedback.sessions=2",
        "feedback.queries=8", "feedback.max_epochs=3", "feedback.segment=10", "eval_skills=16"]


@pytest.fixture(scope="module")
def group(tmp_path_factory):
    """A group as `make train` makes one (the CLI's train command), tiny."""
    out = tmp_path_factory.mktemp("runs")
    assert cli.main(["train", "--steps", "2400", "--num-envs", "4", "--out", str(out), "--name", "g",
                     "--alphas", "0,0.2", "--no-progress", "--set", *TINY]) == 0
    return str(out / "nav2d" / "hasd" / "g")


def readme_example() -> str:
    """The README's Python API block."""
    text = open(os.path.join(ROOT, "README.md")).read()
    block = re.search(r"## Python API.*?```python\n(.*?)```", text, re.S)
    assert block, "README has a Python API section with a python block"
    return block.group(1)


def test_the_readme_example_runs_as_written(group, capsys):
    code = readme_example().replace("runs/nav2d/hasd/<name>", group)
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "(8, 76, 2) skills: (8, 2) (8, 2)" in out  # 8 skills, 75 steps + the start, xy; their actions, phi


def test_the_example_script_loads_the_group(group):
    res = subprocess.run([sys.executable, os.path.join(ROOT, "docs", "api_example.py"), group],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert f"{group}: run s0_a0, 8 skills, mean reach" in res.stdout


def test_a_runs_policy_phi_and_rollouts(group):
    g = api.load(os.path.join(group, "s0_a0.2"))  # a run directory loads its group
    assert g.runs == ["s0_a0", "s0_a0.2"] and g.step == 2400
    run = g.run("s0_a0.2")
    assert run.alpha == 0.2
    z = run.sample_z(jax.random.PRNGKey(0), 5)
    assert z.shape == (5, 2)
    obs = np.zeros((5, 2), np.float32)
    a = np.asarray(run.policy(obs, z))
    assert a.shape == (5, 2) and np.all(np.abs(a) <= 1)
    np.testing.assert_allclose(run.policy(obs[0], z[0]), a[0], rtol=1e-6)  # broadcasts one obs
    assert np.asarray(run.phi(obs)).shape == (5, 2)
    paths = run.rollout(z, key=jax.random.PRNGKey(1))
    assert paths["pos"].shape == (5, 76, 2) and paths["action"].shape == (5, 75, 2) and paths["cost"].shape == (5, 75)
    # the same skills in another env of the API, the random-start room, start elsewhere
    other = run.rollout(z, key=jax.random.PRNGKey(1), env=envs_mjx.make("nav2d_random_start"))
    assert not np.allclose(other["pos"][:, 0], 0.0)
    with pytest.raises(Exception, match="no run 's9'"):
        g.run("s9")
