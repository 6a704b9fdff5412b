"""The paper's experiments run end to end at smoke scale and write CSV, figure and command."""
import csv
import json
import os

import pytest

from experiments import common, nav2d


@pytest.mark.parametrize("name", ["nav2d_alpha", "nav2d_conflicting"])
def test_experiment_smoke(tmp_path, name):
    res = tmp_path / "results"
    assert nav2d.main([name, "--scale", "smoke", "--results", str(res), "--runs", str(tmp_path / "runs")]) == 0
    for f in ("metrics.csv", "figure.png", "command.txt"):
        assert os.path.isfile(res / f), f
    rows = list(csv.DictReader(open(res / "metrics.csv")))
    alphas = {float(r["alpha"]) for r in rows}
    if name == "nav2d_alpha":
        assert alphas == {0.0, 0.1, 0.2, 0.5, 1.0}
    else:
        assert {r["preference"] for r in rows} == {"nav2d_north_east", "nav2d_stack3"}
    assert all(0 <= float(r["coverage_norm"]) <= 1.2 for r in rows)


def test_stored_evaluations_rebuild_an_experiment_without_checkpoints(tmp_path, capsys):
    """nav2d_alpha_generalisation trains alpha-HaSD and evaluates 11 alphas. With the checkpoints and
    rollouts gone (a GPU group brought back as its small files), --stored-evals rebuilds nav2d_alpha
    from those evaluations, the same numbers, and a figure from the runs' own skills plots; a group
    never trained is one error line and exit 2, not a CPU training run."""
    import shutil

    runs = str(tmp_path / "runs")
    gen = tmp_path / "gen"
    assert nav2d.main(["nav2d_alpha_generalisation", "--scale", "smoke", "--results", str(gen), "--runs", runs]) == 0
    gen_rows = list(csv.DictReader(open(gen / "metrics.csv")))
    assert {r["kind"] for r in gen_rows} == {"seen", "interpolation", "extrapolation"}
    assert {-1.0, 0.4, 2.0} <= {float(r["alpha"]) for r in gen_rows}
    group = gen_rows[0]["group"]
    shutil.rmtree(os.path.join(group, "checkpoints"))
    for r in {r["run"] for r in gen_rows}:
        os.remove(os.path.join(group, r, "eval", "rollouts.npz"))
    res = tmp_path / "alpha"
    argv = ["nav2d_alpha", "--scale", "smoke", "--results", str(res), "--runs", runs, "--stored-evals"]
    assert nav2d.main(argv) == 0
    assert "using the stored evaluation" in capsys.readouterr().out
    rows = list(csv.DictReader(open(res / "metrics.csv")))
    assert sorted(float(r["alpha"]) for r in rows if r["seed"] == "0") == [0.0, 0.1, 0.2, 0.5, 1.0]
    seen = {(r["run"], r["alpha"]): r for r in gen_rows if r["kind"] == "seen"}
    assert rows and all(r["coverage"] == seen[(r["run"], r["alpha"])]["coverage"]
                        and r["alignment"] == seen[(r["run"], r["alpha"])]["alignment"] for r in rows)
    assert os.path.getsize(res / "figure.png") > 10_000
    # without its skills plot either, the figure has nothing to draw from: one error line, exit 2
    os.remove(os.path.join(group, "s0", "plots", "skills.png"))
    assert nav2d.main(argv) == 2
    assert "skills plot" in capsys.readouterr().err
    # a method that never trained here: one line naming its group, nothing trained
    assert nav2d.main(["nav2d_pareto", "--scale", "smoke", "--methods", "lsd", "--results", str(tmp_path / "p"),
                       "--runs", runs, "--stored-evals"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nav2d/lsd/lsd" in err and "never trains" in err
    assert not os.path.exists(os.path.join(runs, "experiments", "smoke", "nav2d", "lsd"))


def _fake_training(monkeypatch, record) -> list:
    """Replace nav2d.train_eval by one fixed row per run of the group (with its budget where the group
    has a budget axis); returns the list of record(tag, cfg) per call."""
    from hasd_jax.train import run_table

    calls = []

    def fake(out, tag, cfg, alphas=None):
        calls.append(record(tag, cfg))
        return [{"tag": tag, "run": "s0", "method": cfg.method, "env": cfg.env, "seed": r["seed"], "steps": cfg.steps,
                 **({"budget": r["budget"]} if "budget" in r else {}),
                 "alpha": 0.2, "coverage": 10, "coverage_norm": 0.5, "alignment": 0.0, "alignment_norm": 0.5,
                 "hazard_rate": 0.0, "skills_in_hazard": 0.0, "group": out} for r in run_table(cfg)]

    monkeypatch.setattr(nav2d, "train_eval", fake)
    return calls


def test_methods_option_picks_the_skill_set_methods(monkeypatch, tmp_path):
    """--methods trains only the named methods of nav2d_pareto (then alpha-HaSD), in the order given."""
    calls = _fake_training(monkeypatch, lambda tag, cfg: tag)
    monkeypatch.chdir(tmp_path)
    assert nav2d.main(["nav2d_pareto", "--scale", "quick", "--methods", "smerl,lsd", "--runs", "runs"]) == 0
    assert calls == ["smerl", "lsd", "ahasd"]


def test_unknown_experiment_is_rejected():
    with pytest.raises(SystemExit):
        nav2d.main(["nav2d_everything"])


def test_budgets_option_replaces_the_grid_and_names_the_results(monkeypatch, tmp_path):
    """--budgets runs only those budgets, all on the run axis of one group per method (queries per
    session = budget / sessions; the modules sized for the largest), into results/<name>/<scale>_b<...>;
    training is faked here, the real grid runs in test_experiments_grid_budget."""
    from hasd_jax.train import run_inputs

    calls = _fake_training(monkeypatch, lambda tag, cfg: (tag, cfg.budgets, cfg.group_feedback.queries,
                                                          run_inputs(cfg).queries.tolist()))
    monkeypatch.chdir(tmp_path)
    assert nav2d.main(["nav2d_budget", "--scale", "quick", "--budgets", "60,600", "--runs", "runs"]) == 0
    seeds = 2  # the quick scale's; runs are budget-major, then seed
    assert calls == [(f"{m}_uniform_b60-600", (60, 600), 100, [10] * seeds + [100] * seeds)
                     for m in ("hasd", "smerl_pbrl", "ahasd")]
    out = tmp_path / "results" / "nav2d_budget" / "quick_b60-600"
    assert {r["budget"] for r in csv.DictReader(open(out / "hypervolume.csv"))} == {"60", "600"}
    assert "--budgets 60,600" in open(out / "command.txt").read()
    assert (out / "hypervolume.png").is_file() and (out / "figure.png").is_file()


def test_query_selection_trains_one_group_per_rule(monkeypatch, tmp_path):
    """nav2d_query_selection trains one group per selection rule; the uniform one is nav2d_budget's
    (the whole budget grid, so both experiments share it), and only the selection budgets are kept."""
    calls = _fake_training(monkeypatch, lambda tag, cfg: (tag, cfg.budgets, cfg.feedback.selection))
    monkeypatch.chdir(tmp_path)
    assert nav2d.main(["nav2d_query_selection", "--scale", "quick", "--runs", "runs"]) == 0
    assert calls == [(nav2d.budget_tag("hasd", "uniform", nav2d.BUDGETS), nav2d.BUDGETS, "uniform")] + [
        (nav2d.budget_tag("hasd", s, nav2d.SELECTION_BUDGETS), nav2d.SELECTION_BUDGETS, s)
        for s in ("disagreement", "entropy")]
    out = tmp_path / "results" / "nav2d_query_selection" / "quick"
    hv = list(csv.DictReader(open(out / "hypervolume.csv")))
    assert list(hv[0]) == ["method", "selection", "budget", "seed", "hypervolume"]
    assert {(r["selection"], int(r["budget"]), int(r["seed"])) for r in hv} == {
        (s, b, seed) for s in ("uniform", "disagreement", "entropy") for b in nav2d.SELECTION_BUDGETS for seed in (0, 1)}
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert list(rows[0])[-3:] == ["budget", "selection", "label"] and rows[0]["label"] == "hasd uniform 40"


@pytest.mark.parametrize("argv", [["nav2d_alpha", "--budgets", "40"], ["nav2d_budget", "--budgets", "40,x"],
                                  ["nav2d_budget", "--budgets", "0,40"], ["nav2d_pareto", "--methods", "lsd,sac"],
                                  ["nav2d_pareto", "--methods", "lsd,lsd"], ["nav2d_alpha", "--methods", "lsd"]])
def test_bad_options_are_rejected(argv, capsys):
    """A bad --budgets or --methods is one argparse error naming the option, exit 2."""
    with pytest.raises(SystemExit) as e:
        nav2d.main(argv)
    assert e.value.code == 2 and argv[1] in capsys.readouterr().err


def test_a_cut_group_is_resumed_not_retrained(tmp_path, capsys):
    """A job's time limit cuts an experiment mid-group: the same experiment, run again, continues
    that group from its checkpoint (same config) and ends with one metrics line per logged step."""
    from test_sharding import TINY as tiny

    from hasd_jax import runner
    from hasd_jax.config import make_config

    cfg = make_config("nav2d", "hasd", "quick", steps=600, num_envs=4, chunk=300, buffer_size=4_000, **tiny)
    out = str(tmp_path / "runs")
    group = runner.create_group(cfg, out, "hasd")
    runner.train_group(group, progress=False, stop_after_chunks=1)  # the cut: one chunk of two
    lines = lambda: [json.loads(x)["step"] for x in open(os.path.join(group, "s0_a0.2", "metrics.jsonl"))]  # noqa: E731
    cut = lines()
    assert cut and max(cut) < cfg.steps
    rows = nav2d.train_eval(out, "hasd", cfg)
    assert "resuming" in capsys.readouterr().out
    done = lines()
    assert done[:len(cut)] == cut and max(done) == cfg.steps and len(set(done)) == len(done)
    assert rows[0]["steps"] == cfg.steps and group.is_done()
    # a different config is not resumed: that group is trained afresh
    other = make_config("nav2d", "hasd", "quick", steps=600, num_envs=4, chunk=600, buffer_size=4_000, **tiny)
    assert not common.resumable(group, other)


def test_the_registry_calls_each_experiments_own_function(capsys):
    """`python -m experiments NAME` reaches every experiment by name, each entry its own function (named as
    the experiment where a module holds several); an unknown name is one error line."""
    from experiments import registry, rooms

    several = nav2d.NAV2D_COMMANDS + rooms.ROOM_COMMANDS
    assert set(registry.EXPERIMENTS) == {f.__name__ for f in several} | {
        "nav2d_downstream", "nav2d_random_start_reward", "nav2d_collapse", "nav2d_scale", "report", "paper_claims"}
    assert len({e.run for e in registry.EXPERIMENTS.values()}) == len(registry.EXPERIMENTS)
    assert all(registry.EXPERIMENTS[f.__name__].run is f for f in several)
    assert registry.main(["nav2d_everything"]) == 2
    assert "unknown experiment 'nav2d_everything'" in capsys.readouterr().err
    assert registry.main(["--list"]) == 0 and "nav2d_collapse" in capsys.readouterr().out
    for e in registry.EXPERIMENTS.values():  # each takes its own name and flags under the one entry
        with pytest.raises(SystemExit) as done:
            e.run([e.name, "--help"], "experiments")
        assert done.value.code == 0 and f"python -m experiments {e.name}" in capsys.readouterr().out
