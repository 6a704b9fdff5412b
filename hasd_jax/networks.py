"""Flax modules: actor, TQC critic ensemble, phi encoder, reward ensemble, DIAYN discriminator, and
the optimiser the training step gives them.

Ensembles are one `nn.vmap`-ed module (parameters stacked on a leading axis), so N members cost one
fused matmul per layer instead of N small ones; `flat_adam` does the same for the optimiser's leaves.
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class MLP(nn.Module):
    """`hidden_dtype` (None: the parameters' float32) is the dtype the hidden layers compute and keep their
    activations in; the output layer computes in float32 from them. bfloat16 halves the bytes a large
    batch moves through the hidden layers (the update's main traffic; docs/performance.md) while the
    parameters, their gradients and Adam stay float32."""

    hidden: Sequence[int]
    out: int
    activation: Callable = nn.relu
    out_activation: Callable | None = None
    hidden_dtype: Any = None

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for h in self.hidden:
            x = self.activation(nn.Dense(h, dtype=self.hidden_dtype)(x))
        if self.hidden_dtype is not None:
            x = x.astype(jnp.float32)
        x = nn.Dense(self.out)(x)
        return self.out_activation(x) if self.out_activation is not None else x


class Actor(nn.Module):
    """Tanh-Gaussian policy head: returns (mean, log_std) of the pre-tanh Normal."""

    hidden: Sequence[int]
    action_size: int
    hidden_dtype: Any = None  # MLP's

    @nn.compact
    def __call__(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        out = MLP(self.hidden, 2 * self.action_size, hidden_dtype=self.hidden_dtype)(x)
        mean, log_std = jnp.split(out, 2, axis=-1)
        # Smooth squash of log_std into its range (as SAC implementations do), keeps gradients.
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (jnp.tanh(log_std) + 1.0)
        return mean, log_std


def sample_tanh_normal(key: jax.Array, mean: jax.Array, log_std: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Reparameterised tanh-Normal sample and its log-probability (with the tanh correction)."""
    std = jnp.exp(log_std)
    eps = jax.random.normal(key, mean.shape)
    pre = mean + std * eps
    action = jnp.tanh(pre)
    log_prob = -0.5 * eps**2 - log_std - 0.5 * jnp.log(2 * jnp.pi)
    # log(1 - tanh(x)^2) computed stably as 2 (log 2 - x - softplus(-2x)).
    log_prob = log_prob - 2.0 * (jnp.log(2.0) - pre - jax.nn.softplus(-2.0 * pre))
    return action, jnp.sum(log_prob, axis=-1)


class Ensemble(nn.Module):
    """`num` independent MLPs evaluated as one vmapped module; output (num, ..., out)."""

    num: int
    hidden: Sequence[int]
    out: int
    activation: Callable = nn.relu
    out_activation: Callable | None = None
    per_member_inputs: bool = False  # True: x has a leading (num,) axis, one input per member
    hidden_dtype: Any = None  # MLP's

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        vmapped = nn.vmap(
            MLP,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=0 if self.per_member_inputs else None,
            out_axes=0,
            axis_size=self.num,
        )
        return vmapped(self.hidden, self.out, self.activation, self.out_activation, self.hidden_dtype)(x)


def critic_ensemble(num: int, hidden: Sequence[int], quantiles: int, hidden_dtype: Any = None) -> Ensemble:
    """TQC critics: `num` nets, each returning `quantiles` atoms of Z(s, a)."""
    return Ensemble(num=num, hidden=tuple(hidden), out=quantiles, hidden_dtype=hidden_dtype)


def reward_ensemble(num: int, hidden: Sequence[int], per_member_inputs: bool = False) -> Ensemble:
    """PEBBLE's reward model: LeakyReLU MLPs with a tanh output, one scalar per member.

    The same parameters serve both forms: shared input (inference) and one minibatch per member
    (training, each member sees its own permutation of the data as in PEBBLE).
    """
    return Ensemble(num=num, hidden=tuple(hidden), out=1, activation=nn.leaky_relu, out_activation=jnp.tanh,
                    per_member_inputs=per_member_inputs)


def phi_encoder(hidden: Sequence[int], z_dim: int) -> MLP:
    """LSD's state encoder phi: S -> Z."""
    return MLP(tuple(hidden), z_dim)


def discriminator(hidden: Sequence[int], out: int) -> MLP:
    """DIAYN's q(z | s'): logits over discrete skills (or a mean for continuous ones)."""
    return MLP(tuple(hidden), out)


def flat_adam(lr: float) -> optax.GradientTransformation:
    """Adam over the parameters raveled into one vector: the same update element for element, but one
    kernel for all of a network's leaves, with no moment kept in a layout of its own. On an H100 it
    cuts the Nav2D paper step from 365 to 342 kernel launches and the bare-TQC block from 296 to 272
    (`benchmarks.gpu_kernels`); at one run the step is launch-bound."""
    return optax.flatten(optax.adam(lr))
