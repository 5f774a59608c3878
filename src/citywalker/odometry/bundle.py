"""A small local bundle adjustment (Levenberg–Marquardt with a Schur complement), for the OpenCV backend.

Why: locating each frame by PnP against points triangulated from earlier frames lets errors in depth feed the
next poses, and the scale drifts. Jointly refining the last few keyframes and the points they see, with the
oldest keyframes held fixed (they anchor position, orientation and scale), keeps the scale of a segment steady.

Conventions: cameras are world-to-camera 3×4 [R | t]; a camera update is R ← exp([δ]×) R, t ← t + δt; pixel
residuals use a Huber loss through iterative reweighting.
"""

from __future__ import annotations

import cv2
import numpy as np


def _skew(v: np.ndarray) -> np.ndarray:
    """(N, 3) → (N, 3, 3) cross-product matrices."""
    z = np.zeros(len(v))
    return np.stack([z, -v[:, 2], v[:, 1], v[:, 2], z, -v[:, 0], -v[:, 1], v[:, 0], z], axis=1).reshape(-1, 3, 3)


def bundle_adjust(
    cams: np.ndarray,
    points: np.ndarray,
    cam_idx: np.ndarray,
    pt_idx: np.ndarray,
    uv: np.ndarray,
    k: np.ndarray,
    n_fixed: int,
    iterations: int = 5,
    huber_px: float = 1.5,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Refine cameras (M, 3, 4) and points (N, 3) from observations (cam_idx, pt_idx, uv pixels).

    The first `n_fixed` cameras do not move. With `n_fixed == 1` the scale is held instead by keeping the
    distance between the first two camera centres (to first order, each step). Returns (cams, points,
    residual norms (K,) in pixels).
    """
    cams = cams.astype(np.float64).copy()
    points = points.astype(np.float64).copy()
    m, n = len(cams), len(points)
    free = m - n_fixed
    fx, fy = k[0, 0], k[1, 1]
    lam = 1e-3

    def residuals(cams_: np.ndarray, pts_: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r = cams_[cam_idx, :, :3]
        xc = np.einsum("kij,kj->ki", r, pts_[pt_idx]) + cams_[cam_idx, :, 3]
        z = xc[:, 2:3]
        proj = np.hstack([fx * xc[:, :1] / z + k[0, 2], fy * xc[:, 1:2] / z + k[1, 2]])
        return proj - uv, xc

    def robust_cost(res: np.ndarray) -> tuple[float, np.ndarray]:
        e = np.linalg.norm(res, axis=1)
        w = np.where(e <= huber_px, 1.0, huber_px / np.maximum(e, 1e-12))
        cost = np.where(e <= huber_px, 0.5 * e**2, huber_px * (e - 0.5 * huber_px)).sum()
        return float(cost), w

    res, xc = residuals(cams, points)
    front = xc[:, 2] > 1e-9  # observations behind a camera (bad tracks) take no part
    if not front.all():
        cam_idx, pt_idx, uv = cam_idx[front], pt_idx[front], uv[front]
        res, xc = res[front], xc[front]
    if len(uv) == 0:
        return cams, points, np.zeros(0)
    cost, w = robust_cost(res)
    for _ in range(iterations):
        z = xc[:, 2]
        # d(pixel)/d(camera-frame point), (K, 2, 3)
        dp = np.zeros((len(z), 2, 3))
        dp[:, 0, 0] = fx / z
        dp[:, 0, 2] = -fx * xc[:, 0] / z**2
        dp[:, 1, 1] = fy / z
        dp[:, 1, 2] = -fy * xc[:, 1] / z**2
        rx = xc - cams[cam_idx, :, 3]  # R X
        jc = np.concatenate([dp @ -_skew(rx), dp], axis=2)  # (K, 2, 6): rotation, translation
        jp = dp @ cams[cam_idx, :, :3]  # (K, 2, 3)
        wk = w[:, None, None]
        u_blocks = np.zeros((m, 6, 6))
        np.add.at(u_blocks, cam_idx, np.einsum("kai,kaj->kij", jc * wk, jc))
        v_blocks = np.zeros((n, 3, 3))
        np.add.at(v_blocks, pt_idx, np.einsum("kai,kaj->kij", jp * wk, jp))
        wcp = np.einsum("kai,kaj->kij", jc * wk, jp)  # (K, 6, 3)
        gc = np.zeros((m, 6))
        np.add.at(gc, cam_idx, np.einsum("kai,ka->ki", jc * wk, res))
        gp = np.zeros((n, 3))
        np.add.at(gp, pt_idx, np.einsum("kai,ka->ki", jp * wk, res))
        improved = False
        for _try in range(8):
            u_d = u_blocks + lam * np.eye(6) * (1 + np.einsum("kii->ki", u_blocks)[:, :, None])
            v_d = v_blocks + lam * np.eye(3) * (1 + np.einsum("kii->ki", v_blocks)[:, :, None])
            v_inv = np.linalg.inv(v_d + 1e-9 * np.eye(3))
            # dense W (6M, 3N) is small for a local window
            wmat = np.zeros((m, 6, n, 3))
            np.add.at(wmat, (cam_idx, slice(None), pt_idx), wcp)
            wmat = wmat.reshape(6 * m, n, 3)
            wv = np.einsum("anj,njk->ank", wmat, v_inv)  # W V⁻¹, (6M, N, 3)
            s = np.zeros((6 * m, 6 * m))
            for c in range(m):
                s[6 * c : 6 * c + 6, 6 * c : 6 * c + 6] = u_d[c]
            s -= np.einsum("ank,bnk->ab", wv, wmat)
            rhs = -gc.reshape(-1) + np.einsum("ank,nk->a", wv, gp)
            if n_fixed == 1 and m > 1:
                # gauge: no motion of camera 1's centre along the baseline from camera 0
                b = cams[1, :, :3].T @ -cams[1, :, 3] - cams[0, :, :3].T @ -cams[0, :, 3]
                v = np.zeros(6 * m)
                v[9:12] = cams[1, :, :3] @ (b / max(np.linalg.norm(b), 1e-12))
                s += 1e6 * (np.trace(s) / len(s)) * np.outer(v, v)
            f = slice(6 * n_fixed, 6 * m)
            dc = np.zeros(6 * m)
            try:
                dc[f] = np.linalg.solve(s[f, f], rhs[f])
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            dpts = -np.einsum("njk,nk->nj", v_inv, gp + np.einsum("anj,a->nj", wmat, dc))
            new_cams = cams.copy()
            d = dc.reshape(m, 6)
            for c in range(n_fixed, m):
                new_cams[c, :, :3] = cv2.Rodrigues(d[c, :3])[0] @ cams[c, :, :3]
                new_cams[c, :, 3] = cams[c, :, 3] + d[c, 3:]
            new_pts = points + dpts
            new_res, new_xc = residuals(new_cams, new_pts)
            new_cost, new_w = robust_cost(new_res)
            if np.isfinite(new_cost) and new_cost < cost and (new_xc[:, 2] > 0).all():
                cams, points, res, xc, cost, w = new_cams, new_pts, new_res, new_xc, new_cost, new_w
                lam = max(lam / 10, 1e-7)
                improved = True
                break
            lam *= 10
        if not improved or free == 0:
            break
    full = np.full(len(front), np.inf)
    full[front] = np.linalg.norm(res, axis=1)
    return cams, points, full
