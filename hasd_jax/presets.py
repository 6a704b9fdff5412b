"""The training presets (`paper`, `fast`, `quick`) of each env family, as MuJoCo Playground keeps its
training parameters per environment beside its registry: `values(preset, env)` is the dict of
TrainConfig fields (dotted keys, over the config's defaults) a preset sets for that env; methods add
their own tweaks (`Method.preset`).

`paper` is the appendix's tables (SAC-TQC, LSD, RLHF) for Nav2D and for the Safety-Gymnasium rooms;
`fast` is `paper` with many envs per run and the same gradient samples per env step; `quick` is what a
2-core CPU trains in minutes and still shows the effects.
"""
from __future__ import annotations

from typing import Any, Callable

import envs_mjx

PRESETS = ("quick", "paper", "fast")
# envs per run in the `fast` preset, by env family. Nav2D's 64 reach the paper preset's coverage 4.45x
# sooner in training seconds on an H200 (results/nav2d_fast_vs_paper); past a few thousand samples an
# update is bound by its memory traffic, which grows with the batch (docs/performance.md), so 64 envs ran
# 3.3x the paper preset's env-steps/s, not 64x.
# The rooms' 16 are the largest count trained there so far (results/hazard_room_point).
FAST_ENVS = {"nav2d": 64, "rooms": 16}
# The rooms cap MJX's line search at 8 steps (MuJoCo's default is 50). Under vmap each of the cap's steps
# is computed even after the search converges (a lax.cond turned select), so the cap, not the need, sets
# the cost; on CPU 8 gives the same trajectories bit for bit as 50 on every robot and in a box pushed in
# Push-Room, and 1.75-3.1x cheaper except for Point in Hazard-Room, which has no contacts
# (docs/fidelity.md, environments). `--set env.ls_iterations=0` is MuJoCo's 50.
ROOM_LS_ITERATIONS = 8
# the robots the appendix trains for 10M steps (the others 5M)
LONG_ROBOTS = ("doggo", "ant")
SAC_CRITIC_LR = 3e-4  # SACConfig's default critic lr (the paper's Nav2D value)


def reference_temperature(critic_lr: float) -> dict[str, Any]:
    """The entropy temperature as cleanRL's SAC (sac_continuous_action.py) and tqc_pytorch tune it: its Adam at
    the critic's lr (cleanRL's `q_lr`), one step per critic step (cleanRL's delayed update runs
    `policy_frequency` actor and temperature steps after every `policy_frequency` critic steps; TQC steps
    both every step). Stepped once per actor step at the actor's lr instead, it anneals 6x slower per env
    step at the paper preset, and the skills have not formed when feedback starts."""
    return {"sac.temperature_lr": critic_lr, "sac.compensate_delay": True}


def paper(env: str) -> dict[str, Any]:
    """Appendix values: Nav2D or Safety-Gymnasium (rooms). Nav2D adds a learning curve of 500 skills
    per chunk (a GPU rolls them out in well under a second; the curve shows when a run is done); the
    rooms do not, since 500 MJX rollouts of 200-400 steps would cost several seconds per chunk."""
    if envs_mjx.family(env) == "nav2d":
        return {"steps": 1_000_000, "num_envs": 1, "chunk": 25_000, "curve_skills": 500,
                **reference_temperature(SAC_CRITIC_LR)}
    return {"steps": 10_000_000 if envs_mjx.robot(env) in LONG_ROBOTS else 5_000_000, "num_envs": 1,
            "chunk": 50_000, "eval_skills": 1000, "env.ls_iterations": ROOM_LS_ITERATIONS,
            "sac.hidden": (512, 512), "sac.critic_lr": 1e-4, "sac.actor_lr": 3e-5, **reference_temperature(1e-4),
            "skill.phi_hidden": (512, 512), "skill.phi_lr": 1e-4,
            "feedback.segment": 50, "feedback.queries": 280, "feedback.frequency": 50_000, "feedback.start": 150_000,
            "feedback.batch_size": 256}


def fast(env: str) -> dict[str, Any]:
    """`paper` with N envs per run (`FAST_ENVS`) and the same gradient samples per env step.

    One scan step collects N transitions and still makes `utd` = 4 critic updates, each on an N x
    larger batch (256 N, the paper's 4 x 256 samples per env step), so a run needs N x fewer
    sequential steps. Feedback schedule, learning start and buffer size stay in env steps, as in
    `paper`. So does the entropy temperature's schedule: Adam moves log(temperature) by about its lr
    per temperature step, and a fast run makes N x fewer of them per env step, so its temperature lr
    is N x the paper's. Without that the policy stayed near-uniform past 100K env steps
    (docs/fidelity.md, presets).
    """
    base = paper(env)
    n = FAST_ENVS["nav2d" if envs_mjx.family(env) == "nav2d" else "rooms"]
    base.update({"num_envs": n, "chunk": base["chunk"] * 4,  # a chunk is seconds here: checkpoint less
                 "sac.batch_size": 256 * n, "sac.temperature_lr": base["sac.temperature_lr"] * n})
    return base


def quick(env: str) -> dict[str, Any]:
    """A 2-core-CPU run of minutes that still shows the effects.

    8 envs, 2x64 nets, 2 critic updates per 8 env steps, and a low initial entropy temperature
    (exp(-4.6) = 0.01): with Nav2D's 0.04-unit steps the skill reward is ~1e-2 per step, and at the
    usual temperature of 1 the policy stays random for longer than the whole quick run.
    """
    base = {"steps": 100_000, "num_envs": 8, "chunk": 25_000, "eval_skills": 500,
            "sac.hidden": (64, 64), "sac.utd": 2, "sac.policy_delay": 2, "sac.batch_size": 128,
            "sac.learning_starts": 2_000, "sac.critic_lr": 1e-3, "sac.actor_lr": 3e-4,
            "sac.init_log_temperature": -4.6, **reference_temperature(1e-3),
            "skill.phi_hidden": (64, 64), "skill.phi_lr": 1e-3,
            "feedback.hidden": (64, 64), "feedback.queries": 64, "feedback.sessions": 6, "feedback.frequency": 10_000,
            "feedback.start": 20_000, "feedback.max_epochs": 50}
    if envs_mjx.family(env) != "nav2d":
        base.update({"steps": 40_000, "eval_skills": 64, "chunk": 10_000, "env.ls_iterations": ROOM_LS_ITERATIONS,
                     "feedback.hidden": (128, 128), "feedback.segment": 50, "feedback.queries": 32,
                     "feedback.sessions": 3, "feedback.frequency": 8_000, "feedback.start": 16_000,
                     "feedback.max_epochs": 20})
    return base


BUILDERS: dict[str, Callable[[str], dict[str, Any]]] = {"quick": quick, "paper": paper, "fast": fast}


def values(preset: str, env: str) -> dict[str, Any]:
    """The fields `preset` sets for `env`, as dotted keys ('sac.critic_lr'; KeyError for an unknown preset)."""
    return BUILDERS[preset](env)
