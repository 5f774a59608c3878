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


@pytest.mark.slow
def test_a_lens_whose_k2_cancels_k1_at_the_edges_is_found(kitti07):
    """Fisheye-like lenses pair a negative k1 with a positive k2 that undoes much of it towards the image edges,
    so k1 alone is not significant: the pair is tried together. The frames are seen through the lens k1 = −0.10,
    k2 = +0.13 exactly (each output pixel samples the frame at its undistorted position); their own residual
    k1 ≈ +0.018 adds to the first term. Without the pair the estimate stayed at k1 = 0 and ATE 1.29 %."""
    gt = read_kitti(kitti07 / "poses.txt", kitti07 / "times.txt")
    files = sorted((kitti07 / "image_0").glob("*.png"))
    h, w = cv2.imread(str(files[0]), cv2.IMREAD_GRAYSCALE).shape
    lens = replace(K, k1=-0.10, k2=0.13)
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    at = lens.undistort_pixels(np.c_[xs.ravel(), ys.ravel()]).astype(np.float32)
    mx, my = at[:, 0].reshape(h, w), at[:, 1].reshape(h, w)
    frames = (
        (t, cv2.remap(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE), mx, my, cv2.INTER_LINEAR))
        for t, f in zip(gt.t, files, strict=True)
    )
    res = build_backend("opencv").run(frames, K, ClipSpan("k07", kitti07, gt.t[0], gt.t[-1], ("k1", "k2", "k3")))
    params = res.stats["calibration"]["params"]
    assert params["k1"]["origin"] == "estimated" and params["k2"]["origin"] == "estimated"
    assert params["k1"]["value"] == pytest.approx(-0.10 + 0.018, abs=0.02)
    assert params["k2"]["value"] == pytest.approx(0.13, abs=0.03)
    (s,) = res.segments
    assert len(s.t) == 80 and evaluate(Trajectory(s.t, s.poses), gt).ate_percent <= 0.25
