"""The README's Python API example, as a script: load a group that `make train` made (or train a small
one), roll its skills out in a few lines, and use pi and phi directly.

    .venv/bin/python docs/api_example.py [GROUP]      # GROUP: runs/nav2d/hasd/<name>; default: train one
"""
import sys

import jax
import numpy as np

from hasd_jax import api

if len(sys.argv) > 1:
    group = api.load(sys.argv[1])
else:
    cfg = api.config("nav2d", "hasd", "quick", steps=4000, **{"sac.learning_starts": 1000, "feedback.start": 1500,
                                                               "feedback.frequency": 600, "feedback.sessions": 2})
    group = api.train(cfg, out="runs", name="api_example", overwrite=True)

run = group.run(0)                                    # the first run; group.runs names them all
z = run.sample_z(jax.random.PRNGKey(0), 8)            # 8 skills from the run's prior
paths = run.rollout(z, key=jax.random.PRNGKey(1))     # one episode each in the run's env
reach = np.linalg.norm(paths["pos"][:, -1] - paths["pos"][:, 0], axis=-1)
print(f"{group.root}: run {run.name}, {len(z)} skills, mean reach {reach.mean():.2f}, "
      f"hazard steps {paths['cost'].sum(-1).mean():.1f} per skill")
action = run.policy(paths["obs"][:, 0], z)           # pi's mean action at the start, for every skill
print("phi at the start:", np.round(run.phi(paths["obs"][0, 0]), 3), " first action:", np.round(action[0], 3))
