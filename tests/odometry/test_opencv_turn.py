"""A camera that only turns (a walker standing at a light, looking around), seen through a lens the labeller is
not told about: every frame is posed, by its rotation alone, and the turn self-calibrates the lens.

The truth is constructed from a real frame: KITTI-07's first image (calib.txt's pinhole camera) resampled as a
barrel lens (f 380 px, k1 −0.20, k2 +0.05) would see it after known rotations (yaw ±4°, pitch ±0.8°). A pure
rotation maps a pinhole image to another exactly, whatever the depths, so these frames are what a camera turning
on the spot sees; each has its own sensor noise.
"""

from __future__ import annotations

import cv2
import numpy as np

from citywalker.camera import Intrinsics
from citywalker.geometry import rot_angle_deg, rotvec_to_rot
from citywalker.odometry import build_backend
from citywalker.odometry.base import ClipSpan

LENS = Intrinsics(380.0, 380.0, 220.0, 80.0, k1=-0.20, k2=0.05)
SIZE = (440, 160)
K_SRC = np.array([[707.0912, 0, 601.8873], [0, 707.0912, 183.1104], [0, 0, 1]])  # calib.txt P0


def _turning(kitti07) -> tuple[list[tuple[float, np.ndarray]], list[np.ndarray]]:
    src = cv2.imread(str(kitti07 / "image_0" / "000000.png"), cv2.IMREAD_GRAYSCALE)
    w, h = SIZE
    cols, rows = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rays = np.hstack([LENS.pixels_to_normalised(np.stack([cols.ravel(), rows.ravel()], 1)), np.ones((w * h, 1))])
    rng = np.random.default_rng(0)
    frames, rotations = [], []
    for i in range(40):  # 8 s at 5 Hz
        t = 0.2 * i
        r = rotvec_to_rot(np.radians([0.8 * np.sin(2 * np.pi * t / 3), 4.0 * np.sin(2 * np.pi * t / 4), 0.0]))
        uv = (rays @ r) @ K_SRC.T  # world-to-camera r: the ray in the first frame's camera is rᵀ·ray
        uv = (uv[:, :2] / uv[:, 2:]).astype(np.float32)
        img = cv2.remap(src, uv[:, 0].reshape(h, w), uv[:, 1].reshape(h, w), cv2.INTER_LINEAR)
        frames.append((t, np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)))
        rotations.append(r)
    return frames, rotations


def test_a_camera_turning_on_the_spot_is_posed_and_calibrated_by_its_rotation(kitti07):
    frames, truth = _turning(kitti07)
    span = ClipSpan("turn", kitti07, 0.0, frames[-1][0], ("f", "k1", "k2"))
    res = build_backend("opencv").run(iter(frames), Intrinsics.default_for(*SIZE), span)
    assert [s.end_reason for s in res.segments] == ["standing"] and len(res.segments[0].t) == len(frames)
    seg = res.segments[0]
    assert np.abs(seg.poses[:, :3, 3]).max() == 0.0
    # orientation relative to the first frame, against the constructed turn (camera-to-world → world-to-camera)
    est = np.transpose(seg.poses[:, :3, :3], (0, 2, 1))
    err = rot_angle_deg(np.einsum("nij,nkj->nik", est, np.array(truth)))  # R_est · R_trueᵀ
    assert err.max() < 0.3  # the turn is ±4°
    cal = res.stats["calibration"]["params"]
    assert cal["f"]["origin"] == "estimated" and abs(cal["f"]["value"] / LENS.fx - 1) < 0.05
    assert abs(cal["k1"]["value"] - LENS.k1) < 0.05
