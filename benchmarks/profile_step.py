"""Where the time of one training step goes, on the device it runs on.

`bench` gives the ratio of the full step to the bare-TQC ceiling; this says what fills the gap. It
traces, with `jax.profiler`, one timed chunk of the full step (the same program `bench` times) and
one call of the bare-TQC loop, then reads the trace (Perfetto JSON) beside the compiled HLO:

- device operations (kernels on GPU) per scan step and their mean length;
- device-busy time against wall time: a step that is launch-bound keeps the device idle between
  short kernels, so its busy fraction is low;
- device time per named scope of the step (`act`, `env_step`, `score_r_psi`, `buffer_write`,
  `turn_over`, `feedback`, `sample`, `phi_update`, `reward`, `critic_update`, `actor_update`, ...;
  `jax.named_scope` / `jax.named_call` in train.py and tqc.py), read from each operation's HLO
  metadata, and the longest operations.

    python -m benchmarks.profile_step --out results/bench/profile.json       # paper preset, 1 run
    python -m benchmarks.profile_step --steps 150 --out /tmp/p.json         # CPU smoke

On CPU the "device" is XLA's CPU runtime: the same tables, with CPU thunks in place of kernels.
"""
from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import re
import sys
import tempfile
import time

import jax

from benchmarks.bench import bare_tqc_loop, prepared_step

# The named scopes of the step, innermost wins (critic_update inside the SAC block, and so on).
SCOPES = ("act", "env_step", "score_r_psi", "buffer_write", "turn_over", "feedback", "switch", "sample",
          "phi_update", "disc_update", "reward", "critic_update", "actor_update")
# CPU thunks that only run other thunks: counting them would count their contents twice.
_CONTROL = re.compile(r"^(while|conditional|call|command_buffer)[._]")
_WRAPPED = re.compile(r"^(?:[a-z_]+\()+|\)+$")
_HLO_LINE = re.compile(r"^\s*(?:ROOT )?%(\S+) = ")
_OP_NAME = re.compile(r"metadata=\{op_name=\"([^\"]*)\"")
_CALLS = re.compile(r"calls=%([\w.\-]+)")
_OPERAND = re.compile(r"%([\w.\-]+)")
_COMPUTATION = re.compile(r"^(?:ENTRY )?%([\w.\-]+) ")


def op_scopes(hlo_text: str) -> dict[str, str]:
    """HLO instruction name -> its op_name metadata (the jax name stack), from compiled HLO text.

    XLA CPU's library fusions (its dots) carry no metadata, nor do their fused computations: such
    an op takes that of its fused computation's root, else that of its first operand that has one
    (the layer's input, in the same scope). XLA's own copies keep none (they are counted apart)."""
    out, calls, operands, comp_name, current = {}, {}, {}, {}, None
    for line in hlo_text.splitlines():
        c = _COMPUTATION.match(line)
        if c:
            current = c.group(1)
            continue
        m = _HLO_LINE.match(line)
        if not m:
            continue
        name, op = m.group(1), _OP_NAME.search(line)
        if op:
            out[name] = op.group(1)
            if current and (current not in comp_name or line.lstrip().startswith("ROOT")):
                comp_name[current] = op.group(1)
            continue
        rhs = line[m.end():]
        called = _CALLS.search(rhs)
        if called:
            calls[name] = called.group(1)
        if not re.match(r"\S+ copy\(", rhs):
            operands[name] = _OPERAND.findall(rhs.split("calls=")[0])
    for name, comp in calls.items():
        if comp in comp_name:
            out[name] = comp_name[comp]
    for _ in range(8):  # operands of operands, a few levels deep
        found = {n: next(out[o] for o in ops if o in out) for n, ops in operands.items()
                 if n not in out and any(o in out for o in ops)}
        if not found:
            break
        out.update(found)
    return out


def scope_of(op_name: str) -> str:
    """The innermost of SCOPES in an op_name, or 'other' (the loops' own bookkeeping, copies, RNG)."""
    for p in reversed(op_name.split("/")):
        p = _WRAPPED.sub("", p)  # vmap(feedback), transpose(jvp(critic_update)) -> the scope's own name
        if p in SCOPES:
            return p
    return "other"


def read_trace(log_dir: str) -> list[dict]:
    paths = glob.glob(os.path.join(log_dir, "**", "perfetto_trace.json.gz"), recursive=True)
    if not paths:
        raise SystemExit(f"profile_step: no perfetto trace under {log_dir}")
    with gzip.open(sorted(paths)[-1]) as f:
        data = json.load(f)
    return data["traceEvents"] if isinstance(data, dict) else data


def device_ops(events: list[dict]) -> tuple[list[dict], list[str]]:
    """The device's own operations: kernels on a GPU's stream lines; on CPU, XLA's leaf thunks.

    Returns (ops, the names of the lines read) with each op as {name, hlo_op, ts, dur} in µs."""
    procs = {e["pid"]: e["args"]["name"] for e in events if e.get("ph") == "M" and e.get("name") == "process_name"}
    threads = {(e["pid"], e["tid"]): e["args"]["name"] for e in events
               if e.get("ph") == "M" and e.get("name") == "thread_name"}
    gpu = {pid for pid, n in procs.items() if "/device:" in n and "CPU" not in n}
    if gpu:
        lines = {k for k in threads if k[0] in gpu and threads[k].lower().startswith("stream")}
        if not lines:  # no raw stream lines: the derived per-op line
            lines = {k for k in threads if k[0] in gpu and threads[k] == "XLA Ops"}
        keep = lambda e: (e.get("pid"), e.get("tid")) in lines  # noqa: E731
    else:
        keep = lambda e: "hlo_op" in e.get("args", {}) and not _CONTROL.match(e["args"]["hlo_op"])  # noqa: E731
        lines = {(e.get("pid"), e.get("tid")) for e in events if e.get("ph") == "X" and keep(e)}
    ops = [{"name": e["name"], "hlo_op": e.get("args", {}).get("hlo_op", ""), "ts": float(e["ts"]),
            "dur": float(e.get("dur", 0.0))}
           for e in events if e.get("ph") == "X" and keep(e) and not e["name"].startswith("end: ")]
    return ops, sorted({threads.get(k, str(k)) for k in lines})


def busy_time(ops: list[dict]) -> float:
    """µs during which at least one device op runs (the union of their intervals)."""
    total, end = 0.0, -float("inf")
    for o in sorted(ops, key=lambda o: o["ts"]):
        s, e = o["ts"], o["ts"] + o["dur"]
        if e > end:
            total += e - max(s, end)
            end = e
    return total


def summarise(ops: list[dict], lines: list[str], scopes: dict[str, str], wall_s: float, steps: int,
              top: int = 15) -> dict:
    """The tables of one traced call: per-step counts and times, per scope, and the longest ops."""
    by_scope = collections.defaultdict(lambda: [0.0, 0])
    by_op = collections.defaultdict(lambda: [0.0, 0, ""])
    unmatched = 0
    for o in ops:
        key = o["hlo_op"] or o["name"]
        op_name = scopes.get(key) or scopes.get(re.sub(r"_(\d+)$", r".\1", key))
        if op_name is None:
            unmatched += 1
        # XLA's own copies (copy insertion around loop-carried values) carry no metadata
        sc = scope_of(op_name) if op_name is not None else ("copy" if key.startswith("copy") else "other")
        by_scope[sc][0] += o["dur"]
        by_scope[sc][1] += 1
        row = by_op[(key, sc)]
        row[0] += o["dur"]
        row[1] += 1
        row[2] = o["name"]
    busy = busy_time(ops)
    wall_us = wall_s * 1e6
    span_us = (max(o["ts"] + o["dur"] for o in ops) - min(o["ts"] for o in ops)) if ops else 0.0
    return {
        "steps": steps, "wall_ms": wall_us / 1e3, "wall_us_per_step": wall_us / steps,
        "device_ops": len(ops), "ops_per_step": len(ops) / steps, "device_busy_us_per_step": busy / steps,
        "busy_fraction_of_wall": busy / wall_us if wall_us else 0.0,
        "busy_fraction_of_trace_span": busy / span_us if span_us else 0.0,
        "mean_op_us": busy / len(ops) if ops else 0.0, "ops_without_metadata": unmatched, "lines": lines,
        "by_scope": {k: {"us_per_step": v[0] / steps, "ops_per_step": v[1] / steps,
                         "share_of_device_time": v[0] / max(sum(x[0] for x in by_scope.values()), 1e-9)}
                     for k, v in sorted(by_scope.items(), key=lambda kv: -kv[1][0])},
        "top_ops": [{"hlo_op": k[0], "kernel": v[2], "scope": k[1], "us_per_step": v[0] / steps,
                     "calls_per_step": v[1] / steps}
                    for k, v in sorted(by_op.items(), key=lambda kv: -kv[1][0])[:top]],
    }


def traced(fn, log_dir: str):
    """Run fn() once under the profiler (after the caller warmed it up): (result, wall seconds, events)."""
    with jax.profiler.trace(log_dir, create_perfetto_trace=True):
        t = time.perf_counter()
        out = jax.block_until_ready(fn())
        wall = time.perf_counter() - t
    return out, wall, read_trace(log_dir)


def profile(env: str = "nav2d", method: str = "hasd", preset: str = "paper", runs: int = 1, steps: int = 300,
            keep_trace: str | None = None, **overrides) -> dict:
    """The full step's and the bare-TQC loop's tables, traced in this process one after the other."""
    cfg, tr, chunk, states, steps, n = prepared_step(env, method, runs, steps, preset, **overrides)
    # One compile of the traced length: its executable runs every call below and gives the HLO the
    # trace's op names refer to (the length is static, so the executable takes states and step0).
    run = chunk.lower(states, tr.update_start, n).compile()
    hlo = run.as_text()
    states, _ = run(states, tr.update_start)  # run it once
    jax.block_until_ready(states)
    step0 = tr.update_start + steps
    t = time.perf_counter()
    states, _ = run(states, step0)  # untraced, for the profiler's own overhead
    jax.block_until_ready(states)
    untraced_s = time.perf_counter() - t
    root = keep_trace or tempfile.mkdtemp(prefix="hasd-profile-")
    os.makedirs(root, exist_ok=True)
    with open(os.path.join(root, "full_step.hlo.txt"), "w") as fh:
        fh.write(hlo)
    _, wall, events = traced(lambda: run(states, step0 + steps)[0], os.path.join(root, "full"))
    ops, lines = device_ops(events)
    full = summarise(ops, lines, op_scopes(hlo), wall, n * cfg.num_envs)
    full["untraced_wall_us_per_step"] = untraced_s * 1e6 / (n * cfg.num_envs)

    U = cfg.sac.utd
    loop, bstates, total = bare_tqc_loop(cfg, tr.policy_obs_dim, tr.act_dim, runs, n * U)
    bare_run = loop.lower(bstates, jax.random.PRNGKey(1)).compile()
    jax.block_until_ready(bare_run(bstates, jax.random.PRNGKey(1)))
    _, bwall, bevents = traced(lambda: bare_run(bstates, jax.random.PRNGKey(2)), os.path.join(root, "bare"))
    bops, blines = device_ops(bevents)
    bare = summarise(bops, blines, op_scopes(bare_run.as_text()), bwall, total // U // runs)  # per block of utd

    dev = jax.devices()[0]
    return {"command": "python -m benchmarks.profile_step " + " ".join(sys.argv[1:]), "env": env, "method": method,
            "preset": preset, "runs": runs, "num_envs": cfg.num_envs, "utd": U, "batch_size": cfg.sac.batch_size,
            "device_kind": dev.device_kind, "backend": jax.default_backend(), "jax": jax.__version__,
            "full_step": full, "bare_tqc_per_block": bare,
            "note": "per step = per scan step of every run; the bare loop's 'step' is one block of utd updates"}


def _print(res: dict) -> None:
    f, b = res["full_step"], res["bare_tqc_per_block"]
    print(f"device: {res['device_kind']} ({res['backend']}), {res['env']} {res['method']} {res['preset']}, "
          f"runs={res['runs']}")
    for name, r in (("full step", f), ("bare TQC block", b)):
        print(f"{name:<15} wall {r['wall_us_per_step']:8.1f} us/step  device busy {r['device_busy_us_per_step']:8.1f}"
              f" us/step ({r['busy_fraction_of_wall']:.0%} of wall)  {r['ops_per_step']:6.1f} ops/step, "
              f"mean {r['mean_op_us']:.1f} us")
    print(f"{'scope':<15} {'us/step':>9} {'ops/step':>9} {'share':>6}")
    for k, v in f["by_scope"].items():
        print(f"{k:<15} {v['us_per_step']:9.1f} {v['ops_per_step']:9.1f} {v['share_of_device_time']:6.1%}")


def step_parser(doc: str) -> argparse.ArgumentParser:
    """The arguments that pick the step to look at (env, method, preset, runs, --set), with --out."""
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="nav2d")
    p.add_argument("--method", default="hasd")
    p.add_argument("--preset", default="paper")
    p.add_argument("--runs", type=int, default=1)
    p.add_argument("--set", nargs="*", default=(), metavar="KEY=VALUE", help="config overrides, as train's --set")
    p.add_argument("--out", default=None, help="JSON of the tables")
    return p


def write_result(path: str | None, res: dict) -> None:
    """A tool's result as JSON at `path` (its folder made), or nothing when `path` is None."""
    if path:
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
        with open(path, "w") as fh:
            json.dump(res, fh, indent=2)


def main(argv: list[str] | None = None) -> dict:
    p = step_parser(__doc__)
    p.add_argument("--steps", type=int, default=300, help="traced scan steps (rounded to whole episodes)")
    p.add_argument("--keep-trace", default=None, help="folder for the raw traces (else a temporary one)")
    a = p.parse_args(argv)
    from hasd_jax.overrides import parse_overrides
    from hasd_jax.config import ConfigError

    try:
        res = profile(a.env, a.method, a.preset, a.runs, a.steps, a.keep_trace, **parse_overrides(tuple(a.set), a.method, a.env))
    except ConfigError as e:
        raise SystemExit(f"profile_step: {e}") from None
    _print(res)
    write_result(a.out, res)
    return res


if __name__ == "__main__":
    main()
