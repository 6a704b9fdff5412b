"""The room benchmarks' plumbing on CPU: bench_rooms times one row and writes it; rooms_solver's
fidelity columns give the known answer for a setting equal to the reference (speeds are GPU numbers
and live in results/bench/, never in a test)."""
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


def test_rooms_solver_known_answer_and_bad_settings(tmp_path, capsys):
    """Naming Point's own integrator (Euler) is the reference itself: zero gap, ratio 1."""
    from experiments import rooms_solver

    out = tmp_path / "solver.json"
    rc = rooms_solver.main(["--robots", "point", "--settings", "100/50", "100/50/euler", "--episodes", "1",
                            "--steps", "20", "--calls", "1", "--out", str(out)])
    assert rc == 0
    ref, same = json.loads(out.read_text())["rows"]
    assert ref["integrator"] == same["integrator"] == "euler" and ref["finite"] and same["finite"]
    assert ref["mean_step_displacement"] > 0
    assert same["mean_xy_gap_to_reference"] == 0.0 and same["displacement_ratio"] == 1.0
    assert rooms_solver.main(["--settings", "4/x", "--out", str(out)]) == 2
    assert "iterations/ls_iterations" in capsys.readouterr().err
