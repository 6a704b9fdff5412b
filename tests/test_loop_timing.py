"""hasd_jax.loop.run_chunks times each new chunk length's compile apart from the training it runs."""
from functools import partial
from types import SimpleNamespace

import jax
import jax.numpy as jnp

from hasd_jax import loop


@partial(jax.jit, static_argnums=2, donate_argnums=0)
def _chunk(x, step0, length):
    def body(c, _):
        for i in range(40):  # unrolled: slow to compile, fast to run
            c = jnp.tanh(c @ c.T * 0.01 + i)
        return c, {"value": jnp.mean(c)}

    return jax.lax.scan(body, x, None, length=length)


class _Trainer:
    cfg = SimpleNamespace(num_envs=2)
    total_steps = 5  # chunks of 2, 2 and a last one of 1

    def next_chunk(self, step: int) -> int:
        return min(2, self.total_steps - step)


class _Record(loop.Hook):
    def __init__(self):
        self.chunks = []

    def after(self, chunk):
        self.chunks.append(chunk)


def test_each_new_length_compiles_once_and_apart():
    rec = _Record()
    _, step = loop.run_chunks(_Trainer(), _chunk, jnp.ones((32, 32)), 0, [rec])
    assert step == 5 and [c.length for c in rec.chunks] == [2, 2, 1]
    first, second, last = rec.chunks
    assert first.compile_seconds > 0 and last.compile_seconds > 0  # lengths 2 and 1: two programs
    assert second.compile_seconds == 0
    assert first.seconds < first.compile_seconds  # the chunk's own seconds leave its compile out


def test_metrics_log_keeps_training_and_compile_seconds_apart():
    no_reward_model = SimpleNamespace(reward=None)
    chunks = [loop.Chunk(step=2 * (i + 1), length=2, index=i, states=no_reward_model, log={"step": 4 * (i + 1)},
                         seconds=1.0, compile_seconds=c) for i, c in enumerate((30.0, 0.0, 5.0))]
    log = loop.MetricsLog(SimpleNamespace(cfg=SimpleNamespace(num_envs=2)), runs=[], train_s=10.0, compile_s=2.0)
    seen = []
    for c in chunks:
        log.after(c)
        seen.append((log.train_s, log.compile_s, log.sps))
    assert seen == [(11.0, 32.0, 4.0), (12.0, 32.0, 4.0), (13.0, 37.0, 4.0)]
