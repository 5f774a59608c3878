"""A bundle-adjustment window holds its scale only through its two fixed keyframes: they must be apart."""

from __future__ import annotations

import cv2
import numpy as np

from citywalker.odometry.opencv_vo import holds_scale


def _w2c(yaw: float, centre) -> np.ndarray:
    r = cv2.Rodrigues(np.array([0.0, yaw, 0.0]))[0]
    return np.hstack([r, (-r @ np.asarray(centre, float))[:, None]])


def test_walking_window_is_adjusted():
    assert holds_scale([_w2c(0.02 * i, [0.1 * i, 0, 1.0 * i]) for i in range(6)])  # 1 m apart, 5 m spread


def test_standing_then_walking_window_is_not():
    # two keyframes at one place while the walker looks around, then walking: the fixed pair is 0.05 m apart
    # against 4 m of window, so the adjustment could rescale everything after it
    kfs = [_w2c(0.0, [0, 0, 0]), _w2c(0.4, [0, 0, 0.05])] + [_w2c(0.4, [0, 0, float(i)]) for i in range(1, 5)]
    assert not holds_scale(kfs)
