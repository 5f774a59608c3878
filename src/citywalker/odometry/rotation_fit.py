"""How much of the image motion between two views no rotation explains, with the lens free as well.

Why: the tracker starts a map only from two views with parallax, image motion that the rotation between them does
not explain. Under a lens that is not known (a fisheye taken for the default pinhole), a camera that only turns
moves points near the edges in ways no rotation under the assumed lens explains, so a walker standing at a light
and looking around shows parallax that is not there: the map is then built from the lens error, and the
self-calibration fits a lens to that map (focal lengths 50 % off, "confidently"). Fitting the rotation together
with the intrinsics the clip does not state (one lens for both views) tells the two apart: no lens turns the
motion of points at different depths, or the expansion of walking forward, into a rotation.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from citywalker.camera import Intrinsics
from citywalker.odometry.bundle import robust_noise, with_update

LENS_TERMS = ("f", "k1", "k2", "k3")  # what the fit may free: log focal length, radial terms (normalised)
BOUND_SIGMAS = 2.0  # the fitted lens stays within this many prior widths of the start (the focal length: × 2)


@dataclass
class RotationFit:
    """The best rotation-only explanation of two views.

    Attributes:
        rotation: 3×3, view b ← view a (camera frames).
        camera: the lens it was found with (the free terms fitted, the rest as given).
        unexplained_px: median distance between where each point was seen in b and where the rotation puts it.
        std: posterior standard deviation of each free lens term (units of its prior width).
        noise_px: the pixel noise per coordinate the covariance was scaled by (robust, from the residuals).
        at_bound: the focal length or k1 ended at its bound: a lens at the edge of what cameras are was needed,
            which is no explanation (walking forward, seen through such a lens, can pass for a turn).
    """

    rotation: np.ndarray
    camera: Intrinsics
    unexplained_px: float
    std: dict[str, float]
    noise_px: float
    at_bound: bool = False


def fit_rotation(
    xa: np.ndarray,
    xb: np.ndarray,
    camera: Intrinsics,
    free: tuple[str, ...] = (),
    sigma: dict[str, float] | None = None,
    rotation: np.ndarray | None = None,
    huber_px: float = 1.0,
) -> RotationFit:
    """Fit a rotation R (b ← a) and the `free` lens terms (of `LENS_TERMS`) so that the points seen at pixels
    `xa` (N, 2) in view a land at `xb` in view b: xb ≈ lens(R · ray(xa)). `sigma` (per free term, the units of
    `IntrinsicsPrior.sigma`) keeps the lens near `camera` where the two views cannot tell (a weak prior: one
    standard deviation costs as much as one pixel of one point) and bounds it to `BOUND_SIGMAS` of them (the
    focal length to a factor of 2), where lenses of no camera explain walking forward as a turn; `rotation` is
    the start (identity by default). Robust (Huber at `huber_px`): moving objects and bad tracks do not pull the
    fit."""
    free = tuple(p for p in LENS_TERMS if p in free)
    unknown = set(free) - set(sigma or {})
    if unknown:
        raise ValueError(f"fit_rotation: no prior width for {', '.join(sorted(unknown))}")
    xa, xb = np.asarray(xa, np.float64).reshape(-1, 2), np.asarray(xb, np.float64).reshape(-1, 2)
    widths = np.array([sigma[p] for p in free]) if free else np.zeros(0)
    r0 = np.eye(3) if rotation is None else np.asarray(rotation, np.float64)
    x0 = np.concatenate([cv2.Rodrigues(r0)[0].ravel(), np.zeros(len(free))])

    def predict(x: np.ndarray) -> tuple[np.ndarray, Intrinsics]:
        cam = with_update(camera, free, x[3:])
        rays = np.hstack([cam.pixels_to_normalised(xa), np.ones((len(xa), 1))])
        turned = rays @ cv2.Rodrigues(x[:3])[0].T
        z = np.where(turned[:, 2] > 1e-6, turned[:, 2], 1e-6)
        return cam.normalised_to_pixels(turned[:, :2] / z[:, None]), cam

    def residuals(x: np.ndarray) -> np.ndarray:
        return np.concatenate([(predict(x)[0] - xb).ravel(), x[3:] / widths])

    reach = np.array([np.log(2.0) if p == "f" else BOUND_SIGMAS * sigma[p] for p in free])
    bounds = (np.r_[np.full(3, -np.inf), -reach], np.r_[np.full(3, np.inf), reach])
    fit = least_squares(residuals, x0, bounds=bounds, loss="huber", f_scale=huber_px, x_scale="jac", max_nfev=60)
    uv, cam = predict(fit.x)
    res = uv - xb
    err = np.linalg.norm(res, axis=1)
    noise = robust_noise(res, huber_px)
    std: dict[str, float] = {}
    if free:
        try:
            cov = np.linalg.inv(fit.jac.T @ fit.jac)
            std = {p: float(np.sqrt(max(cov[3 + i, 3 + i], 0.0)) * noise) for i, p in enumerate(free)}
        except np.linalg.LinAlgError:
            std = {p: sigma[p] for p in free}
    edge = [i for i, p in enumerate(free) if p in ("f", "k1") and abs(fit.x[3 + i]) > 0.98 * reach[i]]
    return RotationFit(cv2.Rodrigues(fit.x[:3])[0], cam, float(np.median(err)), std, noise, bool(edge))
