"""The local bundle adjustment on a synthetic scene with known cameras and points."""

from __future__ import annotations

import cv2
import numpy as np

from citywalker.camera import Intrinsics
from citywalker.odometry.bundle import bundle_adjust


def test_bundle_adjustment_recovers_perturbed_cameras():
    rng = np.random.default_rng(0)
    cam = Intrinsics(500, 500, 320, 180)
    k = cam.matrix()
    pts = rng.uniform([-5, -2, 5], [5, 2, 20], (300, 3))
    cams = []
    for i in range(6):
        r = cv2.Rodrigues(np.array([0, 0.05 * i, 0.01 * i]))[0]
        cams.append(np.hstack([r, (-r @ np.array([0.1 * i, 0, 0.8 * i]))[:, None]]))
    cams = np.array(cams)
    ci, pi, uv = [], [], []
    for c in range(6):
        xc = pts @ cams[c, :, :3].T + cams[c, :, 3]
        p = xc @ k.T
        ci.append(np.full(len(pts), c))
        pi.append(np.arange(len(pts)))
        uv.append(p[:, :2] / p[:, 2:] + rng.normal(0, 0.3, (len(pts), 2)))
    ci, pi, uv = map(np.concatenate, (ci, pi, uv))
    noisy = cams.copy()
    for c in range(2, 6):
        noisy[c, :, :3] = cv2.Rodrigues(rng.normal(0, 0.01, 3))[0] @ noisy[c, :, :3]
        noisy[c, :, 3] += rng.normal(0, 0.05, 3)
    start = np.abs(noisy - cams).max()
    a = bundle_adjust(noisy, pts + rng.normal(0, 0.1, pts.shape), ci, pi, uv, cam, n_fixed=2, iterations=8)
    out, err = a.cams, a.residuals
    assert np.abs(out - cams).max() < start / 5
    assert np.median(err) < 0.6  # the noise level (0.3 px per axis)
    assert np.array_equal(out[:2], cams[:2])  # fixed cameras stay
