"""The reference's teleop format, read from small files made by hand, converted and sampled."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from citywalker.dataset.format import Dataset, DatasetError
from citywalker.dataset.samples import SampleConfig, SampleIndex, build_eval_set
from citywalker.dataset.teleop import import_teleop, read_teleop_trajectory
from citywalker.geometry import GeoReference
from citywalker.training.data import SampleDataset

REF = GeoReference(40.6943, -73.9867)


def write_teleop(root, number: int, n: int = 30, gps_yaw: float = 0.4, flags=None):
    """A LiDAR walk: 10 m north (forward = −x of the LiDAR), then a right turn and east; 1 m per record.

    The LiDAR world frame is yawed by `gps_yaw` against east/north. Images forward_{100 + 2k}.jpg.
    """
    (root / "pose_label").mkdir(parents=True, exist_ok=True)
    img_dir = root / "obs" / f"traj_{number:02d}"
    img_dir.mkdir(parents=True, exist_ok=True)
    lines = []
    rng = np.random.default_rng(number)
    flags = rng.integers(0, 2, size=(n, 6)) if flags is None else flags
    for k in range(n):
        pos = np.array([0.0, float(k), 0.0]) if k <= 10 else np.array([k - 10.0, 10.0, 0.0])
        yaw = -math.pi / 2 if k <= 10 else math.pi  # forward −x → world +y, then world +x
        c, s = math.cos(gps_yaw), math.sin(gps_yaw)
        lat, lon = REF.to_latlon(np.array([c * pos[0] - s * pos[1], s * pos[0] + c * pos[1]]))
        lines.append(f"{1700000000 + k}.0, {lat:.10f}, {lon:.10f}, 4.0, 10.0, 0.0")
        lines.append(f"{k}, {pos[0]}, {pos[1]}, {pos[2]}, 0.0, 0.0, {yaw}, {100 + 2 * k}")
        lines.append(", ".join(str(int(v)) for v in flags[k]))
        img = np.zeros((40, 40, 3), dtype=np.uint8)
        img[:] = (k * 8 % 256, 50, 200 - k * 5 % 200)
        cv2.imwrite(str(img_dir / f"forward_{100 + 2 * k:04d}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 100])
    (root / "pose_label" / f"pose_traj_{number:02d}.txt").write_text("\n".join(lines) + "\n")
    return flags


def test_reader_parses_the_three_line_records(tmp_path):
    flags = write_teleop(tmp_path, 3, n=12)
    tr = read_teleop_trajectory(tmp_path / "pose_label" / "pose_traj_03.txt")
    assert len(tr) == 12 and tr.number == 3 and tr.img_idx[:3].tolist() == [100, 102, 104]
    np.testing.assert_array_equal(tr.flags, flags.astype(bool))
    # camera axes: forward (z) = LiDAR −x = world +y at the start; right (x) = world +x; down (y) = world −z
    cam = tr.camera_poses()[0, :3, :3]
    np.testing.assert_allclose(cam, [[1, 0, 0], [0, 0, 1], [0, -1, 0]], atol=1e-12)
    # our order: Turn, Crossing, Detour, Proximity, Crowd, Other ← crowd, close_by, turn, mismatch, crossing, other
    row = np.array([[1, 0, 0, 1, 0, 0]], dtype=bool)
    tr.flags = row
    assert tr.flags_ours().tolist() == [[False, False, True, False, True, False]]


@pytest.mark.parametrize(
    "text,msg",
    [
        ("1, 40.0, -73.0, 4, 10\n0 0 0 0 0 0 0 1\n0,0,0,0,0,0\n1, 40.0\n", "lines; expected three"),
        ("1, 40.0, -73.0, 4, 10\n0 0 0 0 0 0 1\n0,0,0,0,0,0\n", "pose line"),
        ("1, 40.0, -73.0, 4, 10\n0 0 0 0 0 0 0 1\n0,0,2,0,0,0\n", "flags must be 0 or 1"),
        ("1, 40.0, x, 4, 10\n0 0 0 0 0 0 0 1\n0,0,0,0,0,0\n", "not a number"),
    ],
)
def test_reader_errors_name_the_file_and_line(tmp_path, text, msg):
    p = tmp_path / "pose_traj_01.txt"
    p.write_text(text)
    with pytest.raises(DatasetError, match=msg) as e:
        read_teleop_trajectory(p)
    assert "pose_traj_01.txt" in str(e.value)


def test_import_then_samples_flags_and_frames(tmp_path):
    src = tmp_path / "teleop"
    flags = {n: write_teleop(src, n) for n in (1, 9, 12)}
    out = tmp_path / "ds"
    summary = import_teleop(src, out)
    assert summary.startswith("3 trajectories (1 train, 1 val, 1 test), 90 records")
    assert import_teleop(src, out) == summary  # resumable: a second run redoes nothing
    ds = Dataset(out)
    assert [(r.id, r.split) for r in ds.records()] == [("traj_01", "train"), ("traj_09", "val"), ("traj_12", "test")]
    # targets and actions from the LiDAR poses: straight ahead, then the right turn at 10 m
    idx = SampleIndex.build(ds, "test", SampleConfig(noise_std=0, stride=1))
    s = idx.draw(4, np.random.default_rng(0))  # current record 8
    assert s.t == 8 and s.step_length == pytest.approx(1.0)
    np.testing.assert_allclose(s.waypoints, [[0, 1], [0, 2], [1, 2], [2, 2], [3, 2]], atol=1e-6)
    # the reference's evaluation: GPS history with the heading of the last two fixes, every record
    cfg = SampleConfig(history_source="gps", gps_heading="fixes", stride=1)
    es = build_eval_set(ds, "test", seed=0, config=cfg)
    assert es.flag_source and es.flags is not None and len(es) == 30 - 4 - 11
    for i in range(len(es)):
        t = int(es.t[i])
        want = flags[12][t][[2, 4, 3, 1, 0, 5]].astype(bool)  # the current record's flags, our order
        np.testing.assert_array_equal(es.flags[i], want)
    quiet = build_eval_set(
        ds, "test", seed=0, config=SampleConfig(history_source="gps", gps_heading="fixes", stride=1, noise_std=0)
    )
    np.testing.assert_allclose(quiet.coords[0, :5], [[0, -4], [0, -3], [0, -2], [0, -1], [0, 0]], atol=1e-3)
    # the frames of a sample are the records' images, found through citywalker.video
    item = SampleDataset(ds, es, inputs="frames")[0]
    rows = es.obs_rows[0]
    want = (
        np.stack(
            [cv2.imread(str(src / "obs" / "traj_12" / f"forward_{100 + 2 * r:04d}.jpg"))[..., ::-1] for r in rows]
        ).transpose(0, 3, 1, 2)
        / 255.0
    )
    np.testing.assert_allclose(item["frames"].numpy(), want, atol=1e-6)
