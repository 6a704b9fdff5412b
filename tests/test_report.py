"""docs/results.md is what `make report` writes from the committed results; manifests; the claims' verdicts."""
import csv
import json
import os
import re

import pytest

from experiments import paper_claims as pc
from experiments import report

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture
def repo(monkeypatch):
    monkeypatch.chdir(ROOT)


def test_results_md_is_what_make_report_writes(repo):
    with open(report.OUT) as f:
        committed = f.read()
    assert committed == report.render_report(), (
        "docs/results.md is not what the committed results give: run `make report` and commit docs/results.md")


def test_every_result_folder_has_a_valid_manifest(repo):
    folders = report.result_folders()
    assert folders
    problems = []
    for folder in folders:
        try:
            report.load_manifest(folder)
        except report.ManifestError as e:
            problems.append(str(e))
    assert not problems, "\n".join(problems)


def test_result_names_say_what_they_hold(repo):
    """Names by content: no development history in a result folder's name or files."""
    history = re.compile(r"stop[-_ ]?\d|issue[-_ ]?\d|session[-_ ]?\d|gpu_call", re.I)
    for dirpath, dirs, files in os.walk(report.RESULTS):
        for name in dirs + files:
            assert not history.search(name), os.path.join(dirpath, name)


def _folder(root, experiment, name, rows, preset="quick", date="2026-01-01", file="metrics.csv"):
    path = os.path.join(root, experiment, name)
    os.makedirs(path, exist_ok=True)
    with open(os.path.join(path, "manifest.json"), "w") as f:
        json.dump({"experiment": experiment, "command": ["true"], "commit": "abc1234", "date": date,
                   "device": "CPU", "preset": preset, "steps": 1000, "seeds": 2}, f)
    with open(os.path.join(path, file), "w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


def _claim(measure, rule, sources=("paper_*", "quick_*"), experiment="exp"):
    return pc.Claim("c", experiment, sources, measure, rule, "ours")


def test_claim_verdicts_known_answers(tmp_path):
    root = str(tmp_path)
    rows = [{"method": m, "seed": s, "coverage": c, "alpha": a}
            for m, s, c, a in [("lsd", 0, 300, 0), ("lsd", 1, 340, 0), ("hasd", 0, 150, 0.2), ("hasd", 1, 170, 0.2)]]
    quick = _folder(root, "exp", "quick_1k_2s", rows)
    ratio = pc.Ratio(pc.Select("coverage", (("method", "hasd"),)), pc.Select("coverage", (("method", "lsd"),)))
    out = pc.evaluate(_claim(ratio, pc.Rule(">=", 0.8)), root)  # (150 + 170) / (300 + 340) = 0.5
    assert out.value == pytest.approx(0.5) and out.verdict == pc.FAILS and out.folders == (quick,)
    assert pc.evaluate(_claim(ratio, pc.Rule("<", 0.6)), root).verdict == pc.HOLDS
    assert pc.evaluate(_claim(pc.Diff(pc.Select("coverage", (("alpha", 0.2),)), pc.Select("coverage", (("alpha", 0),))),
                              pc.Rule("<", 0)), root).value == pytest.approx(-160)
    # no such method, no such experiment, no folder matching the sources: not measured, never a verdict
    none = pc.Select("coverage", (("method", "diayn"),))
    assert pc.evaluate(_claim(none, pc.Rule(">", 0)), root).verdict == pc.NOT_MEASURED
    assert pc.evaluate(_claim(ratio, pc.Rule(">", 0), experiment="other"), root).verdict == pc.NOT_MEASURED
    assert pc.evaluate(_claim(ratio, pc.Rule(">", 0), sources=("paper_*",)), root).verdict == pc.NOT_MEASURED
    # a paper-preset folder decides before the quick one, the newest first, and one without the rows is skipped
    _folder(root, "exp", "paper_1k_2s_old", [dict(r, coverage=100) for r in rows], preset="paper", date="2026-01-02")
    new = _folder(root, "exp", "paper_1k_2s_new", [dict(r, coverage=int(r["coverage"]) // 2) if r["method"] == "hasd"
                                                   else r for r in rows], preset="paper", date="2026-01-03")
    out = pc.evaluate(_claim(ratio, pc.Rule(">=", 0.8)), root)
    assert out.value == pytest.approx(0.25) and out.folders == (new,)
    _folder(root, "exp", "paper_1k_2s_newest", [{"method": "lsd", "coverage": 1}], preset="paper", date="2026-01-04")
    assert pc.evaluate(_claim(ratio, pc.Rule(">=", 0.8)), root).folders == (new,)


def test_trend_and_cross_experiment_select(tmp_path):
    root = str(tmp_path)
    rows = [{"alpha": a, "coverage": c, "seed": s} for s in (0, 1) for a, c in [(0, 340), (0.5, 200), (1, 120 + s)]]
    _folder(root, "alpha", "quick_1k_2s", rows)
    out = pc.evaluate(_claim(pc.Trend("alpha", "coverage"), pc.Rule("<=", -0.8), experiment="alpha"), root)
    assert out.value == pytest.approx(-1.0) and out.verdict == pc.HOLDS
    _folder(root, "lsd", "quick_1k_2s", [{"method": "lsd", "coverage": 400}])
    cross = pc.Ratio(pc.Select("coverage", (("alpha", 0),)), pc.Select("coverage", (("method", "lsd"),), experiment="lsd"))
    out = pc.evaluate(_claim(cross, pc.Rule(">=", 0.9), experiment="alpha"), root)
    assert out.value == pytest.approx(0.85) and out.verdict == pc.FAILS and len(out.folders) == 2


def test_rules_and_rank_correlation():
    assert pc.Rule(">=", 0.8)(0.8) and not pc.Rule(">", 0.8)(0.8) and pc.Rule("<=", -1)(-1) and not pc.Rule("<", 0)(0)
    assert str(pc.Rule(">=", 0.8)) == "≥ 0.8"
    assert pc.spearman([1, 2, 3, 4], [10, 20, 30, 40]) == pytest.approx(1)
    assert pc.spearman([1, 2, 3], [3, 2, 1]) == pytest.approx(-1)
    assert pc.spearman([1, 2, 3, 4], [1, 1, 2, 2]) == pytest.approx(0.8944, abs=1e-4)  # ties share their rank
    assert pc.spearman([1, 2], [1, 2]) is None and pc.spearman([1, 2, 3], [5, 5, 5]) is None


def test_manifest_problems_name_what_is_wrong(tmp_path):
    folder = tmp_path / "exp" / "quick_1k_2s"
    folder.mkdir(parents=True)
    good = {"experiment": "exp", "command": "make train", "commit": "unknown", "date": "2026-01-01", "device": "CPU",
            "preset": "quick", "steps": {"fast": 10, "paper": 5}, "seeds": 2}
    assert report.manifest_problems(good, str(folder)) == []
    assert report.manifest_problems({k: v for k, v in good.items() if k != "device"}, str(folder)) == ["missing key 'device'"]
    bad = dict(good, experiment="other", commit="HEAD", date="21 Dec", steps=0, tables=[{"csv": "nope.csv"}])
    problems = " ".join(report.manifest_problems(bad, str(folder)))
    for word in ("under 'exp'", "commit", "date", "steps", "nope.csv"):
        assert word in problems


def test_write_manifest_folds_command_txt_and_the_group_config(tmp_path):
    folder = tmp_path / "nav2d_alpha" / "paper_200k_3s_h100"
    (folder / "group").mkdir(parents=True)
    (folder / "command.txt").write_text("python -m experiments.nav2d nav2d_alpha --scale paper\n")
    (folder / "group" / "config.json").write_text(json.dumps({"config": {"preset": "paper", "steps": 200000, "seeds": 3}}))
    m = report.write_manifest(str(folder), "NVIDIA H100 80GB HBM3")
    assert m["experiment"] == "nav2d_alpha" and m["command"] == ["python -m experiments.nav2d nav2d_alpha --scale paper"]
    assert (m["preset"], m["steps"], m["seeds"]) == ("paper", 200000, 3) and not (folder / "command.txt").exists()
    assert report.load_manifest(str(folder)) == m


def test_write_manifest_reads_the_config_of_a_group_its_metrics_name(tmp_path):
    """Groups trained elsewhere (small files copied back from a GPU) are named by metrics.csv's `group`
    column; the manifest's preset, steps and seeds come from the first of them."""
    group = tmp_path / "runs" / "scale_lsd"
    group.mkdir(parents=True)
    (group / "config.json").write_text(json.dumps({"config": {"preset": "paper", "steps": 200000, "seeds": 3}}))
    folder = tmp_path / "nav2d_scale" / "paper_200k_3s_h200"
    folder.mkdir(parents=True)
    (folder / "metrics.csv").write_text(f"tag,group,coverage\nscale_lsd,{group},346\n")
    m = report.write_manifest(str(folder), "NVIDIA H200", ["python -m experiments nav2d_scale --scale paper"])
    assert (m["preset"], m["steps"], m["seeds"]) == ("paper", 200000, 3)


def test_number_formatting_is_stable():
    assert [report.fmt(x) for x in (3, 2.0, 0.123456, 1782.16, 1.5e-05, "020e407", "", None, True)] == [
        "3", "2", "0.1235", "1782", "1.5e-05", "020e407", "", "", "true"]
