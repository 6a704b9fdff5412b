"""Frozen configs and their validation, for every env and method alike.

Every value a user can set is checked here (or by its env's options and its method's `check`, which
this module calls), so bad input fails with one clear line before anything is written. The presets'
values are `hasd_jax.presets`'; a method's own options and preset tweaks are its plug-in's
(`hasd_jax.methods`); an env's settings are its options type (`envs_mjx.options_type`). Fields made
with `per_run` may differ between the runs of one compiled group (`variants`, `--sweep`).
"""
from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Any

import jax
import jax.numpy as jnp

from hasd_jax import presets
from hasd_jax.errors import ConfigError
from hasd_jax.methods import METHODS as _REGISTRY
from hasd_jax.per_run import is_per_run, per_run, register

SELECTIONS = ("uniform", "disagreement", "entropy")
REWARD_INPUTS = ("state_action", "next_state")
PRESETS = presets.PRESETS
ALPHA_SET = (1.0, 0.5, 0.2, 0.1, 0.0)  # the alphas an alpha-input method draws from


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
    # the dtype the actor's and critics' hidden layers compute in: "float32", or "bfloat16" (parameters,
    # gradients, Adam and the outputs stay float32; at large batches about 30 % fewer bytes per update, half
    # with the fused quantile loss: docs/performance.md)
    hidden_dtype: str = "float32"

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
    # k, the weight of r_DSD where a method adds r_psi to it: r = alpha * r_psi + k * r_DSD (the paper's equation
    # has k = 1; k is alpha / k there, since the temperature auto-tunes): CSD-locomotion's --sac_scale_reward.
    # A departure from the paper, off by default.
    dsd_scale: float = per_run(1.0)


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
    # (100 episodes of 75 steps would be 7,500, less than one feedback interval, so every session would
    # label only the skills of the moment)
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
    # tau of `threshold`: r~_psi above it costs nothing. 0.5, not CDP's 0.7: a lower tau penalises fewer
    # of the transitions the teacher rates the same, and leaves the skills more headings (docs/collapse.md)
    threshold: float = per_run(0.5)
    momentum: float = per_run(0.99)  # per update, of r_DSD's running mean and square (`normalised`)


@dataclass(frozen=True)
class TrainConfig:
    env: str  # a name of envs_mjx.ENVS
    method: str  # a name of hasd_jax.methods.METHODS
    preset: str = "quick"
    steps: int = 100_000  # env steps per run (all envs together)
    num_envs: int = 8
    seeds: int = 1
    seed: int = 0  # first seed; runs use seed, seed + 1, ...
    alphas: tuple[float, ...] = (0.2,)  # a method with an alpha axis: one run per alpha (vmapped)
    # One run per total feedback budget (vmapped), each asking max(1, budget // sessions) queries per
    # session; () = one budget, the preset's queries x sessions.
    budgets: tuple[int, ...] = ()
    alpha_set: tuple[float, ...] = ALPHA_SET  # an alpha-input method: sampled per episode
    buffer_size: int = 1_000_000  # transitions
    chunk: int = 25_000  # env steps per jitted call (progress, logging, checkpoints)
    checkpoint_every: int = 1  # chunks
    eval_skills: int = 2000
    curve_skills: int = 0  # >0: after each chunk, roll out this many skills and log curve_coverage etc.
    env_options: Any = None  # the env's settings (`envs_mjx.options_type(env)`, e.g. a room's physics), or None
    sac: SACConfig = field(default_factory=SACConfig)
    skill: SkillConfig = field(default_factory=SkillConfig)
    feedback: FeedbackConfig = field(default_factory=FeedbackConfig)
    scale: ScaleConfig = field(default_factory=ScaleConfig)
    options: Any = None  # the method's own options (`Method.options_type`), or None
    # Runs of one compiled step that differ in per-run fields (`per_run`): each variant is a tuple of
    # (dotted key, value) pairs applied to this config; () is one variant, the config itself. The run table
    # is variants x alphas x budgets x seeds (`--sweep key=v1,v2` makes the product of its keys).
    variants: tuple[tuple[tuple[str, Any], ...], ...] = ()

    # ---------------------------------------------------------------------------------
    @property
    def scan_steps(self) -> int:
        return self.steps // self.num_envs

    def env_kwargs(self) -> dict[str, Any]:
        """The constructor arguments `env_options` gives `envs_mjx.make` (only the settings it changes)."""
        return self.env_options.kwargs() if self.env_options is not None else {}

    @property
    def run_alphas(self) -> tuple[float, ...]:
        """The alpha of each vmapped run group (a method with an alpha axis sweeps them; others ignore alpha)."""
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
        return self.method in _REGISTRY and _REGISTRY[self.method].reward_model

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# ---------------------------------------------------------------------------------------------
# Per-run fields: the config classes are pytrees whose leaves are their per-run fields (all else is
# static metadata), so a run's settings are `with_settings(cfg, variant)` and its compiled step reads
# them from `hyper(...)`, the same config with those leaves as arrays.
GROUPS = {"sac": SACConfig, "skill": SkillConfig, "feedback": FeedbackConfig, "scale": ScaleConfig}
for _cls in GROUPS.values():
    register(_cls)
register(TrainConfig, nested=(*GROUPS, "options"))
ENV_GROUP = "env"  # the dotted prefix of `env_options` (--set env.ls_iterations=0)


def _options_group(method: str) -> str:
    m = _REGISTRY.get(method)
    return m.options_group if m is not None and m.options_type is not None else ""


def _group_class(group: str, method: str, env: str) -> type | None:
    """The dataclass behind a dotted group name for this method and env, or None."""
    if group in GROUPS:
        return GROUPS[group]
    if group and group == _options_group(method):
        return _REGISTRY[method].options_type
    if group == ENV_GROUP:
        import envs_mjx

        try:
            return envs_mjx.options_type(env)
        except envs_mjx.UnknownEnvError:
            return None
    return None


def _field_of(cfg: TrainConfig, group: str) -> str:
    """TrainConfig's field that holds a dotted group ('sac' -> sac, the options group -> options)."""
    return group if group in GROUPS else ("env_options" if group == ENV_GROUP else "options")


def per_run_keys(cfg: TrainConfig | None = None) -> tuple[str, ...]:
    """Every per-run field as a dotted key ('sac.critic_lr'), with `cfg`'s method options' ('<group>.<name>')."""
    keys = [f"{g}.{f.name}" for g, cls in GROUPS.items() for f in dataclasses.fields(cls) if is_per_run(f)]
    group = _options_group(cfg.method) if cfg is not None else ""
    if group:
        keys += [f"{group}.{f.name}" for f in dataclasses.fields(_REGISTRY[cfg.method].options_type) if is_per_run(f)]
    return tuple(keys)


def known_keys(cfg: TrainConfig | None = None) -> tuple[str, ...]:
    """Every field as a dotted key (with `cfg`'s method options and env options)."""
    keys = [f"{g}.{f.name}" for g, cls in GROUPS.items() for f in dataclasses.fields(cls)]
    keys += [f.name for f in dataclasses.fields(TrainConfig) if f.name not in (*GROUPS, "options", "env_options")]
    if cfg is not None:
        for group in (_options_group(cfg.method), ENV_GROUP):
            cls = _group_class(group, cfg.method, cfg.env) if group else None
            if cls is not None:
                keys += [f"{group}.{f.name}" for f in dataclasses.fields(cls)]
    return tuple(keys)


def setting(cfg: TrainConfig, key: str) -> Any:
    """The value of a dotted key ('sac.critic_lr', 'steps') in `cfg`."""
    if "." not in key:
        return getattr(cfg, key)
    group, name = key.split(".", 1)
    return getattr(getattr(cfg, _field_of(cfg, group)), name)


def with_settings(cfg: TrainConfig, settings: tuple[tuple[str, Any], ...] | dict[str, Any]) -> TrainConfig:
    """`cfg` with dotted keys set (one variant's run config; nothing validated here)."""
    items = settings.items() if isinstance(settings, dict) else settings
    for key, value in items:
        if "." in key:
            group, name = key.split(".", 1)
            where = _field_of(cfg, group)
            cfg = replace(cfg, **{where: replace(getattr(cfg, where), **{name: value})})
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


# ---------------------------------------------------------------------------------------------
# Building a config
# Options renamed since configs were first written: config.json files and overrides that use the old
# names still load, under the new ones. A config.json field no dataclass has any more is ignored.
RENAMED = {"sac.alpha_lr": "sac.temperature_lr", "sac.init_log_alpha": "sac.init_log_temperature"}


def _renamed(group: str, name: str) -> str:
    """An option of `group`'s name today (see RENAMED)."""
    return RENAMED.get(f"{group}.{name}", f"{group}.{name}").split(".", 1)[1]


def config_from_dict(d: dict[str, Any]) -> TrainConfig:
    """Inverse of TrainConfig.to_dict (lists back to tuples, renamed options under their new names, the
    method's and env's options from the keys older files kept them under), validated: how a config.json
    is read."""
    import envs_mjx

    d = dict(d)
    tup = lambda v: tuple(v) if isinstance(v, list) else v  # noqa: E731
    for key, cls in GROUPS.items():
        names = {f.name for f in dataclasses.fields(cls)}
        sub = {_renamed(key, k): tup(v) for k, v in d.get(key, {}).items()}
        d[key] = cls(**{k: v for k, v in sub.items() if k in names})
    method = _REGISTRY.get(d.get("method", ""))
    if method is not None and method.options_type is not None:
        sub = d.get("options") or method.options_from_legacy(d) or {}
        d["options"] = method.options_type(**{k: tup(v) for k, v in sub.items()})
    else:
        d["options"] = None
    env_type = envs_mjx.options_type(d["env"]) if d.get("env") in envs_mjx.ENVS else None
    if env_type is not None:
        names = {f.name for f in dataclasses.fields(env_type)}
        sub = d.get("env_options") or {k: d[k] for k in names if k in d}  # older files: top-level fields
        d["env_options"] = env_type(**sub)
    else:
        d["env_options"] = None
    d = {k: tup(v) for k, v in d.items()}
    d["variants"] = tuple(tuple(tuple(kv) for kv in v) for v in d.get("variants", ()))
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    cfg = TrainConfig(**{k: v for k, v in d.items() if k in names})
    validate(cfg)
    return cfg


def _grouped(overrides: dict[str, Any]) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Overrides split into top-level fields and {group: {name: value}} (old names renamed); an unset
    top-level flag (None) is dropped, a nested None is a value."""
    top: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for k, v in overrides.items():
        if "." in k:
            group, name = RENAMED.get(k, k).split(".", 1)
            nested.setdefault(group, {})[name] = v
        elif v is not None:
            top[k] = v
    return top, nested


def _apply(cfg: TrainConfig, top: dict[str, Any], nested: dict[str, dict[str, Any]]) -> TrainConfig:
    """`cfg` with top-level and grouped overrides, each name checked against its dataclass."""
    names = {f.name for f in dataclasses.fields(TrainConfig)} - {"options", "env_options"}
    bad = [k for k in top if k not in names]
    if bad:
        import envs_mjx

        env_type = envs_mjx.options_type(cfg.env) if cfg.env in envs_mjx.ENVS else None
        if env_type is not None and bad[0] in {f.name for f in dataclasses.fields(env_type)}:
            raise ConfigError(f"{bad[0]} is an option of the env: set it as {ENV_GROUP}.{bad[0]}")
        raise ConfigError(f"unknown option {bad[0]!r}")
    cfg = replace(cfg, **top)
    for group, kv in nested.items():
        cls = _group_class(group, cfg.method, cfg.env)
        if cls is None:
            raise ConfigError(f"unknown option group {group!r}")
        bad = [n for n in kv if n not in {f.name for f in dataclasses.fields(cls)}]
        if bad:
            raise ConfigError(f"unknown option {group}.{bad[0]}")
        where = _field_of(cfg, group)
        cfg = replace(cfg, **{where: replace(getattr(cfg, where), **kv)})
    return cfg


def make_config(env: str, method: str, preset: str = "quick", **overrides: Any) -> TrainConfig:
    """Resolve a preset for `env` and `method`, apply overrides (nested ones as 'sac.utd' style keys), validate.

    Order: the defaults, the preset's values for the env (`hasd_jax.presets`), the run length asked for,
    the method's preset tweaks (`Method.preset`, e.g. its own schedule), then every override."""
    import envs_mjx

    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    if env not in envs_mjx.ENVS:
        raise ConfigError(f"unknown env {env!r}; known: {', '.join(envs_mjx.registered())}")
    if method not in _REGISTRY:
        raise ConfigError(f"unknown method {method!r}; known: {', '.join(_REGISTRY)}")
    plugin = _REGISTRY[method]
    env_type = envs_mjx.options_type(env)
    cfg = TrainConfig(env=env, method=method, preset=preset, options=plugin.default_options(),
                      env_options=env_type() if env_type is not None else None)
    cfg = _apply(cfg, *_grouped(presets.values(preset, env)))
    if overrides.get("steps") is not None:
        cfg = replace(cfg, steps=overrides["steps"])
    cfg = _apply(cfg, *_grouped(plugin.preset(preset, cfg)))
    cfg = _apply(cfg, *_grouped(overrides))
    validate(cfg)
    return cfg


# ---------------------------------------------------------------------------------------------
# Validation
def _check(ok: bool, msg: str) -> None:
    if not ok:
        raise ConfigError(msg)


def _check_types(cfg: TrainConfig) -> None:
    """Each field of a group holds its annotation's kind: an integer where an int is declared (1.5 is no
    count of queries), a real number where a float is, true or false where a bool is."""
    groups = [(g, getattr(cfg, g)) for g in GROUPS]  # the top-level fields have checks of their own
    groups += [(g, obj) for g, obj in ((_options_group(cfg.method), cfg.options), (ENV_GROUP, cfg.env_options))
               if g and obj is not None]
    for group, obj in groups:
        for f in dataclasses.fields(obj):
            v, kind, key = getattr(obj, f.name), str(f.type), f"{group}.{f.name}" if group else f.name
            if kind == "int":
                _check(isinstance(v, int) and not isinstance(v, bool), f"{key} must be an integer, got {v!r}")
            elif kind in ("float", "float | None"):
                _check((v is None and kind != "float") or (isinstance(v, (int, float)) and not isinstance(v, bool)
                                                           and not math.isnan(v)),
                       f"{key} must be a number, got {v!r}")
            elif kind == "bool":
                _check(isinstance(v, bool), f"{key} must be true or false, got {v!r}")


def validate(cfg: TrainConfig) -> None:
    """Every range and name in one place (the env's options and the method's own checks called from
    here); raises ConfigError with one line."""
    import envs_mjx
    from envs_mjx.teachers import teacher_names

    _check(cfg.env in envs_mjx.ENVS, f"unknown env {cfg.env!r}; known: {', '.join(envs_mjx.registered())}")
    _check(cfg.method in _REGISTRY, f"unknown method {cfg.method!r}; known: {', '.join(_REGISTRY)}")
    plugin = _REGISTRY[cfg.method]
    _check_types(cfg)
    for name in ("steps", "num_envs", "seeds", "chunk", "eval_skills", "buffer_size", "checkpoint_every"):
        v = getattr(cfg, name)
        _check(isinstance(v, int) and not isinstance(v, bool) and v > 0, f"{name} must be a positive integer, got {v!r}")
    _check(isinstance(cfg.curve_skills, int) and cfg.curve_skills >= 0,
           f"curve_skills must be an integer >= 0, got {cfg.curve_skills!r}")
    _check(cfg.seed >= 0, f"seed must be >= 0, got {cfg.seed}")
    _check(cfg.steps >= cfg.num_envs, "steps must be at least num_envs")
    env_type = envs_mjx.options_type(cfg.env)
    if env_type is None:
        _check(cfg.env_options is None, f"{cfg.env} has no env options to set")
    else:
        _check(isinstance(cfg.env_options, env_type), f"env_options of {cfg.env} must be a {env_type.__name__}")
        try:
            cfg.env_options.check()
        except ValueError as e:
            raise ConfigError(f"{ENV_GROUP}.{e}") from None
    if plugin.options_type is None:
        _check(cfg.options is None, f"{cfg.method} has no options to set")
    else:
        _check(isinstance(cfg.options, plugin.options_type),
               f"options of {cfg.method} must be a {plugin.options_type.__name__}")
    _check(len(cfg.alphas) > 0, "alphas must not be empty")
    for a in tuple(cfg.alphas) + tuple(cfg.alpha_set):
        _check(math.isfinite(a), f"alpha must be finite, got {a}")
        _check(a >= 0, f"alpha must be >= 0 for training, got {a} (the paper warns that a negative alpha "
                       "learns skills contrary to human values)")
    _check_budgets(cfg)
    s, k, f = cfg.sac, cfg.skill, cfg.feedback
    for name in ("utd", "policy_delay", "batch_size", "n_critics", "n_quantiles"):
        _check(getattr(s, name) > 0, f"sac.{name} must be positive")
    _check(s.utd % s.policy_delay == 0, "sac.utd must be a multiple of sac.policy_delay")
    _check(0 <= s.drop_per_net < s.n_quantiles, "sac.drop_per_net must be in [0, n_quantiles)")
    _check(0 < s.gamma < 1, "sac.gamma must be in (0, 1)")
    _check(0 < s.tau <= 1, "sac.tau must be in (0, 1]")
    _check(s.quantile_loss in ("autodiff", "fused"),
           f"sac.quantile_loss must be 'autodiff' or 'fused', got {s.quantile_loss!r}")
    _check(s.hidden_dtype in ("float32", "bfloat16"),
           f"sac.hidden_dtype must be 'float32' or 'bfloat16', got {s.hidden_dtype!r}")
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
    plugin.check(cfg)
    _check_variants(cfg)


def field_type(key: str, method: str, env: str) -> str | None:
    """The annotation of a dotted key's field as written ('float', 'int', 'float | None',
    'tuple[int, ...]'), for `method` on `env`; None for a key no field has."""
    group, _, name = key.rpartition(".")
    cls = _group_class(RENAMED.get(key, key).rpartition(".")[0], method, env) if group else TrainConfig
    name = RENAMED.get(key, key).rpartition(".")[2]
    f = next((f for f in dataclasses.fields(cls) if f.name == name), None) if cls is not None else None
    return None if f is None else str(f.type)


def _field_type(key: str, cfg: TrainConfig | None = None) -> str:
    return field_type(key, cfg.method, cfg.env) if cfg is not None else (
        field_type(key, "", "") or "float")


def check_settings_key(key: str, cfg: TrainConfig | None = None) -> None:
    """A key a variant or --sweep may set: a per-run field (ConfigError naming the problem otherwise;
    `cfg` adds its method's options)."""
    keys = per_run_keys(cfg)
    if key in keys:
        return
    if key in known_keys(cfg):
        raise ConfigError(f"{key} changes shapes or code paths, so it cannot differ between the runs of one "
                          f"compiled group: run one group per value (per-run keys: {', '.join(keys)})")
    raise ConfigError(f"unknown option {key!r} to sweep (per-run keys: {', '.join(keys)})")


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
            check_settings_key(key, cfg)
            kind = _field_type(key, cfg)
            ok = (isinstance(value, int) and not isinstance(value, bool)) if kind == "int" else (
                isinstance(value, (int, float)) and not isinstance(value, bool))
            _check(ok, f"{key} takes {'an integer' if kind == 'int' else 'a number'}, got {value!r}")
        try:
            validate(with_settings(base, v))
        except ConfigError as e:
            raise ConfigError(f"variant {' '.join(f'{k}={x}' for k, x in v)}: {e}") from None


def sweep_variants(sweep: dict[str, tuple[Any, ...]], cfg: TrainConfig | None = None
                   ) -> tuple[tuple[tuple[str, Any], ...], ...]:
    """`--sweep`'s product grid as variants, the first key slowest: {'a': (1, 2), 'b': (3,)} ->
    ((('a', 1), ('b', 3)), (('a', 2), ('b', 3))) (`cfg` adds its method's options to the keys)."""
    for key, values in sweep.items():
        check_settings_key(key, cfg)
        _check(len(values) > 0, f"sweep {key} has no values")
        _check(len(set(values)) == len(values), f"sweep {key} repeats a value: {values}")
    keys = list(sweep)
    return tuple(tuple(zip(keys, combo)) for combo in itertools.product(*(sweep[k] for k in keys)))


def parse_sweep_value(key: str, text: str, cfg: TrainConfig | None = None) -> Any:
    """One value of `--sweep key=v1,v2` in its field's type (an integer field takes integers only)."""
    check_settings_key(key, cfg)
    kind = _field_type(key, cfg)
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
    with_model = ", ".join(n for n, m in _REGISTRY.items() if m.reward_model)
    _check(cfg.uses_feedback, f"budgets apply to methods with a reward model ({with_model}); {cfg.method} has none")
    for b in cfg.budgets:
        _check(isinstance(b, int) and not isinstance(b, bool) and b > 0,
               f"budgets must be positive integers, got {b!r}")
    _check(len(set(cfg.budgets)) == len(cfg.budgets), f"budgets must be distinct, got {tuple(cfg.budgets)}")
    _check(cfg.feedback.teacher != "human", "budgets need a simulated teacher: TEACHER=human labels one budget "
                                            "per group (drop --budgets or the human teacher)")
