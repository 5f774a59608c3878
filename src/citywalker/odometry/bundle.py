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


def _inv3(a: np.ndarray) -> np.ndarray:
    """Inverses of (N, 3, 3) matrices by the adjugate (much cheaper than a general batched inverse)."""
    c0, c1, c2 = a[:, :, 0], a[:, :, 1], a[:, :, 2]
    adj = np.stack([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)], axis=1)  # rows of the adjugate
    det = np.einsum("ni,ni->n", adj[:, 0], c0)
    return adj / det[:, None, None]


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
    rtol: float = 3e-3,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Refine cameras (M, 3, 4) and points (N, 3) from observations (cam_idx, pt_idx, uv pixels).

    Stops after `iterations` steps, or when a step lowers the robust cost by less than `rtol` of it.
    The first `n_fixed` cameras do not move. With `n_fixed == 1` the scale is held instead by keeping the
    distance between the first two camera centres (to first order, each step). Observations may come in any
    order. Returns (cams, points, residual norms (K,) in pixels, in the order given; inf for an observation that
    was behind its camera at the start and took no part).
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
    # observations behind a camera (bad tracks) take no part; the rest are sorted by camera
    keep = np.nonzero(xc[:, 2] > 1e-9)[0]
    keep = keep[np.argsort(cam_idx[keep], kind="stable")]
    full = np.full(len(uv), np.inf)
    cam_idx, pt_idx, uv, res, xc = cam_idx[keep], pt_idx[keep], uv[keep], res[keep], xc[keep]
    if len(uv) == 0:
        return cams, points, full
    cost, w = robust_cost(res)
    cam_start = np.searchsorted(cam_idx, np.arange(m))
    cam_empty = np.bincount(cam_idx, minlength=m) == 0

    def per_cam(x: np.ndarray) -> np.ndarray:
        """Sum (K, …) per-observation terms by camera → (M, …)."""
        out = np.add.reduceat(x, np.minimum(cam_start, len(x) - 1), axis=0)
        out[cam_empty] = 0
        return out

    def per_point(x: np.ndarray) -> np.ndarray:
        """Sum (K, d) per-observation terms by point → (N, d)."""
        d = x.shape[1]
        return np.bincount((pt_idx[:, None] * d + np.arange(d)).ravel(), x.ravel(), n * d).reshape(n, d)

    # the Schur complement is built from pairs of observations of one point by two free cameras (no dense W:
    # large matrix products would start BLAS threads, which on a busy machine cost more than they save)
    table = np.full((n, m), -1)
    table[pt_idx, cam_idx] = np.arange(len(pt_idx))
    pairs, obs_a, obs_b = [], [], []
    for c1 in range(n_fixed, m):
        for c2 in range(c1, m):
            both = (table[:, c1] >= 0) & (table[:, c2] >= 0)
            if both.any():
                pairs.append((c1, c2))
                obs_a.append(table[both, c1])
                obs_b.append(table[both, c2])
    ends = np.cumsum([len(x) for x in obs_a])
    pair_span = list(zip(ends - [len(x) for x in obs_a], ends, strict=True))
    obs_a = np.concatenate(obs_a) if obs_a else np.zeros(0, int)
    obs_b = np.concatenate(obs_b) if obs_b else np.zeros(0, int)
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
        jcw = jc * w[:, None, None]
        jpw = jp * w[:, None, None]
        jcw_t = jcw.transpose(0, 2, 1)
        u_blocks = per_cam(jcw_t @ jc)  # (M, 6, 6)
        gc = per_cam((jcw_t @ res[:, :, None])[:, :, 0])  # (M, 6)
        v_blocks = per_point((jpw.transpose(0, 2, 1) @ jp).reshape(-1, 9)).reshape(n, 3, 3)
        gp = per_point((jpw.transpose(0, 2, 1) @ res[:, :, None])[:, :, 0])  # (N, 3)
        wk = jcw_t @ jp  # (K, 6, 3): each observation's camera–point block of W
        w_b = wk[obs_b].transpose(1, 0, 2)  # (6, P, 3)
        improved = False
        for _try in range(8):
            u_d = u_blocks + lam * np.eye(6) * (1 + np.einsum("kii->ki", u_blocks)[:, :, None])
            v_d = v_blocks + lam * np.eye(3) * (1 + np.einsum("kii->ki", v_blocks)[:, :, None])
            v_inv = _inv3(v_d + 1e-9 * np.eye(3))
            wvk = wk @ v_inv[pt_idx]  # W V⁻¹ per observation, (K, 6, 3)
            s = np.zeros((6 * m, 6 * m))
            for c in range(m):
                s[6 * c : 6 * c + 6, 6 * c : 6 * c + 6] = u_d[c]
            wv_a = wvk[obs_a].transpose(1, 0, 2)  # (6, P, 3)
            for (c1, c2), (lo, hi) in zip(pairs, pair_span, strict=True):
                blk = wv_a[:, lo:hi].reshape(6, -1) @ w_b[:, lo:hi].reshape(6, -1).T
                s[6 * c1 : 6 * c1 + 6, 6 * c2 : 6 * c2 + 6] -= blk
                if c1 != c2:
                    s[6 * c2 : 6 * c2 + 6, 6 * c1 : 6 * c1 + 6] -= blk.T
            rhs = (-gc + per_cam((wvk @ gp[pt_idx][:, :, None])[:, :, 0])).reshape(-1)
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
            wd = per_point((wk.transpose(0, 2, 1) @ dc.reshape(m, 6)[cam_idx][:, :, None])[:, :, 0])  # Wᵀ δc
            dpts = -(v_inv @ (gp + wd)[:, :, None])[:, :, 0]
            new_cams = cams.copy()
            d = dc.reshape(m, 6)
            for c in range(n_fixed, m):
                new_cams[c, :, :3] = cv2.Rodrigues(d[c, :3])[0] @ cams[c, :, :3]
                new_cams[c, :, 3] = cams[c, :, 3] + d[c, 3:]
            new_pts = points + dpts
            new_res, new_xc = residuals(new_cams, new_pts)
            new_cost, new_w = robust_cost(new_res)
            if np.isfinite(new_cost) and new_cost < cost and (new_xc[:, 2] > 0).all():
                improved = cost - new_cost > rtol * cost  # else converged: this step is the last
                cams, points, res, xc, cost, w = new_cams, new_pts, new_res, new_xc, new_cost, new_w
                lam = max(lam / 10, 1e-7)
                break
            lam *= 10
        if not improved or free == 0:
            break
    full[keep] = np.linalg.norm(res, axis=1)
    return cams, points, full
