"""Downstream goal reaching with a meta-controller over frozen skills (the paper's "Nav2D: Downstream
Task" section and its appendix table "Hyperparameter SAC-TQC Downstream-Task").

The setting, as the paper states it:
- start and goal are drawn uniformly in the room outside the hazards (the start by the skill env's own
  random start, `nav2d_random_start`; the goal here, from the room geometry);
- the reward is sparse: 1 on the step that reaches the goal, 0 otherwise;
- the meta-controller's action is a skill z, executed for ONE environment step by the frozen skill
  policy (its mean action), so the skill space replaces the action space;
- the meta-controller sees (agent position, goal) and nothing about hazards.

What the paper leaves open and we fix (fields of `DownstreamConfig`):
- `goal_radius` = 0.1 (the coverage bin size; 2.5 full Nav2D steps): the goal counts as reached when
  the agent is within it; the episode then ends (a terminal: no bootstrap);
- `episode_length` = 100 meta steps (about twice a full-speed crossing of the room), a time limit
  (truncation: bootstrapped);
- z = `z_scale` * tanh(u) with `z_scale` = 2, i.e. z in [-2, 2]^2, which holds about 95 % of each
  coordinate of the N(0, I) prior the skills were trained on;
- goals closer than `goal_radius` to the start are redrawn, so no episode is won before it starts.

Training is SAC+TQC (`hasd_jax.tqc`) over a small flat ring buffer (episodes end early here, so the
skill trainer's [episode, t] buffer does not fit), all in one jitted `lax.scan`, vmapped over runs:
every run is one (skill set, seed) pair, so several methods' frozen actors with the same shapes train
their meta-controllers in one call. Evaluation rolls out `eval_goals` episodes with the meta-controller's
mean action; score = goal-achievement rate, cost = mean hazard steps per episode (counted until the
goal is reached or time runs out). The paper's table, its ranks and its numbers are the experiment's
(experiments/downstream.py).

    config.py     DownstreamConfig and its presets
    goal_env.py   frozen skills (SkillSet) and the goal-reaching env over them
    trainer.py    the meta-controller's SAC+TQC scan and its evaluation policies
"""
from hasd_jax.downstream.config import SCALES, DownstreamConfig, make_downstream_config, preset, validate
from hasd_jax.downstream.goal_env import (GoalEnv, GoalState, SkillSet, direction_shares, make_goal_env, skill_action,
                                          skills_from_group, skills_from_states)
from hasd_jax.downstream.trainer import (GREEDY_CANDIDATES, POLICIES, MetaState, MetaTrainer, evaluate_meta,
                                         make_meta_trainer, policy_index, score_and_cost, stack_skill_sets, train_meta)

__all__ = ["GREEDY_CANDIDATES", "POLICIES", "SCALES", "DownstreamConfig", "GoalEnv", "GoalState", "MetaState",
           "MetaTrainer", "SkillSet", "direction_shares", "evaluate_meta", "make_downstream_config", "make_goal_env",
           "make_meta_trainer", "policy_index", "preset", "score_and_cost", "skill_action", "skills_from_group",
           "skills_from_states", "stack_skill_sets", "train_meta", "validate"]
