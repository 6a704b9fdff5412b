"""The presets' invariants: `fast` keeps the paper's per-env-step schedules, `quick` stays CPU-sized."""
import pytest

from hasd_jax.config import make_config
from hasd_jax.presets import FAST_ENVS


def _per_env_step(cfg):
    """(gradient samples, temperature lr x temperature steps) per env step."""
    s = cfg.sac
    temperature_steps = s.utd if s.compensate_delay else s.utd // s.policy_delay
    return s.utd * s.batch_size / cfg.num_envs, s.effective_temperature_lr * temperature_steps / cfg.num_envs


@pytest.mark.parametrize("env", ["nav2d", "hazard_room_point", "push_room_ant"])
def test_fast_keeps_the_paper_schedules_per_env_step(env):
    paper, fast = make_config(env, "hasd", "paper"), make_config(env, "hasd", "fast")
    assert fast.num_envs == FAST_ENVS["nav2d" if env == "nav2d" else "rooms"] > 1 and paper.num_envs == 1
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


def _room(env, **options):
    from envs_mjx import RoomOptions

    from hasd_jax.config import TrainConfig

    return TrainConfig(env=env, method="lsd", steps=1000, num_envs=2, chunk=1000, env_options=RoomOptions(**options))


def test_integrator_reaches_the_trainers_env_and_is_checked():
    import mujoco

    from hasd_jax.config import ConfigError, TrainConfig, make_config, validate
    from hasd_jax.train import make_trainer

    cfg = _room("hazard_room_ant", integrator="euler")
    validate(cfg)
    assert make_trainer(cfg).env.mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    with pytest.raises(ConfigError, match="unknown integrator 'verlet'"):
        validate(_room("hazard_room_ant", integrator="verlet"))
    with pytest.raises(ConfigError, match="unknown option group 'env'"):
        make_config("nav2d", "lsd", "quick", **{"env.integrator": "euler"})
    with pytest.raises(ConfigError, match="integrator is an option of the env: set it as env.integrator"):
        make_config("hazard_room_ant", "lsd", "quick", integrator="euler")
    with pytest.raises(ConfigError, match="nav2d has no env options"):
        validate(TrainConfig(env="nav2d", method="lsd", env_options=_room("hazard_room_ant").env_options))


def test_solver_caps_reach_the_trainers_env_and_default_to_mujocos():
    from hasd_jax.config import TrainConfig
    from hasd_jax.train import make_trainer

    cfg = _room("hazard_room_car", solver_iterations=4, ls_iterations=8)
    assert cfg.env_kwargs() == {"solver_iterations": 4, "ls_iterations": 8}
    opt = make_trainer(cfg).env.mj_model.opt
    assert (opt.iterations, opt.ls_iterations) == (4, 8)
    default = make_trainer(_room("hazard_room_car"))
    assert (default.env.mj_model.opt.iterations, default.env.mj_model.opt.ls_iterations) == (100, 50)
    assert TrainConfig(env="nav2d", method="lsd").env_kwargs() == {}


def test_unroll_substeps_reaches_the_trainers_env_and_is_checked():
    from hasd_jax.config import ConfigError, validate
    from hasd_jax.train import make_trainer

    cfg = _room("hazard_room_point", unroll_substeps=True)
    validate(cfg)
    assert cfg.env_kwargs() == {"unroll_substeps": True}
    assert make_trainer(cfg).env.unroll_substeps
    assert not make_trainer(_room("hazard_room_point")).env.unroll_substeps
    with pytest.raises(ConfigError, match="must be true or false"):
        validate(_room("hazard_room_point", unroll_substeps="yes"))


def test_room_presets_cap_the_line_search_and_zero_restores_mujocos():
    from hasd_jax.config import make_config
    from hasd_jax.presets import ROOM_LS_ITERATIONS

    for preset in ("quick", "paper", "fast"):
        assert make_config("hazard_room_doggo", "hasd", preset).env_options.ls_iterations == ROOM_LS_ITERATIONS == 8
        assert make_config("nav2d", "hasd", preset).env_kwargs() == {}
    cfg = make_config("push_room_point", "lsd", "paper", **{"env.ls_iterations": 0})
    assert cfg.env_kwargs() == {} and cfg.env_options.solver_iterations == 0


def test_an_older_config_json_reads_its_env_and_method_options():
    """Files written before envs and methods held their own options kept them as top-level keys."""
    from hasd_jax.config import config_from_dict, make_config

    room = make_config("hazard_room_point", "smerl", "quick", **{"smerl.weight": 3.0, "env.ls_iterations": 4})
    old = room.to_dict()
    for k in ("options", "env_options"):
        old.pop(k)
    old.update(ls_iterations=4, integrator="", solver_iterations=0, unroll_substeps=False, smerl_weight=3.0,
               smerl_epsilon=0.1, smerl_bonus="dsd")
    assert config_from_dict(old) == room
    cdp = make_config("nav2d", "cdp", "quick")
    old = cdp.to_dict()
    old["cdp"] = old.pop("options")
    assert config_from_dict(old) == cdp
