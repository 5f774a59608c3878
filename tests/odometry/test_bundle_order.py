"""The bundle adjustment does not depend on the order of its observations, and says which ones it left out."""

from __future__ import annotations

import cv2
import numpy as np

from citywalker.camera import Intrinsics
from citywalker.odometry.bundle import bundle_adjust


def _scene(rng: np.random.Generator):
    k = Intrinsics(500, 500, 320, 180)
    pts = rng.uniform([-5, -2, 5], [5, 2, 20], (200, 3))
    cams = []
    for i in range(5):
        r = cv2.Rodrigues(np.array([0, 0.04 * i, 0]))[0]
        cams.append(np.hstack([r, (-r @ np.array([0.1 * i, 0, 0.7 * i]))[:, None]]))
    cams = np.array(cams)
    ci, pi, uv = [], [], []
    for c in range(5):
        seen = rng.random(len(pts)) < 0.7
        xc = pts[seen] @ cams[c, :, :3].T + cams[c, :, 3]
        p = xc @ k.matrix().T
        ci.append(np.full(seen.sum(), c))
        pi.append(np.nonzero(seen)[0])
        uv.append(p[:, :2] / p[:, 2:] + rng.normal(0, 0.3, (seen.sum(), 2)))
    return k, pts, cams, np.concatenate(ci), np.concatenate(pi), np.concatenate(uv)


def test_shuffled_observations_give_the_same_adjustment():
    rng = np.random.default_rng(1)
    k, pts, cams, ci, pi, uv = _scene(rng)
    noisy = cams.copy()
    noisy[2:, :, 3] += rng.normal(0, 0.05, (3, 3))
    start = pts + rng.normal(0, 0.05, pts.shape)
    a = bundle_adjust(noisy, start, ci, pi, uv, k, n_fixed=2, iterations=6)
    order = rng.permutation(len(ci))
    b = bundle_adjust(noisy, start, ci[order], pi[order], uv[order], k, n_fixed=2, iterations=6)
    out, xyz, err, out2, xyz2, err2 = a.cams, a.points, a.residuals, b.cams, b.points, b.residuals
    assert np.allclose(out, out2, atol=1e-9) and np.allclose(xyz, xyz2, atol=1e-9)
    assert np.allclose(err[order], err2, atol=1e-9)
    assert np.abs(out - cams).max() < np.abs(noisy - cams).max() / 5 and np.median(err) < 0.6


def test_an_observation_behind_its_camera_is_left_out_and_marked():
    rng = np.random.default_rng(2)
    k, pts, cams, ci, pi, uv = _scene(rng)
    pts = pts.copy()
    pts[0, 2] = -10.0  # behind every camera: its observations must not take part
    err = bundle_adjust(cams, pts, ci, pi, uv, k, n_fixed=2, iterations=3).residuals
    assert np.isinf(err[pi == 0]).all() and np.isfinite(err[pi != 0]).all()
