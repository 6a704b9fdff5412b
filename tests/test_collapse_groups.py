"""nav2d_collapse trains its numeric variants as one compiled group (their differences as the group's
variants) and a code-path variant as a group of its own; every row is named by its variant."""
import csv
import os

from experiments import nav2d_collapse as nc


def _configs(names, scale="smoke"):
    return {v: nc.variant_config(scale, 1, None, (0.0, 0.2), v) for v in names}


def test_numeric_variants_share_one_group_and_code_paths_do_not():
    names = ("baseline", "window_100k", "window_all", "dsd_scale_5", "pessimism", "equal_labels",
             "rational_teacher", "dsd_scale=3", "temperature", "next_state", "disagreement")
    groups = nc.variant_groups(_configs(names))
    by_names = {tuple(n for ns in labels.values() for n in ns): (tag, cfg, labels) for tag, cfg, labels in groups}
    numeric = ("baseline", "window_100k", "window_all", "dsd_scale_5", "pessimism", "equal_labels",
               "rational_teacher", "dsd_scale=3")
    assert set(by_names) == {numeric, ("temperature",), ("next_state",), ("disagreement",)}
    tag, cfg, labels = by_names[numeric]
    assert tag == "collapse_baseline_and_7_more" and cfg.num_runs == 8 * 2  # 8 variants x 2 alphas, one seed
    assert cfg.scale.mode == "raw"  # the ablation is of the paper's literal equation
    # each variant's label names exactly what it changes among the group's varying keys
    assert labels["skill.dsd_scale=1_feedback.query_window=0_feedback.pessimism=0_feedback.equal_threshold=0"
                  "_feedback.teacher_beta=inf"] == ["window_all"]
    assert labels["skill.dsd_scale=5_feedback.query_window=7500_feedback.pessimism=0_feedback.equal_threshold=0"
                  "_feedback.teacher_beta=inf"] == ["dsd_scale_5"]
    # a code-path variant keeps its own tag, so groups trained one variant at a time are found again
    assert by_names[("next_state",)][0] == "collapse_next_state" and by_names[("next_state",)][1].variants == ()


def test_identical_variants_are_one_set_of_runs_with_both_names():
    groups = nc.variant_groups(_configs(("preset", "window_100k+temperature")))
    assert len(groups) == 1 and groups[0][2] == {"": ["preset", "window_100k+temperature"]}


def test_smoke_trains_the_numeric_variants_as_one_group(tmp_path):
    res, runs = tmp_path / "res", tmp_path / "runs"
    assert nc.main(["nav2d_collapse", "--scale", "smoke", "--variants", "baseline,dsd_scale_5", "--alphas", "0.2",
                    "--results", str(res), "--runs", str(runs)]) == 0
    groups = os.listdir(runs / "experiments" / "smoke" / "nav2d" / "hasd")
    assert groups == ["collapse_baseline_and_1_more"]
    rows = list(csv.DictReader(open(res / "metrics.csv")))
    assert [r["variant"] for r in rows] == ["baseline", "dsd_scale_5"]
    assert rows[0]["coverage"] != rows[1]["coverage"] or rows[0]["hazard_rate"] != rows[1]["hazard_rate"]
    assert {r["group"] for r in rows} == {str(runs / "experiments" / "smoke" / "nav2d" / "hasd" / groups[0])}
