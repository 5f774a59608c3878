import json
from dataclasses import dataclass, field

import numpy as np
import pytest

from citywalker import geometry as g
from citywalker.camera import Intrinsics
from citywalker.config import ConfigError, apply_overrides, load_config, save_config
from citywalker.dataset.format import ClipRecord, Dataset, DatasetError, DatasetWriter, Segment
from citywalker.trajectory import (
    Trajectory,
    TrajectoryFormatError,
    read_kitti,
    read_trajectory,
    read_tum,
    write_tum,
)


def _traj(n=5):
    t = np.arange(n) * 0.2 + 3.0
    poses = np.stack([g.make_pose(g.rotvec_to_rot([0, 0.1 * i, 0]), [i, 0, 2 * i]) for i in range(n)])
    return Trajectory(t, poses)


def test_tum_round_trip(tmp_path):
    tr = _traj()
    write_tum(tmp_path / "a.tum", tr)
    back = read_tum(tmp_path / "a.tum")
    np.testing.assert_allclose(back.t, tr.t)
    np.testing.assert_allclose(back.poses, tr.poses, atol=1e-7)
    assert read_trajectory(tmp_path / "a.tum").poses.shape == (5, 4, 4)


def test_tum_errors_name_file_and_line(tmp_path):
    p = tmp_path / "bad.tum"
    p.write_text("0 0 0 0 0 0 0 1\n1 0 0 nan 0 0 0 1\n")
    with pytest.raises(TrajectoryFormatError, match=r"bad.tum:2: NaN"):
        read_tum(p)
    p.write_text("0 0 0\n")
    with pytest.raises(TrajectoryFormatError, match=r"bad.tum:1: expected 8"):
        read_tum(p)


def test_kitti_reader(kitti07):
    tr = read_kitti(kitti07 / "poses.txt", kitti07 / "times.txt")
    assert len(tr) == 80
    assert 35 < tr.path_length() < 41


@dataclass
class Inner:
    lr: float = 1e-3
    name: str = "a"


@dataclass
class Outer:
    inner: Inner = field(default_factory=Inner)
    steps: int = 10
    sizes: tuple[int, int] = (3, 4)

    def validate(self):
        if self.steps <= 0:
            raise ValueError("steps must be positive")


def test_config_round_trip_and_errors(tmp_path):
    cfg = load_config(Outer, overrides=["inner.lr=0.5", "steps=3"])
    assert cfg.inner.lr == 0.5 and cfg.steps == 3
    save_config(cfg, tmp_path / "c.yaml")
    assert load_config(Outer, tmp_path / "c.yaml") == cfg
    (tmp_path / "bad.yaml").write_text("inner: {lrr: 1}\n")
    with pytest.raises(ConfigError, match=r"bad.yaml.*unknown key.*lrr"):
        load_config(Outer, tmp_path / "bad.yaml")
    (tmp_path / "bad.yaml").write_text("steps: 'x'\n")
    with pytest.raises(ConfigError, match="steps: expected an integer"):
        load_config(Outer, tmp_path / "bad.yaml")
    (tmp_path / "bad.yaml").write_text("steps: -1\n")
    with pytest.raises(ConfigError, match="steps must be positive"):
        load_config(Outer, tmp_path / "bad.yaml")
    assert apply_overrides({"a": {"b": 1}}, ["a.c=[1, 2]"]) == {"a": {"b": 1, "c": [1, 2]}}


def test_dataset_round_trip(tmp_path):
    w = DatasetWriter(tmp_path / "ds")
    rec = ClipRecord("v0_000", "video.mp4", 0.0, 120.0, 640, 360, 30.0, Intrinsics.default_for(640, 360))
    assert not w.is_done("v0_000")
    w.write_clip(rec, _traj(), {"backend": "opencv", "segments": [{"start": 0, "stop": 3}, {"start": 3, "stop": 5}]})
    w.write_clip(ClipRecord("v1_000", "bad.mp4", 0, 0, 0, 0, 0, status="failed", error="no video stream"))
    assert w.is_done("v0_000") and w.is_done("v1_000")
    ds = Dataset(tmp_path / "ds")
    assert [r.id for r in ds.records()] == ["v0_000"]
    assert ds.record("v1_000").error == "no video stream"
    assert ds.record("v0_000").intrinsics.fx == pytest.approx(410.0)
    assert ds.segments("v0_000") == [Segment(0, 3), Segment(3, 5)]
    assert [len(t) for t in ds.segment_trajectories("v0_000")] == [3, 2]
    assert ds.source_path("v0_000") == tmp_path / "ds" / "video.mp4"


def test_dataset_refuses_unknown_version(tmp_path):
    DatasetWriter(tmp_path)
    info = json.loads((tmp_path / "dataset.json").read_text())
    info["format_version"] = 99
    (tmp_path / "dataset.json").write_text(json.dumps(info))
    with pytest.raises(DatasetError, match="format version 99 is not supported"):
        Dataset(tmp_path)
    with pytest.raises(DatasetError, match="missing"):
        Dataset(tmp_path / "nope")


def test_nearest_rows_by_hand():
    from citywalker.trajectory import nearest_rows

    times = np.array([0.0, 1.0, 2.0, 4.0])
    want = np.array([-1.0, 0.4, 0.5, 0.6, 3.0, 3.1, 9.0])
    assert nearest_rows(times, want).tolist() == [0, 0, 0, 1, 2, 3, 3]  # a tie takes the earlier row
