"""The experiments: points and video selection worked by hand, and the smallest data-scaling sweep end to end
(record → label → features → two zero-shot models → offline scores, closed loop, floors, table, plot), resumed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from citywalker.cli import main
from citywalker.config import ConfigError
from citywalker.experiments.plan import ABLATIONS, ExperimentPlan, videos_for


def test_points_of_each_kind():
    scale = ExperimentPlan(kind="scale", hours=(0.25, 1.0), seeds=(0, 1))
    assert [p.name for p in scale.points()] == ["h0.25-s0", "h1-s0", "h0.25-s1", "h1-s1"]
    assert scale.recording() == (1.0, 0.0)  # the largest amount, walking only
    mix = ExperimentPlan(kind="mix", hours=(0.5,), seeds=(3,))
    assert [(p.mix, p.hours) for p in mix.points()] == [("walk", 0.5), ("drive", 0.5), ("both", 0.5)]
    assert mix.recording() == (1.0, 0.5)  # 0.5 h of each kind
    size = ExperimentPlan(kind="size", hours=(0.5,), seeds=(0,), sizes=((64, 2), (256, 4)))
    assert [(p.width, p.depth) for p in size.points()] == [(64, 2), (256, 4)]
    abl = ExperimentPlan(kind="ablation", hours=(0.5,), seeds=(0,), ablations=("context-3", "no-feature-loss"))
    rows = abl.points()
    assert [p.ablation for p in rows] == ["", "context-3", "no-feature-loss"] and rows[1].context == 3
    assert rows[2].overrides == ABLATIONS["no-feature-loss"][1]
    with pytest.raises(ConfigError, match="unknown ablation"):
        ExperimentPlan(kind="ablation", ablations=("more-data",)).validate()


def test_videos_for_takes_the_first_videos_of_a_kind_until_the_hours_are_covered():
    durations = {"walk_0_0000": 600.0, "drive_0_0001": 600.0, "walk_0_0002": 600.0, "walk_0_0003": 300.0}
    assert videos_for(600 / 3600, "walk", durations) == ["walk_0_0000"]
    assert videos_for(1000 / 3600, "walk", durations) == ["walk_0_0000", "walk_0_0002"]
    assert videos_for(1200 / 3600, "both", durations) == ["walk_0_0000", "drive_0_0001"]
    with pytest.raises(ConfigError, match="only 0.167 h of drive video"):
        videos_for(0.5, "drive", durations)


TINY = [
    "--scale", "tiny", "--hours", "0.005", "0.01", "--seeds", "0", "--epochs", "1", "--workers", "2",
    "--set", "base.video.clip_minutes=0.3", "--set", "base.expert.train_clips=1", "--set", "base.expert.test_clips=1",
    "--set", "base.closed_loop.scenarios=[forward]", "--set", "base.closed_loop.gps_sigma_m=[0.0]",
    "--set", "base.closed_loop.max_time_s=4", "--set", "base.train.encoder=tiny", "--no-progress",
]  # fmt: skip


@pytest.mark.slow
def test_the_smallest_sweep_end_to_end_and_resumed(tmp_path, capsys):
    out = tmp_path / "scale"
    assert main(["experiment", "scale", *TINY, "--out", str(out)]) == 0
    report = json.loads((out / "points.json").read_text())
    points = {r["point"]["name"]: r for r in report["points"]}
    assert set(points) == {"h0.005-s0", "h0.01-s0"}
    for r in points.values():
        mean = r["offline"]["zero-shot"]["Mean"]["maoe"]
        assert 0.0 <= mean <= 180.0 and r["samples"] > 0
        assert set(r["offline"]) == {"zero-shot", "constant velocity", "straight to target"}
        assert set(r["closed_loop"]) == {"0"} and r["times"]["pretrain"]["seconds"] > 0
    # the larger amount trains on the smaller one's videos and more: its view lists more clips
    small = (out / "views" / "walk-0.005h" / "clips.jsonl").read_text().splitlines()
    large = (out / "views" / "walk-0.01h" / "clips.jsonl").read_text().splitlines()
    assert set(small) < set(large)
    table = (out / "scale.md").read_text()
    assert "| 0.005 h |" in table and "| floor: straight to target |" in table and "| record |" in table
    assert (out / "scale.png").stat().st_size > 5_000
    assert set(report["costs"]) >= {"record", "label", "features", "pretrain", "closed_loop"}
    capsys.readouterr()
    written = {p: p.stat().st_mtime_ns for p in (out / "points").rglob("result.json")}
    assert main(["experiment", "scale", *TINY, "--out", str(out)]) == 0  # everything done: nothing is redone
    assert {p: p.stat().st_mtime_ns for p in (out / "points").rglob("result.json")} == written
    assert capsys.readouterr().out.count("skipped") == 3  # the data stages
    # a point whose result was lost is scored again from its finished training, which keeps its cost
    first = points["h0.01-s0"]["times"]["pretrain"]["seconds"]
    (out / "points" / "h0.01-s0" / "result.json").unlink()
    assert main(["experiment", "scale", *TINY, "--out", str(out)]) == 0
    again = json.loads((out / "points" / "h0.01-s0" / "result.json").read_text())
    assert again["times"]["pretrain"]["seconds"] >= first
    assert main(["experiment", "scale", *TINY, "--epochs", "2", "--out", str(out)]) == 2  # other settings: refused
    assert "another --out" in capsys.readouterr().err
    # the true-labels ablation trains on the same rows (frames, features) with the recorder's true poses as labels
    from citywalker.dataset.format import Dataset
    from citywalker.experiments.data import data_context, training_view
    from citywalker.experiments.plan import Point
    from citywalker.trajectory import read_tum

    ctx = data_context(ExperimentPlan(data_dir=str(out / "data")), out)
    view = training_view(ctx, Point("t", 0.01, "walk", 0, 32, 1, ablation="true-labels"), tmp_path)
    assert (view / "features").is_symlink() and not (view / "poses").is_symlink()
    for rec in Dataset(view).records(status="ok"):
        mine = read_tum(view / "poses" / f"{rec.id}.tum")
        vo = read_tum(out / "data" / "web-1hz" / "poses" / f"{rec.id}.tum")
        gt = read_tum(out / "data" / "walks" / "gt" / f"{Path(rec.source).stem}.tum")
        assert np.array_equal(mine.t, vo.t)
        for t, pose in zip(mine.t, mine.poses, strict=True):
            assert np.allclose(pose, gt.poses[np.argmin(np.abs(gt.t - t))], atol=1e-6)
