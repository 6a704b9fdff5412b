"""The room benchmark's plumbing on CPU: one row timed, its JSON written and sane (speeds are GPU
numbers and live in results/bench/, never in a test)."""
import json

from experiments import bench_rooms


def test_bench_rooms_writes_a_finite_row(tmp_path):
    out = tmp_path / "rooms.json"
    rc = bench_rooms.main(["--robots", "point", "--rooms", "hazard_room", "--num-envs", "2", "--calls", "1",
                           "--steps-per-call", "3", "--out", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["command"].startswith("python -m experiments.bench_rooms --robots point")
    (row,) = d["results"]
    assert row["env"] == "hazard_room_point" and row["num_envs"] == 2 and row["finite"]
    assert row["substeps"] == 10 and row["env_steps_per_s"] > 0
    # env-steps/s counts every env of the batch: 2 envs x 3 steps x 1 call over the timed seconds
    assert abs(row["env_steps_per_s"] - 6 / row["run_s"]) / row["env_steps_per_s"] < 0.05
