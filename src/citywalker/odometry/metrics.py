"""Trajectory accuracy: ATE after Sim(3) alignment (Umeyama) and RPE (translation %, rotation °/frame).

Why Sim(3): monocular VO knows positions only up to one global scale, so the estimate is aligned to the ground
truth with rotation, translation and scale before absolute errors are measured. RPE is measured on the aligned
estimate between consecutive poses (delta = 1 frame), as evo does (`evo_rpe -as --delta 1`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from citywalker.geometry import invert_pose
from citywalker.trajectory import Trajectory, nearest_rows

MAX_TIME_DIFF = 0.01  # seconds: estimate and ground-truth rows closer than this are the same instant


def rotation_angle_deg(r: np.ndarray) -> np.ndarray:
    """Angles (degrees) of (…, 3, 3) rotations, precise for small angles too (atan2, not arccos of the trace)."""
    r = np.asarray(r, dtype=np.float64)
    vee = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1)
    cos = (np.trace(r, axis1=-2, axis2=-1) - 1) / 2
    return np.degrees(np.arctan2(np.linalg.norm(vee, axis=-1) / 2, cos))


@dataclass
class Sim3:
    """x ↦ scale · R x + t."""

    r: np.ndarray
    t: np.ndarray
    scale: float

    def apply_poses(self, poses: np.ndarray) -> np.ndarray:
        """(N, 4, 4) camera-to-world poses → the same cameras in the aligned world (rotations stay orthonormal)."""
        out = np.array(poses, dtype=np.float64, copy=True)
        out[:, :3, :3] = self.r @ out[:, :3, :3]
        out[:, :3, 3] = self.scale * out[:, :3, 3] @ self.r.T + self.t
        return out


def umeyama(x: np.ndarray, y: np.ndarray, with_scale: bool = True) -> Sim3:
    """Least-squares Sim(3) (or SE(3)) taking points x (N, 3) onto y (N, 3) (Umeyama, PAMI 1991)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3 or len(x) < 3:
        raise ValueError(f"need two (N ≥ 3, 3) point sets of the same shape, got {x.shape} and {y.shape}")
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    var_x = (xc**2).sum() / len(x)
    cov = yc.T @ xc / len(x)
    u, d, vt = np.linalg.svd(cov)
    if np.count_nonzero(d > np.finfo(float).eps) < 2:
        raise ValueError("degenerate point sets (all on one line or one point): alignment is undefined")
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s[2, 2] = -1
    r = u @ s @ vt
    scale = float(np.trace(np.diag(d) @ s) / var_x) if with_scale else 1.0
    return Sim3(r, my - scale * r @ mx, scale)


def associate(est: Trajectory, gt: Trajectory, max_diff: float = MAX_TIME_DIFF) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i_est, i_gt) of rows at the same time (nearest ground-truth row within max_diff seconds)."""
    j = nearest_rows(gt.t, est.t)
    ok = np.abs(gt.t[j] - est.t) <= max_diff
    i = np.nonzero(ok)[0]
    j = j[ok]
    keep = np.concatenate([[True], np.diff(j) > 0]) if len(j) else np.zeros(0, bool)  # one est row per gt row
    return i[keep], j[keep]


@dataclass
class TrajectoryErrors:
    """ATE/RPE of one estimate against ground truth. Lengths in ground-truth units (metres)."""

    pairs: int
    path_length: float  # ground truth, over the matched rows
    scale: float  # Sim(3) scale applied to the estimate
    ate_rmse: float
    ate_mean: float
    ate_max: float
    ate_percent: float  # ate_rmse / path_length × 100
    rpe_trans_mean: float  # per frame, metres
    rpe_trans_rmse: float
    rpe_trans_percent: float  # Σ per-frame translation errors / Σ ground-truth steps × 100
    rpe_rot_mean_deg: float  # per frame
    rpe_rot_rmse_deg: float
    rpe_rot_max_deg: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def evaluate(est: Trajectory, gt: Trajectory, max_diff: float = MAX_TIME_DIFF) -> TrajectoryErrors:
    """Align `est` to `gt` (Sim(3), matched by time) and measure ATE and RPE (delta = 1 matched row)."""
    i, j = associate(est, gt, max_diff)
    if len(i) < 3:
        raise ValueError(f"only {len(i)} estimate rows match ground-truth times (within {max_diff} s); need ≥ 3")
    p_est, q = est.poses[i], gt.poses[j]
    sim = umeyama(p_est[:, :3, 3], q[:, :3, 3], with_scale=True)
    p = sim.apply_poses(p_est)
    ate = np.linalg.norm(p[:, :3, 3] - q[:, :3, 3], axis=1)
    q_rel = invert_pose(q[:-1]) @ q[1:]
    p_rel = invert_pose(p[:-1]) @ p[1:]
    e = invert_pose(q_rel) @ p_rel
    te = np.linalg.norm(e[:, :3, 3], axis=1)
    re = rotation_angle_deg(e[:, :3, :3])
    steps = np.linalg.norm(q_rel[:, :3, 3], axis=1)
    length = float(steps.sum())
    return TrajectoryErrors(
        pairs=len(i),
        path_length=length,
        scale=sim.scale,
        ate_rmse=float(np.sqrt((ate**2).mean())),
        ate_mean=float(ate.mean()),
        ate_max=float(ate.max()),
        ate_percent=float(100 * np.sqrt((ate**2).mean()) / length) if length > 0 else float("nan"),
        rpe_trans_mean=float(te.mean()),
        rpe_trans_rmse=float(np.sqrt((te**2).mean())),
        rpe_trans_percent=float(100 * te.sum() / length) if length > 0 else float("nan"),
        rpe_rot_mean_deg=float(re.mean()),
        rpe_rot_rmse_deg=float(np.sqrt((re**2).mean())),
        rpe_rot_max_deg=float(re.max()),
    )
