"""A `--sweep` grid as one compiled group in one process, against the same runs as separate processes.

The grid is `--values` critic learning rates x `--seeds` seeds of HaSD on Nav2D: one process, one
compile, every run vmapped through the same step. The other side runs the same cells as one process
per learning rate (each `--seeds` runs), all started together on the same device, as one would
without per-run settings. Every process is launched the same way, so each side's wall time (launch to
the last exit: imports, compiles, the fill past the learning start and the timed chunk) compares
directly; each side also reports its steady run-steps/s over the timed chunk (the separate side: the
sum over its processes) and its longest time to the timed chunk. Only ratios transfer between cards.

    python -m benchmarks.bench_sweep --out results/bench/sweep.json                       # paper preset (GPU)
    python -m benchmarks.bench_sweep --preset quick --steps 150 --values 2 --seeds 1 --out /tmp/s.json   # CPU smoke
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

LEARNING_RATES = (1e-4, 2e-4, 3e-4, 5e-4, 1e-3, 2e-3, 3e-3, 5e-3)


def one_process(preset: str, lrs: tuple[float, ...], seeds: int, steps: int) -> dict:
    """A process's part: the learning rates `lrs` x `seeds` as one group (a grid where there are several)."""
    start = time.perf_counter()
    import jax

    from benchmarks.bench import full_step
    from hasd_jax.config import sweep_variants

    over = {"variants": sweep_variants({"sac.critic_lr": lrs})} if len(lrs) > 1 else {"sac.critic_lr": lrs[0]}
    res = full_step("nav2d", "hasd", seeds, steps, preset, **over)
    runs = len(lrs) * seeds
    return {"lrs": list(lrs), "runs": runs, "run_steps_per_s": res["env_steps_per_s_per_run"] * runs,
            "to_timed_chunk_s": time.perf_counter() - start - res["timed_s"],
            "device": str(jax.devices()[0]), "device_kind": jax.devices()[0].device_kind}


def side(name: str, parts: list[tuple[float, ...]], preset: str, seeds: int, steps: int) -> dict:
    """Launch one process per part together and wait for all: the side's wall time and sums."""
    env = dict(os.environ, XLA_PYTHON_CLIENT_MEM_FRACTION=f"{0.9 / len(parts):.3f}")  # they share one card
    t = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, "-m", "benchmarks.bench_sweep", "--child", ",".join(map(str, lrs)),
                               "--preset", preset, "--seeds", str(seeds), "--steps", str(steps)],
                              stdout=subprocess.PIPE, text=True, env=env) for lrs in parts]
    outs = [p.communicate()[0] for p in procs]
    wall = time.perf_counter() - t
    if any(p.returncode for p in procs):
        raise RuntimeError(f"a {name} process failed: exit codes {[p.returncode for p in procs]}")
    children = [json.loads(o.strip().splitlines()[-1]) for o in outs]
    return {"side": name, "processes": len(parts), "runs": sum(c["runs"] for c in children), "wall_s": wall,
            "run_steps_per_s": sum(c["run_steps_per_s"] for c in children),
            "to_timed_chunk_s": max(c["to_timed_chunk_s"] for c in children), "children": children}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="paper", choices=("quick", "paper", "fast"))
    p.add_argument("--values", type=int, default=5, help=f"learning rates in the grid (at most {len(LEARNING_RATES)})")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--steps", type=int, default=1500, help="scan steps timed (rounded to whole episodes)")
    p.add_argument("--out", default=None)
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child is not None:
        print(json.dumps(one_process(a.preset, tuple(float(x) for x in a.child.split(",")), a.seeds, a.steps)))
        return 0
    if not 1 <= a.values <= len(LEARNING_RATES):
        p.error(f"--values must be in 1..{len(LEARNING_RATES)}, got {a.values}")
    lrs = LEARNING_RATES[:a.values]
    grid = side("grid", [lrs], a.preset, a.seeds, a.steps)
    _write(a.out, {"rows": [grid]})  # the grid's side alone, should the other not finish
    separate = side("separate", [(lr,) for lr in lrs], a.preset, a.seeds, a.steps)
    out = {"command": "python -m benchmarks.bench_sweep " + " ".join(argv if argv is not None else sys.argv[1:]),
           "device": grid["children"][0]["device"], "device_kind": grid["children"][0]["device_kind"],
           "preset": a.preset, "values": a.values, "seeds": a.seeds, "steps": a.steps, "rows": [grid, separate],
           "grid_over_separate_run_steps_per_s": grid["run_steps_per_s"] / separate["run_steps_per_s"],
           "separate_over_grid_wall": separate["wall_s"] / grid["wall_s"]}
    for r in out["rows"]:
        print(f"{r['side']:<9} {r['processes']} process(es), {r['runs']} runs: {r['run_steps_per_s']:9.0f} run-steps/s "
              f"steady, {r['to_timed_chunk_s']:.0f}s to the timed chunk, wall {r['wall_s']:.0f}s", flush=True)
    print(f"grid / separate: {out['grid_over_separate_run_steps_per_s']:.2f}x steady run-steps/s, "
          f"{out['separate_over_grid_wall']:.2f}x less wall time, on {out['device_kind']}")
    _write(a.out, out)
    return 0


def _write(path: str | None, out: dict) -> None:
    if path:
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
        with open(path, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    sys.exit(main())
