"""Recording jobs end to end: files another stage reads (the labeller's probe, the dataset reader)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from citywalker.cli import main
from citywalker.dataset.format import Dataset
from citywalker.sim import CameraConfig
from citywalker.sim.camera import CAMERA_CLASSES, intrinsics_of
from citywalker.trajectory import read_tum
from citywalker.video.source import probe, read_intrinsics_json


@pytest.mark.slow
def test_record_walks_writes_a_video_the_labeller_reads(tmp_path):
    out = tmp_path / "walks"
    args = ["sim", "record-walks", "--out", str(out), "--hours", str(4 / 3600), "--clip-minutes", "0.1"]
    assert main([*args, "--width", "320", "--height", "180", "--seed", "3"]) == 0
    stem = "walk_3_0000"
    info = probe(out / "videos" / f"{stem}.mp4")
    assert (info.width, info.height) == (320, 180) and abs(info.fps - 30) < 1e-6
    k = json.loads((out / "videos" / f"{stem}.intrinsics.json").read_text())
    assert k["fx"] == pytest.approx(410.0 * 320 / 640) and k["cx"] == 160.0
    assert info.intrinsics is not None and info.intrinsics.fx == pytest.approx(k["fx"])
    gt = read_tum(out / "gt" / f"{stem}.tum")
    rows = [json.loads(x) for x in (out / "annotations" / f"{stem}.jsonl").read_text().splitlines()]
    assert len(gt) == len(rows) == 120
    assert np.allclose(gt.t, np.arange(120) / 30.0) and [r["t"] for r in rows] == pytest.approx(list(gt.t))
    heights = gt.positions[:, 2]
    assert 1.5 < heights.mean() < 1.95 and heights.std() > 0.003  # eye height with head bob
    assert gt.path_length() > 2.0
    assert main([*args, "--width", "320", "--height", "180", "--seed", "3"]) == 0  # resumes: nothing to redo


@pytest.mark.slow
def test_hidden_cameras_leave_only_the_truth_in_gt(tmp_path):
    """Cameras drawn per video from the classes cycled over them; with --hide-intrinsics the labeller finds no
    sidecar, and gt/ holds the camera the frames were drawn with (the one its class drew, through
    `intrinsics_of`)."""
    out = tmp_path / "walks"
    args = ["sim", "record-walks", "--out", str(out), "--hours", str(2 / 3600), "--clip-minutes", str(1 / 60)]
    args += ["--width", "160", "--height", "96", "--cameras", "fisheye", "normal", "--hide-intrinsics"]
    assert main([*args, "--motion-blur", "0.5"]) == 0
    for stem, kind in (("walk_0_0000", "fisheye"), ("walk_0_0001", "normal")):
        assert not (out / "videos" / f"{stem}.intrinsics.json").exists()
        assert probe(out / "videos" / f"{stem}.mp4").intrinsics is None
        cam = json.loads((out / "meta" / f"{stem}.json").read_text())["camera"]
        assert cam["class"] == kind
        fov, k1s, _ = CAMERA_CLASSES[kind]
        drawn = intrinsics_of(CameraConfig(160, 96, cam["hfov_deg"], k1=cam["k1"], k2=cam["k2"]))
        truth, _ = read_intrinsics_json(out / "gt" / f"{stem}.intrinsics.json")
        assert truth == drawn and fov[0] <= cam["hfov_deg"] <= fov[1] and k1s[0] <= truth.k1 <= k1s[1]
    assert main(args) == 0  # resumes without the sidecars: nothing to redo
    assert main([*args[:-4], "--cameras", "tele"]) == 2  # an unknown class is a user error


@pytest.mark.slow
def test_record_expert_writes_a_dataset(tmp_path):
    out = tmp_path / "expert"
    argv = ["sim", "record-expert", "--out", str(out), "--clips", "1", "--splits", "test=1"]
    assert main([*argv, "--width", "160", "--height", "96", "--fps", "5"]) == 0
    ds = Dataset(out)
    assert ds.info.kind == "expert" and ds.info.geo_reference is not None and ds.info.pose_rate_hz == 5.0
    (rec,) = ds.records()
    assert rec.split == "test" and rec.kind == "expert" and ds.source_path(rec.id).exists()
    poses, gt = ds.poses(rec.id), ds.gt(rec.id)
    assert np.allclose(np.diff(poses.t), 0.2) and 0.4 < poses.positions[:, 2].mean() < 0.7
    gps = ds.path("gps", rec.id).read_text().splitlines()
    assert gps[0] == "t,lat,lon,accuracy" and len(gps) > 10
    ann = [json.loads(x) for x in ds.path("annotations", rec.id).read_text().splitlines()]
    assert [a["t"] for a in ann] == pytest.approx(list(poses.t))
    assert gt is not None and len(gt) >= len(poses)
