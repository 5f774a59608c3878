"""Bundle adjustment (Levenberg–Marquardt with a Schur complement) for the OpenCV backend, optionally with the
camera's intrinsics as shared unknowns (self-calibration).

Why: locating each frame by PnP against points triangulated from earlier frames lets errors in depth feed the
next poses, and the scale drifts. Jointly refining the last few keyframes and the points they see, with the
oldest keyframes held fixed (they anchor position, orientation and scale), keeps the scale of a segment steady.
With `free` intrinsics (focal length, principal point, radial k1, k2) the same adjustment over many keyframes is
a self-calibration: a focal length or distortion that is off bends the image motion of rotations and of points
crossing the image in ways no poses explain. A Gaussian prior on the free intrinsics (the default or given
camera, with a width per parameter) keeps them where they are when the images cannot tell, and the posterior
covariance (the inverse of the reduced normal equations, scaled by the measured pixel noise) says how well they
were determined.

Conventions: cameras are world-to-camera 3×4 [R | t]; a camera update is R ← exp([δ]×) R, t ← t + δt;
observations are pixels of the distorted image, projected with the camera's radial model
(`citywalker.camera.Intrinsics`); residuals use a Huber loss through iterative reweighting. Intrinsics updates:
focal length in log units (fx and fy scaled together), principal point and k1, k2 as they are.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from citywalker.camera import Intrinsics

INTRINSIC_DIMS = {
    "f": 1,
    "c": 2,
    "k1": 1,
    "k2": 1,
    "k3": 1,
}  # the intrinsics a self-calibration can free, in this order
NOISE_FLOOR_PX = 0.05  # the pixel noise estimate never goes below this (a perfect synthetic fit)
OUTSIDE_PX = 10.0  # the error an observation beyond the lens model's one-to-one radius counts as


@dataclass
class IntrinsicsPrior:
    """A Gaussian prior on free intrinsics: the `mean` camera and one standard deviation per parameter
    ('f': log focal length; 'c': pixels; 'k1', 'k2', 'k3': normalised units)."""

    mean: Intrinsics
    sigma: dict[str, float]


@dataclass
class Adjustment:
    """What `bundle_adjust` returns.

    Attributes:
        cams: (M, 3, 4) world-to-camera.
        points: (N, 3).
        residuals: (K,) pixel residual norms in the order given (inf: behind its camera at the start, left out).
        camera: the intrinsics after the adjustment (the input's when none were free).
        std: posterior standard deviation of each free intrinsic (units of `IntrinsicsPrior.sigma`).
        noise_px: the pixel noise per coordinate the covariance was scaled by (robust, from the residuals).
        cost: robust cost (pixels², Huber) of the observations at the end.
    """

    cams: np.ndarray
    points: np.ndarray
    residuals: np.ndarray
    camera: Intrinsics
    std: dict[str, float]
    noise_px: float
    cost: float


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


def _intrinsics_vector(cam: Intrinsics, free: tuple[str, ...]) -> np.ndarray:
    parts = {"f": [np.log(cam.fx)], "c": [cam.cx, cam.cy], "k1": [cam.k1], "k2": [cam.k2], "k3": [cam.k3]}
    return np.array([v for name in free for v in parts[name]], np.float64)


def with_update(cam: Intrinsics, free: tuple[str, ...], d: np.ndarray) -> Intrinsics:
    i, out = 0, cam
    for name in free:
        if name == "f":
            s = float(np.exp(d[i]))
            out = replace(out, fx=out.fx * s, fy=out.fy * s)
        elif name == "c":
            out = replace(out, cx=out.cx + float(d[i]), cy=out.cy + float(d[i + 1]))
        else:
            out = replace(out, **{name: getattr(out, name) + float(d[i])})
        i += INTRINSIC_DIMS[name]
    return out


def robust_noise(res: np.ndarray, huber_px: float) -> float:
    """Pixel noise per coordinate: 1.4826 × the median absolute residual coordinate of the inlier observations."""
    inl = np.linalg.norm(res, axis=1) <= 3 * huber_px
    r = np.abs(res[inl]).ravel() if inl.any() else np.abs(res).ravel()
    return max(1.4826 * float(np.median(r)) if len(r) else 1.0, NOISE_FLOOR_PX)


def bundle_adjust(
    cams: np.ndarray,
    points: np.ndarray,
    cam_idx: np.ndarray,
    pt_idx: np.ndarray,
    uv: np.ndarray,
    camera: Intrinsics,
    n_fixed: int,
    iterations: int = 5,
    huber_px: float = 1.5,
    rtol: float = 3e-3,
    free: tuple[str, ...] = (),
    prior: IntrinsicsPrior | None = None,
) -> Adjustment:
    """Refine cameras (M, 3, 4) and points (N, 3) from observations (cam_idx, pt_idx, uv pixels of the images
    `camera` describes); with `free` intrinsics (names of `INTRINSIC_DIMS`) also those, under `prior`.

    Stops after `iterations` steps, or when a step lowers the robust cost by less than `rtol` of it.
    The first `n_fixed` cameras do not move. With `n_fixed == 1` the scale is held instead by keeping the
    distance between the first two camera centres (to first order, each step): the gauge a self-calibration
    needs, since two fixed cameras would also fix their relative rotation and with it the focal length.
    Observations may come in any order.
    """
    free = tuple(n for n in INTRINSIC_DIMS if n in free)
    q = sum(INTRINSIC_DIMS[n] for n in free)
    if q and prior is None:
        raise ValueError("free intrinsics need a prior (IntrinsicsPrior)")
    cams = cams.astype(np.float64).copy()
    points = points.astype(np.float64).copy()
    m, n = len(cams), len(points)
    lam = 1e-3
    theta = _intrinsics_vector(camera, free)
    mu = _intrinsics_vector(prior.mean, free) if q else theta
    prior_var = np.array([prior.sigma[name] ** 2 for name in free for _ in range(INTRINSIC_DIMS[name])]) if q else None

    def residuals(cams_: np.ndarray, pts_: np.ndarray, cam_: Intrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel residuals, camera-frame points, and which observations the lens model covers (a ray beyond the
        radius where the radial model folds back has no residual: it counts as an outlier of OUTSIDE_PX)."""
        xc = np.einsum("kij,kj->ki", cams_[cam_idx, :, :3], pts_[pt_idx]) + cams_[cam_idx, :, 3]
        z = np.where(np.abs(xc[:, 2]) > 1e-12, xc[:, 2], 1e-12)
        xn = xc[:, :2] / z[:, None]
        inside = (xn**2).sum(1) < cam_.max_radius() ** 2
        res = cam_.normalised_to_pixels(xn) - uv
        res[~inside] = 0.0
        return res, xc, inside

    def robust_cost(
        res: np.ndarray, th: np.ndarray, noise: float, inside: np.ndarray
    ) -> tuple[float, float, np.ndarray]:
        e = np.where(inside, np.linalg.norm(res, axis=1), OUTSIDE_PX)
        w = np.where(e <= huber_px, 1.0, huber_px / np.maximum(e, 1e-12)) * inside
        data = float(np.where(e <= huber_px, 0.5 * e**2, huber_px * (e - 0.5 * huber_px)).sum())
        prior_cost = 0.5 * noise**2 * float(((th - mu) ** 2 / prior_var).sum()) if q else 0.0
        return data + prior_cost, data, w

    res, xc, inside = residuals(cams, points, camera)
    # observations behind a camera (bad tracks) take no part; the rest are sorted by camera
    keep = np.nonzero(xc[:, 2] > 1e-9)[0]
    keep = keep[np.argsort(cam_idx[keep], kind="stable")]
    full = np.full(len(uv), np.inf)
    cam_idx, pt_idx, uv, res, xc, inside = cam_idx[keep], pt_idx[keep], uv[keep], res[keep], xc[keep], inside[keep]
    if len(uv) == 0:
        return Adjustment(cams, points, full, camera, {}, 1.0, 0.0)
    noise = robust_noise(res[inside], huber_px)
    cost, data_cost, w = robust_cost(res, theta, noise, inside)
    cam_start = np.searchsorted(cam_idx, np.arange(m))
    cam_empty = np.bincount(cam_idx, minlength=m) == 0

    def per_cam(x: np.ndarray) -> np.ndarray:
        """Sum (K, …) per-observation terms by camera → (M, …)."""
        out = np.add.reduceat(x, np.minimum(cam_start, len(x) - 1), axis=0)
        out[cam_empty] = 0
        return out

    def per_point(x: np.ndarray, idx: np.ndarray | None = None) -> np.ndarray:
        """Sum (K, d) per-observation terms by point (`idx`: their points, all observations' by default) → (N, d)."""
        d, idx = x.shape[1], pt_idx if idx is None else idx
        return np.bincount((idx[:, None] * d + np.arange(d)).ravel(), x.ravel(), n * d).reshape(n, d)

    mf = m - n_fixed
    fo = cam_idx >= n_fixed  # observations by free cameras, their camera (among the free ones) and point
    fc, fp = cam_idx[fo] - n_fixed, pt_idx[fo]
    dim = 6 * mf + q  # the reduced system: free cameras, then free intrinsics
    s_last: np.ndarray | None = None  # the undamped reduced system at the final state (for the covariance)

    def linearise(cams_, xc_, res_, cam_: Intrinsics):
        """Jacobians of every observation: camera (K, 2, 6), point (K, 2, 3), intrinsics (K, 2, q)."""
        z = xc_[:, 2]
        a, b = xc_[:, 0] / z, xc_[:, 1] / z
        r2 = a * a + b * b
        d = cam_.distortion_factor(r2)
        g = cam_.k1 + r2 * (2 * cam_.k2 + 3 * cam_.k3 * r2)  # d(distortion factor)/d(r²)
        jd = np.empty((len(z), 2, 2))  # d(pixel)/d(normalised)
        jd[:, 0, 0] = cam_.fx * (d + 2 * a * a * g)
        jd[:, 0, 1] = cam_.fx * 2 * a * b * g
        jd[:, 1, 0] = cam_.fy * 2 * a * b * g
        jd[:, 1, 1] = cam_.fy * (d + 2 * b * b * g)
        jn = np.zeros((len(z), 2, 3))  # d(normalised)/d(camera-frame point)
        jn[:, 0, 0] = jn[:, 1, 1] = 1 / z
        jn[:, 0, 2] = -a / z
        jn[:, 1, 2] = -b / z
        dp = jd @ jn
        rx = xc_ - cams_[cam_idx, :, 3]  # R X
        jc = np.concatenate([dp @ -_skew(rx), dp], axis=2)  # rotation, translation
        jp = dp @ cams_[cam_idx, :, :3]
        cols = []
        for name in free:
            if name == "f":
                cols.append((res_ + uv - [cam_.cx, cam_.cy])[:, :, None])  # d pixel / d log f = pixel − centre
            elif name == "c":
                cols.append(np.broadcast_to(np.eye(2), (len(z), 2, 2)))
            else:
                power = r2 ** {"k1": 1, "k2": 2, "k3": 3}[name]
                cols.append(np.stack([cam_.fx * a * power, cam_.fy * b * power], axis=1)[:, :, None])
        ji = np.concatenate(cols, axis=2) if cols else np.zeros((len(z), 2, 0))
        return jc, jp, ji

    it, converged = 0, False
    while True:
        done = it >= iterations or converged
        if done and not q:
            break
        final = done  # with free intrinsics: one more linearisation, undamped, only to read the covariance
        jc, jp, ji = linearise(cams, xc, res, camera)
        jcw, jpw, jiw = (j * w[:, None, None] for j in (jc, jp, ji))
        jcw_t = jcw.transpose(0, 2, 1)
        u_blocks = per_cam(jcw_t @ jc)  # (M, 6, 6)
        gc = per_cam((jcw_t @ res[:, :, None])[:, :, 0])  # (M, 6)
        v_blocks = per_point((jpw.transpose(0, 2, 1) @ jp).reshape(-1, 9)).reshape(n, 3, 3)
        gp = per_point((jpw.transpose(0, 2, 1) @ res[:, :, None])[:, :, 0])  # (N, 3)
        wk = jcw_t @ jp  # (K, 6, 3): each observation's camera–point block of W
        w_dense = np.zeros((mf, n, 6, 3))  # W as (free camera, point) blocks: the Schur complement is one product
        w_dense[fc, fp] = wk[fo]
        w_rows = w_dense.transpose(0, 2, 1, 3).reshape(6 * mf, 3 * n)
        if q:
            jiw_t = jiw.transpose(0, 2, 1)
            h_ii = (jiw_t @ ji).sum(0) + np.diag(noise**2 / prior_var)  # (q, q), the prior in pixel² units
            g_i = (jiw_t @ res[:, :, None])[:, :, 0].sum(0) + noise**2 * (theta - mu) / prior_var
            h_ci = per_cam(jcw_t @ ji)[n_fixed:]  # (Mf, 6, q)
            h_pi = per_point((jpw.transpose(0, 2, 1) @ ji).reshape(len(ji), -1)).reshape(n, 3, q)
        improved = False
        for _try in range(8):
            damp = 0.0 if final else lam
            u_d = u_blocks + damp * np.eye(6) * (1 + np.einsum("kii->ki", u_blocks)[:, :, None])
            v_d = v_blocks + damp * np.eye(3) * (1 + np.einsum("kii->ki", v_blocks)[:, :, None])
            v_inv = _inv3(v_d + 1e-9 * np.eye(3))
            wvk = wk[fo] @ v_inv[fp]  # W V⁻¹ per observation of a free camera, (Kf, 6, 3)
            y_dense = np.zeros((mf, n, 6, 3))
            y_dense[fc, fp] = wvk
            s = np.zeros((dim, dim))
            s[: 6 * mf, : 6 * mf] = -(y_dense.transpose(0, 2, 1, 3).reshape(6 * mf, 3 * n) @ w_rows.T)  # −W V⁻¹ Wᵀ
            for c in range(mf):
                s[6 * c : 6 * c + 6, 6 * c : 6 * c + 6] += u_d[n_fixed + c]
            rhs = np.zeros(dim)
            rhs[: 6 * mf] = (-gc[n_fixed:] + y_dense.transpose(0, 2, 1, 3).reshape(mf, 6, 3 * n) @ gp.ravel()).ravel()
            if q:
                vh = v_inv @ h_pi  # V⁻¹ H_pθ, (N, 3, q)
                s_ci = h_ci - (y_dense.transpose(0, 2, 1, 3).reshape(mf, 6, 3 * n) @ h_pi.reshape(3 * n, q))
                s_ii = h_ii + damp * np.diag(1 + np.diag(h_ii)) - np.einsum("nki,nkj->ij", h_pi, vh)
                s[: 6 * mf, 6 * mf :] = s_ci.reshape(6 * mf, q)
                s[6 * mf :, : 6 * mf] = s_ci.reshape(6 * mf, q).T
                s[6 * mf :, 6 * mf :] = s_ii
                rhs[6 * mf :] = -g_i + np.einsum("nki,nk->i", vh, gp)
            if n_fixed == 1 and mf > 0:
                # gauge: no motion of camera 1's centre along the baseline from camera 0
                bl = cams[1, :, :3].T @ -cams[1, :, 3] - cams[0, :, :3].T @ -cams[0, :, 3]
                v = np.zeros(dim)
                v[3:6] = cams[1, :, :3] @ (bl / max(np.linalg.norm(bl), 1e-12))
                s += 1e6 * (np.trace(s[: 6 * mf, : 6 * mf]) / (6 * mf)) * np.outer(v, v)
            if final:
                s_last = s
                break
            delta = np.zeros(dim)
            if dim:
                try:
                    delta = np.linalg.solve(s, rhs)
                except np.linalg.LinAlgError:
                    lam *= 10
                    continue
            dc, di = delta[: 6 * mf].reshape(mf, 6), delta[6 * mf :]
            wd = per_point((wk[fo].transpose(0, 2, 1) @ dc[fc][:, :, None])[:, :, 0], fp)  # Wᵀ δc
            if q:
                wd = wd + h_pi @ di
            dpts = -(v_inv @ (gp + wd)[:, :, None])[:, :, 0]
            new_cams = cams.copy()
            for c in range(mf):
                new_cams[n_fixed + c, :, :3] = cv2.Rodrigues(dc[c, :3])[0] @ cams[n_fixed + c, :, :3]
                new_cams[n_fixed + c, :, 3] = cams[n_fixed + c, :, 3] + dc[c, 3:]
            new_pts = points + dpts
            new_cam = with_update(camera, free, di) if q else camera
            new_theta = theta + di
            new_res, new_xc, new_inside = residuals(new_cams, new_pts, new_cam)
            new_cost, new_data, new_w = robust_cost(new_res, new_theta, noise, new_inside)
            if np.isfinite(new_cost) and new_cost < cost and (new_xc[:, 2] > 0).all():
                improved = cost - new_cost > rtol * cost  # else converged: this step is the last
                cams, points, res, xc, w, inside = new_cams, new_pts, new_res, new_xc, new_w, new_inside
                cost, data_cost, camera, theta = new_cost, new_data, new_cam, new_theta
                lam = max(lam / 10, 1e-7)
                break
            lam *= 10
        if final:
            break
        converged = not improved
        it += 1
    std: dict[str, float] = {}
    if q and s_last is not None:
        noise = robust_noise(res[inside], huber_px)
        try:
            sd = np.sqrt(np.maximum(np.diag(np.linalg.inv(s_last)[-q:, -q:]), 0.0)) * noise
        except np.linalg.LinAlgError:
            sd = np.sqrt(prior_var)
        i = 0
        for name in free:
            std[name] = float(np.max(sd[i : i + INTRINSIC_DIMS[name]]))
            i += INTRINSIC_DIMS[name]
    full[keep] = np.where(inside, np.linalg.norm(res, axis=1), np.inf)
    return Adjustment(cams, points, full, camera, std, noise, data_cost)
