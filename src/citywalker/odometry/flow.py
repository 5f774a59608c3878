"""Pyramidal Lucas–Kanade with a forward–backward check: the one point-tracking step of the opencv backend, its
radial scan, its backwards location of frames before initialisation and its standing runs; and the corners they
start tracks from."""

from __future__ import annotations

import cv2
import numpy as np


def track_lk(
    a: np.ndarray, b: np.ndarray, pts: np.ndarray, lk: dict, fb_max_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """Points `pts` (N, 2) of image `a` followed into image `b`: their positions there (N, 2, float32) and which
    held — found, and (when `fb_max_px` > 0) tracked back from `b` to within `fb_max_px` of where they started."""
    p0 = pts.reshape(-1, 1, 2).astype(np.float32)
    p1, st, _ = cv2.calcOpticalFlowPyrLK(a, b, p0, None, **lk)
    ok = st.ravel() == 1
    if fb_max_px > 0:
        back, st2, _ = cv2.calcOpticalFlowPyrLK(b, a, p1, None, **lk)
        ok &= (st2.ravel() == 1) & (np.linalg.norm(back.reshape(-1, 2) - p0.reshape(-1, 2), axis=1) < fb_max_px)
    return p1.reshape(-1, 2), ok


def corners_away_from(img: np.ndarray, pts: np.ndarray, want: int, quality: float, dist: int) -> np.ndarray | None:
    """Up to `want` strong corners of `img` (minimum eigenvalue, Shi–Tomasi, `quality` of the strongest) `dist`
    pixels apart and from the tracked points `pts` (N, 2): (M, 2), or None when there are none."""
    mask = np.full(img.shape[:2], 255, np.uint8)
    for x, y in pts.astype(int):
        cv2.circle(mask, (int(x), int(y)), dist, 0, -1)
    c = cv2.goodFeaturesToTrack(img, want, quality, dist, mask=mask, blockSize=5)
    return None if c is None else c.reshape(-1, 2)
