"""The chunk loop: jitted chunks of the scan until the run's end, with hooks between them, for every
trainer (the skill trainer, sharded or not, and the downstream meta-controller).

    states, step = run_chunks(trainer, chunk, states, step, hooks)
    trainer, states, logs = train(cfg)          # a whole group in memory, no files

A hook sees the state before each chunk (and may replace it: the human teacher's session) and each
chunk's result after it (the NaN guard, the metrics log, the checkpointer, the progress bar). Hooks
run in the order given, so the NaN guard goes before the log and the checkpointer: a failed chunk
is neither logged nor checkpointed.
"""
from __future__ import annotations

import dataclasses
import time
import types
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from hasd_jax import checkpoint, sharding
from hasd_jax.errors import RunFailed
from hasd_jax.rundir import RunPaths
from hasd_jax.scan import summarise
from hasd_jax.train import Trainer, make_trainer, run_inputs


@dataclasses.dataclass(frozen=True)
class Chunk:
    """What a hook sees after a chunk."""

    step: int  # scan steps done, this chunk included
    length: int  # scan steps of this chunk
    index: int  # chunks run by this call, this one excluded
    states: Any
    log: dict  # `scan.summarise`'s per-run means of the chunk's metrics
    seconds: float  # the chunk's wall time, its compile excluded
    # per run, the chunk's episode ends: {"env_step": [...], "episode_return": [...], "episode_cost": [...]}
    episodes: list[dict] = dataclasses.field(default_factory=list)
    compile_seconds: float = 0.0  # compiling this chunk's program, where this call compiled it first

    def env_steps(self, trainer: Any) -> int:
        return self.step * trainer.cfg.num_envs


class Hook:
    """Work between chunks; every method is optional."""

    def before(self, step: int, states: Any) -> Any:
        return states

    def after(self, chunk: Chunk) -> None:
        pass

    def close(self) -> None:
        pass


def run_chunks(trainer: Any, chunk: Callable, states: Any, step: int, hooks: Sequence[Hook] = (),
               stop_after_chunks: int | None = None) -> tuple[Any, int]:
    """Run `chunk` (a trainer's jitted chunk) from scan step `step` to the run's end, or for
    `stop_after_chunks` chunks; returns the states and the scan step reached. `trainer` gives
    `total_steps`, `next_chunk(step)` and `cfg.num_envs` (env steps per scan step).

    A jitted `chunk` is compiled ahead of each new length and timed apart (`Chunk.compile_seconds`),
    so a chunk's `seconds` are training alone: a time to a quality then does not depend on how long
    XLA took, which varies by card and cache far more than the step does."""
    index, compiled = 0, set()
    try:
        while step < trainer.total_steps:
            for h in hooks:
                states = h.before(step, states)
            n = trainer.next_chunk(step)
            compile_seconds = 0.0
            if n not in compiled and hasattr(chunk, "lower"):
                t0 = time.time()
                chunk.lower(states, step, n).compile()  # the call below finds it in jit's cache
                compile_seconds = time.time() - t0
            compiled.add(n)
            t0 = time.time()
            states, m = chunk(states, step, n)
            jax.block_until_ready(states)
            seconds = time.time() - t0
            step += n
            done = Chunk(step=step, length=n, index=index, states=states,
                         log=summarise(m, step * trainer.cfg.num_envs), seconds=seconds,
                         episodes=episode_ends(m, step - n, trainer.cfg.num_envs), compile_seconds=compile_seconds)
            for h in hooks:
                h.after(done)
            index += 1
            if stop_after_chunks is not None and index >= stop_after_chunks:
                break
    finally:
        for h in hooks:
            h.close()
    return states, step


def episode_ends(metrics: dict, step0: int, num_envs: int) -> list[dict]:
    """Per run, the env step, return and cost of each episode end of a chunk's (length, runs) metrics
    (finite only at an episode's last step): a learning curve finer than one point per chunk."""
    if "episode_return" not in metrics:
        return []
    ret, cost = (np.asarray(metrics[k], np.float64) for k in ("episode_return", "episode_cost"))
    out = []
    for i in range(ret.shape[1]):
        t = np.flatnonzero(np.isfinite(ret[:, i]))
        out.append({"env_step": ((step0 + t + 1) * num_envs).tolist(), "episode_return": ret[t, i].tolist(),
                    "episode_cost": cost[t, i].tolist()})
    return out


@dataclasses.dataclass
class Logs(Hook):
    """Every chunk's per-run means (`scan.summarise`), in memory."""

    lines: list[dict] = dataclasses.field(default_factory=list)

    def after(self, chunk: Chunk) -> None:
        self.lines.append(chunk.log)


def train(cfg: Any, teacher: Any = None, hooks: Sequence[Hook] = ()) -> tuple[Trainer, Any, list[dict]]:
    """Train a whole run group in memory (no files); returns the trainer, final states and every
    chunk's per-run means."""
    trainer = make_trainer(cfg, teacher)
    init, chunk = trainer.jitted()
    logs = Logs()
    states, _ = run_chunks(trainer, chunk, init(run_inputs(cfg)), 0, [*hooks, logs])
    return trainer, states, logs.lines


# -----------------------------------------------------------------------------------------
def finite_report(trainer: Trainer, states: Any, log: dict) -> str | None:
    """Name the first module with a non-finite parameter or loss, or None.

    A NaN loss makes its gradients and so its parameters NaN, so checking parameters catches it
    even though chunk means skip NaN entries (NaN marks steps without an update).
    """
    modules = [("critic", "critic_loss", states.sac.critic), ("actor", "actor_loss", states.sac.actor),
               ("phi", "phi_loss", states.phi.params)]
    if states.reward is not None:
        modules.append(("reward model", None, states.reward.params))
    if states.extra is not None:
        modules += trainer.method.nan_report(states.extra)
    for name, loss_key, params in modules:
        if loss_key is not None and np.any(np.isinf(np.asarray(log.get(loss_key, []), np.float64))):
            return f"{name} loss is not finite"
        if not all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(params)):
            return f"{name} parameters are not finite"
    return None


@dataclasses.dataclass
class NanGuard(Hook):
    """Stops training on a non-finite parameter or loss: a status line in every run's metrics.jsonl
    (`runs`: those this process writes), then RunFailed naming the module. The last good
    checkpoint stays."""

    trainer: Trainer
    runs: Sequence[RunPaths]
    checkpoints: str

    def after(self, chunk: Chunk) -> None:
        bad = finite_report(self.trainer, chunk.states, chunk.log)
        if bad is None:
            return
        at = chunk.env_steps(self.trainer)
        for run in self.runs:
            run.append_metrics({"step": at, "status": "failed", "reason": bad})
        raise RunFailed(f"training stopped at step {at}: {bad}; last good checkpoint kept in {self.checkpoints}")


# metrics.jsonl keys that time the machine, not the training: two runs of one config differ in them alone
WALL_CLOCK_KEYS = ("sps", "train_s", "compile_s")


@dataclasses.dataclass
class MetricsLog(Hook):
    """One metrics.jsonl line per run and chunk: the chunk's means, env-steps/s, the cumulative
    training and compile seconds (`train_s` excludes compiles, `compile_s` counts them), the learning
    curve (`curve`) and the reward model's state."""

    trainer: Trainer
    runs: Sequence[RunPaths]  # those this process writes (none on other processes)
    curve: Callable[[Any], list[dict] | None] | None = None
    train_s: float = 0.0  # training seconds before this call (a resumed run's)
    compile_s: float = 0.0  # compile seconds before this call
    sps: float = dataclasses.field(default=0.0, init=False)
    records: list[dict] = dataclasses.field(default_factory=list, init=False)  # the last chunk's lines, per run

    def after(self, chunk: Chunk) -> None:
        self.records = []
        self.sps = chunk.length * self.trainer.cfg.num_envs / chunk.seconds
        self.train_s += chunk.seconds
        self.compile_s += chunk.compile_seconds
        curves = self.curve(chunk.states) if self.curve is not None else None  # collective where sharded
        reward = chunk.states.reward
        if reward is not None and sharding.is_sharded(reward.sessions):
            reward = _reward_view(reward)
        for i, run in enumerate(self.runs):
            rec = {k: (v[i] if isinstance(v, list) else v) for k, v in chunk.log.items()}
            rec["sps"] = self.sps
            rec["train_s"] = self.train_s
            rec["compile_s"] = self.compile_s
            if curves is not None:
                rec.update(curves[i])
            if reward is not None:
                rec["reward_sessions"] = int(reward.sessions[i])
                rec["reward_accuracy"] = float(reward.accuracy[i])
                rec["reward_labels"] = int(reward.data.valid[i].sum())
            run.append_metrics(rec)
            if i < len(chunk.episodes):
                run.append_episodes({"step": rec["step"], **chunk.episodes[i]})
            self.records.append(rec)


@dataclasses.dataclass
class TensorBoardLog(Hook):
    """--logger tensorboard: after the metrics log, the same lines as scalars in each run's TensorBoard
    writer (`writers`: a `hasd_jax.tblog.Writers` over the runs this process writes)."""

    log: MetricsLog
    writers: Any

    def after(self, chunk: Chunk) -> None:
        for i, rec in enumerate(self.log.records):
            self.writers.scalars(i, rec)
        self.writers.flush()

    def close(self) -> None:
        self.writers.close()


def _reward_view(reward: Any) -> Any:
    """The reward-model numbers logged per run, as host arrays (a sharded state's shards may sit on
    other hosts)."""
    v = sharding.to_host({"sessions": reward.sessions, "accuracy": reward.accuracy, "valid": reward.data.valid})
    return types.SimpleNamespace(sessions=v["sessions"], accuracy=v["accuracy"],
                                 data=types.SimpleNamespace(valid=v["valid"]))


@dataclasses.dataclass
class Checkpointer(Hook):
    """A checkpoint every `every` chunks and at the run's end. It runs after the metrics log: a kill
    in between leaves lines newer than the checkpoint, which a resume drops and recomputes; the
    other order would lose a line."""

    trainer: Trainer
    directory: str
    every: int

    def after(self, chunk: Chunk) -> None:
        if chunk.index % self.every == 0 or chunk.step >= self.trainer.total_steps:
            checkpoint.save(self.directory, chunk.env_steps(self.trainer), chunk.states)


@dataclasses.dataclass
class ProgressBar(Hook):
    """A tqdm bar of env steps (tqdm's own rate is the env-steps/s). It says "compiling" until the first
    chunk's program runs, and moves after every chunk and, given to the trainer as its `on_episode`
    (`Trainer.with_progress`), after every episode inside a chunk too (a host callback that reads the
    scan step only, so the run's numbers are the same)."""

    trainer: Any
    desc: str
    bar: Any = dataclasses.field(default=None, init=False)

    def before(self, step: int, states: Any) -> Any:
        if self.bar is None:
            from tqdm import tqdm

            cfg = self.trainer.cfg
            self.bar = tqdm(total=self.trainer.total_steps * cfg.num_envs, initial=step * cfg.num_envs, unit="step",
                            dynamic_ncols=True, desc=self.desc, postfix="compiling the training step")
        return states

    def tick(self, step: Any) -> None:
        """The scan step reached inside a chunk (from a device callback, once per episode; under a mesh
        once per device, so it moves the bar to `step` rather than by an amount)."""
        done = min(int(step), self.trainer.total_steps) * self.trainer.cfg.num_envs
        if self.bar is not None and done > self.bar.n:
            if self.bar.postfix:
                self.bar.set_postfix_str("", refresh=False)
            self.bar.update(done - self.bar.n)

    def after(self, chunk: Chunk) -> None:
        self.tick(chunk.step)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


HumanLabels = Callable[[Trainer, Any, int], Any]  # (trainer, states, scan step) -> states with the labels


@dataclasses.dataclass
class HumanSessions(Hook):
    """TEACHER=human: before the chunk that follows a scheduled session step, hands the states to
    `teacher` (a person's labels, `hasd_jax.labeling.live.HumanTeacher`), once per session."""

    trainer: Trainer
    teacher: HumanLabels

    def before(self, step: int, states: Any) -> Any:
        steps = self.trainer.human_steps
        if step in steps and int(np.asarray(states.reward.sessions)[0]) <= steps.index(step):
            return self.teacher(self.trainer, states, step)
        return states
