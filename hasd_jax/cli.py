"""`python -m hasd_jax {train,eval,alpha,render}`; the Makefile calls these.

Bad input ends with one line on stderr (`error: ...`) and exit code 2; a run stopped by the NaN guard
exits with 3, one stopped by Ctrl-C or SIGTERM with 130 or 143 after naming the command that resumes
it. Nothing is written before the config has been validated.
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import signal
import sys
import typing
from typing import Annotated, Optional

import tyro

import envs_mjx
from envs_mjx.teachers import teacher_names
from hasd_jax import overrides as ov
from hasd_jax.config import PRESETS, ConfigError, TrainConfig, make_config, validate
from hasd_jax.errors import RunFailed
from hasd_jax.methods import METHODS
from hasd_jax.overrides import parse_numbers, parse_sweep  # noqa: F401  (the CLI's own parsers)

PROG = "python -m hasd_jax"


def _arg(text: str):
    return tyro.conf.arg(help=text)


@dataclasses.dataclass
class Train:
    """Train a group of runs (alphas x budgets x variants x seeds, vmapped in one process), then evaluate them."""

    env: Annotated[str, _arg("the environment: " + ", ".join(envs_mjx.registered()))] = "nav2d"
    method: Annotated[str, _arg("the method: " + ", ".join(METHODS))] = "hasd"
    preset: Annotated[str, _arg("the preset: " + ", ".join(PRESETS) + " (docs/fidelity.md#presets)")] = "quick"
    seeds: int = 1  # seeds per group: runs seed, seed + 1, ...
    seed: int = 0  # the first seed
    alphas: Optional[str] = None  # comma-separated, e.g. "0,0.1,0.2,0.5,1" (a method with an alpha axis: one run each)
    budgets: Optional[str] = None  # comma-separated total feedback budgets, e.g. "40,160,640" (one run each)
    steps: Optional[int] = None  # env steps per run (None: the preset's)
    num_envs: Optional[int] = None  # envs per run (None: the preset's)
    teacher: Annotated[Optional[str], _arg(
        "who labels the feedback: the env's ground truth (default), " + ", ".join(teacher_names())
        + ", module:function, learned:<reward.npz> or human")] = None
    out: str = "runs"  # where the group's directory goes: <out>/<env>/<method>/<name>
    name: Optional[str] = None  # the group's name (default: the time)
    resume: Optional[str] = None  # a group directory to continue from its last checkpoint
    overwrite: bool = False  # replace an existing group directory of the same name
    eval: bool = True  # evaluate the group when training ends
    progress: bool = True  # a progress bar of env steps
    logger: str = "jsonl"  # jsonl (metrics.jsonl only) or tensorboard (also <run>/tb/, with the evaluation's figures)
    # any config field in its own type: sac.utd=4 feedback.queries=64 cdp.codes=4 env.ls_iterations=0
    set: tuple[str, ...] = ()
    # per-run settings swept in one compiled group, their product x alphas x budgets x seeds:
    # sac.critic_lr=1e-3,3e-4 skill.dsd_scale=1,5 (keys: hasd_jax.config.per_run_keys())
    sweep: tuple[str, ...] = ()
    devices: Optional[int] = None  # shard the runs over devices: -1 = all (every host), n = first n; unset = one
    coordinator: Optional[str] = None  # multi-host: host:port of process 0 (or JAX_COORDINATOR_ADDRESS)
    num_processes: Optional[int] = None  # multi-host: processes in all (or JAX_NUM_PROCESSES)
    process_id: Optional[int] = None  # multi-host: this process, 0..num_processes-1 (or JAX_PROCESS_ID)


@dataclasses.dataclass
class Eval:
    """Re-evaluate a run directory from its last checkpoint (rollouts, metrics, plots)."""

    run: str  # the group directory
    alphas: Optional[str] = None  # an alpha-input method: evaluate at these alphas instead of the training set
    devices: Optional[int] = None  # restore a sharded checkpoint onto these devices (default: as trained)
    sample_actions: bool = False  # roll out sampled actions -> eval_sampled/ (default: mean actions -> eval/)


@dataclasses.dataclass
class Alpha:
    """Evaluate an alpha-HaSD group's policy over a grid of alphas from its last checkpoint, without
    retraining: <group>/alpha/front.csv and front.png (and with --pick, the picked alpha's skills)."""

    run: str  # the alpha-HaSD group directory
    alphas: Optional[str] = None  # comma-separated; default 0, 0.05, ..., 1
    pick: Optional[str] = None  # "knee" or "max coverage s.t. hazard_rate <= 0.01" (max|min METRIC [s.t. ...])


@dataclasses.dataclass
class Render:
    """Render a strip of MuJoCo frames per skill of every run of a room group (CPU offscreen GL) ->
    <run>/plots/frames.png; --format mp4|gif: skill videos of a room or Nav2D group (hasd_jax/video.py)."""

    run: str
    skills: int = 4
    frames: int = 6  # frames per skill, evenly spaced over the episode
    alpha: Optional[float] = None  # the alpha to roll out at (default: the run's own, or 0.2 for alpha-HaSD)
    format: str = "png"  # png (the frames strip), mp4 or gif (<run>/plots/skills.<format>, rooms also skill_<k>)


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


SUMMARY_KEYS = ("coverage", "coverage_norm", "alignment", "alignment_norm", "hazard_rate")


def _print_results(results: dict) -> None:
    """One line per run, or per run and alpha where the run was evaluated at several (an alpha-input
    method): its skills' coverage, alignment and hazard rate."""
    for name, m in results.items():
        per = m.get("per_alpha")
        rows = [(float(a), pm) for a, pm in per.items()] if per else [(m.get("alpha"), m)]
        for alpha, pm in rows:
            print(json.dumps({"run": name, **({"alpha": alpha} if per else {}), **{k: pm[k] for k in SUMMARY_KEYS}}))


class Interrupted(Exception):
    """SIGTERM, turned into an exception so that the group's resume command can be printed."""


def _on_sigterm(signum, frame) -> None:
    raise Interrupted()


def _resume_hint(rd, code: int) -> int:
    """The line after Ctrl-C or SIGTERM: where the group stands and the command that continues it."""
    steps = rd.checkpoint_steps()
    where = f"last checkpoint at env step {steps[-1]}" if steps else "no checkpoint yet: a resume starts from step 0"
    print(f"interrupted ({where}); resume with: {PROG} train --resume {rd}  (or make train RESUME={rd})",
          file=sys.stderr)
    return code


def _train_config(a: Train) -> TrainConfig:
    """The group's config from the command line, every --set value in its field's type."""
    sets = ov.parse_overrides(a.set, a.method, a.env)
    for key in ("seeds", "seed", "steps", "num_envs", "alphas", "budgets"):  # these have their own flags
        if key in sets:
            raise ConfigError(f"{key} has its own flag: pass --{key.replace('_', '-')}, not --set {key}=...")
    for key, kind in (("alphas", float), ("budgets", int)):
        values = parse_numbers(getattr(a, key), key, kind)
        if values is not None:
            sets[key] = values
    if a.teacher:
        sets["feedback.teacher"] = a.teacher
    cfg = make_config(a.env, a.method, a.preset, seeds=a.seeds, seed=a.seed, steps=a.steps, num_envs=a.num_envs,
                      **sets)
    variants = parse_sweep(a.sweep, cfg)
    if variants:
        cfg = dataclasses.replace(cfg, variants=variants)
        validate(cfg)
    return cfg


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
        if not rd.checkpoint_steps():
            print(f"no checkpoint in {rd.checkpoints} yet: training starts from step 0", flush=True)
    else:
        cfg = _train_config(a)
        rd = runner.create_group(cfg, a.out, a.name, overwrite=a.overwrite)
        print(f"run directory: {rd}", flush=True)
    teacher, human = _teachers(cfg, rd)
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        trainer, states = runner.train_group(rd, cfg, resume=bool(a.resume), progress=a.progress,
                                             devices=a.devices, teacher=teacher, human=human, logger=a.logger)
    except KeyboardInterrupt:
        return _resume_hint(rd, 130)
    except Interrupted:
        return _resume_hint(rd, 143)
    finally:
        signal.signal(signal.SIGTERM, previous)
        if human is not None:
            human.close()
    table = rd.load()[1] if sharding.is_writer() else []
    if a.eval:
        results = evaluate.evaluate_group(rd, trainer, states)
        _print_results(results)
        if a.logger == "tensorboard":
            tblog.write_evaluation([rd.run(r["name"]) for r in table], results, trainer.total_steps * cfg.num_envs)
    for r in table:
        run = rd.run(r["name"])
        print(f"run {r['name']}: {run.root}  plots: {run.plots}" + (f"  tensorboard: {run.tensorboard}"
                                                                      if a.logger == "tensorboard" else ""))
    print(f"done: {rd}")
    return 0


def cmd_eval(a: Eval) -> int:
    from hasd_jax import api, runner
    from hasd_jax.labeling.learned import teacher_for
    from hasd_jax.rundir import RunDir

    rd = RunDir(a.run)
    cfg, _ = rd.load()
    teacher, alphas = teacher_for(cfg.feedback.teacher), parse_numbers(a.alphas, "alphas")
    if a.devices is None:
        _print_results(api.load(str(rd), teacher).evaluate(alphas, a.sample_actions))
    else:  # restored sharded onto the devices asked for
        _print_results(runner.evaluate_checkpoint(rd, alphas=alphas, devices=a.devices,
                                                  sample_actions=a.sample_actions, teacher=teacher))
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
    if a.format not in ("png", "mp4", "gif"):
        raise ConfigError(f"--format must be png, mp4 or gif, got {a.format!r}")
    if a.format != "png":
        from hasd_jax import video

        for path in video.render_videos(RunDir(a.run), a.skills, a.format, a.alpha):
            print(f"video: {path}")
        return 0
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
    """The one sentence of tyro's error text that says what is wrong (its box, rules and the line
    pointing at --help left out)."""
    lines = [" ".join(line.strip(" \u2502\u2500\u256d\u256e\u2570\u256f-").split()) for line in text.splitlines()]
    lines = [line for line in lines if line and not line.lower().startswith("for full helptext")]
    told = [line for line in lines if ": " in line]
    return (told or lines or ["bad command line"])[0]


def _parse(argv: list[str]):
    """tyro's parse; a bad command line is one `error: ...` line (exit code 2) instead of tyro's box."""
    check_integer_flags(argv)
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            cmd = tyro.extras.subcommand_cli_from_dict({k: c for k, (c, _) in COMMANDS.items()}, args=argv, prog=PROG)
    except SystemExit as e:
        if e.code not in (0, None):
            where = f"{PROG} {argv[0]} --help" if argv and argv[0] in COMMANDS else f"{PROG} --help"
            print(f"error: {_usage_message(err.getvalue())} (see {where})", file=sys.stderr)
        else:
            sys.stderr.write(err.getvalue())
        raise
    sys.stderr.write(err.getvalue())
    return cmd


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        try:
            cmd = _parse(argv)
        except SystemExit as e:  # --help (0) or a bad command line, already said in one line (2)
            return int(e.code or 0)
        handler = {c: h for c, h in COMMANDS.values()}[type(cmd)]
        return handler(cmd)
    except (ConfigError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RunFailed as e:
        print(f"error: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:  # outside training (train prints the group's resume command itself)
        print("interrupted", file=sys.stderr)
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
