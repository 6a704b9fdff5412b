"""Checkpoints of a training state with orbax: leaves stored by name, with a format version.

A state is stored as a flat dict {leaf name: array}, the name being the leaf's path in the state
("sac.actor.params.Dense_0.kernel"), plus FORMAT_KEY holding VERSION. Restoring matches leaves by
name, so the order of a state's fields is free to change. A checkpoint of format 1 (leaves by
position, written before names) is refused with one error naming its format.

A leaf that another layout stores as several (the replay buffer's fields, a leaf each) is rebuilt
from those by an `Upgrade` the caller passes, so such a checkpoint resumes.

Orbax writes to a temporary folder and renames it when complete, so a kill never leaves a partial
checkpoint that looks finished. Zero-size leaves (MJX's Data has some) are not stored (orbax refuses
them) and come back as zeros.
"""
from __future__ import annotations

import asyncio
import contextlib
import os
import re
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from hasd_jax.errors import CheckpointError

VERSION = 2
FORMAT_KEY = "__hasd_jax_checkpoint_format__"
KEEP = 2  # checkpoints kept per group
_DRAIN_S = 60.0  # at most this long for tensorstore reads still in flight after a failed restore


@dataclass(frozen=True)
class Upgrade:
    """Leaf `target` of this code's state, built by `build` from leaves `sources` of an older layout
    (host arrays, in that order) when a checkpoint has all the sources and not the target."""
    target: str
    sources: tuple[str, ...]
    build: Callable[[list[np.ndarray]], np.ndarray]


def leaf_names(tree: Any) -> list[str]:
    """Every leaf's path in `tree`, in flatten order ("sac.actor.params.Dense_0.kernel")."""
    return [jax.tree_util.keystr(path, simple=True, separator=".")
            for path, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]


def _named(tree: Any) -> dict[str, Any]:
    """The tree's leaves with elements, keyed by name."""
    return {n: x for n, x in zip(leaf_names(tree), jax.tree.leaves(tree)) if int(np.prod(x.shape)) > 0}


def _manager(directory: str):
    import orbax.checkpoint as ocp

    return ocp.CheckpointManager(os.path.abspath(directory),
                                 options=ocp.CheckpointManagerOptions(max_to_keep=KEEP, create=True),
                                 item_handlers=ocp.StandardCheckpointHandler())  # also reads item_metadata


def save(directory: str, step: int, tree: Any) -> None:
    """Write `tree` as checkpoint `step` under `directory` (every process takes part when sharded)."""
    import orbax.checkpoint as ocp

    mngr = _manager(directory)
    mngr.save(step, args=ocp.args.StandardSave({**_named(tree), FORMAT_KEY: np.asarray([VERSION], np.int32)}))
    mngr.wait_until_finished()
    mngr.close()


def _layout_difference(meta: dict, target: dict) -> str | None:
    """The first leaf whose stored shape or dtype differs from what this code builds, said in words, or
    None: a whole checkpoint of another state layout, which restoring would report only as an opaque
    orbax error."""
    for k in sorted(target):
        if k not in meta:
            continue
        got, want = tuple(getattr(meta[k], "shape", ())), tuple(target[k].shape)
        got_dt, want_dt = str(getattr(meta[k], "dtype", target[k].dtype)), str(target[k].dtype)
        if got != want or got_dt != want_dt:
            return f"leaf {k}: stored {got_dt}{list(got)}, expected {want_dt}{list(want)}"
    extra = sorted(set(meta) - set(target))
    if extra:
        return f"leaf {extra[0]} stored, which this code's state does not have"
    return None


def restore(directory: str, abstract: Any, fresh: Callable[[list[str]], list] | None = None,
            optional: Sequence[str] = (), upgrades: Sequence[Upgrade] = ()) -> tuple[int, Any] | None:
    """The last checkpoint under `directory` as `abstract`'s tree (its shapes, dtypes and shardings),
    or None without one.

    Leaves under a top-level field named in `optional` may be missing (a state written before the
    field existed): those come from `fresh(names)` (zeros without it). Any other missing leaf makes a
    broken checkpoint; a leaf of another shape or dtype, or one this state does not have, another
    layout. Each is one CheckpointError, as is a checkpoint of another format; a broken one's says
    what broke and which older checkpoint (orbax keeps `KEEP`) still restores. `upgrades` rebuild
    leaves an older layout stored in other forms."""
    if not os.path.isdir(directory):
        return None
    with _draining_event_loops():
        mngr = _manager(directory)
        try:
            step = mngr.latest_step()
            if step is None:
                return None
            target = _named(abstract)
            where = os.path.join(directory, str(step))
            try:
                payload, missing = _read(mngr, step, target, optional, where, upgrades)
            except CheckpointError:
                raise
            except Exception as e:
                older = [s for s in mngr.all_steps() if s < step]
                intact = _intact_step(mngr, older, target, optional, upgrades)
                raise CheckpointError(_broken_message(where, describe(e, where), older, intact)) from None
        finally:
            mngr.close()
    if missing:
        values = fresh(missing) if fresh is not None else [jnp.zeros(target[k].shape, target[k].dtype) for k in missing]
        payload.update(zip(missing, values))
    return int(step), _refill(abstract, payload)


def _read(mngr: Any, step: int, target: dict, optional: Sequence[str], where: str,
          upgrades: Sequence[Upgrade] = ()) -> tuple[dict, list[str]]:
    """(payload by name, names of the optional leaves it lacks) of checkpoint `step`. A checkpoint of
    another format or layout is a CheckpointError; any other exception means the checkpoint is broken."""
    import orbax.checkpoint as ocp

    meta = mngr.item_metadata(step).tree
    if FORMAT_KEY not in meta:
        raise CheckpointError(_format_error(where, 1 if meta and all(k.isdigit() for k in meta) else None))
    stored = set(meta) - {FORMAT_KEY}
    applied = [u for u in upgrades if u.target in target and u.target not in stored
               and all(src in stored for src in u.sources)]
    sources = {src for u in applied for src in u.sources}
    stored -= sources
    stored_or_built = stored | {u.target for u in applied}
    missing = [k for k in target if k not in stored_or_built]
    broken = [k for k in missing if k.split(".", 1)[0] not in optional]
    if broken:
        raise ValueError(f"leaf {broken[0]} missing")
    problem = _layout_difference({k: meta[k] for k in stored}, target)
    if problem is not None:
        raise CheckpointError(f"checkpoint {where} holds another layout of the training state than this version of "
                              f"hasd-jax builds ({problem}): resume or evaluate it with the version that wrote it "
                              "(config.json, versions.hasd_jax), or train the group again with --overwrite")
    want = {k: target[k] for k in target if k in stored}
    want.update({src: np.zeros(tuple(meta[src].shape), np.dtype(str(meta[src].dtype))) for src in sources})
    want[FORMAT_KEY] = jax.ShapeDtypeStruct((1,), jnp.int32)
    payload = mngr.restore(step, args=ocp.args.StandardRestore(want))
    version = int(np.asarray(payload.pop(FORMAT_KEY))[0])
    if version != VERSION:
        raise CheckpointError(_format_error(where, version))
    for u in applied:
        built = np.asarray(u.build([np.asarray(payload.pop(src)) for src in u.sources]), target[u.target].dtype)
        sharding = getattr(target[u.target], "sharding", None)
        payload[u.target] = jax.device_put(built, sharding) if sharding is not None else jnp.asarray(built)
    return payload, missing


def _intact_step(mngr: Any, steps: Sequence[int], target: dict, optional: Sequence[str],
                 upgrades: Sequence[Upgrade] = ()) -> int | None:
    """The newest of `steps` that restores whole into `target` (read in full: its metadata alone would
    pass a checkpoint whose array files are cut short), or None."""
    for step in sorted(steps, reverse=True):
        try:
            _read(mngr, step, target, optional, str(step), upgrades)
        except Exception:
            continue
        return int(step)
    return None


def _broken_message(where: str, what: str, older: Sequence[int], intact: int | None) -> str:
    """One line: the broken checkpoint, what broke, and the way on from it."""
    if intact is not None:
        hint = f"the checkpoint at step {intact} is intact: delete the broken folder to resume from it"
    elif older:
        hint = "no older checkpoint is intact either: train the group again with --overwrite"
    else:
        hint = "there is no older checkpoint: train the group again with --overwrite"
    return f"broken checkpoint {where} ({what}); {hint}"


_TS_STATUS = re.compile(r"([A-Z][A-Z_]+): (.*)")  # tensorstore's "DATA_LOSS: Error opening ..."
_TS_FILE = re.compile(r'local file "([^"]+)"')
_SHORT = 200  # characters of `describe`


def describe(e: BaseException, folder: str = "") -> str:
    """What an exception says broke, in one short line. Tensorstore chains every layer's context into
    one message ('DATA_LOSS: Error opening "zarr" driver: ... local file "F": <cause> [tensorstore_spec=
    ...]'): that becomes its status, the last file it names (relative to `folder`) and the cause after
    it. Any other exception is its type and its message's first line."""
    text = e.args[0] if isinstance(e, KeyError) and e.args else e  # str(KeyError) adds quotes
    lines = str(text).strip().splitlines()
    msg = lines[0].split(" [tensorstore_spec=", 1)[0] if lines else ""
    status = _TS_STATUS.fullmatch(msg)
    if status is None:
        out = f"{type(e).__name__}: {msg}" if msg else type(e).__name__
    else:
        code, parts = status.group(1), status.group(2).split(": ")
        named = [i for i, part in enumerate(parts) if _TS_FILE.search(part)]
        if named:
            path = _TS_FILE.search(parts[named[-1]]).group(1)
            cause = ": ".join(parts[named[-1] + 1:]) or parts[named[-1]]
            out = f"tensorstore {code} in {_relative(path, folder)}: {cause}"
        else:
            out = f"tensorstore {code}: {parts[-1]}"
    return out if len(out) <= _SHORT else out[:_SHORT - 3].rstrip() + "..."


def _relative(path: str, folder: str) -> str:
    """`path` inside `folder` relative to it (a checkpoint's own files), else as it is."""
    root = os.path.abspath(folder) if folder else ""
    path = os.path.normpath(path)
    return os.path.relpath(path, root) if root and path.startswith(root + os.sep) else path


def _format_error(where: str, version: int | None) -> str:
    said = {1: "format 1 (leaves by position)", None: "no hasd-jax checkpoint format"}.get(version, f"format {version}")
    return (f"checkpoint {where} is in {said}; this version of hasd-jax reads format {VERSION} (leaves by name): "
            "resume or evaluate it with the version that wrote it (config.json, versions.hasd_jax), or train the "
            "group again with --overwrite")


def _refill(abstract: Any, payload: dict) -> Any:
    """`abstract`'s tree with the payload's leaves, zeros for the zero-size ones."""
    leaves, treedef = jax.tree.flatten(abstract)
    out = [payload[n] if n in payload else jnp.zeros(a.shape, a.dtype) for n, a in zip(leaf_names(abstract), leaves)]
    return jax.tree.unflatten(treedef, out)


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
    running. A read that a failed task started but never awaited can still finish after the close
    (how often depends on the machine's load): its callback is dropped, since nothing waits for it.
    Without pending tasks (every successful restore) close is unchanged. A task that failed beside
    the one whose error was raised, and that nothing awaited, is marked as seen at the close too: else
    the garbage collector logs its traceback ("Task exception was never retrieved") whenever it runs,
    during a later restore (of an older checkpoint, say) or after the error line."""

    class DrainingLoop(asyncio.SelectorEventLoop):
        def __init__(self) -> None:
            super().__init__()
            self._made: list[asyncio.Task] = []

        def create_task(self, coro, **kwargs):
            task = super().create_task(coro, **kwargs)
            self._made.append(task)
            return task

        def call_soon_threadsafe(self, callback, *args, context=None):
            if self.is_closed():
                return None
            return super().call_soon_threadsafe(callback, *args, context=context)

        def close(self) -> None:
            if not self.is_running() and not self.is_closed():
                pending = [t for t in asyncio.all_tasks(self) if not t.done()]
                if pending:
                    self.run_until_complete(asyncio.wait(pending, timeout=_DRAIN_S))
                for t in self._made:  # their errors repeat the one already raised
                    if t.done() and not t.cancelled():
                        t.exception()
                self._made.clear()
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
