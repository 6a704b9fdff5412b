"""Runs sharded over devices: a tiny HaSD sweep (2 seeds x 2 alphas) on 4 forced CPU devices equals
the one-device sweep run for run, checkpoints restore sharded and resume, padding and bad input.

The forced devices must exist before JAX starts, so the sweep runs in a subprocess (this file
with --worker) that prints one JSON summary; the tests assert on it.

Equality: up to the first gradient update the two layouts are bit-identical (init, env, buffer).
After it they agree to float rounding only: XLA compiles a vmapped step for its batch size, and a
device holding 1 run gets other kernels and summation orders than one holding 4 (the same happens
without sharding: a run inside a 2-run vmap differs in the last bits from the same run inside a
4-run vmap). So the second chunk is compared with a tight tolerance, and the 4-device checkpoint
taken before the first update, resumed on one device, must give the one-device run bit for bit.
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = {"sac.hidden": (16, 16), "skill.phi_hidden": (16, 16), "feedback.hidden": (16, 16), "sac.batch_size": 32,
        "sac.learning_starts": 300, "feedback.start": 400, "feedback.frequency": 80, "feedback.sessions": 1,
        "feedback.queries": 8, "feedback.max_epochs": 3, "feedback.segment": 10, "eval_skills": 8}
# 4 envs: 150 scan steps in 2 chunks of one 75-step episode; updates from scan step 75, the session at
# the end of episode 2 (scan step 149).
CFG = dict(steps=600, num_envs=4, chunk=300, buffer_size=4_000, seeds=2, alphas=(0.0, 0.5), **TINY)
RTOL = 1e-3  # metric lines of the second chunk: 75 update steps apart from rounding
STATE_TOL = 1e-2  # every state leaf, |a - b| / (1 + |a|) (phi's biases drift most: large dual lambda)


def _lines(group, run):
    from hasd_jax.loop import WALL_CLOCK_KEYS  # imported here: jax is imported inside the tests

    out = []
    for line in open(os.path.join(group, run, "metrics.jsonl")):
        rec = json.loads(line)
        out.append({k: v for k, v in rec.items() if k not in WALL_CLOCK_KEYS})
    return out


def _close(a, b, rtol):
    for k in a:
        if isinstance(a[k], float):
            if not (np.isnan(a[k]) and np.isnan(b[k])) and not abs(a[k] - b[k]) <= rtol * (1e-3 + abs(a[k])):
                return False
        elif a[k] != b[k]:
            return False
    return a.keys() == b.keys()


def worker(tmp: str) -> dict:
    import shutil

    import jax
    from jax.sharding import PartitionSpec as P

    jax.config.update("jax_compilation_cache_dir", os.path.join(tmp, "xla_cache"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
    from hasd_jax import checkpoint, evaluate, runner, sharding
    from hasd_jax.config import ConfigError, make_config
    from hasd_jax.rundir import RunDir
    from hasd_jax.train import make_trainer, run_inputs

    cfg = make_config("nav2d", "hasd", "quick", **CFG)
    import time

    res = {"devices": len(jax.devices())}
    t0 = time.time()
    tick = lambda name: res.setdefault("seconds", {}).__setitem__(name, round(time.time() - t0, 1))  # noqa: E731
    host = lambda s: [np.asarray(x) for x in jax.tree.leaves(jax.device_get(s))]  # noqa: E731

    g1 = runner.create_group(cfg, tmp, "one")
    _, s1 = runner.train_group(g1, progress=False)
    tick("one_device")
    # 4 devices: one chunk, a checkpoint, then a resume (the layout comes from sharding.json)
    g4 = runner.create_group(cfg, tmp, "four")
    runner.train_group(g4, progress=False, devices=4, stop_after_chunks=1)
    tick("four_devices_chunk1")
    gx = RunDir(os.path.join(os.path.dirname(g4), "four_then_one"))
    shutil.copytree(g4, gx)
    res["record"] = sharding.read_record(g4.sharding_record)
    shards = sharding.make_run_sharding(4, cfg.num_runs)
    init, _, padded = sharding.programs(make_trainer(cfg), run_inputs(cfg), shards)
    step, restored = checkpoint.restore(g4.checkpoints, shards.abstract(init, padded))
    res["restored_step"] = step
    res["restored_sharded"] = all(len(x.sharding.device_set) == 4 for x in jax.tree.leaves(restored)
                                  if int(np.prod(x.shape)) > 0)
    _, s4 = runner.train_group(g4, resume=True, progress=False)
    tick("four_devices_resume")
    leaves = jax.tree.leaves(s4)
    res["sharded_leaves"] = sum(len(x.sharding.device_set) == 4 and x.sharding.spec == P("runs") for x in leaves)
    res["leaves"] = len(leaves)
    res["shard_rows"] = sorted({s.data.shape[0] for x in leaves for s in x.addressable_shards})
    a1, a4 = host(s1), host(s4)
    res["bit_equal_leaves"] = sum(np.array_equal(x, y) for x, y in zip(a1, a4))
    res["max_rel_diff"] = max(float(np.max(np.abs(x.astype(np.float64) - y) / (1.0 + np.abs(x))))
                              for x, y in zip(a1, a4) if x.size and x.dtype.kind == "f")
    runs = [r["name"] for r in g1.load()[1]]
    res["groups"] = {"one": str(g1), "four": str(g4)}
    l1, l4 = {r: _lines(g1, r) for r in runs}, {r: _lines(g4, r) for r in runs}
    res["first_chunk_bit_equal"] = all(l1[r][0] == l4[r][0] for r in runs)
    res["second_chunk_close"] = all(_close(l1[r][1], l4[r][1], RTOL) for r in runs)
    res["second_chunk_bit_equal"] = all(l1[r][1] == l4[r][1] for r in runs)
    res["lines"] = [len(l4[r]) for r in runs]
    # the 4-device checkpoint (before any update, so bit-identical to one device's) resumed on one
    # device gives the one-device run bit for bit
    _, sx = runner.train_group(gx, resume=True, progress=False, devices=0)
    res["cross_resume_bit_equal_to_one_device"] = all(np.array_equal(x, y) for x, y in zip(a1, host(sx)))
    res["cross_resume_lines_equal"] = all(_lines(gx, r) == l1[r] for r in runs)
    res["record_after_one_device_resume"] = sharding.read_record(gx.sharding_record)
    tick("one_device_resume")

    # evaluation: from the live sharded states and from the sharded checkpoint, one run directory each
    ev = evaluate.evaluate_group(g4, make_trainer(cfg), s4)
    ev_ckpt = runner.evaluate_checkpoint(g4)
    res["eval_runs"] = sorted(ev)
    res["eval_files"] = all(os.path.isfile(os.path.join(g4, r, "eval", "metrics.json")) for r in runs)
    res["eval_live_equals_checkpoint"] = ev == ev_ckpt
    tick("evaluations")

    # padding: 3 runs on 4 devices -> a copy of the last run fills the 4th slot
    cfg3 = make_config("nav2d", "hasd", "quick", **{**CFG, "seeds": 3, "alphas": (0.5,)})
    shards3 = sharding.make_run_sharding(4, cfg3.num_runs)
    init3, _, padded3 = sharding.programs(make_trainer(cfg3), run_inputs(cfg3), shards3)
    p = init3(padded3)
    kernel = np.asarray(jax.tree.leaves(p.sac.actor)[1])
    res["padded"] = shards3.padded
    res["pad_copies_last_run"] = bool(np.array_equal(kernel[3], kernel[2]) and not np.array_equal(kernel[2], kernel[1]))
    try:
        sharding.check_resumable(str(g4), g4.sharding_record, sharding.make_run_sharding(3, cfg.num_runs), cfg.num_runs)
        res["mismatch_error"] = None
    except ConfigError as e:
        res["mismatch_error"] = str(e)
    tick("padding")
    return res


@pytest.fixture(scope="module")
def summary(tmp_path_factory):
    tmp = str(tmp_path_factory.mktemp("sharding"))
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu",
               PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", tmp], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    print(json.dumps(res, indent=1))
    return res


def test_resumed_states_are_sharded_over_four_devices(summary):
    assert summary["devices"] == 4
    assert summary["sharded_leaves"] == summary["leaves"]
    assert summary["shard_rows"] == [1]  # 4 runs on 4 devices: one run per device


def test_sharded_sweep_equals_one_device_run_for_run(summary):
    assert summary["lines"] == [2, 2, 2, 2]  # one metrics line per chunk
    assert summary["first_chunk_bit_equal"]  # before any update: bit for bit
    assert summary["second_chunk_close"]  # after 75 updates: float rounding only
    assert summary["max_rel_diff"] < STATE_TOL


def test_sharded_checkpoint_restores_sharded_and_resumes(summary):
    assert summary["restored_step"] == 300 and summary["restored_sharded"]
    assert summary["record"]["devices"] == 4 and summary["record"]["padded_runs"] == 4
    assert summary["cross_resume_bit_equal_to_one_device"] and summary["cross_resume_lines_equal"]
    assert summary["record_after_one_device_resume"] is None


def test_sharded_evaluation_writes_each_run(summary):
    assert summary["eval_runs"] == ["s0_a0", "s0_a0.5", "s1_a0", "s1_a0.5"]
    assert summary["eval_files"] and summary["eval_live_equals_checkpoint"]


def test_padding_and_layout_mismatch(summary):
    assert summary["padded"] == 4 and summary["pad_copies_last_run"]
    # resuming the 4-device group on 3 devices would pad its 4 runs to 6: one clear line instead
    assert summary["mismatch_error"] and "--devices 4" in summary["mismatch_error"]


@pytest.mark.skipif(os.environ.get("HASD_MULTIHOST_TEST") != "1", reason="opt-in (HASD_MULTIHOST_TEST=1): ~3 min")
def test_two_processes_equal_one_process_on_four_devices(summary, tmp_path):
    """Two processes of 2 forced CPU devices each (jax.distributed over localhost, gloo) run the same
    4-device mesh through the CLI; process 0 writes every run's lines and evaluation."""
    sets = [f"{k}={v}".replace(" ", "") for k, v in CFG.items() if k not in ("steps", "num_envs", "seeds", "alphas")]
    procs = []
    for i in range(2):
        env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu",
                   PYTHONPATH=ROOT, JAX_COORDINATOR_ADDRESS="localhost:12355", JAX_NUM_PROCESSES="2",
                   JAX_PROCESS_ID=str(i))
        cmd = [sys.executable, "-m", "hasd_jax", "train", "--seeds", "2", "--alphas", "0,0.5", "--steps", "600",
               "--num-envs", "4", "--devices", "-1", "--name", "mh", "--out", str(tmp_path), "--no-progress",
               "--set", *sets]
        procs.append(subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      text=True))
    logs = [p.communicate(timeout=900)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs), logs[0][-2000:] + logs[1][-2000:]
    group = os.path.join(str(tmp_path), "nav2d", "hasd", "mh")
    for r in ("s0_a0", "s0_a0.5", "s1_a0", "s1_a0.5"):
        assert _lines(group, r) == _lines(summary["groups"]["four"], r)  # the same layout: bit for bit
    assert json.load(open(os.path.join(group, "sharding.json")))["processes"] == 2
    assert logs[0].count('{"run":') == 4 and logs[1].count('{"run":') == 0  # process 0 evaluates


def test_bad_device_counts():
    from hasd_jax import sharding
    from hasd_jax.config import ConfigError

    assert sharding.make_run_sharding(None, 4) is None and sharding.make_run_sharding(0, 4) is None
    with pytest.raises(ConfigError, match="visible"):
        sharding.resolve_devices(64)
    with pytest.raises(ConfigError, match="-1"):
        sharding.resolve_devices(-2)
    assert sharding.maybe_initialize_distributed() is False  # no coordinator: one process


if __name__ == "__main__" and sys.argv[1:2] == ["--worker"]:
    print(json.dumps(worker(sys.argv[2])))
