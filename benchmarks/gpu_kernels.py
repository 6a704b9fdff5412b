"""GPU kernel launches per training step, counted from XLA's GPU compile, with no GPU attached.

At one run the Nav2D step is launch-bound on a GPU (its ratio to the bare-TQC ceiling follows the
kernel count, not the multiply-adds), so the launches per scan step of the full step against
those per block of the bare-TQC loop predict that ratio. This compiles both programs for a CUDA
target described by a spec file (`benchmarks/gpu_specs/*.txtpb`: the device facts XLA's GPU
compiler uses) through JAX's compile-only topology, then counts, in each loop body of the compiled
HLO, the instructions that launch a kernel (fusions, library calls, copies, sorts), by named scope.
A while loop inside the step (the rooms' 9 looped physics substeps) counts its body once per
iteration of XLA's known trip count, and each iteration is also a device-to-host sync on a GPU.

It needs JAX's CUDA plugin of the installed JAX version (`make install-cuda-aot`: a separate venv
`.venv-cuda`, about 6 GB), but no GPU:

    .venv-cuda/bin/python -m benchmarks.gpu_kernels [--runs 1] [--spec h100_sxm] [--out F.json]

GEMM autotuning is off (it needs the device), so a real GPU may pick other GEMM kernels; the count
of launches does not depend on that choice.

It also estimates each scope's memory traffic, with no cache reuse: a launch reads its operands and
writes its result at their full shapes, except where it reads an operand in part: an in-place update
(a dynamic-update-slice fusion, the buffer write) moves its update twice, and an operand 16x its
launch's result or more that is not reduced (a gather or slice of the replay buffer) is read at the
result's size (a reduction or a matrix product reads all of it). Divided by the card's bandwidth
(the spec's), the update scopes' traffic bounds a block of updates from below once its batch is
large enough that launches no longer set its time.
"""
from __future__ import annotations

import collections
import math
import os
import re
import sys

SPECS = os.path.join(os.path.dirname(__file__), "gpu_specs")
# instructions that launch nothing: tuple plumbing, aliases, constants
_NO_LAUNCH = {"parameter", "get-tuple-element", "tuple", "bitcast", "constant", "after-all", "partition-id",
              "replica-id", "opt-barrier"}
_COMPUTATION = re.compile(r"^(?:ENTRY )?%([\w.\-]+) .*\{\s*$")
_INSTR = re.compile(r"^(?:ROOT )?%([\w.\-]+) = (\([^)]*\)|\S+)\s+([\w\-]+)\(")
_TRIPS = re.compile(r'"known_trip_count":\{"n":"(\d+)"\}')
_ARRAY = re.compile(r"\b(pred|[su](?:8|16|32|64)|bf16|f(?:16|32|64))\[([\d,]*)\]")
_ITEM_BYTES = {"pred": 1, "s8": 1, "u8": 1, "s16": 2, "u16": 2, "f16": 2, "bf16": 2, "s32": 4, "u32": 4, "f32": 4,
               "s64": 8, "u64": 8, "f64": 8}
_OPERANDS = re.compile(r"%([\w.\-]+)")
UPDATE_SCOPES = ("critic_update", "actor_update", "phi_update")


def _called(line: str, attr: str) -> str:
    """The computation an instruction names in `attr` (to_apply, body, condition)."""
    return re.search(attr + r"=%([\w.\-]+)", line).group(1)


def computations(hlo_text: str) -> dict[str, list[str]]:
    """Computation name -> its instruction lines, from compiled HLO text."""
    comps, current = {}, None
    for line in hlo_text.splitlines():
        m = _COMPUTATION.match(line)
        if m:
            current = m.group(1)
            comps[current] = []
        elif line.startswith("}"):
            current = None
        elif current and " = " in line:
            comps[current].append(line.strip())
    return comps


def launches(comps: dict[str, list[str]], name: str, scopes: dict[str, str]) -> collections.Counter:
    """Kernel launches of one computation by scope ('copy' for XLA's copies, '<while>' and '<cond>' for
    the nested control flow, whose bodies are counted as loops of their own); calls are inlined."""
    out = collections.Counter()
    for line, instr, kind in _instructions(comps, name):
        if kind == "call":
            out.update(launches(comps, _called(line, "to_apply"), scopes))
        elif kind in ("while", "conditional"):
            out["<while>" if kind == "while" else "<cond>"] += 1
        else:
            out[_scope(scopes, instr, kind)] += 1
    return out


def _instructions(comps: dict[str, list[str]], name: str):
    """(line, name, opcode) of each instruction of a computation that launches or calls something."""
    for line in comps[name]:
        m = _INSTR.match(line)
        if m and m.group(3) not in _NO_LAUNCH:
            yield line, m.group(1), m.group(3)


def _scope(scopes: dict[str, str], instr: str, kind: str) -> str:
    from benchmarks.profile_step import scope_of

    return "copy" if kind == "copy" else scope_of(scopes.get(instr, ""))


def shape_bytes(shape: str) -> int:
    """Bytes of an HLO shape (an array or a tuple of them), e.g. 'f32[256,75]{1,0}' -> 76800."""
    return sum(_ITEM_BYTES[dt] * math.prod(int(d) for d in dims.split(",") if d) for dt, dims in _ARRAY.findall(shape))


def traffic(comps: dict[str, list[str]], name: str, scopes: dict[str, str]) -> collections.Counter:
    """Bytes the launches of one iteration of `name` read and write, by scope (see the module's note):
    calls inlined, inner loops run out by their known trip counts."""
    sizes = {}
    for line in comps[name]:
        m = _INSTR.match(line)
        if m:
            sizes[m.group(1)] = shape_bytes(m.group(2))
    out = collections.Counter()
    for line, instr, kind in _instructions(comps, name):
        if kind == "call":
            out.update(traffic(comps, _called(line, "to_apply"), scopes))
        elif kind == "while":
            trips = _TRIPS.search(line)
            inner = traffic(comps, _called(line, "body"), scopes)
            out.update({k: v * (int(trips.group(1)) if trips else 1) for k, v in inner.items()})
        elif kind != "conditional":
            args = line[line.index(kind + "(") + len(kind) + 1:].split(")", 1)[0]  # the operands, before the attributes
            out[_scope(scopes, instr, kind)] += launch_bytes(instr, sizes[instr],
                                                             [sizes.get(o, 0) for o in _OPERANDS.findall(args)])
    return out


def launch_bytes(instr: str, result: int, operands: list[int]) -> int:
    """One launch's estimated traffic (the module's note): result and operands, partial reads as such."""
    if "dynamic_update_slice" in instr and operands:
        return 2 * (sum(operands) - max(operands))  # in place: the update is read and written
    if any(k in instr for k in ("reduce", "dot", "gemm", "custom-call", "cublas")):  # reads all of each operand
        return result + sum(operands)
    return result + sum(min(o, result) if o >= 16 * result else o for o in operands)


def launches_with_inner_loops(comps: dict[str, list[str]], name: str, scopes: dict[str, str]) -> collections.Counter:
    """Kernel launches of one iteration of a loop body, its inner loops run out: an inner while's body
    and condition count once per iteration (XLA's known trip count), and '<iteration>' counts the
    iterations, each of which ends on a GPU with a device-to-host copy of the loop predicate and a wait.

    The body alone (`launches`) misses the rooms' physics substeps, a while loop inside the step."""
    out = collections.Counter()
    for line in comps[name]:
        m = _INSTR.match(line)
        if not m or m.group(3) != "while":
            continue
        trips = _TRIPS.search(line)
        n = int(trips.group(1)) if trips else 1  # unknown: counted once, and said
        inner = (launches_with_inner_loops(comps, _called(line, "body"), scopes)
                 + launches(comps, _called(line, "condition"), scopes))
        out.update({k: v * n for k, v in inner.items()})
        out["<iteration>"] += n
        if not trips:
            out["<unknown trip count>"] += 1
    own = launches(comps, name, scopes)
    own.pop("<while>", None)
    out.update(own)
    return +out


def loop_bodies(hlo_text: str) -> list[dict]:
    """Every while loop of a compiled program: its body's launches per iteration, by scope."""
    from benchmarks.profile_step import op_scopes

    comps, scopes = computations(hlo_text), op_scopes(hlo_text)
    rows = []
    for parent, lines in comps.items():
        for line in lines:
            m = _INSTR.match(line)
            if m and m.group(3) == "while":
                body = _called(line, "body")
                by_scope = launches(comps, body, scopes)
                total = launches_with_inner_loops(comps, body, scopes)
                moved = traffic(comps, body, scopes)
                iterations, unknown = total.pop("<iteration>", 0), total.pop("<unknown trip count>", 0)
                rows.append({"body": body, "in": parent, "launches": sum(by_scope.values()),
                             "by_scope": dict(by_scope.most_common()),
                             "launches_with_inner_loops": sum(total.values()),
                             "by_scope_with_inner_loops": dict(total.most_common()),
                             "inner_loop_iterations": iterations, "inner_loops_of_unknown_trip_count": unknown,
                             "traffic_mb_by_scope": {k: round(v / 2**20, 1) for k, v in moved.most_common()},
                             "update_traffic_mb": sum(v for k, v in moved.items() if k in UPDATE_SCOPES) / 2**20})
    return rows


def spec_path(spec: str) -> str:
    return spec if os.path.exists(spec) else os.path.join(SPECS, spec + ".txtpb")


def memory_bandwidth(spec: str) -> float:
    """The card's memory bandwidth in bytes/s, as the spec gives it."""
    with open(spec_path(spec)) as f:
        return float(re.search(r"memory_bandwidth:\s*(\d+)", f.read()).group(1))


def compile_only_device(spec: str):
    """A compile-only CUDA device for the target in `spec` (a name in gpu_specs/ or a path)."""
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_gpu_autotune_level=0"
                               " --xla_gpu_enable_cub_radix_sort=false")  # both would query a device
    from jax.experimental import topologies

    with open(spec_path(spec)) as f:
        topo = topologies.get_topology_desc(platform="cuda", target_config=f.read(), topology="1x1x1")
    return topo.devices[0]


def main(argv: list[str] | None = None) -> dict:
    # before JAX loads: the host runs nothing on a GPU (the CUDA plugin would look for one)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    from benchmarks.profile_step import step_parser, write_result

    p = step_parser(__doc__)
    p.add_argument("--spec", default="h100_sxm", help="a spec in benchmarks/gpu_specs/ or a .txtpb path")
    a = p.parse_args(argv)
    try:
        device = compile_only_device(a.spec)
    except Exception as e:  # noqa: BLE001 - no CUDA plugin: say what to install
        raise SystemExit(f"gpu_kernels: no compile-only CUDA target ({type(e).__name__}: {e}); "
                         "run it from `make install-cuda-aot`'s .venv-cuda") from None
    import jax
    import jax.numpy as jnp

    from benchmarks.bench import bare_tqc_loop
    from hasd_jax.overrides import parse_overrides
    from hasd_jax.config import ConfigError, make_config
    from hasd_jax.train import make_trainer, run_inputs

    sharding = jax.sharding.SingleDeviceSharding(device)
    abstract = lambda t: jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding), t)  # noqa: E731
    try:
        cfg = make_config(a.env, a.method, a.preset, seeds=a.runs,
                          **{"sac.learning_starts": 1000, **parse_overrides(tuple(a.set), a.method, a.env)})
    except ConfigError as e:
        raise SystemExit(f"gpu_kernels: {e}") from None
    tr = make_trainer(cfg)
    init, chunk = tr.jitted()
    states = jax.eval_shape(init, run_inputs(cfg))
    T = tr.horizon
    step0 = jax.ShapeDtypeStruct((), jnp.int32, sharding=sharding)
    compiled = chunk.lower(abstract(states), step0, 2 * T).compile()
    full = loop_bodies(compiled.as_text())
    temp_mb = compiled.memory_analysis().temp_size_in_bytes / 2**20
    loop, bstates, _ = bare_tqc_loop(cfg, tr.policy_obs_dim, tr.act_dim, a.runs, 4 * cfg.sac.utd)
    bare = loop_bodies(loop.lower(abstract(bstates), abstract(jax.random.PRNGKey(0))).compile().as_text())
    # the inner step: the loop whose body runs the critic updates and the env step (the T - 1 cond-free
    # steps of an episode); the bare loop has one body, a block of utd updates
    steps = [r for r in full if "env_step" in r["by_scope"] and "critic_update" in r["by_scope"]]
    step = max(steps or full, key=lambda r: r["launches"])  # no scopes (older code): the largest body
    block = max(bare, key=lambda r: r["launches"])
    bandwidth = memory_bandwidth(a.spec)  # bytes/s
    res = {"command": "python -m benchmarks.gpu_kernels " + " ".join(argv if argv is not None else sys.argv[1:]),
           "env": a.env, "method": a.method, "preset": a.preset, "runs": a.runs, "target": str(device),
           "spec": a.spec, "jax": jax.__version__,
           # inner loops (the rooms' physics substeps) run out by their trip counts
           "launches_per_step": step["launches_with_inner_loops"],
           "step_by_scope": step["by_scope_with_inner_loops"],
           "launches_in_step_body": step["launches"],
           "inner_loop_iterations_per_step": step["inner_loop_iterations"],
           "bare_launches_per_block": block["launches_with_inner_loops"], "bare_by_scope": block["by_scope_with_inner_loops"],
           "predicted_ratio_if_launch_bound": block["launches_with_inner_loops"] / step["launches_with_inner_loops"],
           "chunk_temp_mb": temp_mb,  # XLA's temporary buffers of the compiled chunk (all runs)
           # the update scopes' estimated traffic (module note) and the time it takes at the spec's bandwidth
           "step_traffic_mb_by_scope": step["traffic_mb_by_scope"],
           "bare_traffic_mb_by_scope": block["traffic_mb_by_scope"],
           "update_traffic_mb_per_step": step["update_traffic_mb"],
           "bare_traffic_mb_per_block": block["update_traffic_mb"],
           "memory_bandwidth_gb_s": bandwidth / 1e9,
           "update_byte_bound_ms_per_step": step["update_traffic_mb"] * 2**20 / bandwidth * 1e3,
           "bare_byte_bound_ms_per_block": block["update_traffic_mb"] * 2**20 / bandwidth * 1e3,
           "all_loops": {"full": full, "bare": bare}}
    inner = (f" ({step['launches']} in its body, inner loops {step['inner_loop_iterations']} iterations)"
             if step["inner_loop_iterations"] else "")
    print(f"{a.env} {a.method} {a.preset}, {a.runs} run(s), target {device}: {res['launches_per_step']} launches per "
          f"scan step{inner}, bare TQC {res['bare_launches_per_block']} per block of {cfg.sac.utd} updates: ratio "
          f"{res['predicted_ratio_if_launch_bound']:.3f} if launch-bound; chunk temporaries {temp_mb:.0f} MB")
    print(f"  update traffic {res['update_traffic_mb_per_step']:.0f} MB per scan step "
          f"({res['update_byte_bound_ms_per_step']:.3f} ms at {res['memory_bandwidth_gb_s']:.0f} GB/s), bare "
          f"{res['bare_traffic_mb_per_block']:.0f} MB per block ({res['bare_byte_bound_ms_per_block']:.3f} ms)")
    print("  step by scope:", res["step_by_scope"])
    print("  bare by scope:", res["bare_by_scope"])
    write_result(a.out, res)
    return res


if __name__ == "__main__":
    main()
