"""Frames before the opencv backend could initialise: a camera that stands still at the start of a clip (a walker
waiting at a light) is posed too, once the walk gives the parallax to start from.

The truth is KITTI-07's ground truth: the dev sequence with its first frame held for 4 s (40 copies, each with its
own sensor noise) before the car drives off, so every held frame's true pose is the first frame's.
"""

from __future__ import annotations

import cv2
import numpy as np

from citywalker.camera import Intrinsics
from citywalker.geometry import rot_angle_deg
from citywalker.odometry import build_backend, evaluate
from citywalker.odometry.base import ClipSpan
from citywalker.odometry.opencv_vo import OpenCVVOConfig
from citywalker.trajectory import Trajectory, read_kitti

K = Intrinsics(707.0912, 707.0912, 601.8873, 183.1104, k1=0.018)  # calib.txt P0, the frames' residual k1
HELD = 40  # more than `max_init_frames`: the first attempt to initialise is given up while the camera stands


def _held_start(kitti07) -> tuple[list[tuple[float, np.ndarray]], Trajectory]:
    gt = read_kitti(kitti07 / "poses.txt", kitti07 / "times.txt")
    files = sorted((kitti07 / "image_0").glob("*.png"))
    rng = np.random.default_rng(0)
    first = cv2.imread(str(files[0]), cv2.IMREAD_GRAYSCALE).astype(np.float32)
    frames = [(0.1 * i, np.clip(first + rng.normal(0, 2.0, first.shape), 0, 255).astype(np.uint8)) for i in range(HELD)]
    shift = 0.1 * HELD - gt.t[0]
    frames += [(t + shift, cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)) for t, f in zip(gt.t[1:], files[1:], strict=True)]
    t_all = np.array([t for t, _ in frames])
    poses = np.concatenate([np.repeat(gt.poses[:1], HELD, axis=0), gt.poses[1:]])
    return frames, Trajectory(t_all, poses)


def _track(kitti07, frames, cfg: OpenCVVOConfig) -> tuple[Trajectory, dict]:
    span = ClipSpan("held", kitti07, 0.0, frames[-1][0], ())
    res = build_backend("opencv", **vars(cfg)).run(iter(frames), K, span)
    assert len(res.segments) == 1
    s = res.segments[0]
    return Trajectory(s.t, s.poses), res.stats


def test_a_camera_standing_before_it_moves_is_posed_where_it_stood(kitti07):
    frames, truth = _held_start(kitti07)
    traj, stats = _track(kitti07, frames, OpenCVVOConfig())
    assert stats["init_restarts"] >= 1  # the first attempt was given up: no parallax within max_init_frames
    assert len(traj) == len(frames) and stats["unposed_frames"] == 0
    e = evaluate(traj, truth)
    assert e.ate_percent <= 0.25  # the dev sequence alone: 0.095 % (docs/labeling.md)
    # the held frames stand where the first frame was: within 2 cm of one another, in metres of the aligned path
    held = traj.poses[:HELD, :3, 3] * e.scale
    assert np.linalg.norm(held - held.mean(0), axis=1).max() < 0.02


def test_without_backfill_the_abandoned_frames_are_posed_as_standing(kitti07):
    """With `backfill_frames=0` the map does not locate the given-up attempt's frames: they are posed as a
    camera standing on the spot (their own segment, `standing`: one position, and the orientation the held
    frames share), and the map's segment follows them."""
    frames, _ = _held_start(kitti07)
    span = ClipSpan("held", kitti07, 0.0, frames[-1][0], ())
    res = build_backend("opencv", backfill_frames=0).run(iter(frames), K, span)
    stand, walk = res.segments[0], res.segments[-1]
    assert stand.end_reason == "standing" and len(stand.t) >= OpenCVVOConfig().max_init_frames - 1
    assert np.abs(stand.poses[:, :3, 3]).max() == 0.0
    assert rot_angle_deg(stand.poses[:, :3, :3]).max() < 0.05  # the held frames do not turn
    assert walk.t[0] > stand.t[-1] and res.stats["standing_frames"] == len(stand.t)
    assert res.stats["poses"] == len(frames) - res.stats["unposed_frames"]
