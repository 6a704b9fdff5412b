"""The TQC critic step in three forms, timed in one process, alternately.

`sort`: the reference's form (tqc_pytorch): sort the N*M pooled target atoms and keep the first
N*M - k*N. `topk` (tqc's default): find the k*N largest with top_k and mask them out of the
loss. `topk_fused`: the mask and the loss's written-out gradient (`tqc.quantile_huber_loss_fused`),
a candidate for large batches on GPU. All give the same loss and gradient (tests/test_tqc.py); this
prints what each costs per critic step (target, loss, gradient, Adam, Polyak), median over
alternated blocks.

    python -m benchmarks.bench_tqc_target [--batch 256] [--blocks 5] [--calls 100] [--out F.json]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from hasd_jax import tqc
from hasd_jax.config import make_config
from hasd_jax.train import make_trainer


def sorted_kept(next_atoms: jax.Array, keep: int) -> tuple[jax.Array, None]:
    """The reference's truncation: (N, B, M) -> the `keep` smallest pooled atoms of each row, sorted
    (no mask: the loss averages over all of them)."""
    pooled = jnp.moveaxis(next_atoms, 0, 1).reshape(next_atoms.shape[1], -1)
    return jnp.sort(pooled, axis=-1)[:, :keep], None


FORMS = {"sort": (sorted_kept, tqc.quantile_huber_loss),
         "topk": (tqc.truncated_target, tqc.quantile_huber_loss),
         "topk_fused": (tqc.truncated_target, tqc.quantile_huber_loss_fused)}


def critic_step(m: tqc.SACModules, hp, form: str):
    """`tqc.critic_update` with the target's truncation and the loss in `form` ('topk' is tqc's own)."""
    truncate, quantile_loss = FORMS[form]
    return lambda s, b, key: tqc.critic_update(m, hp, s, b["obs"], b["action"], b["reward"], b["next_obs"],
                                               b["discount"], key, truncate=truncate,
                                               quantile_loss=quantile_loss)[0]


def main(batch: int = 256, blocks: int = 5, calls: int = 100, out: str | None = None) -> dict:
    cfg = make_config("nav2d", "hasd", "paper", seeds=1)
    tr = make_trainer(cfg)
    obs_dim, act_dim = tr.policy_obs_dim, tr.act_dim  # the policy's input: Nav2D's (x, y) and the skill
    m = tqc.make_sac(cfg.sac, act_dim)
    hp = dataclasses.replace(cfg.sac, init_log_temperature=0.0)
    s = tqc.init_sac(m, hp, jax.random.PRNGKey(0), obs_dim, act_dim)
    k = jax.random.split(jax.random.PRNGKey(1), 4)
    b = {"obs": jax.random.normal(k[0], (batch, obs_dim)), "next_obs": jax.random.normal(k[1], (batch, obs_dim)),
         "action": jax.random.uniform(k[2], (batch, act_dim), minval=-1.0, maxval=1.0),
         "reward": jax.random.normal(k[3], (batch,)), "discount": jnp.full((batch,), cfg.sac.gamma)}
    steps = {f: jax.jit(critic_step(m, hp, f)) for f in FORMS}
    for f in steps.values():
        jax.block_until_ready(f(s, b, k[0]))  # compile
    ms = {f: [] for f in steps}
    for _ in range(blocks):
        for form, f in steps.items():
            st = s
            t = time.perf_counter()
            for key in jax.random.split(jax.random.PRNGKey(2), calls):
                st = f(st, b, key)
            jax.block_until_ready(st)
            ms[form].append((time.perf_counter() - t) * 1e3 / calls)
    dev = jax.devices()[0]
    res = {"command": "python -m benchmarks.bench_tqc_target " + " ".join(sys.argv[1:]), "batch": batch,
           "device_kind": dev.device_kind, "backend": jax.default_backend(), "jax": jax.__version__,
           "ms_per_critic_step": ms, "median_ms": {f: float(np.median(v)) for f, v in ms.items()}}
    med = res["median_ms"]
    res["speedup_over_sort"] = {f: med["sort"] / med[f] for f in FORMS}
    print(f"device: {dev.device_kind} ({jax.default_backend()}), batch {batch}, ms per critic step: "
          + ", ".join(f"{f} {med[f]:.3f} ({res['speedup_over_sort'][f]:.2f}x)" for f in FORMS), flush=True)
    if out:
        with open(out, "w") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--blocks", type=int, default=5)
    p.add_argument("--calls", type=int, default=100)
    p.add_argument("--out", default=None)
    a = p.parse_args()
    main(a.batch, a.blocks, a.calls, a.out)
