"""A saved Bradley-Terry reward ensemble as a teacher: `TEACHER=learned:<path>`.

File format (.npz, no pickles): `__header__` holds a JSON object (format, version, ensemble,
hidden, input_keys, in_dim, plus training facts such as held-out accuracy); every other entry is
one parameter array named by its flattened path ("p/params/VmapMLP_0/Dense_0/kernel"). The input is
concat(prev_pos, pos) of each step: xy only, so a model trained on one env's paths is usable on
any env whose features carry agent xy (Nav2D included, whose obs is xy).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import traverse_util

from hasd_jax import networks
from hasd_jax.rundir import atomic_write

FORMAT, VERSION = "hasd-reward-model", 1
INPUT_KEYS = ("prev_pos", "pos")
_PREFIX = "p/"


@dataclass(frozen=True)
class RewardModel:
    header: dict
    params: Any
    net: Any  # shared-input networks.reward_ensemble

    @property
    def input_keys(self) -> tuple[str, ...]:
        return tuple(self.header["input_keys"])


def make_net(ensemble: int, hidden) -> Any:
    return networks.reward_ensemble(int(ensemble), tuple(int(h) for h in hidden))


def init_params(ensemble: int, hidden, in_dim: int, key: jax.Array) -> Any:
    return make_net(ensemble, hidden).init(key, jnp.zeros((1, in_dim)))


def save_reward_model(path: str, params: Any, header: dict) -> None:
    """Atomic .npz write: header JSON + flattened parameter arrays."""
    header = {"format": FORMAT, "version": VERSION, **header}
    flat = traverse_util.flatten_dict(jax.device_get(params), sep="/")
    arrays = {_PREFIX + k: np.asarray(v, np.float32) for k, v in flat.items()}
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with atomic_write(path) as tmp:
        np.savez(tmp, __header__=np.array(json.dumps(header)), **arrays)


def load_reward_model(path: str) -> RewardModel:
    """Read and check a saved model; any problem is one ValueError line naming the file."""
    try:
        with np.load(path, allow_pickle=False) as f:
            header = json.loads(str(f["__header__"]))
            flat = {k[len(_PREFIX):]: np.asarray(f[k]) for k in f.files if k.startswith(_PREFIX)}
    except FileNotFoundError:
        raise ValueError(f"no reward model at {path}") from None
    except Exception as e:  # zip, key, json, pickle-refused errors
        raise ValueError(f"corrupt reward model {path}: {type(e).__name__}") from None
    try:
        if header.get("format") != FORMAT or int(header.get("version", 0)) != VERSION:
            raise ValueError("not a hasd reward model (format/version)")
        ens, hidden, keys = int(header["ensemble"]), list(header["hidden"]), list(header["input_keys"])
        in_dim = int(header["in_dim"])
        if in_dim != 2 * len(keys):
            raise ValueError("in_dim does not match input_keys (2 each)")
        expected = traverse_util.flatten_dict(
            jax.eval_shape(lambda: init_params(ens, hidden, in_dim, jax.random.PRNGKey(0))), sep="/")
        if set(expected) != set(flat) or any(tuple(expected[k].shape) != flat[k].shape for k in flat):
            raise ValueError("parameter shapes do not match its header")
        if not all(np.all(np.isfinite(v)) for v in flat.values()):
            raise ValueError("non-finite parameters")
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"corrupt reward model {path}: {e}") from None
    params = traverse_util.unflatten_dict({k: jnp.asarray(v, jnp.float32) for k, v in flat.items()}, sep="/")
    return RewardModel(header=header, params=params, net=make_net(ens, hidden))


def model_input(model: RewardModel, feats: dict) -> jax.Array:
    """concat of the model's input features, (..., in_dim)."""
    missing = [k for k in model.input_keys if k not in feats]
    if missing:
        raise ValueError(f"learned teacher needs features {', '.join(missing)}")
    return jnp.concatenate([jnp.asarray(feats[k], jnp.float32) for k in model.input_keys], -1)


def member_rewards(model: RewardModel, feats: dict) -> jax.Array:
    """Per-member per-step reward, (E, ...)."""
    return model.net.apply(model.params, model_input(model, feats))[..., 0]


def load_learned_teacher(path: str) -> Callable[[dict], jax.Array]:
    """A pure jnp teacher `features -> per-step reward` (the ensemble mean), for any leading shape."""
    model = load_reward_model(path)

    def teacher(feats: dict) -> jax.Array:
        return jnp.mean(member_rewards(model, feats), axis=0)

    teacher.__name__ = f"learned:{os.path.basename(path)}"
    return teacher


def teacher_for(name: str) -> Callable[[dict], jax.Array] | None:
    """The teacher function `feedback.teacher` names where it is a saved model ('learned:<path>'),
    else None (the trainer's default resolves every other name)."""
    return load_learned_teacher(name.split(":", 1)[1]) if name.startswith("learned:") else None
