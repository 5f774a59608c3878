"""ATE / RPE against hand-worked cases and against evo (the reference implementation) on the same inputs."""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import numpy as np
import pytest

from citywalker.geometry import make_pose, rotvec_to_rot
from citywalker.odometry.metrics import evaluate, umeyama
from citywalker.trajectory import Trajectory, write_kitti, write_tum


def wiggly_trajectory(n: int = 60, seed: int = 0) -> Trajectory:
    rng = np.random.default_rng(seed)
    yaw = np.cumsum(rng.normal(0, 0.05, n))
    r = rotvec_to_rot(np.stack([rng.normal(0, 0.02, n), yaw, rng.normal(0, 0.02, n)], axis=1))
    steps = np.stack([np.sin(yaw), 0.02 * rng.normal(size=n), np.cos(yaw)], axis=1) * 0.5
    return Trajectory(np.arange(n) * 0.2, make_pose(r, np.cumsum(steps, axis=0)))


def noisy_similar(gt: Trajectory, scale: float = 3.0, seed: int = 1) -> Trajectory:
    """gt seen through an unknown Sim(3) plus noise, as a monocular estimate would be."""
    rng = np.random.default_rng(seed)
    s_r = rotvec_to_rot(np.array([0.3, -1.0, 0.2]))
    noise_r = rotvec_to_rot(rng.normal(0, 0.01, (len(gt), 3)))
    poses = gt.poses.copy()
    poses[:, :3, :3] = s_r @ poses[:, :3, :3] @ noise_r
    poses[:, :3, 3] = (gt.positions + rng.normal(0, 0.05, gt.positions.shape)) @ s_r.T / scale + [1.0, 2.0, 3.0]
    return Trajectory(gt.t, poses)


def test_umeyama_recovers_a_known_similarity():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 3))
    r = rotvec_to_rot(np.array([0.1, 0.7, -0.3]))
    y = 2.5 * x @ r.T + [1.0, -2.0, 0.5]
    sim = umeyama(x, y)
    assert sim.scale == pytest.approx(2.5) and np.allclose(sim.r, r) and np.allclose(sim.t, [1.0, -2.0, 0.5])


def test_exact_estimate_up_to_similarity_has_zero_error():
    gt = wiggly_trajectory()
    est = copy.deepcopy(gt)
    r = rotvec_to_rot(np.array([0.0, 0.5, 0.0]))
    est.poses[:, :3, :3] = r @ est.poses[:, :3, :3]
    est.poses[:, :3, 3] = 0.1 * est.positions @ r.T + 4.0
    e = evaluate(est, gt)
    assert e.ate_rmse < 1e-9 and e.rpe_trans_mean < 1e-9 and e.rpe_rot_mean_deg < 1e-6
    assert e.scale == pytest.approx(10.0)


def test_hand_worked_rpe():
    """An L-shaped path of 1 m steps; the estimate has the same positions but turns 1° too much at frame 2."""
    t = np.arange(4.0)
    pos = np.array([[0, 0, 0], [0, 0, 1], [1, 0, 1], [1, 0, 2]], float)
    gt = Trajectory(t, make_pose(np.tile(np.eye(3), (4, 1, 1)), pos))
    rots = np.tile(np.eye(3), (4, 1, 1))
    rots[2:] = rotvec_to_rot(np.array([0, np.radians(1.0), 0]))
    e = evaluate(Trajectory(t, make_pose(rots, pos)), gt)
    assert e.pairs == 4 and e.path_length == pytest.approx(3.0) and e.ate_rmse < 1e-9
    # the rotation error appears once (frame 1 → 2)
    assert e.rpe_rot_mean_deg == pytest.approx(1.0 / 3, abs=1e-9)
    assert e.rpe_rot_max_deg == pytest.approx(1.0, abs=1e-9)
    # frame 2 → 3 is a 1 m step seen from a camera turned by 1°: chord 2 sin(0.5°)
    chord = 2 * np.sin(np.radians(0.5))
    assert e.rpe_trans_mean == pytest.approx(chord / 3, abs=1e-12)
    assert e.rpe_trans_percent == pytest.approx(100 * chord / 3, abs=1e-9)


def _evo_numbers(est: Trajectory, gt: Trajectory) -> dict[str, float]:
    from evo.core import metrics
    from evo.core.trajectory import PoseTrajectory3D

    def to_evo(tr: Trajectory) -> PoseTrajectory3D:
        return PoseTrajectory3D(poses_se3=list(tr.poses), timestamps=tr.t)

    ref, e = to_evo(gt), to_evo(est)
    e.align(ref, correct_scale=True)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, e))
    rpe_t = metrics.RPE(metrics.PoseRelation.translation_part, 1, metrics.Unit.frames, all_pairs=False)
    rpe_t.process_data((ref, e))
    rpe_r = metrics.RPE(metrics.PoseRelation.rotation_angle_deg, 1, metrics.Unit.frames, all_pairs=False)
    rpe_r.process_data((ref, e))
    a, t, r = ape.get_all_statistics(), rpe_t.get_all_statistics(), rpe_r.get_all_statistics()
    return {
        "ate_rmse": a["rmse"],
        "ate_mean": a["mean"],
        "ate_max": a["max"],
        "rpe_trans_mean": t["mean"],
        "rpe_trans_rmse": t["rmse"],
        "rpe_rot_mean_deg": r["mean"],
        "rpe_rot_rmse_deg": r["rmse"],
        "rpe_rot_max_deg": r["max"],
    }


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_agrees_with_evo(seed, require):
    require.module("evo")
    gt = wiggly_trajectory(seed=seed)
    est = noisy_similar(gt, seed=seed + 10)
    ours = evaluate(est, gt).to_dict()
    for k, v in _evo_numbers(est, gt).items():
        assert ours[k] == pytest.approx(v, abs=1e-6), k


def test_matches_rows_by_time_and_refuses_disjoint_times():
    gt = wiggly_trajectory(40)
    est = noisy_similar(gt)
    sub = Trajectory(est.t[::2] + 0.003, est.poses[::2])  # every other row, 3 ms late
    assert evaluate(sub, gt).pairs == 20
    with pytest.raises(ValueError, match="match"):
        evaluate(Trajectory(est.t + 100, est.poses), gt)


def test_vo_eval_command_tum_vs_kitti(tmp_path):
    gt = wiggly_trajectory(30)
    est = noisy_similar(gt)
    write_tum(tmp_path / "est.tum", est)
    write_kitti(tmp_path / "gt.txt", gt)
    (tmp_path / "times.txt").write_text("".join(f"{t:.6f}\n" for t in gt.t))
    cmd = [sys.executable, "-m", "citywalker", "vo-eval", str(tmp_path / "est.tum"), str(tmp_path / "gt.txt")]
    out = subprocess.run(cmd + ["--json", "-"], capture_output=True, text=True, check=True)
    got = json.loads(out.stdout)
    assert got["pairs"] == 30 and got["ate_rmse"] == pytest.approx(evaluate(est, gt).ate_rmse, abs=1e-6)
    human = subprocess.run(cmd + ["--json", str(tmp_path / "e.json")], capture_output=True, text=True, check=True)
    assert "ATE rmse" in human.stdout and json.loads((tmp_path / "e.json").read_text())["pairs"] == 30
