"""The pinhole camera shared by the renderer and the annotations, so a projected point lands where it was drawn.

Poses are camera-to-world 4×4 with OpenCV axes (x right, y down, z forward) in the world frame (x east, y north,
z up). Pixel coordinates are continuous with (0, 0) at the top-left corner of the top-left pixel, so pixel
(col, row) covers [col, col + 1) × [row, row + 1) and cx = width / 2 is the image centre.
"""

from __future__ import annotations

import math

import numpy as np

from citywalker.camera import Intrinsics
from citywalker.sim.config import CameraConfig

NEAR_M = 0.05
FAR_M = 800.0


def intrinsics_of(cam: CameraConfig) -> Intrinsics:
    """Square-pixel intrinsics of a camera config (principal point at the image centre)."""
    f = cam.fx
    return Intrinsics(f, f, cam.width / 2.0, cam.height / 2.0)


def camera_pose(x: float, y: float, z: float, heading: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """Camera-to-world 4×4 for a camera at (x, y, z) looking along `heading` (radians from north, clockwise).

    `pitch` > 0 looks up, `roll` > 0 rotates the image clockwise (the camera's right side dips).
    """
    ch, sh = math.cos(heading), math.sin(heading)
    cp, sp = math.cos(pitch), math.sin(pitch)
    f = np.array([sh * cp, ch * cp, sp])
    r0 = np.array([ch, -sh, 0.0])
    d0 = np.cross(f, r0)  # "down" before roll
    cr, sr = math.cos(roll), math.sin(roll)
    r = cr * r0 - sr * d0
    d = sr * r0 + cr * d0
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = r, d, f, (x, y, z)
    return pose


def world_to_camera(pose: np.ndarray) -> np.ndarray:
    """Inverse of a camera-to-world pose: world → OpenCV camera coordinates."""
    r = pose[:3, :3]
    out = np.eye(4)
    out[:3, :3] = r.T
    out[:3, 3] = -r.T @ pose[:3, 3]
    return out


def project(points: np.ndarray, pose: np.ndarray, k: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) → pixels (N, 2) and depth z (N,) along the optical axis (metres; ≤ 0 behind)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    w2c = world_to_camera(pose)
    pc = pts @ w2c[:3, :3].T + w2c[:3, 3]
    z = pc[:, 2]
    safe = np.where(np.abs(z) > 1e-9, z, 1e-9)
    uv = np.stack([k.fx * pc[:, 0] / safe + k.cx, k.fy * pc[:, 1] / safe + k.cy], axis=1)
    return uv, z


def gl_projection(k: Intrinsics, width: int, height: int, near: float = NEAR_M, far: float = FAR_M) -> np.ndarray:
    """4×4 clip matrix acting on OpenCV camera coordinates (not OpenGL's), matching `project` exactly.

    x_ndc = 2u/W − 1 and y_ndc = 1 − 2v/H (image top at +1); depth maps [near, far] to [−1, 1].
    """
    p = np.zeros((4, 4))
    p[0, 0] = 2 * k.fx / width
    p[0, 2] = 2 * k.cx / width - 1
    p[1, 1] = -2 * k.fy / height
    p[1, 2] = 1 - 2 * k.cy / height
    p[2, 2] = (far + near) / (far - near)
    p[2, 3] = -2 * far * near / (far - near)
    p[3, 2] = 1.0
    return p


def depth_from_buffer(d: np.ndarray, near: float = NEAR_M, far: float = FAR_M) -> np.ndarray:
    """Window depth values in [0, 1] (the GL depth buffer) → metric depth z along the optical axis."""
    ndc = 2.0 * np.asarray(d, dtype=np.float64) - 1.0
    return 2.0 * far * near / ((far + near) - ndc * (far - near))
