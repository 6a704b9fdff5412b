"""One training loop for every method: env step, buffer write, feedback session, phi update and the
UTD SAC+TQC updates, all inside one jitted `lax.scan`, vmapped over runs (alpha x budget x seed).

The global step is carried *outside* the vmap, so the branch predicates that depend on it only
(episode end, feedback session, learning start) stay real `lax.cond`s under vmap instead of being
turned into selects that would run the expensive branch every step.

A method (`hasd_jax.methods`) is a plug-in: the trainer builds the modules its flags ask for, and the
method composes the reward, keeps its own state (`RunState.extra`) with its own updates and scheduled
work, all through a `methods.Context`: the trainer never hands itself to a method.
"""
from __future__ import annotations

import dataclasses
import math
from functools import partial
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

import envs_mjx
from envs_mjx import teachers
from hasd_jax import preference, replay, reward_scale, scan, tqc
from hasd_jax import config as config_lib
from hasd_jax.config import ConfigError, TrainConfig
from hasd_jax.methods import Context, Method, get_method
from hasd_jax.methods.base import episode_end
from hasd_jax.skills import encoder

Teacher = Callable[[dict], jax.Array]  # per-step features -> per-step reward (envs_mjx.teachers)


@struct.dataclass
class RunState:
    """One run's whole training state; checkpoints store its leaves by name (`hasd_jax.checkpoint`)."""

    key: jax.Array
    env: Any  # env State batched over num_envs
    z: jax.Array  # (E, z_dim) skill of the current episodes
    alpha: jax.Array  # (E,) alpha of the current episodes
    ep_return: jax.Array  # (E,) running ground-truth return
    ep_cost: jax.Array  # (E,) running hazard steps
    buf: replay.Replay
    sac: tqc.SACState
    phi: encoder.PhiState
    reward: Any  # preference.RewardState (reward-model methods; None otherwise)
    # (C, T) r_psi(s_t, a_t) of every stored transition under the current reward model (reward-model
    # methods; None otherwise): written for each episode as it ends and rewritten for the whole buffer
    # after each session, as PEBBLE relabels its buffer. r_psi changes only at sessions, so this
    # gives the updates the same reward as evaluating the ensemble on every sampled batch, which at
    # the paper preset costs about 30 % of the TQC updates' own work. Kept beside the buffer, not in it.
    pref: Any
    scale: Any  # reward_scale.ScaleState (reward-model methods; None otherwise): the two terms' statistics
    extra: Any  # the method's own state (`Method.init_state`, e.g. a discriminator or a VQ-VAE) or None
    run_alpha: jax.Array  # this run's fixed alpha (a method with an alpha axis)
    run_queries: jax.Array  # int32: this run's queries per feedback session (its budget's)
    hyper: Any  # TrainConfig of this run's per-run settings as arrays (`config.hyper`): what the step reads them from


# Leaves a checkpoint may lack, taken from a fresh init of the group (`runner.restore_states`): the
# per-run query count and settings (both set by the run table), the stored r_psi and the reward
# scale's statistics (both recomputed from the restored reward model).
RESTORABLE_FIELDS = ("run_queries", "pref", "scale", "hyper")


@struct.dataclass
class RunInputs:
    """What tells the runs of a group apart, one row per run in `run_table` order (`Trainer.init`
    takes one row; `init_runs` vmaps over them)."""

    key: jax.Array  # PRNG key of the run's seed
    alpha: jax.Array  # float32: the run's fixed alpha
    queries: jax.Array  # int32: queries per feedback session
    hyper: Any  # the run's per-run settings (`config.hyper` of its variant)


def default_teacher(name: str, env: Any) -> Teacher:
    """The simulated teacher `feedback.teacher` names: '' is the env's own ground truth, a name or
    'module:function' one of `envs_mjx.teachers`. 'human' labels come from a person between chunks
    (`hasd_jax.runner`), so the ground truth stays the module's teacher for diagnostics only. A saved
    reward model ('learned:<path>') is loaded by the caller (`hasd_jax.labeling.learned.teacher_for`)
    and handed to `make_trainer`."""
    if name == "human":
        return teachers.get_teacher(env.room.teacher)
    if name.startswith("learned:"):
        raise ConfigError(f"feedback.teacher {name!r} is a saved reward model: load it with "
                          "hasd_jax.labeling.learned.teacher_for and pass it as the trainer's teacher")
    return teachers.get_teacher(name or env.room.teacher)


@dataclasses.dataclass(frozen=True)
class Trainer:
    """Everything static about a run group; `init` and `chunk` are the pure, jittable parts."""

    cfg: TrainConfig
    env: envs_mjx.SkillEnv
    method: Method
    sac_m: tqc.SACModules
    phi_m: encoder.PhiModules
    rew_m: Any  # preference.RewardModules, or None without a reward model
    obs_dim: int
    act_dim: int
    horizon: int
    feedback_steps: tuple[int, ...]  # scan steps at which a session runs
    update_start: int  # first scan step with gradient updates
    random_until: int  # scan steps with uniform random actions
    uses_phi: bool  # the skill encoder phi is trained
    gt_teacher: Teacher  # the env's ground-truth reward (a method's complete information, diagnostics)
    ctx: Context  # what the method's hooks see of this group
    on_episode: Callable[[Any], None] | None = None  # host callback of the scan step after each episode (a progress bar)

    def with_progress(self, on_episode: Callable[[Any], None] | None) -> "Trainer":
        """This trainer with `on_episode` called (on the host, from inside the chunk's scan) with the
        scan step reached after every episode of a whole-episode chunk; it reads that step only, so
        the states and metrics are the same as without it."""
        return dataclasses.replace(self, on_episode=on_episode)

    # -------------------------------------------------------------------------------------
    def policy_obs(self, obs: jax.Array, z: jax.Array, alpha: jax.Array) -> jax.Array:
        parts = [obs, self.method.skill_input(self.cfg, z)]
        if self.method.alpha_input:
            parts.append(alpha[..., None])
        return jnp.concatenate(parts, -1)

    @property
    def policy_obs_dim(self) -> int:
        return self.obs_dim + self.method.skill_dim(self.cfg) + int(self.method.alpha_input)

    def sample_z(self, key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
        """Skills from the run's prior: N(0, I), or unit-length under `scale.mode=metra`."""
        return reward_scale.sample_z(self.scale_mode, key, shape)

    @property
    def scale_mode(self) -> str:
        """The `scale.mode` this group's reward follows (raw for methods that honour no other)."""
        return self.cfg.scale.mode if self.cfg.scale.mode in self.method.scale_modes else "raw"

    def _draw_episode(self, key: jax.Array, run_alpha: jax.Array):
        E = self.cfg.num_envs
        kz, ka, kr = jax.random.split(key, 3)
        z = self.sample_z(kz, (E, self.cfg.skill.z_dim))
        if self.method.alpha_sampled:
            alpha = jax.random.choice(ka, jnp.asarray(self.cfg.alpha_set, jnp.float32), (E,))
        else:
            alpha = jnp.full((E,), run_alpha, jnp.float32)
        env_state = jax.vmap(self.env.reset)(jax.random.split(kr, E))
        return z, alpha, env_state

    def init(self, run: RunInputs) -> RunState:
        """A fresh run (`init_runs` vmaps this over a group's `RunInputs`)."""
        cfg, hp = self.cfg, run.hyper
        k_ep, k_sac, k_phi, k_rew, key = jax.random.split(run.key, 5)
        z, alpha, env_state = self._draw_episode(k_ep, run.alpha)
        feat_shapes = {k: tuple(np.shape(env_state.info[k])[1:]) for k in self.env.feature_keys}
        buf = replay.init_replay(math.ceil(cfg.buffer_size / self.horizon), self.horizon, self.obs_dim,
                                 self.act_dim, cfg.skill.z_dim, feat_shapes, cfg.num_envs)
        buf = replay.start_episodes(buf, env_state.obs, z, alpha)
        sac = tqc.init_sac(self.sac_m, hp.sac, k_sac, self.policy_obs_dim, self.act_dim)
        phi = encoder.init_phi(self.phi_m, hp.skill, k_phi)
        reward = (preference.init_reward(self.rew_m, hp.feedback, k_rew,
                                         preference.input_dim(cfg.feedback, self.obs_dim, self.act_dim))
                  if self.method.reward_model else None)
        extra = self.method.init_state(self.ctx, hp, k_phi)
        zeros = jnp.zeros((cfg.num_envs,))
        pref = jnp.zeros((buf.capacity, buf.horizon), jnp.float32) if self.method.reward_model else None
        scale = reward_scale.init_state() if self.method.reward_model else None
        return RunState(key=key, env=env_state, z=z, alpha=alpha, ep_return=zeros, ep_cost=zeros, buf=buf,
                        sac=sac, phi=phi, reward=reward, pref=pref, scale=scale, extra=extra,
                        run_alpha=jnp.asarray(run.alpha, jnp.float32), run_queries=jnp.asarray(run.queries, jnp.int32),
                        hyper=hp)

    def episode_r_psi(self, hp, reward_params, buf: replay.Replay, slot: jax.Array) -> jax.Array:
        """(T,) the policy's r_psi of each transition of the episode in `slot` (`hp`: the run's settings)."""
        rows = buf.steps[slot]
        obs = replay.field(buf, "obs", rows)
        x = preference.reward_input(self.cfg.feedback, obs[:-1], replay.field(buf, "action", rows[1:]), obs[1:])
        return preference.policy_reward(self.rew_m, hp.feedback, reward_params, x)

    def relabel(self, hp, reward_params, buf: replay.Replay) -> jax.Array:
        """(C, T) r_psi of every stored transition, 64 episodes at a time."""
        return jax.lax.map(partial(self.episode_r_psi, hp, reward_params, buf), jnp.arange(buf.capacity),
                           batch_size=64)

    def relabelled(self, rs: RunState) -> RunState:
        """`rs` with `pref` (and the episode returns under r_psi, for a method that keeps them) recomputed from its reward
        model, after that model changed (a session, outside labels, an older checkpoint)."""
        if not self.method.reward_model:
            return rs
        pref = self.relabel(rs.hyper, rs.reward.params, rs.buf)
        if self.method.pred_returns:
            rs = rs.replace(buf=rs.buf.replace(pred_return=jnp.sum(pref, -1)))
        return rs.replace(pref=pref, scale=reward_scale.observe_psi(rs.scale, pref, replay.complete_mask(rs.buf)))

    # -------------------------------------------------------------------------------------
    def reward_parts(self, rs: RunState, batch: dict) -> dict:
        """Every reward term the method combines, computed at sample time from current modules: the
        shared modules' (r_DSD, r_psi), then the method's own."""
        shape = batch["obs"].shape[:-1]
        flat = lambda x: x.reshape((-1, x.shape[-1]))  # noqa: E731
        parts = {}
        if self.uses_phi:
            parts["dsd"] = encoder.skill_reward(self.phi_m, rs.phi.params, flat(batch["obs"]), flat(batch["next_obs"]),
                                            flat(batch["z"])).reshape(shape)
            parts["dsd_scale"] = jnp.asarray(rs.hyper.skill.dsd_scale, jnp.float32)
        if self.method.reward_model:
            parts["pref"] = rs.pref[batch["slot"], batch["t"]]
        if self.scale_mode != "raw":
            sc = rs.hyper.scale
            parts.update(scale_mode=self.scale_mode, scale_state=rs.scale, scale_threshold=sc.threshold,
                         scale_momentum=sc.momentum)
        parts.update(self.method.reward_parts(self.ctx, rs, batch, parts))
        return parts

    def _update(self, rs: RunState, key: jax.Array):
        cfg = self.cfg
        k_batch, k_sac, key = jax.random.split(key, 3)
        with jax.named_scope("sample"):
            batch = replay.sample_transitions(rs.buf, k_batch, (cfg.sac.utd, cfg.sac.batch_size))
        metrics = {}
        phi = rs.phi
        if self.uses_phi:
            with jax.named_scope("phi_update"):
                for i in range(cfg.skill.phi_updates):
                    j = i % cfg.sac.utd
                    phi, pm = encoder.phi_update(self.phi_m, rs.hyper.skill, phi, batch["obs"][j], batch["next_obs"][j],
                                             batch["z"][j])
            metrics.update(pm)
        extra, own = self.method.learn(self.ctx, rs.replace(phi=phi), batch)
        metrics.update(own)
        rs = rs.replace(phi=phi, extra=extra)
        with jax.named_scope("reward"):
            parts = self.reward_parts(rs, batch)
            if self.scale_mode == "normalised":
                scale = reward_scale.observe_dsd(rs.scale, parts["dsd"], parts["scale_momentum"])
                rs = rs.replace(scale=scale)
                parts["scale_state"] = scale
                metrics["dsd_std"] = reward_scale.dsd_std(scale, parts["scale_momentum"])
            alpha = (batch["alpha"] if self.method.alpha_sampled
                     else jnp.broadcast_to(rs.run_alpha, batch["alpha"].shape))
            if self.method.reward_model:
                alpha = jnp.where(rs.reward.sessions > 0, alpha, 0.0)  # alpha = 0 until tau
                metrics["pref_reward"] = jnp.mean(parts["pref"])
            r = self.method.compose(parts, alpha)
        sac_batch = {
            "obs": self.policy_obs(batch["obs"], batch["z"], batch["alpha"]),
            "next_obs": self.policy_obs(batch["next_obs"], batch["z"], batch["alpha"]),
            "action": batch["action"],
        }
        sac, sm = tqc.update_block(self.sac_m, rs.hyper.sac, rs.sac, sac_batch, r, k_sac, cfg.sac.policy_delay)
        metrics.update(sm)
        metrics["policy_reward"] = jnp.mean(r)
        metrics.update(self.method.update_metrics(rs, parts))
        return (sac, phi, extra, rs.scale), metrics

    def _no_update(self, rs: RunState, key: jax.Array):
        shapes = jax.eval_shape(self._update, rs, key)[1]
        return (rs.sac, rs.phi, rs.extra, rs.scale), jax.tree.map(lambda s: jnp.full(s.shape, jnp.nan, s.dtype), shapes)

    def _collect(self, rs: RunState, step: jax.Array):
        """Act, step the envs and write the transition; returns the state and the step's other keys."""
        E = self.cfg.num_envs
        t = step % self.horizon
        key, k_act, k_rand, k_ep, k_fb, k_upd = jax.random.split(rs.key, 6)
        with jax.named_scope("act"):
            pobs = self.policy_obs(rs.env.obs, rs.z, rs.alpha)
            a_pol = tqc.act(self.sac_m, rs.sac.actor, pobs, k_act)
            a_rand = jax.random.uniform(k_rand, (E, self.act_dim), minval=-1.0, maxval=1.0)
            action = jnp.where(step < self.random_until, a_rand, a_pol)
        with jax.named_scope("env_step"):
            env_state = jax.vmap(self.env.step)(rs.env, action)
        feats = {k: env_state.info[k] for k in self.env.feature_keys}
        with jax.named_scope("buffer_write"):
            buf = replay.add_step(rs.buf, t, action, env_state.obs, feats)
        rs = rs.replace(key=key, env=env_state, buf=buf, ep_return=rs.ep_return + env_state.reward,
                        ep_cost=rs.ep_cost + env_state.info["cost"])
        return rs, (k_ep, k_fb, k_upd)

    @partial(jax.named_call, name="turn_over")
    def _turn_over(self, rs: RunState, last, key: jax.Array):
        """Close the episodes and open new ones where `last` (a traced bool, or True when the caller
        knows statically that this is an episode's final step: then no cond at all).

        Only the small new-episode draw sits in a cond; the buffer writes are masked scatters (a
        buffer passed through a cond is copied every step).
        """
        if last is True:
            z, alpha, env_state = self._draw_episode(key, rs.run_alpha)
        else:
            z, alpha, env_state = jax.lax.cond(last, lambda k: self._draw_episode(k, rs.run_alpha),
                                               lambda k: (rs.z, rs.alpha, rs.env), key)
        pref, pred = rs.pref, None
        if self.method.reward_model:
            # r_psi of the closing episodes, scored once, all T steps as one batch, at their end:
            # sampling never reads an episode in progress, and one pass over T transitions costs
            # fewer launches than T passes over one, with no per-step write into the (C, T) array.
            slots = replay.current_slots(rs.buf)
            with jax.named_scope("score_r_psi"):
                def score():
                    return jax.vmap(partial(self.episode_r_psi, rs.hyper, rs.reward.params, rs.buf))(slots)

                rows = score() if last is True else jax.lax.cond(last, score, lambda: rs.pref[slots])
                pref = rs.pref.at[slots].set(rows)
            # R_hat(tau) of the closing episodes, for a method that keeps predicted returns
            pred = jnp.sum(rows, -1) if self.method.pred_returns else None
        last = jnp.asarray(last)
        buf = replay.maybe_turn_over(rs.buf, last, rs.ep_return, env_state.obs, z, alpha, pred)
        nan = jnp.full((), jnp.nan)
        ep_metrics = {"episode_return": jnp.where(last, jnp.mean(rs.ep_return), nan),
                      "episode_cost": jnp.where(last, jnp.mean(rs.ep_cost), nan)}
        keep = jnp.where(last, 0.0, 1.0)
        rs = rs.replace(env=env_state, z=z, alpha=alpha, buf=buf, ep_return=rs.ep_return * keep,
                        ep_cost=rs.ep_cost * keep, pref=pref)
        return rs, ep_metrics

    @partial(jax.named_call, name="feedback")
    def _feedback(self, rs: RunState, step: jax.Array, key: jax.Array) -> RunState:
        """The simulated teacher's session, inside the jit, at the scheduled scan steps."""
        if not self.method.reward_model or self.human:
            return rs
        is_fb = jnp.any(step == jnp.asarray(self.feedback_steps, jnp.int32))

        # The reward model and the (C, T) relabelled r_psi (with the (C,) predicted episode returns)
        # leave the cond, never the buffer itself.
        def session(r):
            r = preference.feedback_session(self.rew_m, rs.hyper.feedback, r, rs.buf, key, rs.run_queries)
            new = self.relabelled(rs.replace(reward=r))
            return r, new.pref, new.buf.pred_return, new.scale

        reward, pref, pred, scale = jax.lax.cond(is_fb, session, lambda r: (r, rs.pref, rs.buf.pred_return, rs.scale),
                                                 rs.reward)
        return rs.replace(reward=reward, pref=pref, buf=rs.buf.replace(pred_return=pred), scale=scale)

    def _learn(self, rs: RunState, key: jax.Array, updates):
        """The phi / discriminator / SAC updates: a cond on the traced `updates`, or none when static."""
        if updates is True:
            mods, metrics = self._update(rs, key)
        elif updates is False:
            mods, metrics = self._no_update(rs, key)
        else:
            mods, metrics = jax.lax.cond(updates, self._update, self._no_update, rs, key)
        sac, phi, extra, scale = mods
        return rs.replace(sac=sac, phi=phi, extra=extra, scale=scale), metrics

    def step(self, rs: RunState, step: jax.Array, last: bool | None = None, updates: bool | None = None):
        """One env step of one run (`step` is unbatched): act and store, then at an episode's last step
        the turn-over, the feedback session and the method's scheduled work, then the updates.

        `last` (this is an episode's last step) and `updates` (past the learning start) are static
        where the caller knows them (the episode scan of `chunk`): then there is no cond for them at all.
        None decides them by conds on `step` (the general per-step path)."""
        rs, (k_ep, k_fb, k_upd) = self._collect(rs, step)
        if last is False:
            nan = jnp.full((), jnp.nan)
            ep_metrics = {"episode_return": nan, "episode_cost": nan}
        else:
            rs, ep_metrics = self._turn_over(rs, True if last else step % self.horizon == self.horizon - 1, k_ep)
            rs = self._feedback(rs, step, k_fb)
            with jax.named_scope("switch"):
                rs = self.method.scheduled(self.ctx, rs, step, k_fb)
        rs, upd_metrics = self._learn(rs, k_upd, step >= self.update_start if updates is None else updates)
        return rs, {**ep_metrics, **upd_metrics}

    def _episode(self, states: RunState, step0: jax.Array, updates: bool):
        """One whole episode of every run: T - 1 cond-free steps, then the final step."""
        inner = jax.vmap(partial(self.step, last=False, updates=updates), in_axes=(0, None))
        final = jax.vmap(partial(self.step, last=True, updates=updates), in_axes=(0, None))

        layout = []

        def body(carry, _):
            s, step = carry
            s, m = inner(s, step)
            packed, meta = _pack_metrics(m)
            layout[:] = [meta]
            return (s, step + 1), packed

        (states, step), packed = jax.lax.scan(body, (states, step0), None, length=self.horizon - 1)
        m_inner = _unpack_metrics(packed, layout[0])
        states, m_last = final(states, step)
        metrics = jax.tree.map(lambda a, b: jnp.concatenate([a, b[None]], 0), m_inner, m_last)
        return states, metrics

    def chunk(self, states: RunState, step0: jax.Array, length: int):
        """`length` scan steps of every run (states batched over runs).

        When `length` is a whole number of episodes (and `step0` an episode boundary, which every
        caller in this package keeps) the chunk scans over episodes: the episode end, the learning
        start and all but the feedback check are then static, so the only per-step control flow
        left is the scan itself (each `lax.cond` costs a device-to-host sync on GPU). Other lengths
        take the general per-step path; both give the same results.
        """
        step0 = jnp.asarray(step0, jnp.int32)
        T = self.horizon
        if length % T == 0 and self.update_start % T == 0:
            def episode(carry, _):
                states, step = carry
                states, m = jax.lax.cond(step >= self.update_start, partial(self._episode, updates=True),
                                         partial(self._episode, updates=False), states, step)
                if self.on_episode is not None:
                    jax.debug.callback(self.on_episode, step + T)
                return (states, step + T), m

            (states, _), metrics = jax.lax.scan(episode, (states, step0), None, length=length // T)
            return states, jax.tree.map(lambda x: x.reshape((length,) + x.shape[2:]), metrics)

        return scan.scan_steps(self.step, states, step0, length)

    @property
    def total_steps(self) -> int:
        """Scan steps of a run (`steps / num_envs`). Chunks are whole episodes but for a last,
        shorter one, which takes the general per-step path."""
        return self.cfg.scan_steps

    @property
    def chunk_steps(self) -> int:
        """Scan steps per jitted call: `chunk / num_envs`, rounded to whole episodes (at least one)."""
        return max(1, round(self.cfg.chunk / self.cfg.num_envs / self.horizon)) * self.horizon

    def next_chunk(self, step: int) -> int:
        """Length of the chunk starting at `step`: up to `chunk_steps`, ending at the run's end and,
        with a human teacher, at the next session (both episode boundaries)."""
        ends = [self.total_steps] + [s for s in self.human_steps if s > step]
        return min(self.chunk_steps, min(ends) - step)

    @property
    def human_steps(self) -> list[int]:
        """Scan steps before which a human session runs: right after the scheduled session step
        (an episode's last step), i.e. at an episode boundary."""
        return [s + 1 for s in self.feedback_steps] if self.human else []

    @property
    def human(self) -> bool:
        """Labels from a person: sessions run between chunks (`hasd_jax.loop.HumanSessions`), not inside the scan."""
        return self.method.reward_model and self.cfg.feedback.teacher == "human"

    def propose(self, states: RunState, key: jax.Array):
        """Every run's query pairs for an outside teacher: (x, feats), batched over runs."""
        keys = jax.random.split(key, jax.tree.leaves(states.run_alpha)[0].shape[0])
        return jax.vmap(lambda h, r, b, k, q: preference.propose_queries(self.rew_m, h.feedback, r, b, k, q))(
            states.hyper, states.reward, states.buf, keys, states.run_queries)

    def apply(self, states: RunState, x, label, valid, key: jax.Array) -> RunState:
        """Add outside labels (batched over runs) and retrain each run's ensemble."""
        keys = jax.random.split(key, label.shape[0])
        reward = jax.vmap(lambda h, r, xi, li, vi, k, q: preference.apply_labels(self.rew_m, h.feedback, r, xi, li, vi,
                                                                                   k, q))(
            states.hyper, states.reward, x, label, valid, keys, states.run_queries)
        return jax.vmap(self.relabelled)(states.replace(reward=reward))

    def init_runs(self, runs: RunInputs) -> RunState:
        return jax.vmap(self.init)(runs)

    def jitted(self, shardings: tuple[dict, dict] | None = None):
        """(init_runs, chunk) compiled (`scan.jit_programs`; `shardings` lay the run axis over a mesh)."""
        return scan.jit_programs(self.init_runs, self.chunk, shardings)


def make_trainer(cfg: TrainConfig, teacher: Teacher | None = None) -> Trainer:
    """The static trainer of `cfg`'s group. `teacher` labels the simulated feedback sessions; None is
    the one `feedback.teacher` names (`default_teacher`)."""
    env = envs_mjx.make(cfg.env, **cfg.env_kwargs())
    method = get_method(cfg.method)
    E = cfg.num_envs
    horizon = int(env.episode_length)
    obs_dim, act_dim = int(env.observation_size), int(env.action_size)
    sac_m = tqc.make_sac(cfg.sac, act_dim)
    mode = cfg.scale.mode if cfg.scale.mode in method.scale_modes else "raw"
    phi_m = encoder.make_phi(cfg.skill, obs_dim, env.phi_mask, distance_one=reward_scale.phi_distance_is_one(mode))
    rew_m = None
    fb = ()
    if method.reward_model:
        pessimism = any(run_config(cfg, r).feedback.pessimism > 0 for r in run_table(cfg))
        rew_m = preference.make_reward(cfg.group_feedback, teacher or default_teacher(cfg.feedback.teacher, env),
                                       pessimism)
        f = cfg.feedback
        # A session runs at the end of the episode in which the env steps reach start + k * frequency
        # (at most one episode late), so it never needs a per-step check.
        # Sessions closer than an episode go to consecutive episode ends.
        fb = []
        for k in range(f.sessions):
            s = episode_end(int(math.ceil((f.start + k * f.frequency) / E)), horizon)
            fb.append(max(s, fb[-1] + horizon) if fb else s)
        fb = tuple(fb)
    if fb and fb[-1] >= cfg.scan_steps:
        raise ConfigError(f"feedback schedule does not fit: sessions run at the end of an episode, and the last "
                          f"one falls at env step {(fb[-1] + 1) * E} of a {cfg.steps}-step run (lower "
                          "feedback.sessions/frequency/start or raise steps)")
    random_until = int(math.ceil(cfg.sac.learning_starts / E))
    # At least one complete episode in the buffer; rounded up to an episode boundary so whole
    # episodes either update at every step or at none.
    update_start = -(-max(random_until, horizon) // horizon) * horizon
    gt_teacher = teachers.get_teacher(env.room.teacher)
    policy_obs_dim = obs_dim + method.skill_dim(cfg) + int(method.alpha_input)
    ctx = Context(cfg=cfg, env=env, sac_m=sac_m, phi_m=phi_m, rew_m=rew_m, modules=method.make_modules(cfg, phi_m, horizon),
                  obs_dim=obs_dim, act_dim=act_dim, policy_obs_dim=policy_obs_dim, horizon=horizon, gt_teacher=gt_teacher)
    return Trainer(cfg=cfg, env=env, method=method, sac_m=sac_m, phi_m=phi_m, rew_m=rew_m, obs_dim=obs_dim,
                   act_dim=act_dim, horizon=horizon, feedback_steps=fb, update_start=update_start,
                   random_until=random_until, uses_phi=method.trains_phi(cfg), gt_teacher=gt_teacher, ctx=ctx)


def _pack_metrics(metrics: dict) -> tuple[dict, tuple]:
    """The float32 metrics of a scan step stacked into one (runs, K) array (others left as they are).

    A scan writes each of its per-step outputs with its own kernel on GPU: one stacked output is one
    write per step instead of one per metric (about ten)."""
    leaves, treedef = jax.tree.flatten(metrics)
    floats = [i for i, x in enumerate(leaves) if x.dtype == jnp.float32]
    shapes = [leaves[i].shape for i in floats]
    packed = {"floats": jnp.concatenate([leaves[i].reshape(leaves[i].shape[:1] + (-1,)) for i in floats], -1)
              if floats else None,
              "rest": [x for i, x in enumerate(leaves) if i not in floats]}
    return packed, (treedef, floats, shapes, len(leaves))


def _unpack_metrics(packed: dict, meta: tuple) -> dict:
    """`_pack_metrics` undone on its stacked scan outputs (a leading time axis added)."""
    treedef, floats, shapes, n = meta
    leaves, rest, at = [None] * n, iter(packed["rest"]), 0
    for i, shape in zip(floats, shapes):
        size = math.prod(shape[1:])
        leaves[i] = packed["floats"][..., at:at + size].reshape(packed["floats"].shape[:1] + shape)
        at += size
    for i in range(n):
        if leaves[i] is None:
            leaves[i] = next(rest)
    return jax.tree.unflatten(treedef, leaves)


def run_table(cfg: TrainConfig) -> list[dict]:
    """The runs of a group, in vmap order: variant-major, then alpha, budget and seed. A run's
    `budget` is listed only in a group with a budget axis (`cfg.budgets`), and its `settings` (the
    variant's (key, value) pairs) only in a group with variants. Runs of one seed share its key,
    whatever their variant, alpha or budget."""
    return [{"seed": cfg.seed + s, "alpha": float(a), **({"budget": b} if cfg.budgets else {}),
             **({"settings": [list(kv) for kv in v]} if cfg.variants else {})}
            for v in cfg.run_variants for a in cfg.run_alphas for b in cfg.run_budgets for s in range(cfg.seeds)]


def run_config(cfg: TrainConfig, run: dict) -> TrainConfig:
    """The config a run of the group trains with: the group's, with its variant's settings."""
    return config_lib.with_settings(cfg, [tuple(kv) for kv in run.get("settings", ())])


def run_inputs(cfg: TrainConfig) -> RunInputs:
    """`Trainer.init_runs`'s input: every run's key, alpha, queries per session and settings, in
    `run_table` order."""
    table = run_table(cfg)
    hypers = [config_lib.hyper(run_config(cfg, r)) for r in table]
    return RunInputs(key=jnp.stack([jax.random.PRNGKey(r["seed"]) for r in table]),
                     alpha=jnp.asarray([r["alpha"] for r in table], jnp.float32),
                     queries=jnp.asarray([cfg.session_queries(r.get("budget", cfg.feedback.budget)) for r in table],
                                         jnp.int32),
                     hyper=jax.tree.map(lambda *v: jnp.stack(v), *hypers))
