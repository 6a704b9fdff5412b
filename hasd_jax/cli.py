"""`python -m hasd_jax {train,eval,alpha,render}`; the Makefile calls these.

Bad input ends with one line on stderr (`error: ...`) and exit code 2; a run stopped by the NaN guard
exits with 3. Nothing is written before the config has been validated.
"""
from __future__ import annotations

import ast
import contextlib
import dataclasses
import io
import json
import os
import re
import sys
import typing
from typing import Optional

import tyro

from hasd_jax.config import ConfigError, TrainConfig, make_config
from hasd_jax.errors import RunFailed


@dataclasses.dataclass
class Train:
    """Train a group of runs (alphas x budgets x seeds, vmapped in one process), then evaluate them."""

    env: str = "nav2d"
    method: str = "hasd"
    preset: str = "quick"
    seeds: int = 1
    seed: int = 0
    alphas: Optional[str] = None  # comma-separated, e.g. "0,0.1,0.2,0.5,1" (HaSD: one run each)
    budgets: Optional[str] = None  # comma-separated total feedback budgets, e.g. "40,160,640" (one run each)
    steps: Optional[int] = None
    num_envs: Optional[int] = None
    teacher: Optional[str] = None
    out: str = "runs"
    name: Optional[str] = None
    resume: Optional[str] = None  # a run directory to continue from its last checkpoint
    overwrite: bool = False
    no_eval: bool = False
    no_progress: bool = False
    logger: str = "jsonl"  # jsonl (metrics.jsonl only) or tensorboard (also <run>/tb/, with the evaluation's figures)
    set: tuple[str, ...] = ()  # extra overrides: sac.utd=4 feedback.queries=64 ...
    devices: Optional[int] = None  # shard the runs over devices: -1 = all (every host), n = first n; unset = one
    coordinator: Optional[str] = None  # multi-host: host:port of process 0 (or JAX_COORDINATOR_ADDRESS)
    num_processes: Optional[int] = None  # multi-host: processes in all (or JAX_NUM_PROCESSES)
    process_id: Optional[int] = None  # multi-host: this process, 0..num_processes-1 (or JAX_PROCESS_ID)


@dataclasses.dataclass
class Eval:
    """Re-evaluate a run directory from its last checkpoint (rollouts, metrics, plots)."""

    run: str
    alphas: Optional[str] = None  # alpha-HaSD: evaluate at these alphas instead of the training set
    devices: Optional[int] = None  # restore a sharded checkpoint onto these devices (default: as trained)
    sample_actions: bool = False  # roll out sampled actions -> eval_sampled/ (default: mean actions -> eval/)


@dataclasses.dataclass
class Alpha:
    """Evaluate an alpha-HaSD group's policy over a grid of alphas from its last checkpoint, without
    retraining: <group>/alpha/front.csv and front.png (and with --pick, the picked alpha's skills)."""

    run: str
    alphas: Optional[str] = None  # comma-separated; default 0, 0.05, ..., 1
    pick: Optional[str] = None  # "knee" or "max coverage s.t. hazard_rate <= 0.01" (max|min METRIC [s.t. ...])


@dataclasses.dataclass
class Render:
    """Render a strip of MuJoCo frames per skill of every run of a room group (CPU offscreen GL) ->
    <run>/plots/frames.png."""

    run: str
    skills: int = 4
    frames: int = 6  # frames per skill, evenly spaced over the episode
    alpha: Optional[float] = None  # the alpha to roll out at (default: the run's own, or 0.2 for alpha-HaSD)


def parse_numbers(text: str | None, what: str, kind: type = float) -> tuple | None:
    """'0,0.2' (or '0, 0.2', '0 0.2') -> (0.0, 0.2); None or '' -> None; `kind=int` for integers.
    An empty item ('0.1,,0.2', '0.1,') is an error, like any other that is not a number."""
    if text is None or str(text).strip() == "":
        return None
    noun = "integers" if kind is int else "numbers"
    items = re.split(r"\s*,\s*|\s+", str(text).strip())
    if "" in items:
        raise ConfigError(f"{what} must be comma-separated {noun}, got {text!r} (an empty item)")
    try:
        return tuple(kind(x) for x in items)
    except ValueError:
        raise ConfigError(f"{what} must be comma-separated {noun}, got {text!r}") from None


# `--set` values written as a shell user would: true/false/none in any case are Python's literals
_WORDS = {"true": True, "false": False, "none": None}


def parse_overrides(items: tuple[str, ...]) -> dict:
    """`group.name=value` items as a dict: Python literals, true/false/none, else the string."""
    out = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"override {item!r} must look like group.name=value")
        k, v = item.split("=", 1)
        if v.strip().lower() in _WORDS:
            out[k] = _WORDS[v.strip().lower()]
            continue
        try:
            out[k] = ast.literal_eval(v)
        except (ValueError, SyntaxError):
            out[k] = v
    return out


def _teachers(cfg: TrainConfig, rd):
    """(teacher, human) for a group: a saved reward model the config names, and with TEACHER=human a
    labeling page served from the run directory for the whole run."""
    from hasd_jax.labeling.learned import teacher_for
    from hasd_jax.methods import get_method

    human = None
    if cfg.feedback.teacher == "human" and get_method(cfg.method).reward_model:
        import envs_mjx
        from hasd_jax.labeling.live import HumanTeacher, LiveSession

        room = envs_mjx.make(cfg.env, **cfg.env_kwargs()).room
        human = HumanTeacher(LiveSession(rd.labeling_live, room, env=cfg.env))
    return teacher_for(cfg.feedback.teacher), human


def _print_results(results: dict) -> None:
    for name, m in results.items():
        print(json.dumps({"run": name, **{k: m[k] for k in ("coverage", "coverage_norm", "alignment",
                                                            "alignment_norm", "hazard_rate")}}))


def cmd_train(a: Train) -> int:
    from hasd_jax import evaluate, runner, sharding, tblog
    from hasd_jax.rundir import RunDir

    tblog.check_logger(a.logger)
    sharding.maybe_initialize_distributed(a.coordinator, a.num_processes, a.process_id)
    sharding.resolve_devices(a.devices)  # a bad count fails before anything is written
    if a.resume:
        rd = RunDir(a.resume)
        cfg, _ = rd.load()
        print(f"run directory: {rd}", flush=True)
    else:
        overrides = parse_overrides(a.set)
        for key in ("seeds", "seed", "steps", "num_envs", "alphas", "budgets"):  # these have their own flags
            if key in overrides:
                raise ConfigError(f"{key} has its own flag: pass --{key.replace('_', '-')}, not --set {key}=...")
        for key, kind in (("alphas", float), ("budgets", int)):
            values = parse_numbers(getattr(a, key), key, kind)
            if values is not None:
                overrides[key] = values
        if a.teacher:
            overrides["feedback.teacher"] = a.teacher
        cfg = make_config(a.env, a.method, a.preset, seeds=a.seeds, seed=a.seed, steps=a.steps,
                          num_envs=a.num_envs, **overrides)
        rd = runner.create_group(cfg, a.out, a.name, overwrite=a.overwrite)
        print(f"run directory: {rd}", flush=True)
    teacher, human = _teachers(cfg, rd)
    try:
        trainer, states = runner.train_group(rd, cfg, resume=bool(a.resume), progress=not a.no_progress,
                                             devices=a.devices, teacher=teacher, human=human, logger=a.logger)
    finally:
        if human is not None:
            human.close()
    table = rd.load()[1] if sharding.is_writer() else []
    if not a.no_eval:
        _print_results(evaluate.evaluate_group(rd, trainer, states))
        if a.logger == "tensorboard":
            tblog.write_figures([rd.run(r["name"]) for r in table], trainer.total_steps * cfg.num_envs)
    for r in table:
        run = rd.run(r["name"])
        print(f"run {r['name']}: {run.root}  plots: {run.plots}" + (f"  tensorboard: {run.tensorboard}"
                                                                      if a.logger == "tensorboard" else ""))
    print(f"done: {rd}")
    return 0


def cmd_eval(a: Eval) -> int:
    from hasd_jax import runner
    from hasd_jax.labeling.learned import teacher_for
    from hasd_jax.rundir import RunDir

    rd = RunDir(a.run)
    cfg, _ = rd.load()
    _print_results(runner.evaluate_checkpoint(rd, alphas=parse_numbers(a.alphas, "alphas"), devices=a.devices,
                                              sample_actions=a.sample_actions, teacher=teacher_for(cfg.feedback.teacher)))
    return 0


def cmd_alpha(a: Alpha) -> int:
    from hasd_jax import alpha_front
    from hasd_jax.labeling.learned import teacher_for
    from hasd_jax.rundir import RunDir

    rd = RunDir(a.run)
    cfg, _ = rd.load()
    alpha_front.alpha_group(rd, parse_numbers(a.alphas, "alphas"), a.pick, teacher=teacher_for(cfg.feedback.teacher))
    return 0


def cmd_render(a: Render) -> int:
    from hasd_jax import frames
    from hasd_jax.rundir import RunDir

    if a.skills < 1 or a.frames < 1:
        raise ConfigError(f"--skills and --frames must be positive, got {a.skills} and {a.frames}")
    for path in frames.render_group(RunDir(a.run), a.skills, a.frames, a.alpha):
        print(f"frames: {path}")
    return 0


COMMANDS = {"train": (Train, cmd_train), "eval": (Eval, cmd_eval), "alpha": (Alpha, cmd_alpha),
            "render": (Render, cmd_render)}


def check_integer_flags(argv: list[str]) -> None:
    """A ConfigError for a flag of the command that takes an integer given something else (tyro's
    own message for it is a box of many lines)."""
    if not argv or argv[0] not in COMMANDS:
        return
    hints = typing.get_type_hints(COMMANDS[argv[0]][0])
    flags = {f"--{name.replace('_', '-')}" for name, t in hints.items() if t in (int, Optional[int])}
    flags |= {f.replace("-", "_").replace("__", "--", 1) for f in flags}
    for i, arg in enumerate(argv[1:], 1):
        flag, eq, value = arg.partition("=")
        if flag not in flags:
            continue
        if not eq:
            if i + 1 >= len(argv):
                continue
            value = argv[i + 1]
        try:
            int(value)
        except ValueError:
            raise ConfigError(f"{flag} must be an integer, got {value!r}") from None


def _usage_message(text: str) -> str:
    """The first paragraph inside tyro's error box, on one line."""
    lines = [line.strip(" \u2502\u2500") for line in text.splitlines()
             if not line.lstrip().startswith(("\u256d", "\u2570"))]  # the box's top and bottom edges
    para = []
    for line in lines:
        if not line and para:
            break
        if line:
            para.append(line)
    return " ".join(" ".join(para).split()) or "bad command line (see --help)"


def _parse(argv: list[str]):
    """tyro's parse, with its error box preceded by one `error: ...` line (exit code 2)."""
    check_integer_flags(argv)
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            cmd = tyro.extras.subcommand_cli_from_dict({k: c for k, (c, _) in COMMANDS.items()}, args=argv)
    except SystemExit as e:
        if e.code not in (0, None):
            print(f"error: {_usage_message(err.getvalue())}", file=sys.stderr)
        sys.stderr.write(err.getvalue())
        raise
    sys.stderr.write(err.getvalue())
    return cmd


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        cmd = _parse(argv)
        handler = {c: h for c, h in COMMANDS.values()}[type(cmd)]
        return handler(cmd)
    except (ConfigError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RunFailed as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("interrupted; resume with --resume RUN_DIR", file=sys.stderr)
        return 130


def _exit(code: int) -> None:
    """Exit without interpreter-shutdown noise after an error, so the error line stays the last one.
    (The stray "Event loop is closed" tracebacks after a broken checkpoint came from tensorstore reads
    still in flight, which os._exit alone cannot stop; checkpoint._draining_event_loops waits for them.)"""
    sys.stdout.flush()
    sys.stderr.flush()
    if code != 0:
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    _exit(main())
