"""benchmarks/time_to_quality: known answers on hand-written learning curves, and bad input."""
import json
import os

import pytest

from benchmarks import time_to_quality as ttq


def write_run(group, run, lines):
    os.makedirs(os.path.join(group, run), exist_ok=True)
    with open(os.path.join(group, run, "metrics.jsonl"), "w") as f:
        for step, s, cov, al in lines:
            f.write(json.dumps({"step": step, "train_s": s, "curve_coverage": cov, "curve_alignment_norm": al}) + "\n")
        f.write('{"step": 9')  # a last line cut by a kill is ignored


def test_time_to_quality_known_answer(tmp_path):
    paper, fast = str(tmp_path / "paper"), str(tmp_path / "fast")
    # the reference reaches 90 % of its final coverage (300) at 60 s; fast at 20 s: 3x
    write_run(paper, "s0_a0", [(100, 30, 200, 0.9), (200, 60, 280, 0.9), (300, 90, 300, 0.92)])
    # fast's coverage gets there at 10 s, but its alignment only at 20 s
    write_run(fast, "s0_a0", [(100, 10, 290, 0.5), (200, 20, 310, 0.85), (300, 30, 320, 0.9)])
    write_run(fast, "s0_a0.2", [(100, 10, 50, 0.9)])  # not in the reference: no row
    curves, rows = ttq.compare({"paper": paper, "fast": fast}, "paper", tolerance=0.1)
    assert len(curves) == 7
    by = {r["group"]: r for r in rows}
    assert set(by) == {"paper", "fast"}
    assert by["paper"]["reached_train_s"] == 60 and by["paper"]["speedup_vs_reference"] == 1.0
    assert by["fast"]["reached_train_s"] == 20 and by["fast"]["speedup_vs_reference"] == pytest.approx(3.0)
    assert by["fast"]["target_coverage"] == 300 and by["fast"]["final_coverage"] == 320


def test_never_reached_and_cli(tmp_path, capsys):
    paper, slow = str(tmp_path / "paper"), str(tmp_path / "slow")
    write_run(paper, "s0", [(100, 30, 300, 0.9)])
    write_run(slow, "s0", [(100, 30, 100, 0.9), (200, 60, 200, 0.95)])
    out = str(tmp_path / "out")
    assert ttq.main(["--groups", f"paper={paper}", f"slow={slow}", "--reference", "paper", "--out", out]) == 0
    rows = [json.loads(l) for l in capsys.readouterr().out.splitlines()]
    slow_row = next(r for r in rows if r["group"] == "slow")
    assert slow_row["reached_train_s"] is None and slow_row["speedup_vs_reference"] is None
    for f in ("curves.csv", "time_to_quality.csv", "curves.png"):
        assert os.path.isfile(os.path.join(out, f))


def test_bad_input_is_one_error_line(tmp_path, capsys):
    empty = tmp_path / "g" / "s0"
    empty.mkdir(parents=True)
    (empty / "metrics.jsonl").write_text('{"step": 1, "sps": 3}\n')  # trained without curve_skills
    assert ttq.main(["--groups", f"g={tmp_path / 'g'}", "--reference", "g", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "curve_skills" in err[0]
    assert ttq.main(["--groups", f"g={tmp_path / 'g'}", "--reference", "nope", "--out", str(tmp_path / "o")]) == 2
    assert "reference" in capsys.readouterr().err


def test_compile_seconds_are_reported_beside_training_seconds(tmp_path):
    """train_s leaves the compiles out; each row carries the run's compile_s (0 where a run logged none)."""
    paper, fast = str(tmp_path / "paper"), str(tmp_path / "fast")
    write_run(paper, "s0", [(100, 30, 300, 0.9)])
    os.makedirs(os.path.join(fast, "s0"))
    with open(os.path.join(fast, "s0", "metrics.jsonl"), "w") as f:
        for step, s in ((100, 5), (200, 10)):
            f.write(json.dumps({"step": step, "train_s": s, "compile_s": 70.0, "curve_coverage": 300,
                                "curve_alignment_norm": 0.9}) + "\n")
    curves, rows = ttq.compare({"paper": paper, "fast": fast}, "paper")
    by = {r["group"]: r for r in rows}
    assert by["fast"]["reached_train_s"] == 5 and by["fast"]["compile_s"] == 70.0
    assert by["fast"]["speedup_vs_reference"] == pytest.approx(6.0) and by["paper"]["compile_s"] == 0.0
    assert {c["compile_s"] for c in curves if c["group"] == "fast"} == {70.0}
