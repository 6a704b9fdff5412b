"""The room benchmarks' plumbing on CPU: bench_rooms times one row and writes it; rooms_solver's
fidelity columns give the known answer for a setting equal to the reference (speeds are GPU numbers
and live in results/bench/, never in a test)."""
import json

from experiments import bench_room_physics, bench_rooms


def test_bench_rooms_writes_a_finite_row(tmp_path):
    out = tmp_path / "rooms.json"
    rc = bench_rooms.main(["--robots", "point", "--rooms", "hazard_room", "--num-envs", "2", "--calls", "1",
                           "--steps-per-call", "3", "--out", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["command"].startswith("python -m experiments.bench_rooms --robots point")
    assert d["env_kwargs"] == {"ls_iterations": 8}  # the physics training steps (the presets' cap)
    (row,) = d["results"]
    assert row["env"] == "hazard_room_point" and row["num_envs"] == 2 and row["finite"]
    assert row["substeps"] == 10 and row["env_steps_per_s"] > 0
    # env-steps/s counts every env of the batch: 2 envs x 3 steps x 1 call over the timed seconds
    assert abs(row["env_steps_per_s"] - 6 / row["run_s"]) / row["env_steps_per_s"] < 0.05


def test_bench_rooms_side_by_side_compiles_time_every_row_in_order(tmp_path):
    """--compile-workers compiles all rows in threads, then times each; the rows come back in plan
    order, each with its own compile time."""
    out = tmp_path / "rooms.json"
    rc = bench_rooms.main(["--robots", "point", "--rooms", "hazard_room", "--num-envs", "1", "2", "--calls", "1",
                           "--steps-per-call", "2", "--compile-workers", "2", "--out", str(out)])
    assert rc == 0
    rows = json.loads(out.read_text())["results"]
    assert [(r["env"], r["num_envs"]) for r in rows] == [("hazard_room_point", 1), ("hazard_room_point", 2)]
    assert all(r["finite"] and r["compile_s"] > 0 and r["env_steps_per_s"] > 0 for r in rows)


def test_bench_room_physics_pairs_identical_trajectories(tmp_path):
    """The physics steps it times follow one trajectory (Hazard-Room Point: bit for bit)."""
    out = tmp_path / "physics.json"
    rc = bench_room_physics.main(["--rooms", "hazard_room", "--num-envs", "2", "--calls", "1",
                                  "--steps-per-call", "3", "--one-loop", "--out", str(out)])
    assert rc == 0
    (row,) = json.loads(out.read_text())["rows"]
    assert row["env"] == "hazard_room_point" and row["envs"] == 2 and row["ls_iterations"] == 8
    assert row["max_qpos_diff"] == 0.0 and row["max_obs_diff"] < 1e-5
    assert row["now_env_steps_per_s"] > 0 and row["plain_env_steps_per_s"] > 0
    assert row["speedup"] == round(row["now_env_steps_per_s"] / row["plain_env_steps_per_s"], 3)
    assert row["one_loop_max_qpos_diff"] == 0.0  # the one-loop form: the same trajectory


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


def test_rooms_solver_box_contact_counts_and_exact_line_search_cap(tmp_path, capsys):
    """Point pushed into the box: native MuJoCo counts real solver work, and a line-search cap at or
    above what the search needs leaves the agent's and the box's paths bit-identical (the cap only
    removes no-op steps that vmap would otherwise compute)."""
    from experiments import rooms_solver

    out = tmp_path / "box.json"
    rc = rooms_solver.main(["--robots", "point", "--push", "--near-box", "--action-bias", "0.5",
                            "--settings", "100/50", "100/8", "--episodes", "1", "--steps", "30", "--calls", "1",
                            "--out", str(out)])
    assert rc == 0
    ref, capped = json.loads(out.read_text())["rows"]
    assert ref["box_path_length"] > 0.02  # the box moved: its contacts reached the solver
    assert ref["native_solver_niter_max"] >= 1 and 1 <= ref["native_ls_evals_max"] <= 8
    assert capped["mean_box_gap_to_reference"] == 0.0 and capped["mean_xy_gap_to_reference"] == 0.0
    assert rooms_solver.main(["--near-box", "--out", str(out)]) == 2
    assert "--near-box needs --push" in capsys.readouterr().err
