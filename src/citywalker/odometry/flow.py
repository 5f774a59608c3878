"""Pyramidal Lucas–Kanade with a forward–backward check: the one point-tracking step of the opencv backend, its
radial scan and its backwards location of frames before initialisation."""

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
