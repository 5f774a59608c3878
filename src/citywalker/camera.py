"""The one camera model shared by every stage: pinhole intrinsics in pixels with radial distortion, and the same
camera at another frame size.

At the bottom of the package (it imports nothing of ours), so that video decoding, odometry, the simulator and
the dataset format all speak of one `Intrinsics` without depending on each other.

Distortion is OpenCV's radial model in normalised coordinates: a ray with pinhole coordinates (x, y) = (X/Z, Y/Z)
is seen at (x, y)·(1 + k1 r² + k2 r⁴ + k3 r⁶), r² = x² + y², then at pixels (fx·x_d + cx, fy·y_d + cy). k1 < 0 is barrel
distortion (wide-angle and action cameras), k1 > 0 pincushion. Resizing a frame changes fx, fy, cx, cy and leaves
k1, k2 as they are (they act on normalised coordinates).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

UNDISTORT_ITERATIONS = 8  # Newton steps on the radius: quadratic convergence, exact to 1e-12 well before 8


@dataclass
class Intrinsics:
    """Pinhole intrinsics in pixels of the frames at (width, height), with radial distortion k1, k2, k3."""

    fx: float
    fy: float
    cx: float
    cy: float
    k1: float = 0.0
    k2: float = 0.0
    k3: float = 0.0

    @classmethod
    def default_for(cls, width: int, height: int, fx_at_640: float = 410.0) -> Intrinsics:
        """The paper's assumption (fx = fy = 410 px at 640×360), scaled to the frame width."""
        f = fx_at_640 * width / 640.0
        return cls(f, f, width / 2.0, height / 2.0)

    @property
    def distorted(self) -> bool:
        return self.k1 != 0.0 or self.k2 != 0.0 or self.k3 != 0.0

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def scaled(self, src: tuple[int, int], dst: tuple[int, int]) -> Intrinsics:
        """These intrinsics at `src` (width, height) pixels → the same camera at `dst` pixels (pixel centres at
        +0.5, so a resize maps centre to centre); the distortion, in normalised units, stays."""
        sx, sy = dst[0] / src[0], dst[1] / src[1]
        return replace(
            self, fx=self.fx * sx, fy=self.fy * sy, cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5
        )

    def shifted(self, dx: float, dy: float) -> Intrinsics:
        """The same camera with the image origin moved by (dx, dy) pixels: a crop whose top-left corner was at
        (dx, dy) of these frames."""
        return replace(self, cx=self.cx - dx, cy=self.cy - dy)

    def pinhole(self) -> Intrinsics:
        """The distortion-free camera with the same K (what undistorted pixels are measured in)."""
        return replace(self, k1=0.0, k2=0.0, k3=0.0)

    # ------------------------------------------------------------------ the model
    def distortion_factor(self, r2: np.ndarray) -> np.ndarray:
        """1 + k1 r² + k2 r⁴ + k3 r⁶ for squared pinhole radii r² (normalised units)."""
        return 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))

    def distortion_slope(self, r2: np.ndarray) -> np.ndarray:
        """d(distorted radius)/d(pinhole radius) = 1 + 3 k1 r² + 5 k2 r⁴ + 7 k3 r⁶."""
        return 1.0 + r2 * (3 * self.k1 + r2 * (5 * self.k2 + r2 * 7 * self.k3))

    def max_radius(self) -> float:
        """Largest pinhole radius (normalised) up to which the model is one-to-one (where the distorted radius
        stops growing, `distortion_slope` = 0; inf when it never does)."""
        coeffs = np.trim_zeros([7 * self.k3, 5 * self.k2, 3 * self.k1, 1.0], "f")
        roots = np.roots(coeffs) if len(coeffs) > 1 else np.zeros(0)
        s = [float(r.real) for r in roots if abs(r.imag) < 1e-9 and r.real > 0]
        return float(np.sqrt(min(s))) if s else float("inf")

    def project(self, points: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3) (OpenCV axes, z > 0 in front) → pixels (N, 2) of the distorted image."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        z = np.where(np.abs(p[:, 2]) > 1e-12, p[:, 2], 1e-12)
        xn = p[:, :2] / z[:, None]
        return self.normalised_to_pixels(xn)

    def normalised_to_pixels(self, xn: np.ndarray) -> np.ndarray:
        """Pinhole normalised coordinates (N, 2) → distorted pixels (N, 2)."""
        xn = np.asarray(xn, np.float64).reshape(-1, 2)
        xd = xn * self.distortion_factor((xn**2).sum(1))[:, None]
        return np.stack([self.fx * xd[:, 0] + self.cx, self.fy * xd[:, 1] + self.cy], axis=1)

    def pixels_to_normalised(self, uv: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) → pinhole normalised coordinates (N, 2), inverting the radial model by Newton's
        method on the radius (OpenCV's fixed-point `undistortPoints` converges slowly for strong barrel distortion).
        Radii beyond the model's one-to-one range are clamped to its edge."""
        uv = np.asarray(uv, np.float64).reshape(-1, 2)
        xd = np.stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy], axis=1)
        if not self.distorted or len(xd) == 0:
            return xd
        rd = np.sqrt((xd**2).sum(1))
        r_max = self.max_radius()
        r = np.minimum(rd, r_max) if np.isfinite(r_max) else rd.copy()
        for _ in range(UNDISTORT_ITERATIONS):
            s = r * r
            g = r * self.distortion_factor(s) - rd
            r = r - g / np.maximum(self.distortion_slope(s), 1e-3)
            r = np.clip(r, 0.0, r_max)
        scale = np.where(rd > 1e-12, r / np.maximum(rd, 1e-12), 1.0)
        return xd * scale[:, None]

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Distorted pixels (N, 2) → the pixels (N, 2) of the distortion-free camera with the same K."""
        if not self.distorted:
            return np.asarray(uv, np.float64).reshape(-1, 2)
        return self.pinhole().normalised_to_pixels(self.pixels_to_normalised(uv))


__all__ = ["Intrinsics"]
