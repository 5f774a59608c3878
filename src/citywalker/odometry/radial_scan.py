"""A first guess of a lens's radial distortion from raw point tracks: the k1 under which two views fit one
epipolar geometry best.

Why: a tracker that assumes the wrong distortion drops the tracks it cannot explain — near the image edges,
where a strong barrel lens (k1 ≈ −0.3) moves points by tens of pixels — so the map a self-calibrating bundle
adjustment sees has lost the very points that show the distortion, and the adjustment finds almost none. Tracks
followed by Lucas–Kanade alone (checked forward and backward, no geometry) keep them: undistorted with the right
k1 they satisfy x₂ᵀ F x₁ = 0 for some fundamental matrix F; with a wrong one, points far from the centre miss
their epipolar lines. The scan fits F by RANSAC at each k1 of a grid and scores it with a truncated (MSAC) sum of
Sampson distances; a parabola through the best three gives the value. It needs views from places apart
(translation; a pure rotation fits any F), and forward motion alone cannot show it (the epipole is then at the
centre and radial distortion moves points along their epipolar lines), which is why it is only the start of the
bundle adjustment's estimate, not a result.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from citywalker.camera import Intrinsics
from citywalker.odometry.flow import track_lk

SCAN_K1 = np.round(np.arange(-0.45, 0.1501, 0.05), 3)  # k1 values tried (normalised at the camera's focal length)
TRUNCATE_PX = 2.0  # Sampson distances are counted up to this (MSAC)
FB_MAX_PX = 0.5  # forward–backward disagreement above which a track is dropped


def chain_tracks(frames: list[np.ndarray], lk: dict, max_points: int = 800) -> tuple[np.ndarray, np.ndarray]:
    """Corners of the first frame followed through all `frames` by Lucas–Kanade, forward–backward checked:
    (positions in the first frame, positions in the last), (N, 2) pixels each."""
    p0 = cv2.goodFeaturesToTrack(frames[0], max_points, 0.001, 8, blockSize=5)
    if p0 is None:
        return np.zeros((0, 2)), np.zeros((0, 2))
    p0 = p0.reshape(-1, 2)
    p, ok = p0.copy(), np.ones(len(p0), bool)
    for a, b in zip(frames[:-1], frames[1:], strict=True):
        p, held = track_lk(a, b, p, lk, FB_MAX_PX)
        ok &= held
    return p0[ok].astype(np.float64), p[ok].astype(np.float64)


def epipolar_cost(x1: np.ndarray, x2: np.ndarray, camera: Intrinsics) -> float:
    """MSAC cost (pixels²) of the best fundamental matrix between x1 and x2 undistorted by `camera`."""
    u1, u2 = camera.undistort_pixels(x1), camera.undistort_pixels(x2)
    f, _ = cv2.findFundamentalMat(u1, u2, cv2.FM_RANSAC, 1.0, 0.999)
    if f is None:
        return np.inf
    f = f[:3]
    h1, h2 = np.c_[u1, np.ones(len(u1))], np.c_[u2, np.ones(len(u2))]
    l2, l1 = h1 @ f.T, h2 @ f
    d2 = (h2 * l2).sum(1) ** 2 / (l2[:, 0] ** 2 + l2[:, 1] ** 2 + l1[:, 0] ** 2 + l1[:, 1] ** 2 + 1e-12)
    return float(np.minimum(d2, TRUNCATE_PX**2).sum())


def scan_k1(
    frames: list[np.ndarray], camera: Intrinsics, lk: dict, min_parallax_px: float, min_tracks: int = 60
) -> tuple[float, float] | None:
    """The k1 (and the cost ratio against `camera`'s own k1: < 1 is better) under which tracks from the first
    to the last of `frames`, and from the middle one to the last, fit epipolar geometries best; None when the
    tracks are too few or move less than `min_parallax_px` (median)."""
    pairs = []
    for start in (0, len(frames) // 2):
        x1, x2 = chain_tracks(frames[start:], lk)
        if len(x1) >= min_tracks and np.median(np.linalg.norm(x2 - x1, axis=1)) >= min_parallax_px:
            pairs.append((x1, x2))
    if not pairs:
        return None
    values = np.union1d(SCAN_K1, [camera.k1])
    costs = np.array(
        [sum(epipolar_cost(a, b, replace(camera, k1=float(v), k2=0.0, k3=0.0)) for a, b in pairs) for v in values]
    )
    i = int(np.clip(np.argmin(costs), 1, len(values) - 2))
    c0, c1, c2 = costs[i - 1 : i + 2]
    v0, v1, v2 = values[i - 1 : i + 2]
    best = float(values[np.argmin(costs)])
    curv = (c0 - c1) / (v0 - v1) - (c1 - c2) / (v1 - v2)
    if np.isfinite(curv) and curv > 0 and v0 < v1 < v2:
        # vertex of the parabola through the three points
        num = (v1 - v0) ** 2 * (c1 - c2) - (v1 - v2) ** 2 * (c1 - c0)
        den = (v1 - v0) * (c1 - c2) - (v1 - v2) * (c1 - c0)
        if abs(den) > 1e-12:
            best = float(np.clip(v1 - 0.5 * num / den, v0, v2))
    own = costs[int(np.nonzero(values == camera.k1)[0][0])]
    return best, float(costs.min() / own) if own > 0 else 1.0
