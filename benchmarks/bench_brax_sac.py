"""Brax's own SAC trainer beside our full HaSD step and bare TQC loop on Nav2D, in one process.

A peer figure: every row runs in the same process, so on the same card (or CPU) under the same XLA
flags, at the paper's update-to-data ratio (4 gradient updates per scan step), batch 256 and 2x256
networks, with 1 and 16 envs per scan step (`--envs`). The 16-env rows keep batch 256 and UTD 4 (the
`paper` preset with `num_envs=16`, not the `fast` preset with its larger batch), so one scan step collects 16
transitions and makes 4 updates in every row. Rows:

- `brax_sac`: `brax.training.agents.sac.train.train` on `envs_mjx.make("nav2d")` (its own wrappers,
  replay buffer and pmapped epoch), `grad_updates_per_step=4`, `hidden_layer_sizes=(256, 256)`.
- `our_full`: `benchmarks.bench.full_step`, the whole HaSD training step (env, buffer, phi, dual,
  reward model, TQC updates) of `make_config("nav2d", "hasd", "paper")`.
- `our_bare`: `benchmarks.bench.bare_tqc`, the TQC update loop alone on fixed batches; its env-steps/s
  is the update rate divided by UTD times the envs per step (one measurement serves both env counts).

Compile time is excluded everywhere. Ours: `full_step` and `bare_tqc` run the compiled program once,
then time a second call. Brax's `train()` compiles inside: it is run with `--brax-epochs` + 1 training
epochs of `--steps` scan steps each (its `num_evals` is that + 1), and brax times each epoch itself
(one pmapped call, blocked on its result, evaluation outside the timer); the first epoch carries the
compile and is dropped, the rate is the other epochs' steps over the growth of `training/walltime`.
brax's evaluations between epochs (`--eval-envs` envs, 75 steps) are never inside a timed span.

The algorithms differ, so this compares implementations of one workload shape, not equal programs:
brax's SAC has 2 Q-networks and updates critic, actor and temperature on every gradient step; TQC has
3 critics x 25 quantiles and updates actor and temperature every `policy_delay` (2) critic updates.
Gradient updates/s counts critic updates in every row.

    python -m benchmarks.bench_brax_sac --out results/bench/brax_sac_$(date +%Y%m%d).json        # GPU
    python -m benchmarks.bench_brax_sac --steps 75 --envs 1 --out /tmp/brax_sac.json          # CPU smoke
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime
import json
import os
import sys
from typing import Any, Iterator

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State, Wrapper

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import envs_mjx  # noqa: E402
from benchmarks import bench  # noqa: E402

EPISODE = 75  # Nav2D's episode length: our timed spans are whole episodes


def _device_put_replicated(x: Any, devices: list) -> Any:
    """What `jax.device_put_replicated` returned: each leaf stacked once per device along a new leading
    axis, slice i on devices[i] (a NamedSharding over a 1-d mesh of `devices`, as JAX built it).
    brax's `_unpmap` reads `addressable_shards[0].data.squeeze(0)`, which needs exactly this layout."""
    devices = list(devices)
    sharding = jax.sharding.NamedSharding(jax.sharding.Mesh(np.array(devices), ("replica",)),
                                          jax.sharding.PartitionSpec("replica"))
    return jax.tree.map(lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices)), sharding), x)


@contextlib.contextmanager
def device_put_replicated_shim() -> Iterator[None]:
    """brax 0.14's SAC calls `jax.device_put_replicated` (in `_init_training_state`, and `pmap.
    bcast_local_devices`), which JAX 0.10 removed from its namespace; this puts a public-API
    replacement there for the duration of the block, and nothing where JAX still has its own."""
    if "device_put_replicated" in vars(jax):
        yield
        return
    jax.device_put_replicated = _device_put_replicated
    try:
        yield
    finally:
        del jax.device_put_replicated


class EnvStateInPipeline(Wrapper):
    """Carries our env's own `info` entries in `pipeline_state`, so brax's AutoResetWrapper resets them.

    Our envs keep their dynamic state (position, previous positions, step count) in `state.info` and
    set `pipeline_state=None`; brax's AutoResetWrapper restores only `pipeline_state` and `obs` at an
    episode's end, so without this the first observation of a new episode would be the start but the
    next step would move on from where the last episode ended. Inside brax's VmapWrapper (unbatched).
    """

    def reset(self, rng: jax.Array) -> State:
        state = self.env.reset(rng)
        return state.replace(pipeline_state=dict(state.info))

    def step(self, state: State, action: jax.Array) -> State:
        own = state.pipeline_state
        inner = self.env.step(state.replace(pipeline_state=None, info={**state.info, **own}), action)
        return inner.replace(pipeline_state={k: inner.info[k] for k in own})


def brax_env(name: str = "nav2d") -> Env:
    """Our env as brax's SAC trains it (brax adds its Vmap, Episode and AutoReset wrappers)."""
    return EnvStateInPipeline(envs_mjx.make(name))


def _recording_factory(hidden: tuple[int, ...], record: dict):
    """brax's SAC network factory at these widths, keeping the policy's initial parameters in `record`
    (brax initialises eagerly, outside any jit, so they are concrete arrays)."""
    from brax.training.agents.sac import networks as sac_networks

    def factory(**kw):
        nets = sac_networks.make_sac_networks(**kw, hidden_layer_sizes=tuple(hidden))
        policy = nets.policy_network

        def init(key):
            params = policy.init(key)
            record["policy_init"] = jax.tree.map(np.asarray, params)
            return params

        return nets.replace(policy_network=dataclasses.replace(policy, init=init))

    return factory


def _max_abs_change(a: Any, b: Any) -> float:
    return float(max(np.max(np.abs(np.asarray(x) - np.asarray(y))) for x, y in
                     zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)))


def brax_sac_row(num_envs: int, steps: int, *, epochs: int = 2, utd: int = 4, batch: int = 256,
                 hidden: tuple[int, ...] = (256, 256), min_replay: int = 1000, eval_envs: int = 16,
                 seed: int = 0) -> dict:
    """Env-steps/s and gradient updates/s of brax's SAC training epoch (`steps` scan steps each),
    compile excluded: the first of `epochs` + 1 epochs is dropped (module docstring)."""
    from brax.training.agents.sac import train as sac

    prefill = -(-min_replay // num_envs) * num_envs
    num_epochs = epochs + 1
    record: dict = {}
    progress: list[tuple[int, dict]] = []
    with device_put_replicated_shim():
        _, params, _ = sac.train(
            environment=brax_env(), num_timesteps=prefill + num_epochs * steps * num_envs,
            episode_length=EPISODE, num_envs=num_envs, num_eval_envs=eval_envs, learning_rate=3e-4,
            discounting=0.99, seed=seed, batch_size=batch, num_evals=num_epochs + 1, min_replay_size=min_replay,
            grad_updates_per_step=utd, network_factory=_recording_factory(hidden, record),
            progress_fn=lambda step, m: progress.append((int(step), {k: float(v) for k, v in m.items()})))
    epochs_seen = [(s, m) for s, m in progress if "training/walltime" in m]
    if len(epochs_seen) != num_epochs:
        raise RuntimeError(f"brax reported {len(epochs_seen)} training epochs, expected {num_epochs}")
    timed_s = epochs_seen[-1][1]["training/walltime"] - epochs_seen[0][1]["training/walltime"]
    sps = epochs * steps * num_envs / timed_s
    last = epochs_seen[-1][1]
    return {"kind": "brax_sac", "num_envs": num_envs, "batch_size": batch, "utd": utd, "hidden": list(hidden),
            "timed_scan_steps": epochs * steps, "timed_s": timed_s, "env_steps_per_s": sps,
            "grad_updates_per_s": sps / num_envs * utd,
            "prefill_plus_first_epoch_s": epochs_seen[0][1]["training/walltime"],  # both compiles in it
            "epoch_sps": [m["training/sps"] for _, m in epochs_seen],
            "env_steps_trained": epochs_seen[-1][0], "min_replay_size": min_replay,
            "final_metrics": {k: v for k, v in last.items() if k.startswith(("training/", "eval/"))},
            "policy_max_abs_change": _max_abs_change(params[1], record["policy_init"])}


def our_rows(num_envs: int, steps: int, *, utd: int = 4, batch: int = 256, hidden: tuple[int, ...] = (256, 256),
             min_replay: int = 1000, method: str = "hasd", bare_cache: dict | None = None) -> list[dict]:
    """Our full step and the bare TQC loop at `num_envs` envs per scan step, as `benchmarks.bench` times them."""
    overrides = {"num_envs": num_envs, "sac.utd": utd, "sac.batch_size": batch, "sac.hidden": tuple(hidden),
                 "skill.phi_hidden": tuple(hidden), "sac.learning_starts": min_replay}
    res = bench.full_step("nav2d", method, 1, steps, "paper", **overrides)
    cfg, obs_dim, act_dim = res.pop("cfg"), res.pop("obs_dim"), res.pop("act_dim")
    utd = cfg.sac.utd
    timed = max(1, round(steps / EPISODE)) * EPISODE
    full = {"kind": "our_full", "method": method, "preset": "paper", "num_envs": cfg.num_envs,
            "batch_size": cfg.sac.batch_size, "utd": utd, "hidden": list(cfg.sac.hidden), "timed_scan_steps": timed,
            "env_steps_per_s": res["env_steps_per_s_total"], "grad_updates_per_s": res["critic_updates_per_s_total"],
            "compile_plus_first_s": res["compile_plus_first_s"], "state_mb": res["state_mb_per_run"],
            "policy_delay": cfg.sac.policy_delay, "n_critics": cfg.sac.n_critics}
    cache = {} if bare_cache is None else bare_cache
    key = (cfg.sac, obs_dim, act_dim)
    if key not in cache:  # the bare loop has no env: one measurement serves every env count
        cache[key] = bench.bare_tqc(cfg, obs_dim, act_dim, 1, timed * utd)
    ups = cache[key]
    bare = {"kind": "our_bare", "num_envs": cfg.num_envs, "batch_size": cfg.sac.batch_size, "utd": utd,
            "hidden": list(cfg.sac.hidden), "timed_updates": timed * utd, "grad_updates_per_s": ups,
            "env_steps_per_s": ups / utd * cfg.num_envs, "policy_delay": cfg.sac.policy_delay,
            "n_critics": cfg.sac.n_critics}
    return [full, bare]


def ratios(rows: list[dict]) -> list[dict]:
    """our_full / brax and our_bare / brax env-steps/s at each env count (UTD is equal, so updates/s too)."""
    out = []
    for e in sorted({r["num_envs"] for r in rows}):
        by = {r["kind"]: r for r in rows if r["num_envs"] == e}
        if "brax_sac" in by:
            b = by["brax_sac"]["env_steps_per_s"]
            out.append({"num_envs": e, **{f"{k[4:]}_over_brax": by[k]["env_steps_per_s"] / b
                                          for k in ("our_full", "our_bare") if k in by}})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=1500,
                   help="timed scan steps per row (rounded to whole 75-step episodes); brax runs this per epoch")
    p.add_argument("--envs", default="1,16", help="comma-separated envs per scan step, one row set each")
    p.add_argument("--out", default=f"results/bench/brax_sac_{datetime.date.today():%Y%m%d}.json")
    p.add_argument("--utd", type=int, default=4, help="gradient updates per scan step (4: the paper preset's)")
    p.add_argument("--batch", type=int, default=256, help="batch per gradient update (smoke runs only)")
    p.add_argument("--hidden", default="256,256", help="MLP widths of actor, critics and phi (smoke runs only)")
    p.add_argument("--brax-epochs", type=int, default=2, help="timed brax epochs (one more runs first, to compile)")
    p.add_argument("--min-replay", type=int, default=1000,
                   help="brax's prefill and our learning start, in env steps")
    p.add_argument("--eval-envs", type=int, default=16, help="envs of brax's (untimed) evaluations")
    p.add_argument("--method", default="hasd")
    a = p.parse_args(argv)
    envs = [int(x) for x in a.envs.split(",") if x]
    hidden = tuple(int(x) for x in a.hidden.split(",") if x)
    if not envs or min(envs) < 1 or a.steps < 1 or a.brax_epochs < 1 or not hidden:
        p.error("--envs, --steps, --brax-epochs and --hidden need positive values")
    steps = max(1, round(a.steps / EPISODE)) * EPISODE
    dev = jax.devices()[0]
    note = (f"every row: batch {a.batch}, UTD {a.utd}, {'x'.join(map(str, hidden))} nets; rows of more than one env "
            f"keep batch {a.batch} (the paper preset with num_envs set, not the fast preset)")
    print(f"device: {dev.device_kind} ({jax.default_backend()}), jax {jax.__version__}\n{note}", flush=True)

    rows: list[dict] = []
    cache: dict = {}

    def write() -> None:
        import brax

        os.makedirs(os.path.dirname(a.out) or ".", exist_ok=True)
        with open(a.out, "w") as f:
            json.dump({"command": "python -m benchmarks.bench_brax_sac " + " ".join(argv if argv is not None
                                                                                   else sys.argv[1:]),
                       "device_kind": dev.device_kind, "device": str(dev), "backend": jax.default_backend(),
                       "jax_version": jax.__version__, "brax_version": brax.__version__,
                       "xla_flags": os.environ.get("XLA_FLAGS", ""), "prng_impl": jax.config.jax_default_prng_impl,
                       "settings": {"env": "nav2d", "method": a.method, "preset": "paper", "steps": steps,
                                    "envs": envs, "utd": a.utd, "batch_size": a.batch, "hidden": list(hidden),
                                    "brax_timed_epochs": a.brax_epochs, "min_replay": a.min_replay,
                                    "brax_eval_envs": a.eval_envs,
                                    "note": note},
                       "rows": rows, "ratios": ratios(rows)}, f, indent=2)

    for e in envs:
        row = brax_sac_row(e, steps, epochs=a.brax_epochs, utd=a.utd, batch=a.batch, hidden=hidden,
                           min_replay=a.min_replay, eval_envs=a.eval_envs)
        rows.append(row)
        ours = our_rows(e, steps, utd=a.utd, batch=a.batch, hidden=hidden, min_replay=a.min_replay,
                        method=a.method, bare_cache=cache)
        rows += ours
        for r in (row, *ours):
            print(f"{r['kind']:<9} envs={e:3d} batch={r['batch_size']} utd={r['utd']} "
                  f"{r['env_steps_per_s']:10.0f} env-steps/s {r['grad_updates_per_s']:10.0f} updates/s", flush=True)
        write()
    for q in ratios(rows):
        print(f"envs={q['num_envs']:3d}  our_full/brax {q['full_over_brax']:.2f}  "
              f"our_bare/brax {q['bare_over_brax']:.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
