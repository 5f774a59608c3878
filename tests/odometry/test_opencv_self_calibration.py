"""The opencv backend's radial-distortion self-calibration, against distortion added to real frames on purpose.

KITTI's rectified frames keep a small residual distortion (the backend finds k1 ≈ +0.018 on the dev frames).
Warping the same frames by a known extra distortion must move the estimate by that amount (to first order the two
radial factors add), and the trajectory must stay as accurate: the truth here is the warp we applied and the
KITTI ground truth, not anything the backend computed.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from citywalker.camera import Intrinsics
from citywalker.odometry import build_backend, evaluate
from citywalker.odometry.base import ClipSpan
from citywalker.trajectory import Trajectory, read_kitti

K = Intrinsics(707.0912, 707.0912, 601.8873, 183.1104)  # calib.txt P0 of the dev frames


def _run(
    kitti07: Path, extra_k1: float, free: tuple[str, ...] = ("k1", "k2", "k3"), k1: float = 0.0
) -> tuple[float | None, Trajectory]:
    """Track all 80 frames, each warped so that a point seen at x is seen at D⁻¹(x) with D of k1 = `extra_k1`
    (≈ adding −extra_k1 to the frames' own k1), calib.txt's focal length given and `free` estimated; returns
    (the clip's k1, None when not estimated, trajectory)."""
    gt = read_kitti(kitti07 / "poses.txt", kitti07 / "times.txt")
    files = sorted((kitti07 / "image_0").glob("*.png"))
    maps = None
    if extra_k1:
        first = cv2.imread(str(files[0]), cv2.IMREAD_GRAYSCALE)
        h, w = first.shape
        maps = cv2.initUndistortRectifyMap(
            K.matrix(), np.array([extra_k1, 0, 0, 0.0]), None, K.matrix(), (w, h), cv2.CV_32FC1
        )

    def frames():
        for t, f in zip(gt.t, files, strict=True):
            img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
            yield t, img if maps is None else cv2.remap(img, *maps, cv2.INTER_LINEAR)

    span = ClipSpan("k07", kitti07, gt.t[0], gt.t[-1], free)
    res = build_backend("opencv").run(frames(), replace(K, k1=k1), span)
    assert len(res.segments) == 1 and len(res.segments[0].t) == 80
    s = res.segments[0]
    k1_found = res.stats["calibration"]["params"].get("k1", {}).get("value")
    return k1_found, Trajectory(s.t, s.poses)


@pytest.mark.slow
def test_added_distortion_is_found_and_the_trajectory_stays_accurate(kitti07):
    gt = read_kitti(kitti07 / "poses.txt", kitti07 / "times.txt")
    k1_own, _ = _run(kitti07, 0.0)
    assert 0.005 < k1_own < 0.03  # the frames' own residual distortion
    k1_warped, traj = _run(kitti07, 0.03)
    assert k1_warped - k1_own == pytest.approx(-0.03, abs=0.006)
    e = evaluate(traj, gt)
    assert e.ate_percent <= 0.25 and e.rpe_rot_mean_deg <= 0.1


def test_distortion_is_what_bends_the_turn(kitti07):
    """With the estimate off, a k1 given by hand is used as it is: k1 = 0 (the calibration file's model) leaves
    the scale drift in the turn, the self-calibrated value removes it."""
    gt = read_kitti(kitti07 / "poses.txt", kitti07 / "times.txt")
    found, without = _run(kitti07, 0.0, free=())
    assert found is None
    _, given = _run(kitti07, 0.0, free=(), k1=0.018)
    e0, e1 = evaluate(without, gt), evaluate(given, gt)
    assert e0.ate_percent > 0.4  # measured 0.66 %
    assert e1.ate_percent <= 0.25 and e1.ate_rmse <= 0.1
