"""Per-run settings in one compiled step (TrainConfig.variants, --sweep): every run of a grid trains
bit for bit as the same settings do without a sweep, in a group of the same size (XLA's CPU kernels
give the same bits for a run only at the same vmapped batch size); one program serves every value."""
import jax
import numpy as np
import pytest

from hasd_jax import cli, loop, rundir, train
from hasd_jax.overrides import parse_sweep
from hasd_jax.config import ConfigError, make_config, per_run_keys, sweep_variants, with_settings

TINY = {"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16), "feedback.hidden": (16, 16), "sac.batch_size": 32,
        "sac.learning_starts": 600, "feedback.start": 1200, "feedback.frequency": 600, "feedback.sessions": 2,
        "feedback.queries": 8, "feedback.max_epochs": 3, "feedback.segment": 10, "eval_skills": 8}

# Two variants that differ in every per-run setting HaSD reads (a learning rate of each module, phi's
# dual, the r_DSD scale, the reward model's training, its query window, the policy's pessimism and
# every teacher setting), each a value that changes the run.
A = {"sac.critic_lr": 1e-3, "sac.actor_lr": 3e-4, "sac.temperature_lr": 1e-3, "sac.tau": 0.005, "sac.gamma": 0.99,
     "sac.init_log_temperature": -4.6, "skill.phi_lr": 1e-3, "skill.dual_lambda0": 3000.0, "skill.dual_lr": 3e-4,
     "skill.dual_eps": 1e-6, "skill.dsd_scale": 1.0, "feedback.lr": 3e-4, "feedback.max_epochs": 3,
     "feedback.stop_accuracy": 0.97, "feedback.query_window": 0, "feedback.pessimism": 0.5,
     "feedback.mistake": 0.0, "feedback.teacher_beta": float("inf"), "feedback.equal_threshold": 0.0,
     "feedback.skip_threshold": -1e9, "feedback.myopic_gamma": 1.0}
B = {"sac.critic_lr": 5e-4, "sac.actor_lr": 1e-4, "sac.temperature_lr": 3e-3, "sac.tau": 0.01, "sac.gamma": 0.95,
     "sac.init_log_temperature": -3.0, "skill.phi_lr": 5e-4, "skill.dual_lambda0": 1000.0, "skill.dual_lr": 1e-3,
     "skill.dual_eps": 1e-3, "skill.dsd_scale": 5.0, "feedback.lr": 1e-3, "feedback.max_epochs": 5,
     "feedback.stop_accuracy": 0.9, "feedback.query_window": 600, "feedback.pessimism": 1.0,
     "feedback.mistake": 0.2, "feedback.teacher_beta": 2.0, "feedback.equal_threshold": 0.05,
     "feedback.skip_threshold": 0.5, "feedback.myopic_gamma": 0.9}


def _cfg(**kw):
    return make_config("nav2d", "hasd", "quick", steps=2400, num_envs=4, chunk=1200, buffer_size=20_000,
                       **{**TINY, **kw})


def _run(states, i):
    return [np.asarray(x)[i] for x in jax.tree.leaves(states.replace(hyper=None))]


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_every_run_of_a_grid_is_the_run_without_one():
    """A 2-variant x 2-seed grid (4 runs) against each variant's settings in a 4-seed group of its own:
    the same chunk metrics and the same final state, bit for bit, for both seeds of both variants."""
    grid = _cfg(seeds=2, variants=(tuple(A.items()), tuple(B.items())))
    assert grid.num_runs == 4
    _, states, logs = loop.train(grid)
    for v, settings in enumerate((A, B)):
        _, alone, alone_logs = loop.train(_cfg(seeds=4, **settings))
        for seed in range(2):
            i = 2 * v + seed
            _same(_run(states, i), _run(alone, seed))
            for chunk, chunk_alone in zip(logs, alone_logs):
                assert {k: x[i] for k, x in chunk.items() if k != "step"} == \
                       {k: x[seed] for k, x in chunk_alone.items() if k != "step"}
    # and the variants really differ (in their trained parameters, not their seed's keys)
    assert not all(np.array_equal(x, y) for x, y in zip(_run(states, 0), _run(states, 2)))


def test_one_program_serves_every_value():
    """Groups that differ only in per-run values lower to the same program text: no value is baked
    into the compiled step, so a sweep is one trace and one compile."""
    texts = []
    for lrs in ((1e-3, 3e-4), (5e-4, 2e-3)):
        cfg = _cfg(variants=sweep_variants({"sac.critic_lr": lrs, "skill.dsd_scale": (1.0, 3.0)}))
        trainer = train.make_trainer(cfg)
        init, chunk = trainer.jitted()
        states = jax.eval_shape(init, train.run_inputs(cfg))
        texts.append(chunk.lower(states, 0, trainer.chunk_steps).as_text())
    assert texts[0] == texts[1]


def test_a_sweep_is_the_product_and_names_its_runs():
    variants = parse_sweep(("sac.critic_lr=1e-3,3e-4", "feedback.query_window=0,7500"), _cfg())
    assert variants == ((("sac.critic_lr", 1e-3), ("feedback.query_window", 0)),
                        (("sac.critic_lr", 1e-3), ("feedback.query_window", 7500)),
                        (("sac.critic_lr", 3e-4), ("feedback.query_window", 0)),
                        (("sac.critic_lr", 3e-4), ("feedback.query_window", 7500)))
    cfg = _cfg(seeds=2, alphas=(0.0, 0.2), variants=variants)
    table = train.run_table(cfg)
    assert cfg.num_runs == len(table) == 16
    names = [rundir.run_name(cfg, r) for r in table]
    assert len(set(names)) == 16 and names[0] == "s0_a0_sac.critic_lr=0.001_feedback.query_window=0"
    assert train.run_config(cfg, table[-1]).sac.critic_lr == 3e-4
    assert train.run_config(cfg, table[-1]).feedback.query_window == 7500
    hyper = train.run_inputs(cfg).hyper
    assert np.asarray(hyper.feedback.query_window).tolist() == [0] * 4 + [7500] * 4 + [0] * 4 + [7500] * 4
    assert set(per_run_keys()) >= set(A)


def test_every_per_run_key_is_read_per_run():
    """Each per-run field changes the compiled step's input, not its program: setting it in a variant
    gives a hyper leaf of that value."""
    cfg = _cfg()
    for key in per_run_keys():
        group, _, name = key.rpartition(".")
        base = getattr(getattr(cfg, group) if group else cfg, name)
        value = 2 if isinstance(base, int) else 0.5
        run = with_settings(cfg, {key: value})
        got = getattr(getattr(run, group) if group else run, name)
        assert got == value, key


@pytest.mark.parametrize("items,message", [
    (("sac.hidden=32,64",), "sac.hidden changes shapes or code paths"),
    (("feedback.selection=uniform",), "feedback.selection changes shapes or code paths"),
    (("sac.nope=1,2",), "unknown option 'sac.nope' to sweep"),
    (("sac.critic_lr=",), "sweep sac.critic_lr has no values"),
    (("sac.critic_lr=1e-3,,3e-4",), "has an empty item"),
    (("sac.critic_lr=fast",), "'fast' is not a number"),
    (("feedback.query_window=1.5",), "is not an integer"),
    (("sac.critic_lr=1e-3,1e-3",), "repeats a value"),
    (("sac.critic_lr=1e-3", "sac.critic_lr=3e-4"), "is given twice"),
    (("sac.critic_lr",), "must look like group.name=v1,v2"),
])
def test_bad_sweeps_are_one_config_error(items, message):
    with pytest.raises(ConfigError, match=message):
        parse_sweep(items, _cfg())


def test_a_value_out_of_range_names_its_variant():
    with pytest.raises(ConfigError, match="variant sac.critic_lr=-0.001: sac.critic_lr must be positive"):
        _cfg(variants=parse_sweep(("sac.critic_lr=1e-3,-1e-3",), _cfg()))
    with pytest.raises(ConfigError, match="feedback.mistake must be in"):
        _cfg(variants=parse_sweep(("feedback.mistake=0.1,1.5",), _cfg()))


def test_bad_sweep_on_the_command_line_writes_nothing(tmp_path, capsys):
    code = cli.main(["train", "--out", str(tmp_path), "--sweep", "sac.hidden=32,64"])
    assert code == 2 and not any(tmp_path.iterdir())
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: sac.hidden changes shapes or code paths")
