"""Settings that may differ between the runs of one compiled group.

A config field made with `per_run(default)` is a number that changes no shape and no code path, so
it can travel into the compiled step with each run's state, as alpha does; every other field is
static, the same for the whole group and part of what is compiled. `register` makes a config
dataclass a pytree whose leaves are exactly its per-run fields (and those of the config groups
nested in it), so `jax.tree.map` turns a run's config into the arrays its step reads
(`hasd_jax.config.hyper`) while the static fields stay Python values in the tree's structure.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import jax

_PER_RUN = "per_run"


def per_run(default: Any) -> Any:
    """A dataclass field that the runs of one group may set each to its own value."""
    return dataclasses.field(default=default, metadata={_PER_RUN: True})


def is_per_run(f: dataclasses.Field) -> bool:
    return bool(f.metadata.get(_PER_RUN))


def register(cls: type, nested: tuple[str, ...] = ()) -> type:
    """Register the frozen dataclass `cls` as a pytree: its per-run fields and the `nested` fields
    (config groups, themselves registered) are children, every other field static metadata."""
    fs = dataclasses.fields(cls)
    data = [f.name for f in fs if is_per_run(f) or f.name in nested]
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=[f.name for f in fs if f.name not in data])
    return cls


def per_run_names(cls: type) -> tuple[str, ...]:
    """The per-run fields of a config dataclass, in declaration order."""
    return tuple(f.name for f in dataclasses.fields(cls) if is_per_run(f))
