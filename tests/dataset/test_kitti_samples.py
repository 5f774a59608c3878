"""Samples on a real trajectory (KITTI-07 ground truth: ~38 m at ~10 Hz with a ~90° left turn)."""

from __future__ import annotations

import numpy as np

from citywalker.dataset.format import Dataset
from citywalker.dataset.samples import SampleConfig, SampleIndex
from citywalker.geometry import agent_angle, estimate_up, estimate_up_from_path
from citywalker.trajectory import read_kitti


def test_kitti_turn_goes_left_and_steps_are_metres(kitti07, make_dataset):
    traj = read_kitti(kitti07 / "poses.txt", kitti07 / "times.txt")
    ds = Dataset(make_dataset({"k07": traj}, kind="sim"))
    # labels on every other frame (~4.8 Hz; the clip is 8 s); short targets so that windows fit
    rate = 1.0 / (2 * np.median(np.diff(traj.t)))
    cfg = SampleConfig(label_rate_hz=rate, stride=1, noise_std=0.0, arrived_steps=(5, 6), target_steps=(7, 8))
    index = SampleIndex.build(ds, None, cfg)
    assert len(index.tracks) == 1 and len(index.tracks[0]) == 40
    tr = index.tracks[0]
    # independent truth: the camera centres on the rows the grid picked, horizontal distance (world y is down)
    c = traj.positions[tr.rows][:, [0, 2]]
    assert abs(tr.step_length - np.linalg.norm(np.diff(c, axis=0), axis=1).mean()) < 0.01
    # a level car camera: the path's plane and the cameras' mean up agree within a few degrees
    cos = float(estimate_up_from_path(traj.poses) @ estimate_up(traj.poses))
    assert np.degrees(np.arccos(min(cos, 1.0))) < 3.0
    # the heading change over the clip is the left turn: the last waypoint of every window lies left of ahead
    turn = [agent_angle(index.draw(i, np.random.default_rng(0)).waypoints[-1]) for i in range(len(index))]
    assert min(np.degrees(turn)) < -15 and max(np.degrees(turn)) < 5  # negative = left (x right, angles from +y)
