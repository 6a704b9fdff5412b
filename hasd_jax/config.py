"""Frozen configs, presets (`quick`, `paper`) and validation in one place.

Every value a user can set is checked here, so bad input fails with one clear line before anything
is written. Hyper-parameters of the `paper` preset are the appendix tables (SAC-TQC, LSD, RLHF).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, replace
from typing import Any

import jax
import jax.numpy as jnp

from hasd_jax.errors import ConfigError
from hasd_jax.methods import METHODS as _REGISTRY

METHODS = tuple(_REGISTRY)
FEEDBACK_METHODS = tuple(n for n, m in _REGISTRY.items() if m.reward_model)  # a reward model learned from preferences
GOAL_METHODS = tuple(n for n, m in _REGISTRY.items() if m.goals)  # an exploration phase, then goal skills (CDP)
SELECTIONS = ("uniform", "disagreement", "entropy")
REWARD_INPUTS = ("state_action", "next_state")
PRESETS = ("quick", "paper", "fast")
FAST_ENVS = 16  # envs per run in the `fast` preset
AHASD_ALPHAS = (1.0, 0.5, 0.2, 0.1, 0.0)
_PER_RUN = "per_run"


def per_run(default: Any) -> Any:
    """A field that may differ between the runs of one group: a number that changes no shape and no code
    path, so it travels into the compiled step with each run's state (`TrainConfig.variants`, `--sweep`),
    as alpha does. Every other field is static: the same for the whole group, part of what is compiled."""
    return field(default=default, metadata={_PER_RUN: True})


@dataclass(frozen=True)
class SACConfig:
    hidden: tuple[int, ...] = (256, 256)
    critic_lr: float = per_run(3e-4)
    actor_lr: float = per_run(1e-4)
    n_critics: int = 3
    n_quantiles: int = 25
    drop_per_net: int = 2
    utd: int = 4  # critic updates per scan step
    policy_delay: int = 2  # one actor/entropy update every `policy_delay` critic updates
    batch_size: int = 256
    gamma: float = per_run(0.99)
    tau: float = per_run(0.005)  # Polyak rate (the appendix's smoothing coefficient 0.995 = 1 - tau)
    init_log_temperature: float = per_run(0.0)  # log of SAC's entropy temperature at the start
    # entropy-temperature lr; None = actor_lr (every preset sets the critic's: reference_temperature). Adam
    # moves log(temperature) by about lr per step, so with N envs per scan step it anneals N x slower in env steps
    temperature_lr: float | None = per_run(None)
    # cleanRL's delayed update: after every `policy_delay` critic steps, `policy_delay` actor and temperature
    # steps (its "compensate for the delay" loop), so both step as often as the critic; False: one of each
    compensate_delay: bool = False
    learning_starts: int = 5000  # env steps of uniform random actions before any update
    # the quantile loss's gradient: "autodiff", or "fused" (tqc.quantile_huber_loss_fused: the same
    # gradient written out, which stores no pairwise tensor on GPU; untimed there, slower on CPU)
    quantile_loss: str = "autodiff"

    @property
    def effective_temperature_lr(self) -> float:
        """The entropy temperature's lr: temperature_lr, or actor_lr where it is None."""
        return self.actor_lr if self.temperature_lr is None else self.temperature_lr


@dataclass(frozen=True)
class SkillConfig:
    z_dim: int = 2
    phi_hidden: tuple[int, ...] = (256, 256)
    phi_lr: float = per_run(3e-4)
    dual_lambda0: float = per_run(3000.0)
    dual_eps: float = per_run(1e-6)
    dual_lr: float = per_run(3e-4)
    phi_updates: int = 1  # phi gradient steps per scan step
    # k in HaSD's r = alpha * r_psi + k * r_DSD (the paper's equation has k = 1; k is alpha / k there, since the
    # temperature auto-tunes): CSD-locomotion's --sac_scale_reward. A departure from the paper, off by default.
    dsd_scale: float = per_run(1.0)
    diayn_skills: int = 0  # 0 = continuous z for DIAYN (Gaussian q), >0 = that many discrete skills


@dataclass(frozen=True)
class FeedbackConfig:
    segment: int = 25
    queries: int = 128  # per session
    sessions: int = 10
    frequency: int = 12_000  # env steps between sessions
    start: int = 30_000  # tau: env step of the first session (alpha = 0 before it)
    ensemble: int = 3
    hidden: tuple[int, ...] = (256, 256, 256)
    lr: float = per_run(3e-4)
    batch_size: int = 128
    max_epochs: int = per_run(200)
    stop_accuracy: float = per_run(0.97)
    selection: str = "uniform"
    candidates: int = 10  # disagreement/entropy draw this many times `queries` candidates
    # query candidates come from the newest episodes holding this many transitions (0: the whole buffer):
    # BPref/PEBBLE's reward_model.py draws from its last 100 episodes of 1000 steps, i.e. 100K transitions
    # (100 Nav2D episodes would be 7,500, less than one feedback interval, so every session would label
    # only the skills of the moment)
    query_window: int = per_run(100_000)
    # what r_psi reads: "state_action" r_psi(s, a) as PEBBLE, or "next_state" r_psi(s') (a departure)
    reward_input: str = "state_action"
    # the policy's reward is the ensemble's mean - pessimism * its std (0: the mean, as PEBBLE; a departure)
    pessimism: float = per_run(0.0)
    teacher: str = ""  # '' = the env's ground truth; 'human'; 'learned:<path>'; a teacher name
    skip_threshold: float = per_run(-math.inf)  # skip a query when max segment return <= this
    equal_threshold: float = per_run(0.0)  # label 0.5 when |R1 - R2| < this
    mistake: float = per_run(0.0)  # flip probability
    # BPref's Bradley-Terry rational teacher: sigma2 is preferred with probability sigmoid(beta (R2 - R1))
    # (inf: always the higher return, BPref's oracle). A finite beta makes near-ties coin flips, so r_psi
    # learns no preference between what the teacher barely tells apart, and r_psi ~ beta * r_true.
    teacher_beta: float = per_run(math.inf)
    myopic_gamma: float = per_run(1.0)  # step weight gamma^(seg - 1 - t)

    @property
    def budget(self) -> int:
        return self.queries * self.sessions


@dataclass(frozen=True)
class ScaleConfig:
    """How r_psi and r_DSD are put on one scale before alpha weighs them, for the methods that add
    r_psi to a skill reward (`hasd_jax/reward_scale.py` says what each mode does and what it follows)."""

    mode: str = "raw"  # raw | metra | normalised | threshold | gate
    threshold: float = per_run(0.7)  # tau of `threshold`: r~_psi above it costs nothing (CDP's Nav2D value)
    momentum: float = per_run(0.99)  # per update, of r_DSD's running mean and square (`normalised`)


@dataclass(frozen=True)
class CDPConfig:
    """CDP: exploration + preference until `switch`, then goal skills from a VQ-VAE (reference values
    from HussonnoisMaxence/CDP's Nav2D config: 10 codes of dim 10, 2x32 nets, beta 0.7, 1000 steps)."""

    switch: int = 150_000  # env step: fit the VQ-VAE on the preferred region, start goal skills
    codes: int = 10  # K skills = codebook size
    code_dim: int = 10
    hidden: tuple[int, ...] = (32, 32)
    beta: float = per_run(0.7)  # keep states whose min-max normalised r_psi exceeds beta
    commitment: float = per_run(0.3)
    lr: float = per_run(1e-3)
    fit_steps: int = 1000
    fit_batch: int = 256
    fit_samples: int = 20_000  # buffer transitions scored by r_psi at the switch
    knn: int = 5  # k of the k-NN state-entropy bonus (phase 1)
    pref_weight: float = per_run(1.0)  # w of w * r_psi in phase 1 (the reference adds r_hat unscaled)
    reset_sac: bool = True  # phase 2 starts a fresh SAC, as the reference trains a new agent


@dataclass(frozen=True)
class TrainConfig:
    env: str = "nav2d"
    method: str = "hasd"
    preset: str = "quick"
    steps: int = 100_000  # env steps per run (all envs together)
    num_envs: int = 8
    seeds: int = 1
    seed: int = 0  # first seed; runs use seed, seed + 1, ...
    alphas: tuple[float, ...] = (0.2,)  # HaSD: one run per alpha (vmapped)
    # One run per total feedback budget (vmapped), each asking max(1, budget // sessions) queries per
    # session; () = one budget, the preset's queries x sessions (every group before the budget axis).
    budgets: tuple[int, ...] = ()
    alpha_set: tuple[float, ...] = AHASD_ALPHAS  # alpha-HaSD: sampled per episode
    buffer_size: int = 1_000_000  # transitions
    chunk: int = 25_000  # env steps per jitted call (progress, logging, checkpoints)
    checkpoint_every: int = 1  # chunks
    eval_skills: int = 2000
    curve_skills: int = 0  # >0: after each chunk, roll out this many skills and log curve_coverage etc.
    integrator: str = ""  # MJX rooms: "" = the robot's own (Safety-Gymnasium's); euler | rk4 | implicitfast
    # MJX rooms: MuJoCo's constraint-solver caps (opt.iterations / opt.ls_iterations); 0 = MuJoCo's
    # 100 / 50. The room presets set ls_iterations (ROOM_LS_ITERATIONS): under vmap the line search's
    # cap, not its need, sets the cost (benchmarks/rooms_solver.py).
    solver_iterations: int = 0
    ls_iterations: int = 0
    # MJX rooms: unroll the 10 physics substeps of an env step (no while loop, whose every iteration
    # costs a GPU a host round trip; the same trajectory, tested). Off: it compiles ~10x the physics.
    unroll_substeps: bool = False
    sac: SACConfig = field(default_factory=SACConfig)
    skill: SkillConfig = field(default_factory=SkillConfig)
    feedback: FeedbackConfig = field(default_factory=FeedbackConfig)
    scale: ScaleConfig = field(default_factory=ScaleConfig)
    cdp: CDPConfig = field(default_factory=CDPConfig)
    smerl_epsilon: float = per_run(0.1)  # SMERL: bonus on episodes with return >= R* - eps |R*|
    smerl_weight: float = per_run(10.0)  # SMERL's w
    smerl_bonus: str = "dsd"  # the diversity bonus: 'dsd' (over LSD, as the paper) or 'diayn'
    # Runs of one compiled step that differ in per-run fields (`per_run`): each variant is a tuple of
    # (dotted key, value) pairs applied to this config; () is one variant, the config itself. The run table
    # is variants x alphas x budgets x seeds (`--sweep key=v1,v2` makes the product of its keys).
    variants: tuple[tuple[tuple[str, Any], ...], ...] = ()

    # ---------------------------------------------------------------------------------
    @property
    def scan_steps(self) -> int:
        return self.steps // self.num_envs

    def env_kwargs(self) -> dict[str, Any]:
        """The physics overrides this config passes to `envs_mjx.make` (only the ones it sets)."""
        kwargs: dict[str, Any] = {}
        if self.integrator:
            kwargs["integrator"] = self.integrator
        if self.solver_iterations:
            kwargs["solver_iterations"] = self.solver_iterations
        if self.ls_iterations:
            kwargs["ls_iterations"] = self.ls_iterations
        if self.unroll_substeps:
            kwargs["unroll_substeps"] = True
        return kwargs

    @property
    def run_alphas(self) -> tuple[float, ...]:
        """The alpha of each vmapped run group (HaSD sweeps them; others ignore alpha)."""
        return tuple(self.alphas) if self.method in _REGISTRY and _REGISTRY[self.method].alpha_axis else (0.0,)

    @property
    def run_budgets(self) -> tuple[int, ...]:
        """The total feedback budget of each run of the budget axis: `budgets`, else the preset's one."""
        return tuple(self.budgets) or (self.feedback.budget,)

    def session_queries(self, budget: int) -> int:
        """Queries per session of a run with this total budget (the last `budget % sessions` go unasked)."""
        return max(1, budget // self.feedback.sessions)

    @property
    def group_feedback(self) -> FeedbackConfig:
        """The feedback config the reward modules are built with: the largest run's queries per session
        (static shapes: candidate pool, top-k, dataset capacity); each run asks its own count of them.
        Without a budget axis, `feedback` itself."""
        queries = max(self.session_queries(b) for b in self.run_budgets)
        return self.feedback if queries == self.feedback.queries else replace(self.feedback, queries=queries)

    @property
    def run_variants(self) -> tuple[tuple[tuple[str, Any], ...], ...]:
        """The group's variants: `variants`, or the one variant of no changes."""
        return tuple(self.variants) or ((),)

    @property
    def num_runs(self) -> int:
        return len(self.run_variants) * self.seeds * len(self.run_alphas) * len(self.run_budgets)

    @property
    def uses_feedback(self) -> bool:
        return self.method in FEEDBACK_METHODS

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# ---------------------------------------------------------------------------------------------
# Per-run fields: the config classes are pytrees whose leaves are their per-run fields (all else is
# static metadata), so a run's settings are `with_settings(cfg, variant)` and its compiled step reads
# them from `hyper(...)`, the same config with those leaves as arrays.
GROUPS = {"sac": SACConfig, "skill": SkillConfig, "feedback": FeedbackConfig, "scale": ScaleConfig, "cdp": CDPConfig}


def _register(cls: type) -> None:
    nested = set(GROUPS) if cls is TrainConfig else set()
    fs = dataclasses.fields(cls)
    jax.tree_util.register_dataclass(
        cls, data_fields=[f.name for f in fs if f.metadata.get(_PER_RUN) or f.name in nested],
        meta_fields=[f.name for f in fs if not (f.metadata.get(_PER_RUN) or f.name in nested)])


for _cls in (*GROUPS.values(), TrainConfig):
    _register(_cls)


def per_run_keys() -> tuple[str, ...]:
    """Every per-run field as a dotted key ('sac.critic_lr', 'smerl_weight')."""
    keys = [f"{g}.{f.name}" for g, cls in GROUPS.items() for f in dataclasses.fields(cls) if f.metadata.get(_PER_RUN)]
    keys += [f.name for f in dataclasses.fields(TrainConfig) if f.metadata.get(_PER_RUN)]
    return tuple(keys)


def known_keys() -> tuple[str, ...]:
    """Every field as a dotted key."""
    keys = [f"{g}.{f.name}" for g, cls in GROUPS.items() for f in dataclasses.fields(cls)]
    keys += [f.name for f in dataclasses.fields(TrainConfig) if f.name not in GROUPS]
    return tuple(keys)


def with_settings(cfg: TrainConfig, settings: tuple[tuple[str, Any], ...] | dict[str, Any]) -> TrainConfig:
    """`cfg` with dotted keys set (one variant's run config; nothing validated here)."""
    items = settings.items() if isinstance(settings, dict) else settings
    for key, value in items:
        if "." in key:
            group, name = key.split(".", 1)
            cfg = replace(cfg, **{group: replace(getattr(cfg, group), **{name: value})})
        else:
            cfg = replace(cfg, **{key: value})
    return cfg


def hyper(cfg: TrainConfig) -> TrainConfig:
    """The run's per-run fields as arrays (float32, int32 for integer fields), in the config's own shape:
    what the compiled step reads them from. `sac.temperature_lr` None is resolved to the actor's lr."""
    cfg = replace(cfg, sac=replace(cfg.sac, temperature_lr=cfg.sac.effective_temperature_lr))
    return jax.tree.map(lambda v: jnp.asarray(v, jnp.int32 if isinstance(v, int) else jnp.float32), cfg)


def variant_label(variant: tuple[tuple[str, Any], ...]) -> str:
    """A variant's part of a run name: '_sac.critic_lr=0.001_skill.dsd_scale=5' ('' for no changes)."""
    return "".join(f"_{k}={v:g}" if isinstance(v, float) else f"_{k}={v}" for k, v in variant)


# Every room preset caps MJX's line search at 8 steps (MuJoCo's default is 50). Under vmap each of the
# cap's steps is computed even after the search converges (a lax.cond turned select), so the cap, not
# the need, sets the cost; on CPU 8 gives the same trajectories bit for bit as 50 on every robot and in
# a box pushed in Push-Room, and 1.75-3.1x cheaper except for Point in Hazard-Room, which has no contacts
# (docs/fidelity.md, environments). `--set ls_iterations=0` is MuJoCo's 50.
ROOM_LS_ITERATIONS = 8


def reference_temperature(sac: SACConfig) -> SACConfig:
    """The entropy temperature as cleanRL's SAC (sac_continuous_action.py) and tqc_pytorch tune it: its Adam at
    the critic's lr (cleanRL's `q_lr`), one step per critic step (cleanRL's delayed update runs
    `policy_frequency` actor and temperature steps after every `policy_frequency` critic steps; TQC steps
    both every step). Stepped once per actor step at the actor's lr instead, it anneals 6x slower per env
    step at the paper preset, and the skills have not formed when feedback starts."""
    return replace(sac, temperature_lr=sac.critic_lr, compensate_delay=True)


def paper_preset(env: str) -> dict[str, Any]:
    """Appendix values: Nav2D or Safety-Gymnasium (rooms). Nav2D adds a learning curve of 500 skills
    per chunk (a GPU rolls them out in well under a second; the curve shows when a run is done); the
    rooms do not, since 500 MJX rollouts of 200-400 steps would cost several seconds per chunk."""
    if env.startswith("nav2d"):
        return dict(
            steps=1_000_000, num_envs=1, chunk=25_000, curve_skills=500,
            sac=reference_temperature(SACConfig()), skill=SkillConfig(), feedback=FeedbackConfig(),
        )
    long = any(r in env for r in ("doggo", "ant"))
    return dict(
        steps=10_000_000 if long else 5_000_000, num_envs=1, chunk=50_000, eval_skills=1000,
        ls_iterations=ROOM_LS_ITERATIONS,
        sac=reference_temperature(SACConfig(hidden=(512, 512), critic_lr=1e-4, actor_lr=3e-5)),
        skill=SkillConfig(phi_hidden=(512, 512), phi_lr=1e-4),
        feedback=FeedbackConfig(segment=50, queries=280, frequency=50_000, start=150_000, batch_size=256),
    )


def fast_preset(env: str) -> dict[str, Any]:
    """`paper` with 16 envs per run and the same gradient samples per env step.

    One scan step collects 16 transitions and still makes `utd` = 4 critic updates, each on a
    16x larger batch (4096, the paper's 4 x 256 samples per env step), so a run needs 16x fewer
    sequential steps; a 4096-batch step still costs 5.7x a 256-batch one on an H200 at Nav2D's
    widths (measured: 2.8x the paper preset's env-steps/s, not 16x). Feedback schedule,
    learning start and buffer size stay in env steps, as in `paper`. So does the entropy temperature's
    schedule: Adam moves log(temperature) by about its lr per temperature step, and a fast run makes 16x
    fewer of them per env step, so its temperature lr is 16x the paper's. Without that the policy stayed
    near-uniform past 100K env steps on an H200 (docs/fidelity.md, presets).
    """
    base = paper_preset(env)
    sac = base["sac"]
    base.update(num_envs=FAST_ENVS, chunk=base["chunk"] * 4,  # a chunk is seconds here: checkpoint less often
                sac=replace(sac, batch_size=sac.batch_size * FAST_ENVS,
                            temperature_lr=sac.effective_temperature_lr * FAST_ENVS))
    return base


def quick_preset(env: str) -> dict[str, Any]:
    """A 2-core-CPU run of minutes that still shows the effects.

    8 envs, 2x64 nets, 2 critic updates per 8 env steps, and a low initial entropy temperature
    (exp(-4.6) = 0.01): with Nav2D's 0.04-unit steps the skill reward is ~1e-2 per step, and at the
    usual temperature of 1 the policy stays random for longer than the whole quick run.
    """
    base = dict(
        steps=100_000, num_envs=8, chunk=25_000, eval_skills=500,
        sac=reference_temperature(SACConfig(hidden=(64, 64), utd=2, policy_delay=2, batch_size=128,
                                            learning_starts=2_000, critic_lr=1e-3, actor_lr=3e-4, init_log_temperature=-4.6)),
        skill=SkillConfig(phi_hidden=(64, 64), phi_lr=1e-3),
        feedback=FeedbackConfig(hidden=(64, 64), queries=64, sessions=6, frequency=10_000, start=20_000,
                                max_epochs=50),
    )
    if not env.startswith("nav2d"):
        base.update(steps=40_000, eval_skills=64, chunk=10_000, ls_iterations=ROOM_LS_ITERATIONS,
                    feedback=FeedbackConfig(hidden=(128, 128), segment=50, queries=32, sessions=3,
                                            frequency=8_000, start=16_000, max_epochs=20))
    return base


def cdp_preset(preset: str, values: dict[str, Any]) -> dict[str, Any]:
    """CDP's schedule on top of a preset: every feedback session before the switch, since the region
    is fit once there (the reference asks all its labels during exploration). Same budget as HaSD.

    quick: switch at 40% of the run, sessions evenly from 10% until then; paper and fast: switch
    after the preset's last session.
    """
    f = values["feedback"]
    if preset in ("paper", "fast"):
        last = f.start + (f.sessions - 1) * f.frequency
        return {"cdp": CDPConfig(switch=last + f.frequency)}
    switch = int(0.4 * values["steps"])
    start = int(0.1 * values["steps"])
    return {"cdp": CDPConfig(switch=switch),
            "feedback": replace(f, start=start, frequency=max(1, (switch - start) // f.sessions))}


# Options renamed since configs were first written: config.json files and overrides that use the old
# names still load, under the new ones.
RENAMED = {"sac.alpha_lr": "sac.temperature_lr", "sac.init_log_alpha": "sac.init_log_temperature"}


def config_from_dict(d: dict[str, Any]) -> TrainConfig:
    """Inverse of TrainConfig.to_dict (lists back to tuples, renamed options under their new names),
    validated: how a config.json is read."""
    d = dict(d)
    for key, cls in (("sac", SACConfig), ("skill", SkillConfig), ("feedback", FeedbackConfig), ("scale", ScaleConfig),
                     ("cdp", CDPConfig)):
        sub = {_renamed(key, k): tuple(v) if isinstance(v, list) else v for k, v in d.get(key, {}).items()}
        d[key] = cls(**sub)
    d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    d["variants"] = tuple(tuple(tuple(kv) for kv in v) for v in d.get("variants", ()))
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    cfg = TrainConfig(**{k: v for k, v in d.items() if k in names})
    validate(cfg)
    return cfg


def _renamed(group: str, name: str) -> str:
    """An option of `group`'s name today (see RENAMED)."""
    return RENAMED.get(f"{group}.{name}", f"{group}.{name}").split(".", 1)[1]


def make_config(env: str = "nav2d", method: str = "hasd", preset: str = "quick", **overrides: Any) -> TrainConfig:
    """Resolve a preset for `env`, apply overrides (nested ones as 'sac.utd' style keys), validate."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    values = {"paper": paper_preset, "fast": fast_preset, "quick": quick_preset}[preset](env)
    values.update(env=env, method=method, preset=preset)
    if method in GOAL_METHODS:
        values.update(cdp_preset(preset, {**values, "steps": overrides.get("steps") or values["steps"]}))
    nested: dict[str, dict[str, Any]] = {}
    for k, v in overrides.items():
        if v is None and "." not in k:  # an unset top-level flag (--steps ...); a nested None is a value
            continue
        if "." in k:
            group, name = RENAMED.get(k, k).split(".", 1)
            nested.setdefault(group, {})[name] = v
        else:
            values[k] = v
    top = {f.name for f in dataclasses.fields(TrainConfig)}
    bad = [k for k in values if k not in top]
    if bad:
        raise ConfigError(f"unknown option {bad[0]!r}")
    cfg = TrainConfig(**values)
    for group, kv in nested.items():
        if group not in ("sac", "skill", "feedback", "scale", "cdp"):
            raise ConfigError(f"unknown option group {group!r}")
        sub = getattr(cfg, group)
        bad = [n for n in kv if n not in {f.name for f in dataclasses.fields(sub)}]
        if bad:
            raise ConfigError(f"unknown option {group}.{bad[0]}")
        cfg = replace(cfg, **{group: replace(sub, **kv)})
    validate(cfg)
    return cfg


def _check(ok: bool, msg: str) -> None:
    if not ok:
        raise ConfigError(msg)


def validate(cfg: TrainConfig) -> None:
    """Every range and name in one place; raises ConfigError with one line."""
    from envs_mjx import registered
    from envs_mjx.teachers import teacher_names

    _check(cfg.env in registered(), f"unknown env {cfg.env!r}; known: {', '.join(registered())}")
    _check(cfg.method in METHODS, f"unknown method {cfg.method!r}; known: {', '.join(METHODS)}")
    for name in ("steps", "num_envs", "seeds", "chunk", "eval_skills", "buffer_size", "checkpoint_every"):
        v = getattr(cfg, name)
        _check(isinstance(v, int) and not isinstance(v, bool) and v > 0, f"{name} must be a positive integer, got {v!r}")
    _check(isinstance(cfg.curve_skills, int) and cfg.curve_skills >= 0,
           f"curve_skills must be an integer >= 0, got {cfg.curve_skills!r}")
    _check(cfg.seed >= 0, f"seed must be >= 0, got {cfg.seed}")
    _check(cfg.steps >= cfg.num_envs, "steps must be at least num_envs")
    is_room = cfg.env.startswith(("hazard_room", "push_room"))
    if cfg.integrator:
        from envs_mjx.rooms.room import INTEGRATORS

        _check(is_room, f"integrator is an MJX room option; {cfg.env!r} has no integrator to set")
        _check(cfg.integrator in INTEGRATORS, f"unknown integrator {cfg.integrator!r}; choose from {', '.join(INTEGRATORS)}")
    for name in ("solver_iterations", "ls_iterations"):
        v = getattr(cfg, name)
        _check(isinstance(v, int) and not isinstance(v, bool) and v >= 0,
               f"{name} must be an integer >= 0 (0 = MuJoCo's default), got {v!r}")
        _check(v == 0 or is_room, f"{name} is an MJX room option; {cfg.env!r} has no constraint solver to set")
    _check(isinstance(cfg.unroll_substeps, bool), f"unroll_substeps must be true or false, got {cfg.unroll_substeps!r}")
    _check(not cfg.unroll_substeps or is_room, f"unroll_substeps is an MJX room option; {cfg.env!r} has no substeps")
    _check(len(cfg.alphas) > 0, "alphas must not be empty")
    for a in tuple(cfg.alphas) + tuple(cfg.alpha_set):
        _check(math.isfinite(a), f"alpha must be finite, got {a}")
        _check(a >= 0, f"alpha must be >= 0 for training, got {a} (the paper warns that a negative alpha "
                       "learns skills contrary to human values)")
    _check_budgets(cfg)
    _check_variants(cfg)
    s, k, f = cfg.sac, cfg.skill, cfg.feedback
    for name in ("utd", "policy_delay", "batch_size", "n_critics", "n_quantiles"):
        _check(getattr(s, name) > 0, f"sac.{name} must be positive")
    _check(s.utd % s.policy_delay == 0, "sac.utd must be a multiple of sac.policy_delay")
    _check(0 <= s.drop_per_net < s.n_quantiles, "sac.drop_per_net must be in [0, n_quantiles)")
    _check(0 < s.gamma < 1, "sac.gamma must be in (0, 1)")
    _check(0 < s.tau <= 1, "sac.tau must be in (0, 1]")
    _check(s.quantile_loss in ("autodiff", "fused"),
           f"sac.quantile_loss must be 'autodiff' or 'fused', got {s.quantile_loss!r}")
    for name in ("critic_lr", "actor_lr"):
        _check(getattr(s, name) > 0, f"sac.{name} must be positive")
    _check(s.temperature_lr is None or s.temperature_lr > 0,
           f"sac.temperature_lr must be positive or None, got {s.temperature_lr!r}")
    _check(s.learning_starts >= 0, "sac.learning_starts must be >= 0")
    _check(k.z_dim > 0 and k.phi_lr > 0 and k.dual_lambda0 > 0 and k.phi_updates >= 1, "invalid skill settings")
    _check(f.selection in SELECTIONS, f"unknown query selection {f.selection!r}; known: {', '.join(SELECTIONS)}")
    _check(f.segment > 0 and f.queries > 0 and f.sessions > 0 and f.frequency > 0, "feedback sizes must be positive")
    _check(f.start >= 0, "feedback.start must be >= 0")
    _check(0.0 <= f.mistake <= 1.0, f"feedback.mistake must be in [0, 1], got {f.mistake}")
    _check(f.teacher_beta > 0, f"feedback.teacher_beta must be > 0 (inf: the deterministic teacher), got {f.teacher_beta}")
    _check(0.0 < f.myopic_gamma <= 1.0, "feedback.myopic_gamma must be in (0, 1]")
    _check(isinstance(f.query_window, int) and not isinstance(f.query_window, bool) and f.query_window >= 0,
           f"feedback.query_window must be an integer >= 0 (0 = the whole buffer), got {f.query_window!r}")
    _check(f.reward_input in REWARD_INPUTS,
           f"feedback.reward_input must be one of {', '.join(REWARD_INPUTS)}, got {f.reward_input!r}")
    _check(f.pessimism >= 0, f"feedback.pessimism must be >= 0, got {f.pessimism}")
    _check(k.dsd_scale > 0, f"skill.dsd_scale must be positive, got {k.dsd_scale}")
    _check_scale(cfg)
    _check(isinstance(s.compensate_delay, bool), f"sac.compensate_delay must be true or false, got {s.compensate_delay!r}")
    _check(f.candidates >= 1 and f.ensemble >= 1 and f.batch_size >= 1 and f.max_epochs >= 1, "invalid feedback settings")
    if f.teacher and f.teacher != "human" and not f.teacher.startswith("learned:"):
        _check(f.teacher in teacher_names() or ":" in f.teacher,
               f"unknown teacher {f.teacher!r}; known: {', '.join(teacher_names())}, human, module:function "
               "or learned:<path>")
    if cfg.uses_feedback:
        last = f.start + (f.sessions - 1) * f.frequency
        _check(last < cfg.steps, f"feedback schedule does not fit: the last session is at step {last} but the run "
                                 f"has {cfg.steps} steps (lower feedback.sessions/frequency/start or raise steps)")
    _check(cfg.buffer_size >= 2 * cfg.num_envs, "buffer_size too small")
    _check(cfg.smerl_bonus in ("dsd", "diayn"), f"smerl_bonus must be 'dsd' or 'diayn', got {cfg.smerl_bonus!r}")
    _check(cfg.smerl_epsilon >= 0 and cfg.smerl_weight >= 0, "smerl_epsilon and smerl_weight must be >= 0")
    c = cfg.cdp
    for name in ("codes", "code_dim", "fit_steps", "fit_batch", "fit_samples", "knn"):
        v = getattr(c, name)
        _check(isinstance(v, int) and not isinstance(v, bool) and v > 0,
               f"cdp.{name} must be a positive integer, got {v!r}")
    _check(c.codes >= 2, "cdp.codes must be at least 2")
    _check(0.0 <= c.beta < 1.0, f"cdp.beta must be in [0, 1), got {c.beta}")
    _check(c.lr > 0 and c.commitment >= 0 and c.pref_weight >= 0,
           "cdp.lr must be > 0, cdp.commitment and cdp.pref_weight >= 0")
    _check(c.fit_samples >= c.codes, "cdp.fit_samples must be at least cdp.codes")
    _check(c.knn < c.fit_batch and c.knn < cfg.sac.batch_size, "cdp.knn must be below sac.batch_size and cdp.fit_batch")
    if cfg.method in GOAL_METHODS:
        _check(cfg.skill.z_dim >= 2, "cdp maps z to a code by the angle of its first two dims: "
                                     "skill.z_dim must be >= 2")
        _check(0 < c.switch < cfg.steps, f"cdp.switch must be in (0, steps), got {c.switch}")
        last = f.start + (f.sessions - 1) * f.frequency
        _check(last < c.switch, f"cdp: the last feedback session (step {last}) must come before cdp.switch "
                                f"({c.switch}): the preferred region is fit once, at the switch")


def _field_type(key: str) -> str:
    """The annotation of a dotted key's field, as written ('float', 'int', 'float | None', ...)."""
    group, _, name = key.rpartition(".")
    cls = GROUPS[group] if group else TrainConfig
    return str(next(f.type for f in dataclasses.fields(cls) if f.name == name))


def check_settings_key(key: str) -> None:
    """A key a variant or --sweep may set: a per-run field (ConfigError naming the problem otherwise)."""
    if key in per_run_keys():
        return
    if key in known_keys():
        raise ConfigError(f"{key} changes shapes or code paths, so it cannot differ between the runs of one "
                          f"compiled group: run one group per value (per-run keys: {', '.join(per_run_keys())})")
    raise ConfigError(f"unknown option {key!r} to sweep (per-run keys: {', '.join(per_run_keys())})")


def _check_variants(cfg: TrainConfig) -> None:
    """Each variant sets per-run keys to values of their type, distinct variants, and each variant's
    run config is valid."""
    _check(isinstance(cfg.variants, tuple), f"variants must be a tuple, got {type(cfg.variants).__name__}")
    if not cfg.variants:
        return
    _check(len(set(cfg.variants)) == len(cfg.variants), "variants must be distinct")
    base = replace(cfg, variants=())
    for v in cfg.variants:
        _check(isinstance(v, tuple) and len(v) > 0, f"a variant must set at least one key, got {v!r}")
        for key, value in v:
            check_settings_key(key)
            kind = _field_type(key)
            ok = (isinstance(value, int) and not isinstance(value, bool)) if kind == "int" else (
                isinstance(value, (int, float)) and not isinstance(value, bool))
            _check(ok, f"{key} takes {'an integer' if kind == 'int' else 'a number'}, got {value!r}")
        try:
            validate(with_settings(base, v))
        except ConfigError as e:
            raise ConfigError(f"variant {' '.join(f'{k}={x}' for k, x in v)}: {e}") from None


def sweep_variants(sweep: dict[str, tuple[Any, ...]]) -> tuple[tuple[tuple[str, Any], ...], ...]:
    """`--sweep`'s product grid as variants, the first key slowest: {'a': (1, 2), 'b': (3,)} ->
    ((('a', 1), ('b', 3)), (('a', 2), ('b', 3)))."""
    import itertools

    for key, values in sweep.items():
        check_settings_key(key)
        _check(len(values) > 0, f"sweep {key} has no values")
        _check(len(set(values)) == len(values), f"sweep {key} repeats a value: {values}")
    keys = list(sweep)
    return tuple(tuple(zip(keys, combo)) for combo in itertools.product(*(sweep[k] for k in keys)))


def parse_sweep_value(key: str, text: str) -> Any:
    """One value of `--sweep key=v1,v2` in its field's type (an integer field takes integers only)."""
    check_settings_key(key)
    kind = _field_type(key)
    try:
        number = float(text)
    except ValueError:
        raise ConfigError(f"sweep {key}: {text!r} is not a number") from None
    if kind == "int":
        _check(number.is_integer() and "." not in text and "e" not in text.lower(),
               f"sweep {key}: {text!r} is not an integer")
        return int(number)
    return number


def _check_scale(cfg: TrainConfig) -> None:
    """A scale mode other than raw needs a method that adds r_psi to a skill reward."""
    from hasd_jax.reward_scale import MODES

    sc = cfg.scale
    _check(sc.mode in MODES, f"scale.mode must be one of {', '.join(MODES)}, got {sc.mode!r}")
    supported = _REGISTRY[cfg.method].scale_modes
    _check(sc.mode in supported, f"scale.mode {sc.mode!r} does not apply to {cfg.method} "
                                 f"(its modes: {', '.join(supported)})")
    _check(math.isfinite(sc.threshold), f"scale.threshold must be finite, got {sc.threshold}")
    _check(0.0 <= sc.momentum < 1.0, f"scale.momentum must be in [0, 1), got {sc.momentum}")


def _check_budgets(cfg: TrainConfig) -> None:
    """A budget axis needs a reward model to spend it on, and simulated labels: a person labels every
    run's queries in one session (hasd_jax.labeling.live.HumanTeacher), which is not split per budget."""
    _check(isinstance(cfg.budgets, (tuple, list)), f"budgets must be a tuple of integers, got {cfg.budgets!r}")
    if not cfg.budgets:
        return
    _check(cfg.uses_feedback, f"budgets apply to methods with a reward model ({', '.join(FEEDBACK_METHODS)}); "
                              f"{cfg.method} has none")
    for b in cfg.budgets:
        _check(isinstance(b, int) and not isinstance(b, bool) and b > 0,
               f"budgets must be positive integers, got {b!r}")
    _check(len(set(cfg.budgets)) == len(cfg.budgets), f"budgets must be distinct, got {tuple(cfg.budgets)}")
    _check(cfg.feedback.teacher != "human", "budgets need a simulated teacher: TEACHER=human labels one budget "
                                            "per group (drop --budgets or the human teacher)")
