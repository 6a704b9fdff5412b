"""What every trainer's chunk shares: the per-step scan of a vmapped step, the one place a trainer's
programs are jitted, and the per-run means of a chunk's metrics.

The skill trainer (`hasd_jax.train`) and the downstream meta-controller (`hasd_jax.downstream`) both
run `scan_steps` inside their chunk and compile through `jit_programs`; `hasd_jax.loop.run_chunks`
calls the compiled chunk until a run's end for either.
"""
from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np


def scan_steps(step: Callable[[Any, jax.Array], tuple[Any, dict]], states: Any, step0: jax.Array | int,
               length: int) -> tuple[Any, dict]:
    """`length` calls of `step(state, t)` vmapped over runs, `t` the unbatched scan step from `step0`;
    returns the states and the metrics stacked (length, runs, ...)."""
    def body(carry, _):
        states, t = carry
        states, metrics = jax.vmap(step, in_axes=(0, None))(states, t)
        return (states, t + 1), metrics

    (states, _), metrics = jax.lax.scan(body, (states, jnp.asarray(step0, jnp.int32)), None, length=length)
    return states, metrics


def jit_programs(init_runs: Callable, chunk: Callable, shardings: tuple[dict, dict] | None = None
                 ) -> tuple[Callable, Callable]:
    """(init_runs, chunk) compiled: chunk(states, step0, length) with `length` static and the states
    donated, so the buffers are updated in place. `shardings` ({init's jit arguments}, {chunk's}) lay
    the run axis out over a device mesh (`hasd_jax.sharding.RunSharding.jit_shardings`)."""
    init_kw, chunk_kw = shardings or ({}, {})
    return (jax.jit(init_runs, **init_kw),
            jax.jit(chunk, static_argnums=2, donate_argnums=0, **chunk_kw))


def summarise(metrics: dict, env_steps: int) -> dict:
    """Chunk metrics (length, runs) -> per-run means, NaN-aware (NaN = 'not this step')."""
    out = {"step": env_steps}
    for k, v in metrics.items():
        v = np.asarray(v, np.float64)
        with np.errstate(all="ignore"):
            cnt = np.sum(~np.isnan(v), axis=0)
            mean = np.where(cnt > 0, np.nansum(v, axis=0) / np.maximum(cnt, 1), np.nan)
        out[k] = mean.tolist()
    return out
