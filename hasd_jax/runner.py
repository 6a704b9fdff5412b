"""Run directories, chunked training with checkpoints and resume, the NaN guard, evaluation.

    runs/<env>/<method>/<name>/           one invocation: a vmapped group of runs (alpha x budget x seed)
      config.json                          resolved config, versions, device, the run table
      checkpoints/                         orbax, the whole vmapped state (buffer, dataset, key ...)
      <run>/config.json                    this run's config (its seed, alpha and budget)
      <run>/metrics.jsonl                  one line per chunk
      <run>/eval/rollouts.npz, metrics.json
      <run>/plots/skills.png, curves.png
      sharding.json                        only for runs sharded over devices (hasd_jax/sharding.py)
"""
from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import datetime as dt
import json
import os
import shutil
import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from hasd_jax import evaluate, plots, preference, probe, sharding
from hasd_jax.config import ConfigError, TrainConfig, config_from_dict
from hasd_jax.methods import get_method
from hasd_jax.train import RESTORABLE_FIELDS, RunInputs, Trainer, make_trainer, run_inputs, run_table, summarise


class RunFailed(RuntimeError):
    """Training stopped on a non-finite value; the message names the module."""


def run_name(cfg: TrainConfig, r: dict) -> str:
    """s<seed>, then _a<alpha> for HaSD and _b<budget> in a group with a budget axis."""
    return (f"s{r['seed']}" + (f"_a{r['alpha']:g}" if get_method(cfg.method).alpha_axis else "")
            + (f"_b{r['budget']}" if "budget" in r else ""))


def _versions() -> dict:
    import flax
    import optax

    return {"hasd_jax": _code_version(), "jax": jax.__version__, "flax": flax.__version__,
            "optax": optax.__version__, "device": str(jax.devices()[0]), "backend": jax.default_backend()}


def _code_version() -> str:
    """The package version and, in a git checkout, its commit: what a checkpoint's state layout
    belongs to (a checkpoint restores only with the code that wrote its layout)."""
    import importlib.metadata
    import subprocess

    try:
        version = importlib.metadata.version("hasd-jax")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=os.path.dirname(__file__),
                                capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return f"{version}+{commit}" if commit else version


def group_path(out: str, cfg: TrainConfig, name: str) -> str:
    """Where a group of `cfg` named `name` lives under `out`: <out>/<env>/<method>/<name>."""
    return os.path.join(out, cfg.env, cfg.method, name)


def eval_alphas(cfg: TrainConfig, alphas: tuple[float, ...] | None) -> tuple[float, ...] | None:
    """The alphas `evaluate_group` rolls out: those asked, else an alpha-input method's training set,
    else None (each run at its own alpha)."""
    if alphas is not None:
        return tuple(alphas)
    return tuple(cfg.alpha_set) if get_method(cfg.method).alpha_input else None


def create_group(cfg: TrainConfig, out: str, name: str | None, overwrite: bool = False) -> str:
    """Make the run directory (refusing to overwrite unless told) and write the configs.

    Several processes (multi-host): every one checks, process 0 writes, all meet before returning.
    """
    if jax.process_count() > 1 and not name:
        raise ConfigError("a multi-host run needs --name: every host must agree on the run directory")
    name = name or dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    group = group_path(out, cfg, name)
    if os.path.exists(group) and not overwrite:
        raise ConfigError(f"run directory {group} exists; pass --resume to continue it or --overwrite to replace it")
    sharding.barrier("create_group:checked")
    if sharding.is_writer():
        if os.path.exists(group):
            shutil.rmtree(group)
        os.makedirs(group)
        table = run_table(cfg)
        evaluate.write_json(os.path.join(group, "config.json"),
                            {"config": cfg.to_dict(), "runs": [dict(r, name=run_name(cfg, r)) for r in table],
                             "versions": _versions()})
        for r in table:
            d = os.path.join(group, run_name(cfg, r))
            os.makedirs(d)
            evaluate.write_json(os.path.join(d, "config.json"), {"config": cfg.to_dict(), **r})
    sharding.barrier("create_group:written")
    return group


def load_group(group: str) -> tuple[TrainConfig, list[dict]]:
    path = os.path.join(group, "config.json")
    if not os.path.isfile(path):
        raise ConfigError(f"no run directory at {group} (missing config.json)")
    try:
        with open(path) as f:
            meta = json.load(f)
        return config_from_dict(meta["config"]), meta["runs"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise ConfigError(f"corrupt config.json in {group}: {type(e).__name__}: {e}") from None


# -----------------------------------------------------------------------------------------
# Checkpoints
def _manager(group: str):
    import orbax.checkpoint as ocp

    return ocp.CheckpointManager(os.path.abspath(os.path.join(group, "checkpoints")),
                                 options=ocp.CheckpointManagerOptions(max_to_keep=2, create=True),
                                 item_handlers=ocp.StandardCheckpointHandler())  # also reads item_metadata


_DRAIN_S = 60.0  # at most this long for tensorstore reads still in flight after a failed restore


@contextlib.contextmanager
def _draining_event_loops():
    """Event loops that finish their pending tasks before they close, while orbax runs inside.

    Orbax runs each of its coroutines in a fresh loop (`run_until_complete`, then `close`) and
    gathers one tensorstore future per array. When one read fails (a corrupt checkpoint), gather
    raises at once and the loop is closed with the other reads still in flight; as each finishes,
    tensorstore's callback thread calls `loop.call_soon_threadsafe` on the closed loop and prints
    "RuntimeError: Event loop is closed" tracebacks, racing the CLI's error line and its exit.
    Waiting for those tasks (not cancelling them: a cancelled task leaves tensorstore's callback
    registered) lets every callback land in an open loop, so the restore returns with nothing left
    running. Without pending tasks (every successful restore) close is unchanged."""

    class DrainingLoop(asyncio.SelectorEventLoop):
        def close(self) -> None:
            if not self.is_running() and not self.is_closed():
                pending = [t for t in asyncio.all_tasks(self) if not t.done()]
                if pending:
                    self.run_until_complete(asyncio.wait(pending, timeout=_DRAIN_S))
                    for t in pending:  # their errors repeat the one already raised
                        if t.done() and not t.cancelled():
                            t.exception()
            super().close()

    previous = asyncio.get_event_loop_policy()

    class Policy(type(previous)):
        def new_event_loop(self):
            return DrainingLoop()

    asyncio.set_event_loop_policy(Policy())
    try:
        yield
    finally:
        asyncio.set_event_loop_policy(previous)


def _nonempty(tree: Any) -> dict:
    """The tree's leaves with elements, keyed by position: orbax refuses zero-size arrays, which
    MJX's Data has (e.g. `act` for a model without activations)."""
    return {str(i): x for i, x in enumerate(jax.tree.leaves(tree)) if int(np.prod(x.shape)) > 0}


def _refill(abstract: Any, payload: dict) -> Any:
    leaves, treedef = jax.tree.flatten(abstract)
    out = [payload[str(i)] if str(i) in payload else jnp.zeros(a.shape, a.dtype) for i, a in enumerate(leaves)]
    return jax.tree.unflatten(treedef, out)


def _layout_difference(meta: dict, target: dict) -> str | None:
    """The first leaf whose stored shape or dtype differs from what this code builds, said in words, or
    None. Such a checkpoint is whole but from another state layout (e.g. stop 31 flattened the Adam
    moments), which restoring would report only as an opaque orbax error."""
    for k in sorted(target, key=int):
        if k not in meta:
            continue
        got, want = tuple(getattr(meta[k], "shape", ())), tuple(target[k].shape)
        got_dt, want_dt = str(getattr(meta[k], "dtype", target[k].dtype)), str(target[k].dtype)
        if got != want or got_dt != want_dt:
            return f"leaf {k}: stored {got_dt}{list(got)}, expected {want_dt}{list(want)}"
    return None


def save_checkpoint(group: str, step: int, states: Any) -> None:
    """Orbax writes to a temporary folder and renames it when complete, so a kill never leaves a
    partial checkpoint that looks finished."""
    import orbax.checkpoint as ocp

    mngr = _manager(group)
    mngr.save(step, args=ocp.args.StandardSave(_nonempty(states)))
    mngr.wait_until_finished()
    mngr.close()


def restore_checkpoint(group: str, abstract: Any, fresh: Callable[[list[int]], list] | None = None
                       ) -> tuple[int, Any] | None:
    """The last checkpoint as `abstract`'s tree, or None without one.

    Leaves are stored by position. A checkpoint written before leaves were appended to the state
    (RunState.run_queries) lacks the last ones: those come from `fresh(positions)`, the group's init
    values (zeros without it). Any other missing leaf is a broken checkpoint."""
    import orbax.checkpoint as ocp

    if not os.path.isdir(os.path.join(group, "checkpoints")):
        return None
    with _draining_event_loops():
        mngr = _manager(group)
        step = mngr.latest_step()
        if step is None:
            mngr.close()
            return None
        other_layout = None
        try:
            target = _nonempty(abstract)
            meta = mngr.item_metadata(step).tree
            stored = set(meta)
            missing = [int(k) for k in target if k not in stored]
            if missing and min(missing) <= max(int(k) for k in stored):
                raise ValueError(f"leaf {min(missing)} missing")
            other_layout = _layout_difference(meta, target)
            if other_layout is None:
                payload = mngr.restore(step, args=ocp.args.StandardRestore({k: target[k] for k in target if k in stored}))
        except Exception as e:
            raise ConfigError(f"broken checkpoint {group}/checkpoints/{step}: {type(e).__name__}") from None
        finally:
            mngr.close()
    if other_layout is not None:
        raise ConfigError(f"checkpoint {group}/checkpoints/{step} holds another layout of the training state than "
                          f"this version of hasd-jax builds ({other_layout}): resume or evaluate it with the version "
                          "that wrote it (config.json, versions.hasd_jax), or train the group again with --overwrite")
    if missing and fresh is not None:
        payload = {**payload, **{str(i): x for i, x in zip(missing, fresh(missing))}}
    return int(step), _refill(abstract, payload)


# -----------------------------------------------------------------------------------------
def _finite_report(trainer, states, log: dict) -> str | None:
    """Name the first module with a non-finite parameter or loss, or None.

    A NaN loss makes its gradients and so its parameters NaN, so checking parameters catches it
    even though chunk means skip NaN entries (NaN marks steps without an update).
    """
    modules = [("critic", "critic_loss", states.sac.critic), ("actor", "actor_loss", states.sac.actor),
               ("phi", "phi_loss", states.phi.params)]
    if states.reward is not None:
        modules.append(("reward model", None, states.reward.params))
    if states.disc is not None:
        modules.append(("discriminator", "disc_loss", states.disc.params))
    if states.extra is not None and trainer.method.extra_module is not None:
        modules.append((*trainer.method.extra_module, states.extra.params))
    for name, loss_key, params in modules:
        if loss_key is not None and np.any(np.isinf(np.asarray(log.get(loss_key, []), np.float64))):
            return f"{name} loss is not finite"
        if not all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(params)):
            return f"{name} parameters are not finite"
    return None


def _append_jsonl(path: str, obj: dict) -> None:
    with open(path, "a") as f:
        f.write(json.dumps(obj) + "\n")
        f.flush()
        os.fsync(f.fileno())


def _truncate_jsonl(path: str, last_step: int) -> None:
    """Drop lines logged after the checkpoint being resumed (they are recomputed identically)."""
    if not os.path.exists(path):
        return
    keep = [rec for rec in read_metrics(path) if rec.get("step", 0) <= last_step]
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.writelines(json.dumps(rec) + "\n" for rec in keep)
    os.replace(tmp, path)


def human_session(trainer: Trainer, states: Any, step: int, live: Any, timeout: float | None = None) -> Any:
    """TEACHER=human: propose each run's pairs, wait for a person's answers on the labeling page,
    then add them and retrain the ensembles (one jitted call each side of the wait).

    Batch folders are numbered by (session, run), so after a crash the same proposals (same key)
    find the answers already stored and nothing is asked twice.
    """
    from hasd_jax.labeling.live import ask_human

    key = jax.random.fold_in(jax.random.PRNGKey(trainer.cfg.seed), step)
    x, feats = jax.jit(trainer.propose)(states, key)
    feats = jax.device_get(feats)
    runs = int(np.asarray(states.run_alpha).shape[0])
    session = int(np.asarray(states.reward.sessions)[0])
    labels, valids = [], []
    for i in range(runs):
        pos, prev = np.asarray(feats["pos"][i]), np.asarray(feats["prev_pos"][i])
        xy = np.concatenate([prev[:, :, :1], pos], axis=2)  # (Q, 2, L + 1, 2)
        start = np.asarray(feats["start_pos"][i])[:, :, 0] if "start_pos" in feats else None
        live.batch = session * runs + i
        print(f"feedback session {session + 1}, run {i}: label {xy.shape[0]} pairs at {live.url or '(starting)'}",
              flush=True)
        label, valid = ask_human(live, {"xy": xy, "start_pos": start}, timeout=timeout)
        labels.append(label)
        valids.append(valid)
    return jax.jit(trainer.apply)(states, x, jnp.asarray(np.stack(labels)), jnp.asarray(np.stack(valids)),
                                  jax.random.fold_in(key, 1))


def _setup_states(group: str, cfg: TrainConfig, trainer: Trainer, runs: list[dict], devices: int | None,
                  resume: bool) -> tuple[Any, Any, RunInputs, Any]:
    """(init, chunk, run inputs, run sharding or None): one device as ever, or the run axis
    sharded over `devices` (hasd_jax/sharding.py; the run inputs padded to the mesh)."""
    inputs = run_inputs(cfg)
    if resume:
        devices = sharding.devices_for_group(group, devices)
    rs = sharding.make_run_sharding(devices, len(runs))
    if resume:
        sharding.check_resumable(group, rs, len(runs))
    if rs is None:
        return (*trainer.jitted(), inputs, None)
    return (*rs.jitted(trainer), rs.pad(inputs), rs)


def _restore_target(group: str, init: Any, inputs: RunInputs, rs: Any) -> Any:
    """Shapes (and shardings) to restore a checkpoint into. A checkpoint written sharded carries
    its layout; restored onto one device it must name that device, or orbax would bring back the
    old layout."""
    if rs is not None:
        return rs.abstract(init, inputs)
    abstract = jax.eval_shape(init, inputs)
    if sharding.read_record(group) is not None:
        abstract = sharding.on_one_device(abstract)
    return abstract


def _restore_states(group: str, trainer: Trainer, init: Any, inputs: RunInputs, rs: Any
                    ) -> tuple[int, Any] | None:
    """(env steps, states) of the group's last checkpoint, or None; leaves an older checkpoint lacks
    are computed alone from `init(inputs)` (XLA drops the rest of the init, the buffer included),
    but for the stored r_psi (`RunState.pref`), which is relabelled from the restored reward model."""
    missing = []

    def fresh(positions: list[int]) -> list:
        missing.extend(positions)
        return jax.jit(lambda r: [jax.tree.leaves(init(r))[i] for i in positions])(inputs)

    restored = restore_checkpoint(group, _restore_target(group, init, inputs, rs), fresh)
    if restored is None or not missing:
        return restored
    step, states = restored
    return step, jax.jit(jax.vmap(trainer.relabelled))(states)


def restore_group(group: str) -> tuple[TrainConfig, list[dict], Trainer, int, Any] | None:
    """(config, run table, trainer, step, states) of a group's last checkpoint on this one device,
    for reading a group outside training (its skills, its reward models); None without a checkpoint.
    A checkpoint written sharded is brought onto this device (`_restore_target`)."""
    cfg, runs = load_group(group)
    trainer = make_trainer(cfg)
    init, _ = trainer.jitted()
    restored = _restore_states(group, trainer, init, run_inputs(cfg), None)
    return None if restored is None else (cfg, runs, trainer, *restored)


def train_group(group: str, resume: bool = False, progress: bool = True, stop_after_chunks: int | None = None,
                live: Any = None, devices: int | None = None) -> Any:
    """Train (or continue) every run of a group directory, chunk by chunk.

    With TEACHER=human, chunks also end at every feedback step and `live` (a labeling LiveSession,
    made here if not given) serves that session's queries to a person.

    `devices` (None/0: one device; -1: all; n: the first n) shards the run axis over a device mesh;
    a resumed group defaults to the device count it was trained with (hasd_jax/sharding.py).
    """
    cfg, runs = load_group(group)
    trainer = make_trainer(cfg)
    init, chunk, inputs, rs = _setup_states(group, cfg, trainer, runs, devices, resume)
    if rs is not None and trainer.human and (rs.padded != rs.runs or jax.process_count() > 1):
        raise ConfigError("TEACHER=human with --devices needs one process and a run count divisible by the devices")
    writer = sharding.is_writer()
    step = 0
    states = None
    if resume:
        restored = _restore_states(group, trainer, init, inputs, rs)
        if restored is not None:
            step, states = restored
            step //= cfg.num_envs
            if rs is not None:
                states = rs.place(states)
            for r in runs if writer else ():
                _truncate_jsonl(os.path.join(group, r["name"], "metrics.jsonl"), step * cfg.num_envs)
    sharding.write_record(group, rs)
    if states is None:
        states = init(inputs)
    total = trainer.total_steps
    bar = None
    if progress and writer:
        from tqdm import tqdm

        bar = tqdm(total=total * cfg.num_envs, initial=step * cfg.num_envs, unit="step", dynamic_ncols=True,
                   desc=f"{cfg.env}/{cfg.method} x{len(runs)}")
    chunks = 0
    curve = _learning_curve(trainer, cfg, runs) if cfg.curve_skills else None
    train_s = _last_value(group, runs, "train_s") if resume else 0.0
    human_steps = trainer.human_steps
    own_live = trainer.human and live is None
    if own_live:
        from hasd_jax.labeling.live import LiveSession

        live = LiveSession(os.path.join(group, "labeling_live"), trainer.env.room, env=cfg.env)
    while step < total:
        if step in human_steps and int(np.asarray(states.reward.sessions)[0]) <= human_steps.index(step):
            states = human_session(trainer, states, step, live)
        n = trainer.next_chunk(step)
        t0 = time.time()
        states, m = chunk(states, step, n)
        jax.block_until_ready(states)
        elapsed = time.time() - t0
        step += n
        log = summarise(m, step * cfg.num_envs)
        bad = _finite_report(trainer, states, log)
        if bad is not None:
            for r in runs if writer else ():
                _append_jsonl(os.path.join(group, r["name"], "metrics.jsonl"),
                              {"step": step * cfg.num_envs, "status": "failed", "reason": bad})
            raise RunFailed(f"training stopped at step {step * cfg.num_envs}: {bad}; last good checkpoint kept in {group}/checkpoints")
        sps = n * cfg.num_envs / elapsed
        train_s += elapsed
        curves = curve(states) if curve is not None else None
        reward_state = states.reward
        if rs is not None and reward_state is not None:
            reward_state = _reward_view(reward_state)
        for i, r in enumerate(runs if writer else ()):
            rec = {k: (v[i] if isinstance(v, list) else v) for k, v in log.items()}
            rec["sps"] = sps
            rec["train_s"] = train_s
            if curves is not None:
                rec.update(curves[i])
            if reward_state is not None:
                rec["reward_sessions"] = int(reward_state.sessions[i])
                rec["reward_accuracy"] = float(reward_state.accuracy[i])
                rec["reward_labels"] = int(reward_state.data.valid[i].sum())
            _append_jsonl(os.path.join(group, r["name"], "metrics.jsonl"), rec)
        # Metrics first, then the checkpoint: a kill in between leaves lines newer than the
        # checkpoint, which resume drops and recomputes; the other order would lose a line.
        if chunks % cfg.checkpoint_every == 0 or step >= total:
            save_checkpoint(group, step * cfg.num_envs, states)
        if bar is not None:
            bar.update(n * cfg.num_envs)
            bar.set_postfix(sps=f"{sps:,.0f}")
        chunks += 1
        if stop_after_chunks is not None and chunks >= stop_after_chunks:
            break
    if bar is not None:
        bar.close()
    if own_live:
        live.close()
    return trainer, states


def _learning_curve(trainer: Trainer, cfg: TrainConfig, runs: list[dict]):
    """states -> per-run curve_* metrics of `cfg.curve_skills` skills (the same z every chunk, so a
    curve's steps differ by training alone), or None on processes that do not write. It is how a
    preset's time to reach a coverage is read off metrics.jsonl (with train_s, its training seconds)."""
    rollout = evaluate.make_rollout(trainer)

    def measure(states: Any) -> list[dict] | None:
        actors = _host_actors(states)
        if actors is None:
            return None
        out = []
        for i, r in enumerate(runs):
            actor = jax.tree.map(lambda x: x[i], actors)
            rolled = evaluate.rollout_skills(trainer, actor, jax.random.PRNGKey(20_000 + r["seed"]), cfg.curve_skills,
                                             alpha=r["alpha"], rollout=rollout)
            m = evaluate.metrics_from_rollouts(rolled, trainer.env.room)
            out.append({f"curve_{k}": m[k] for k in ("coverage", "coverage_norm", "alignment", "alignment_norm")})
        return out

    return measure


def _host_actors(states: Any) -> Any | None:
    """Every run's actor as host arrays, or None on a process that does not write. A sharded
    state's shards may sit on other hosts, and gathering them is collective: every process calls this."""
    actors = states.sac.actor
    if sharding.is_sharded(actors):
        actors = sharding.to_host(actors)
        if not sharding.is_writer():
            return None
    return actors


def _last_value(group: str, runs: list[dict], key: str) -> float:
    """`key` of the first run's last metrics line (0 if none): what a resumed run continues from."""
    logs = read_metrics(os.path.join(group, runs[0]["name"], "metrics.jsonl")) if runs else []
    return float(logs[-1].get(key, 0.0)) if logs else 0.0


def _reward_view(reward: Any) -> Any:
    """The reward-model numbers logged per run, as host arrays (a sharded state's shards may sit on
    other hosts)."""
    import types

    v = sharding.to_host({"sessions": reward.sessions, "accuracy": reward.accuracy, "valid": reward.data.valid})
    return types.SimpleNamespace(sessions=v["sessions"], accuracy=v["accuracy"],
                                 data=types.SimpleNamespace(valid=v["valid"]))


def _reward_agreement(trainer: Trainer, states: Any, runs: int) -> dict[str, np.ndarray]:
    """Per run: how r_psi ranks fresh buffer segments against the env's ground truth
    (`preference.pair_agreement`); {} for methods without a reward model or across hosts (the
    buffers are not all on this one); NaN for a run cut before its first session. A state padded for
    a device mesh (more rows than `runs`) gets the last run's key in its copies."""
    if not trainer.method.reward_model or jax.process_count() > 1:
        return {}
    fn = jax.jit(jax.vmap(lambda p, b, k: preference.pair_agreement(trainer.rew_m, p, b, k, trainer.gt_teacher)))
    keys = jax.random.split(jax.random.PRNGKey(30_000), runs)
    keys = jnp.concatenate([keys, jnp.repeat(keys[-1:], states.run_alpha.shape[0] - runs, axis=0)])
    out = fn(states.reward.params, states.buf, keys)
    sessions = np.asarray(sharding.to_host(states.reward.sessions))
    return {k: np.where(sessions > 0, np.asarray(sharding.to_host(v)), np.nan) for k, v in out.items()}


def _probe_alpha(trainer: Trainer, run: dict) -> float:
    """The alpha a run's probe headline uses: HaSD's own; alpha-HaSD's at the paper's HaSD alpha (its
    whole set is in probe_per_alpha); 0 for methods whose reward is not alpha * r_psi + r_DSD."""
    if trainer.method.alpha_axis:
        return float(run["alpha"])
    return probe.AHASD_ALPHA if trainer.method.alpha_input else 0.0


def _probe_runs(trainer: Trainer, states: Any, runs: list[dict]) -> tuple[dict, list[tuple[dict, Any, Any]]] | None:
    """The probe's rays and, per run, (metrics, R_psi, phi(s_T) - phi(s_0)) (`hasd_jax.probe`), or None
    where it does not apply: a method without phi, or an env without straight rays."""
    if not trainer.uses_phi or not probe.probe_supported(trainer.env):
        return None
    rays = probe.cast_rays(trainer.env)
    phi = sharding.to_host(states.phi.params)
    reward = sharding.to_host(states.reward.params) if trainer.method.reward_model else None
    alphas = tuple(trainer.cfg.alpha_set) if trainer.method.alpha_input else ()
    out = []
    for i, r in enumerate(runs):
        pick = lambda tree: jax.tree.map(lambda x: x[i], tree)  # noqa: E731
        r_psi, dphi = probe.ray_returns(trainer, None if reward is None else pick(reward), pick(phi), rays)
        alpha = _probe_alpha(trainer, r)
        out.append((probe.probe_metrics(rays, r_psi, dphi, alpha, probe.SWEEP_ALPHAS + alphas), r_psi, dphi))
    return rays, out


def evaluate_group(group: str, trainer: Trainer | None = None, states: Any = None,
                   alphas: tuple[float, ...] | None = None, devices: int | None = None,
                   sample_actions: bool = False) -> dict[str, dict]:
    """Roll out each run's skills, write eval/ and plots/; returns {run name: metrics}.

    `sample_actions` rolls out sampled instead of mean actions and writes eval_sampled/ and
    plots/skills_sampled.png beside the mean-action results.

    A sharded group (states given sharded, or a checkpoint restored onto `devices`, by default the
    count it was trained with) is evaluated by process 0 alone from a host copy of the actors; the
    other processes return {}.
    """
    cfg, runs = load_group(group)
    if trainer is None:
        trainer = make_trainer(cfg)
    trained_steps = trainer.total_steps * cfg.num_envs  # what a finished run trained
    if states is None:
        init, _, inputs, rs = _setup_states(group, cfg, trainer, runs, devices, resume=True)
        restored = _restore_states(group, trainer, init, inputs, rs)
        if restored is None:
            raise ConfigError(f"no checkpoint in {group}/checkpoints to evaluate")
        trained_steps, states = restored  # a run cut short is evaluated at its last checkpoint
    agreement = _reward_agreement(trainer, states, len(runs))
    probed = None if sample_actions else _probe_runs(trainer, states, runs)  # collective where sharded
    actors = _host_actors(states)
    if actors is None:
        return {}
    alphas = eval_alphas(cfg, alphas)
    results = {}
    rollout = evaluate.make_rollout(trainer, sample_actions)
    eval_dir, skills_png = ("eval_sampled", "skills_sampled.png") if sample_actions else ("eval", "skills.png")
    for i, r in enumerate(runs):
        actor = jax.tree.map(lambda x: x[i], actors)
        key = jax.random.PRNGKey(10_000 + r["seed"])
        run_dir = os.path.join(group, r["name"])
        os.makedirs(os.path.join(run_dir, eval_dir), exist_ok=True)
        if alphas is None:
            parts = [(None, evaluate.rollout_skills(trainer, actor, key, cfg.eval_skills, alpha=r["alpha"],
                                                    rollout=rollout))]
        else:
            parts = [(a, evaluate.rollout_skills(trainer, actor, key, cfg.eval_skills, alpha=a, rollout=rollout))
                     for a in alphas]
        merged = {k: np.concatenate([p[k] for _, p in parts], 0) for k in parts[0][1]}
        evaluate.save_rollouts(os.path.join(run_dir, eval_dir, "rollouts.npz"), merged)
        metrics = evaluate.metrics_from_rollouts(merged, trainer.env.room)
        if alphas is not None:
            metrics["per_alpha"] = {f"{a:g}": evaluate.metrics_from_rollouts(p, trainer.env.room) for a, p in parts}
        metrics.update({k: float(v[i]) for k, v in agreement.items()})
        if probed is not None:
            rays, (probe_metrics, r_psi, dphi) = probed[0], probed[1][i]
            metrics.update(probe_metrics)
            plots.probe_figure(os.path.join(run_dir, "plots", "probe.png"), rays, r_psi, dphi,
                               probe_metrics["probe_alpha"], probe_metrics, title=f"{cfg.method} {r['name']}")
        metrics.update({"env": cfg.env, "method": cfg.method, "seed": r["seed"], "alpha": r["alpha"],
                        **({"budget": r["budget"]} if "budget" in r else {}),
                        "steps": int(trained_steps), "configured_steps": cfg.steps})
        metrics["actions"] = "sampled" if sample_actions else "mean"
        metrics_path = os.path.join(run_dir, eval_dir, "metrics.json")
        evaluate.write_json(metrics_path, _keep_earlier_alphas(metrics_path, metrics, cfg.eval_skills))
        # HaSD runs differ only by alpha, so the title names it (as the run name does)
        run_alpha = r["alpha"] if trainer.method.alpha_axis else None
        shown = [a if a is not None else run_alpha for a, _ in parts]
        titles = [cfg.method if a is None else f"{cfg.method} alpha={a:g}" for a in shown]
        box = [p["box_xy"] for _, p in parts] if "box_xy" in merged else None
        plots.skills_figure(os.path.join(run_dir, "plots", skills_png),
                            [(t, p["agent_xy"], p["z"]) for t, (_, p) in zip(titles, parts)], trainer.env.room, box)
        logs = read_metrics(os.path.join(run_dir, "metrics.jsonl"))
        plots.curves_figure(os.path.join(run_dir, "plots", "curves.png"), logs)
        results[r["name"]] = metrics
    return results


def _keep_earlier_alphas(path: str, metrics: dict, skills: int) -> dict:
    """`metrics` with the per-alpha entries of the evaluation already at `path` that this one did not
    redo, where both evaluated the same checkpoint the same way (seed, steps trained and configured,
    `eval_skills`, action mode).

    The experiments evaluate one group at several alpha sets (nav2d_alpha, then the generalisation
    grid); without this each overwrote the last one's table, so a group's stored evaluation held
    only the set evaluated last. The rollouts and the top-level metrics stay this evaluation's own.
    """
    if "per_alpha" not in metrics:
        return metrics
    metrics = {**metrics, "eval_skills": skills}
    try:
        with open(path) as f:
            old = json.load(f)
    except (OSError, ValueError):
        return metrics  # none yet, or unreadable: nothing to keep
    same = all(old.get(k) == metrics.get(k) for k in ("steps", "configured_steps", "actions", "seed"))
    if not same or old.get("eval_skills", skills) != skills or not isinstance(old.get("per_alpha"), dict):
        return metrics  # another checkpoint or another kind of evaluation: stale, dropped
    kept = {a: m for a, m in old["per_alpha"].items() if a not in metrics["per_alpha"]}
    return {**metrics, "per_alpha": {**kept, **metrics["per_alpha"]}}


def read_metrics(path: str) -> list[dict]:
    """Metric lines of a run, skipping status lines and a last line cut by a kill."""
    if not os.path.exists(path):
        return []
    out = []
    with open(path) as f:
        for line in f:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue
            if "status" not in rec:
                out.append(rec)
    return out
