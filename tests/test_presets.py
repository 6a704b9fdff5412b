"""The presets' invariants: `fast` keeps the paper's per-env-step schedules, `quick` stays CPU-sized."""
import pytest

from hasd_jax.config import make_config


def _per_env_step(cfg):
    """(gradient samples, temperature lr x temperature steps) per env step."""
    s = cfg.sac
    temperature_steps = s.utd if s.compensate_delay else s.utd // s.policy_delay
    return s.utd * s.batch_size / cfg.num_envs, s.effective_temperature_lr * temperature_steps / cfg.num_envs


@pytest.mark.parametrize("env", ["nav2d", "hazard_room_point", "push_room_ant"])
def test_fast_keeps_the_paper_schedules_per_env_step(env):
    paper, fast = make_config(env, "hasd", "paper"), make_config(env, "hasd", "fast")
    assert fast.num_envs == 16 and paper.num_envs == 1
    assert _per_env_step(fast) == pytest.approx(_per_env_step(paper))
    # the feedback schedule, learning start and networks are the paper's, in env steps
    assert (fast.feedback, fast.sac.learning_starts, fast.sac.hidden, fast.steps) == \
        (paper.feedback, paper.sac.learning_starts, paper.sac.hidden, paper.steps)


@pytest.mark.parametrize("env", ["nav2d", "hazard_room_point"])
def test_paper_tunes_the_temperature_as_the_references(env):
    """cleanRL and tqc_pytorch: the temperature's Adam at the critic's lr, one step per critic step; and
    BPref's query pool of about 100K transitions."""
    cfg = make_config(env, "hasd", "paper")
    assert cfg.sac.temperature_lr == cfg.sac.critic_lr and cfg.sac.compensate_delay
    assert _per_env_step(cfg)[1] == pytest.approx(cfg.sac.utd * cfg.sac.critic_lr)
    assert cfg.feedback.query_window == 100_000


def test_learning_curves_only_where_they_are_cheap():
    """Nav2D's GPU presets log a 500-skill curve per chunk; the rooms' MJX rollouts and the CPU preset don't."""
    assert make_config("nav2d", "hasd", "paper").curve_skills == 500
    assert make_config("nav2d", "lsd", "fast").curve_skills == 500
    assert make_config("hazard_room_point", "hasd", "paper").curve_skills == 0
    assert make_config("nav2d", "hasd", "quick").curve_skills == 0


def test_integrator_reaches_the_trainers_env_and_is_checked():
    import mujoco

    from hasd_jax.config import ConfigError, TrainConfig, validate
    from hasd_jax.train import make_trainer

    cfg = TrainConfig(env="hazard_room_ant", method="lsd", steps=1000, num_envs=2, chunk=1000, integrator="euler")
    validate(cfg)
    assert make_trainer(cfg).env.mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    with pytest.raises(ConfigError, match="unknown integrator 'verlet'"):
        validate(TrainConfig(env="hazard_room_ant", integrator="verlet"))
    with pytest.raises(ConfigError, match="no integrator to set"):
        validate(TrainConfig(env="nav2d", integrator="euler"))


def test_solver_caps_reach_the_trainers_env_and_default_to_mujocos():
    from hasd_jax.config import TrainConfig, validate
    from hasd_jax.train import make_trainer

    cfg = TrainConfig(env="hazard_room_car", method="lsd", steps=1000, num_envs=2, chunk=1000,
                      solver_iterations=4, ls_iterations=8)
    validate(cfg)
    assert cfg.env_kwargs() == {"solver_iterations": 4, "ls_iterations": 8}
    opt = make_trainer(cfg).env.mj_model.opt
    assert (opt.iterations, opt.ls_iterations) == (4, 8)
    default = make_trainer(TrainConfig(env="hazard_room_car", method="lsd", steps=1000, num_envs=2, chunk=1000))
    assert (default.env.mj_model.opt.iterations, default.env.mj_model.opt.ls_iterations) == (100, 50)
    assert TrainConfig().env_kwargs() == {}


def test_unroll_substeps_reaches_the_trainers_env_and_is_checked():
    from hasd_jax.config import ConfigError, TrainConfig, validate
    from hasd_jax.train import make_trainer

    cfg = TrainConfig(env="hazard_room_point", method="lsd", steps=1000, num_envs=2, chunk=1000, unroll_substeps=True)
    validate(cfg)
    assert cfg.env_kwargs() == {"unroll_substeps": True}
    assert make_trainer(cfg).env.unroll_substeps
    assert not make_trainer(TrainConfig(env="hazard_room_point", method="lsd", steps=1000, num_envs=2,
                                        chunk=1000)).env.unroll_substeps
    with pytest.raises(ConfigError, match="no substeps"):
        validate(TrainConfig(env="nav2d", unroll_substeps=True))
    with pytest.raises(ConfigError, match="must be true or false"):
        validate(TrainConfig(env="hazard_room_point", unroll_substeps="yes"))


def test_room_presets_cap_the_line_search_and_zero_restores_mujocos():
    from hasd_jax.config import ROOM_LS_ITERATIONS, make_config

    for preset in ("quick", "paper", "fast"):
        assert make_config("hazard_room_doggo", "hasd", preset).ls_iterations == ROOM_LS_ITERATIONS == 8
        assert make_config("nav2d", "hasd", preset).env_kwargs() == {}
    cfg = make_config("push_room_point", "lsd", "paper", ls_iterations=0)
    assert cfg.env_kwargs() == {} and cfg.solver_iterations == 0
