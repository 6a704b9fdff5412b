"""A sweep's runs spread over several devices (and hosts) with JAX's own sharding.

Runs of a group are independent, so the leading run axis of every leaf of the vmapped RunState is
sharded over a 1-D mesh with axis name `runs`; `Trainer.init_runs` and `Trainer.chunk` are jitted
with those shardings and XLA's partitioner runs each device's slice of the vmap with no
communication inside the scan (only the small per-chunk metrics are gathered). No scheduler: one
process per host, the same program on every process (JAX's multi-controller model).

Run count not a multiple of the device count: the run axis is padded with copies of the last run
(same key, alpha and budget, so the copies compute exactly what that run computes) and the copies are
never logged or evaluated. They cost compute, so a grid divisible by the device count is best.
The checkpoint holds the padded state, so a padded group must be resumed with the same device
count; the group's `sharding.json` (`RunDir.sharding_record`) records it.

Multi-host: `maybe_initialize_distributed` calls `jax.distributed.initialize` when a coordinator is
given (flag or JAX_COORDINATOR_ADDRESS) or a SLURM / Open MPI launch of several tasks is seen.
Process 0 writes every shared file (configs, metrics.jsonl of every run, eval/, plots/); every
process takes part in orbax's checkpoint save and restore (it writes the shards it holds), so the
run directory must be on a file system all hosts see. See docs/multi_gpu.md.
"""
from __future__ import annotations

import dataclasses
import json
import os
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import AxisType, Mesh, NamedSharding, PartitionSpec as P

from hasd_jax.errors import ConfigError
from hasd_jax.rundir import atomic_write
from hasd_jax.train import RunInputs, Trainer

AXIS = "runs"


def _env_int(name: str) -> int | None:
    v = os.environ.get(name)
    if v in (None, ""):
        return None
    try:
        return int(v)
    except ValueError:
        raise ConfigError(f"{name} must be an integer, got {v!r}") from None


def maybe_initialize_distributed(coordinator: str | None = None, num_processes: int | None = None,
                                 process_id: int | None = None) -> bool:
    """Join a multi-host job when one is described; a no-op (False) otherwise.

    Must run before anything touches a JAX backend. A coordinator comes from `coordinator` or
    JAX_COORDINATOR_ADDRESS (host:port of process 0); the process count and id from the arguments
    or JAX_NUM_PROCESSES / JAX_PROCESS_ID. Under SLURM or Open MPI with several tasks, JAX finds all
    three itself.
    """
    if jax.distributed.is_initialized():
        return True
    coordinator = coordinator or os.environ.get("JAX_COORDINATOR_ADDRESS") or None
    num_processes = num_processes if num_processes is not None else _env_int("JAX_NUM_PROCESSES")
    process_id = process_id if process_id is not None else _env_int("JAX_PROCESS_ID")
    launched = (_env_int("SLURM_NTASKS") or 1) > 1 or (_env_int("OMPI_COMM_WORLD_SIZE") or 1) > 1
    if coordinator is None and not launched:
        if num_processes not in (None, 1) or process_id not in (None, 0):
            raise ConfigError("a multi-host run needs the coordinator's host:port (--coordinator or "
                              "JAX_COORDINATOR_ADDRESS)")
        return False
    if num_processes is not None and process_id is not None and not 0 <= process_id < num_processes:
        raise ConfigError(f"process id {process_id} must lie in [0, {num_processes})")
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes, process_id=process_id)
    return True


def is_writer() -> bool:
    """Process 0 writes the shared files of a run directory."""
    return jax.process_index() == 0


def resolve_devices(devices: int | None) -> list | None:
    """`devices`: None or 0 -> None (one device, the unsharded path); -1 -> every device of every
    process; n > 0 -> the first n devices (all of them when several processes run)."""
    if devices is None or devices == 0:
        return None
    every = jax.devices()
    if devices == -1:
        return every
    if devices < -1:
        raise ConfigError(f"devices must be -1 (all), 0 (one, unsharded) or a positive count, got {devices}")
    if devices > len(every):
        raise ConfigError(f"devices={devices} but only {len(every)} {jax.default_backend()} device(s) are visible")
    if jax.process_count() > 1 and devices != len(every):
        raise ConfigError(f"with {jax.process_count()} processes use every device (devices=-1 or {len(every)})")
    return every[:devices]


@dataclasses.dataclass(frozen=True)
class RunSharding:
    """The run axis of a group laid over a 1-D device mesh."""

    mesh: Mesh
    runs: int  # runs of the group (the run table)
    padded: int  # runs in the state: `runs` rounded up to a multiple of the device count

    @property
    def num_devices(self) -> int:
        return int(self.mesh.devices.size)

    @property
    def runs_sharding(self) -> NamedSharding:
        return NamedSharding(self.mesh, P(AXIS))

    @property
    def replicated(self) -> NamedSharding:
        return NamedSharding(self.mesh, P())

    def pad(self, runs: Any) -> Any:
        """Append copies of the last run up to `padded` runs to every leaf of `runs` (a group's
        `train.RunInputs`), as arrays laid over the mesh."""
        extra = self.padded - self.runs
        rep = lambda x: np.concatenate([x, np.repeat(x[-1:], extra, axis=0)], 0)  # noqa: E731
        return jax.tree.map(lambda x: self._global(rep(np.asarray(x))), runs)

    def _global(self, value: np.ndarray) -> jax.Array:
        """A host value every process holds in full -> one array over the (global) mesh; each
        process fills only the shards of its own devices."""
        sh = self.leaf_sharding(value.shape)
        return jax.make_array_from_callback(value.shape, sh, lambda idx: value[idx])

    def leaf_sharding(self, shape: tuple[int, ...]) -> NamedSharding:
        """Run-batched leaves are split along runs; anything else (scalars) is replicated."""
        return self.runs_sharding if len(shape) >= 1 and shape[0] == self.padded else self.replicated

    def tree_shardings(self, tree: Any) -> Any:
        return jax.tree.map(lambda x: self.leaf_sharding(tuple(np.shape(x))), tree)

    def place(self, tree: Any) -> Any:
        """Put a (padded) batched state on the mesh, e.g. after a restore whose zero-size leaves
        were refilled on the default device."""
        def one(x):
            sh = self.leaf_sharding(tuple(np.shape(x)))
            if isinstance(x, jax.Array) and x.sharding.is_equivalent_to(sh, x.ndim):
                return x
            return self._global(np.asarray(x))

        return jax.tree.map(one, tree)

    def abstract(self, init, runs: Any) -> Any:
        """Shapes, dtypes and shardings of `init(runs)` (orbax restores into these)."""
        shapes = jax.eval_shape(init, runs)
        return jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=self.leaf_sharding(s.shape)),
                            shapes)

    def jit_shardings(self, trainer: Trainer, inputs: RunInputs) -> tuple[dict, dict]:
        """The jit arguments of `Trainer.jitted` that shard the run axis over the mesh (`inputs`: the
        group's run inputs, padded, for the state's shapes).

        Explicit shardings (not propagation) fix the state's layout across chunks, so donation
        reuses the buffers in place; chunk metrics come back replicated (small) so every process
        can read every run's line.
        """
        state_sh = self.tree_shardings(jax.eval_shape(trainer.init_runs, inputs))
        return ({"in_shardings": (self.runs_sharding,), "out_shardings": state_sh},
                {"in_shardings": (state_sh, self.replicated), "out_shardings": (state_sh, self.replicated)})

    def record(self) -> dict:
        return {"devices": self.num_devices, "runs": self.runs, "padded_runs": self.padded,
                "processes": jax.process_count(), "platform": jax.default_backend()}


def make_run_sharding(devices: int | None, runs: int) -> RunSharding | None:
    """None for the one-device path; else the mesh and the padded run count."""
    devs = resolve_devices(devices)
    if devs is None:
        return None
    n = len(devs)
    mesh = Mesh(np.asarray(devs, dtype=object), (AXIS,), axis_types=(AxisType.Auto,))
    return RunSharding(mesh=mesh, runs=runs, padded=-(-runs // n) * n)


def programs(trainer: Trainer, inputs: RunInputs, shards: RunSharding | None) -> tuple[Callable, Callable, RunInputs]:
    """(init_runs, chunk, run inputs) compiled for one device as ever, or with the run axis sharded over
    `shards`' mesh (the run inputs padded to it)."""
    if shards is None:
        return (*trainer.jitted(), inputs)
    padded = shards.pad(inputs)
    return (*trainer.jitted(shards.jit_shardings(trainer, padded)), padded)


def restore_target(init: Callable, inputs: RunInputs, shards: RunSharding | None, was_sharded: bool) -> Any:
    """Shapes (and shardings) to restore a checkpoint into. A checkpoint written sharded carries
    its layout; restored onto one device it must name that device, or orbax would bring back the
    old layout."""
    if shards is not None:
        return shards.abstract(init, inputs)
    abstract = jax.eval_shape(init, inputs)
    return on_one_device(abstract) if was_sharded else abstract


def read_record(path: str) -> dict | None:
    """A group's device record (`RunDir.sharding_record`), or None: trained on one device."""
    if not os.path.isfile(path):
        return None
    with open(path) as f:
        return json.load(f)


def devices_for_group(record: str, devices: int | None) -> int | None:
    """The device count to resume or evaluate a group with when none is asked for: the one it was
    trained with if that many are visible or its checkpoint is padded (which fits only that
    padding), else one device (orbax reshards an unpadded checkpoint onto it)."""
    rec = read_record(record)
    if devices is not None or rec is None:
        return devices
    if int(rec["padded_runs"]) != int(rec["runs"]) or int(rec["devices"]) <= len(jax.devices()):
        return int(rec["devices"])
    return None


def check_resumable(group: str, record: str, shards: RunSharding | None, runs: int) -> None:
    """A checkpoint holds `padded_runs` runs; refuse a layout with another count in one clear line."""
    rec = read_record(record)
    saved = int(rec["padded_runs"]) if rec is not None else runs
    now = shards.padded if shards is not None else runs
    if saved != now:
        was = f"{rec['devices']} devices (padded to {saved} runs)" if rec is not None else "one device"
        hint = f"--devices {rec['devices']}" if rec is not None else "a device count that divides the run count"
        raise ConfigError(f"{group} holds {runs} runs checkpointed on {was}; --devices "
                          f"{shards.num_devices if shards is not None else 0} would pad to {now}: use {hint}")


def write_record(record: str, shards: RunSharding | None) -> None:
    """Record the layout the group's next checkpoints will have (none: one device, no file)."""
    if not is_writer():
        return
    if shards is None:
        if os.path.exists(record):
            os.remove(record)
    else:
        with atomic_write(record) as tmp, open(tmp, "w") as f:
            json.dump(shards.record(), f, indent=1)


def barrier(name: str) -> None:
    """Every process waits here (no-op for one process): e.g. process 0 has written a file."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def to_host(tree: Any) -> Any:
    """Host numpy copy of a tree that may be sharded (over hosts, too)."""
    leaves = jax.tree.leaves(tree)
    if jax.process_count() > 1 and leaves and isinstance(leaves[0].sharding, NamedSharding):
        tree = jax.jit(lambda t: t, out_shardings=NamedSharding(leaves[0].sharding.mesh, P()))(tree)
    return jax.device_get(tree)


def on_one_device(abstract: Any) -> Any:
    """ShapeDtypeStructs placed on the default device (the unsharded layout)."""
    one = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    return jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=one), abstract)


def is_sharded(tree: Any) -> bool:
    """True when some leaf lives on more than one device."""
    return any(isinstance(x, jax.Array) and len(x.sharding.device_set) > 1 for x in jax.tree.leaves(tree))
