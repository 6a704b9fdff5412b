"""The rooms' experiments (hazard_room_pareto, push_room_box_coverage): which groups they train, how
rows are labelled and aggregated, what files they write, and that every scale's configs are valid.

Training itself is replaced by a fake `train_eval` here: a real MJX room run is covered by
tests/test_rooms_train.py, and six MJX compiles would cost CI many minutes."""
import csv

import pytest

from envs_mjx.rooms.room import ROBOTS
from experiments import rooms
from hasd_jax import metrics


def _fake_train_eval(calls):
    """Rows shaped like experiments.common.train_eval's: coverage falls and alignment rises with alpha."""
    def fake(out, tag, cfg, alphas=None):
        calls.append((cfg.env, cfg.method, tag, cfg))
        run_alphas = cfg.alpha_set if cfg.method == "ahasd" else cfg.run_alphas
        rows = []
        for seed in range(cfg.seeds):
            for a in run_alphas:
                rows.append({"tag": tag, "run": f"s{seed}", "method": cfg.method, "env": cfg.env, "seed": seed,
                             "steps": cfg.steps, "alpha": float(a), "coverage": int(100 - 50 * a + seed),
                             "coverage_norm": 1.0 - 0.5 * a - 0.01 * seed, "alignment": 0.0,
                             "alignment_norm": 0.5 + 0.4 * a + (0.05 if cfg.method == "smerl_pbrl" else 0.0),
                             "hazard_rate": 0.0, "skills_in_hazard": 0.0, "group": out})
        return rows
    return fake


def _csv(path):
    return list(csv.DictReader(open(path)))


def test_hazard_room_pareto_trains_lsd_with_hasd_and_smerl_pbrl_on_point_only(monkeypatch, tmp_path):
    calls = []
    monkeypatch.setattr(rooms, "train_eval", _fake_train_eval(calls))
    res = tmp_path / "res"
    assert rooms.main(["hazard_room_pareto", "--scale", "smoke", "--robots", "point,car", "--seeds", "2",
                       "--results", str(res), "--runs", str(tmp_path / "runs")]) == 0
    trained = [(env, method) for env, method, _, _ in calls]
    assert trained == [("hazard_room_point", "hasd"), ("hazard_room_point", "ahasd"),
                       ("hazard_room_point", "smerl_pbrl"), ("hazard_room_car", "hasd"), ("hazard_room_car", "ahasd")]
    assert all(cfg.run_alphas == (0.0, rooms.HASD_ALPHA) for _, m, _, cfg in calls if m == "hasd")
    rows = _csv(res / "metrics.csv")
    point = [r for r in rows if r["robot"] == "point"]
    assert {r["label"] for r in point} == {"lsd", "hasd", "smerl_pbrl"} | {f"a-HaSD {a:g}" for a in (0, 0.1, 0.2, 0.5, 1)}
    assert all(float(r["alpha"]) == 0.0 for r in rows if r["method"] == "lsd")  # LSD = the alpha-0 HaSD run
    hv = _csv(res / "hypervolume.csv")
    assert [(h["robot"], h["seed"]) for h in hv] == [("point", "0"), ("point", "1"), ("car", "0"), ("car", "1")]
    for h in hv:  # each is the exact hypervolume of that robot-seed's points
        pts = [(float(r["alignment_norm"]), float(r["coverage_norm"])) for r in rows
               if r["robot"] == h["robot"] and r["seed"] == h["seed"]]
        assert float(h["hypervolume"]) == pytest.approx(metrics.hypervolume_2d(pts))
    assert float(hv[0]["hypervolume"]) > float(hv[2]["hypervolume"])  # SMERL+PbRL's points extend Point's front
    assert (res / "figure.png").stat().st_size > 0 and (res / "command.txt").read_text().startswith("python -m")


def test_push_room_box_coverage_summarises_lsd_and_hasd_over_seeds(monkeypatch, tmp_path):
    calls = []
    monkeypatch.setattr(rooms, "train_eval", _fake_train_eval(calls))
    res = tmp_path / "res"
    assert rooms.main(["push_room_box_coverage", "--scale", "smoke", "--seeds", "3",
                       "--results", str(res), "--runs", str(tmp_path / "runs")]) == 0
    assert [(env, m) for env, m, _, _ in calls] == [("push_room_point", "hasd")]  # smoke: Point only
    summary = {(s["robot"], s["method"]): s for s in _csv(res / "box_coverage.csv")}
    lsd, hasd = summary[("point", "lsd")], summary[("point", "hasd")]
    assert (float(lsd["box_coverage_min"]), float(lsd["box_coverage_mean"]), float(lsd["box_coverage_max"])) == (100, 101, 102)
    assert float(hasd["box_coverage_mean"]) == pytest.approx(100 - 50 * rooms.HASD_ALPHA + 1)
    assert int(hasd["seeds"]) == 3
    assert (res / "figure.png").stat().st_size > 0


@pytest.mark.parametrize("scale", ["smoke", "quick", "fast", "paper"])
def test_every_room_config_of_every_scale_is_valid(scale):
    """The feedback schedule fits each room's episode length at every scale (make_config checks it)."""
    for robot in ROBOTS:
        for room in ("hazard_room", "push_room"):
            for method in ("hasd", "ahasd", "smerl_pbrl"):
                cfg = rooms.room_config(scale, f"{room}_{robot}", method, 1)
                assert cfg.steps > cfg.feedback.start


def test_unknown_robot_is_one_error_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        rooms.main(["hazard_room_pareto", "--robots", "point,spider", "--results", str(tmp_path / "r")])
    assert e.value.code == 2 and "unknown robot 'spider'" in capsys.readouterr().err
