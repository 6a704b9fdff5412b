"""A group's training from its run directory: create it, set up one device or a device mesh,
restore or start the state, and run the chunk loop with its hooks (docs/design.md).

    rd = create_group(cfg, "runs", "name")         # hasd_jax/rundir.py: the directory and its configs
    trainer, states = train_group(rd, cfg)         # hasd_jax/loop.py: chunks, log, checkpoints, NaN guard
    evaluate.evaluate_group(rd, trainer, states)   # hasd_jax/evaluate.py: eval/ and plots/

The teacher is a function the caller hands over (`teacher`, e.g. a saved reward model, or `human`,
a person's labels between chunks); this module knows nothing of where either comes from.
"""
from __future__ import annotations

import os
from typing import Any

import jax

from hasd_jax import checkpoint, evaluate, loop, replay, sharding, tblog
from hasd_jax.config import TrainConfig
from hasd_jax.errors import ConfigError, RunFailed
from hasd_jax.rundir import RunDir, new_name, run_name
from hasd_jax.train import RESTORABLE_FIELDS, RunInputs, Teacher, Trainer, make_trainer, run_inputs, run_table

__all__ = ["RunFailed", "create_group", "evaluate_checkpoint", "restore_group", "restore_states", "train_group"]


def create_group(cfg: TrainConfig, out: str, name: str | None, overwrite: bool = False) -> RunDir:
    """Make the run directory (refusing to overwrite unless told) and write the configs.

    Several processes (multi-host): every one checks, process 0 writes, all meet before returning.
    """
    if jax.process_count() > 1 and not name:
        raise ConfigError("a multi-host run needs --name: every host must agree on the run directory")
    rd = RunDir.for_group(out, cfg, name or new_name())
    if os.path.exists(rd.root) and not overwrite:
        raise ConfigError(f"run directory {rd} exists; pass --resume to continue it or --overwrite to replace it")
    sharding.barrier("create_group:checked")
    if sharding.is_writer():
        rd.write(cfg, run_table(cfg), overwrite=True)
    sharding.barrier("create_group:written")
    return rd


def _table(cfg: TrainConfig) -> list[dict]:
    """The run table as config.json stores it (with each run's name)."""
    return [dict(r, name=run_name(cfg, r)) for r in run_table(cfg)]


def _programs(rd: RunDir, trainer: Trainer, runs: int, devices: int | None, resume: bool):
    """(init, chunk, run inputs, shards or None): one device, or the run axis sharded over `devices`;
    a resumed group defaults to the layout it was trained with, and refuses another padding."""
    if resume:
        devices = sharding.devices_for_group(rd.sharding_record, devices)
    shards = sharding.make_run_sharding(devices, runs)
    if resume:
        sharding.check_resumable(rd.root, rd.sharding_record, shards, runs)
    return (*sharding.programs(trainer, run_inputs(trainer.cfg), shards), shards)


def restore_states(rd: RunDir, trainer: Trainer, init: Any, inputs: RunInputs, shards: Any) -> tuple[int, Any] | None:
    """(env steps, states) of the group's last checkpoint, or None; leaves a checkpoint lacks (of
    `train.RESTORABLE_FIELDS`) are computed alone from `init(inputs)` (XLA drops the rest of the init,
    the buffer included), and then the stored r_psi (`RunState.pref`) is relabelled from the restored
    reward model."""
    missing: list[str] = []
    abstract = jax.eval_shape(init, inputs)
    names = checkpoint.leaf_names(abstract)

    def fresh(wanted: list[str]) -> list:
        missing.extend(wanted)
        at = [names.index(n) for n in wanted]
        return jax.jit(lambda r: [jax.tree.leaves(init(r))[i] for i in at])(inputs)

    target = sharding.restore_target(init, inputs, shards, sharding.read_record(rd.sharding_record) is not None)
    restored = checkpoint.restore(rd.checkpoints, target, fresh, optional=RESTORABLE_FIELDS,
                                  upgrades=[replay.checkpoint_upgrade(abstract.buf)])
    if restored is None or not missing:
        return restored
    step, states = restored
    return step, jax.jit(jax.vmap(trainer.relabelled))(states)


def restore_group(group: RunDir | str, teacher: Teacher | None = None
                  ) -> tuple[TrainConfig, list[dict], Trainer, int, Any] | None:
    """(config, run table, trainer, step, states) of a group's last checkpoint on this one device,
    for reading a group outside training (its skills, its reward models); None without a checkpoint.
    A checkpoint written sharded is brought onto this device."""
    rd = RunDir.of(group)
    cfg, runs = rd.load()
    trainer = make_trainer(cfg, teacher)
    init, _ = trainer.jitted()
    restored = restore_states(rd, trainer, init, run_inputs(cfg), None)
    return None if restored is None else (cfg, runs, trainer, *restored)


def load_trained(group: RunDir | str, teacher: Teacher | None = None, purpose: str = ""
                 ) -> tuple[TrainConfig, list[dict], Trainer, int, Any]:
    """`restore_group` of a group that must have a checkpoint: a ConfigError naming its checkpoints
    folder otherwise (`purpose` ends the message: ' to load')."""
    restored = restore_group(group, teacher)
    if restored is None:
        raise ConfigError(f"no checkpoint in {RunDir.of(group).checkpoints}{purpose}")
    return restored


def train_group(group: RunDir | str, cfg: TrainConfig | None = None, resume: bool = False, progress: bool = True,
                stop_after_chunks: int | None = None, devices: int | None = None, teacher: Teacher | None = None,
                human: loop.HumanLabels | None = None, logger: str = "jsonl") -> tuple[Trainer, Any]:
    """Train (or continue) every run of a group directory, chunk by chunk; returns the trainer and
    the final states.

    `cfg` is the group's config (read from its config.json when not given). `teacher` labels the
    simulated sessions (default: the one the config names); with TEACHER=human, chunks also end at
    every feedback step and `human` (`hasd_jax.labeling.live.HumanTeacher`) brings a person's labels.

    `devices` (None/0: one device; -1: all; n: the first n) shards the run axis over a device mesh;
    a resumed group defaults to the device count it was trained with (hasd_jax/sharding.py).

    `logger` "tensorboard" also writes each chunk's metrics.jsonl line to the run's TensorBoard
    event files (hasd_jax/tblog.py); metrics.jsonl is written either way. `progress` draws a bar
    that moves after every episode (`Trainer.with_progress`).
    """
    rd = RunDir.of(group)
    cfg, table = (cfg, _table(cfg)) if cfg is not None else rd.load()
    tblog.check_logger(logger)
    writer = sharding.is_writer()
    trainer = make_trainer(cfg, teacher)
    bar = loop.ProgressBar(trainer, f"{cfg.env}/{cfg.method} x{len(table)}") if progress and writer else None
    if bar is not None:
        trainer = trainer.with_progress(bar.tick)
    init, chunk, inputs, shards = _programs(rd, trainer, len(table), devices, resume)
    if trainer.human and human is None:
        raise ConfigError("TEACHER=human needs a person on the labeling page: train through the CLI "
                          "(python -m hasd_jax train), which serves it")
    if shards is not None and trainer.human and (shards.padded != shards.runs or jax.process_count() > 1):
        raise ConfigError("TEACHER=human with --devices needs one process and a run count divisible by the devices")
    runs = [rd.run(r["name"]) for r in table] if writer else []
    step, states, train_s, compile_s = 0, None, 0.0, 0.0
    if resume:
        restored = restore_states(rd, trainer, init, inputs, shards)
        if restored is not None:
            env_steps, states = restored
            step = env_steps // cfg.num_envs
            if shards is not None:
                states = shards.place(states)
            for run in runs:
                run.truncate_metrics(env_steps)
            last = rd.run(table[0]["name"]).read_metrics()
            train_s = float(last[-1].get("train_s", 0.0)) if last else 0.0
            compile_s = float(last[-1].get("compile_s", 0.0)) if last else 0.0
    sharding.write_record(rd.sharding_record, shards)
    if states is None:
        states = init(inputs)
    log = loop.MetricsLog(trainer, runs, evaluate.learning_curve(trainer, table) if cfg.curve_skills else None,
                          train_s, compile_s)
    hooks: list[loop.Hook] = [loop.HumanSessions(trainer, human)] if trainer.human else []
    hooks += [loop.NanGuard(trainer, runs, rd.checkpoints), log]
    if logger == "tensorboard":
        hooks.append(loop.TensorBoardLog(log, tblog.Writers(runs)))
    hooks.append(loop.Checkpointer(trainer, rd.checkpoints, cfg.checkpoint_every))
    if bar is not None:
        hooks.append(bar)
    states, _ = loop.run_chunks(trainer, chunk, states, step, hooks, stop_after_chunks)
    return trainer, states


def evaluate_checkpoint(group: RunDir | str, alphas: tuple[float, ...] | None = None, devices: int | None = None,
                        sample_actions: bool = False, teacher: Teacher | None = None) -> dict[str, dict]:
    """`evaluate.evaluate_group` of the group's last checkpoint (a run cut short is evaluated at it),
    restored onto `devices` (by default the count it was trained with)."""
    rd = RunDir.of(group)
    cfg, table = rd.load()
    trainer = make_trainer(cfg, teacher)
    init, _, inputs, shards = _programs(rd, trainer, len(table), devices, resume=True)
    restored = restore_states(rd, trainer, init, inputs, shards)
    if restored is None:
        raise ConfigError(f"no checkpoint in {rd.checkpoints} to evaluate")
    trained_steps, states = restored
    return evaluate.evaluate_group(rd, trainer, states, trained_steps, alphas, sample_actions, runs=table)
