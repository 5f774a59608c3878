"""The camera shared by the renderer and the annotations, so a projected point lands where it was drawn.

Poses are camera-to-world 4×4 with OpenCV axes (x right, y down, z forward) in the world frame (x east, y north,
z up). Pixel coordinates are continuous with (0, 0) at the top-left corner of the top-left pixel, so pixel
(col, row) covers [col, col + 1) × [row, row + 1) and cx = width / 2 is the image centre.

A camera with radial distortion (`Intrinsics.k1`, `k2`) is drawn as a real lens forms its image: `Lens` renders
a pinhole view wide enough for every ray the distorted image sees, then resamples it through the distortion
(`cv2.remap`), so straight lines bend as they would on a phone or action camera. `project` applies the same
distortion, so annotations stay where things were drawn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from citywalker.camera import Intrinsics
from citywalker.config import ConfigError
from citywalker.sim.config import CameraConfig

NEAR_M = 0.05
FAR_M = 800.0


def intrinsics_of(cam: CameraConfig) -> Intrinsics:
    """Square-pixel intrinsics of a camera config (principal point at the image centre), with its distortion.

    The horizontal field of view is what the lens sees: the rays at the left and right image edges are
    ±hfov / 2 off the axis, so a barrel lens (k1 < 0) of the same field of view has a longer focal length."""
    edge = math.tan(math.radians(cam.hfov_deg) / 2.0)  # pinhole coordinate of the edge ray
    lens = Intrinsics(1.0, 1.0, 0.0, 0.0, cam.k1, cam.k2)
    edge_seen = float(edge * lens.distortion_factor(edge * edge))
    if not edge < lens.max_radius() or edge_seen <= 0:
        raise ConfigError(
            f"camera: k1 = {cam.k1}, k2 = {cam.k2} fold the image before its edge at hfov {cam.hfov_deg}°"
        )
    f = cam.width / 2.0 / edge_seen
    k = Intrinsics(f, f, cam.width / 2.0, cam.height / 2.0, cam.k1, cam.k2)
    corner = np.array([[0.0, 0.0]])
    r_corner = float(np.linalg.norm(k.pixels_to_normalised(corner)))
    if r_corner >= 0.999 * k.max_radius() or math.degrees(math.atan(r_corner)) > MAX_RAY_DEG:
        raise ConfigError(
            f"camera: k1 = {cam.k1}, k2 = {cam.k2} at hfov {cam.hfov_deg}° leave no lens model at the corners"
        )
    return k


MAX_RAY_DEG = 75.0  # a lens whose corner rays are further off axis cannot be drawn through a pinhole view

# camera classes of web videos: horizontal field of view (degrees), k1 and k2 ranges, drawn uniformly
CAMERA_CLASSES: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "normal": ((55.0, 75.0), (-0.05, 0.05), (0.0, 0.0)),  # phones' main cameras, dash cameras
    "wide": ((75.0, 95.0), (-0.15, -0.05), (0.0, 0.02)),  # phones' wide cameras
    "fisheye": ((95.0, 120.0), (-0.3, -0.15), (0.02, 0.08)),  # action cameras
}


def draw_camera(rng: np.random.Generator, kind: str, base: CameraConfig) -> CameraConfig:
    """`base` with a lens drawn from the camera class `kind` (`CAMERA_CLASSES`); redrawn until it can be
    drawn (`intrinsics_of` accepts it)."""
    if kind not in CAMERA_CLASSES:
        raise ConfigError(f"unknown camera class {kind!r}; choose from {', '.join(CAMERA_CLASSES)}")
    (f0, f1), (a0, a1), (b0, b1) = CAMERA_CLASSES[kind]
    for _ in range(100):
        hfov = round(float(rng.uniform(f0, f1)), 2)
        k1, k2 = round(float(rng.uniform(a0, a1)), 4), round(float(rng.uniform(b0, b1)), 4)
        cam = CameraConfig(base.width, base.height, hfov, base.height_m, base.pitch_deg, k1, k2)
        try:
            intrinsics_of(cam)
            return cam
        except ConfigError:
            continue
    raise ConfigError(f"camera class {kind!r}: no lens of it fits a {base.width}×{base.height} frame")


def blend_pose(a: np.ndarray, b: np.ndarray, alpha: float) -> np.ndarray:
    """Camera-to-world pose a … b at fraction alpha (rotation along the geodesic, position on the line)."""
    import cv2

    r = a[:3, :3] @ cv2.Rodrigues(alpha * cv2.Rodrigues(a[:3, :3].T @ b[:3, :3])[0])[0]
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = r, (1 - alpha) * a[:3, 3] + alpha * b[:3, 3]
    return out


@dataclass
class Lens:
    """How a distorted camera's frame is drawn: a pinhole view `render` (intrinsics) of `render_size` pixels
    covering every ray the frame sees, resampled into the frame by `warp` (maps in render pixels per frame
    pixel, pixel centres as cv2.remap counts them)."""

    camera: Intrinsics
    size: tuple[int, int]
    render: Intrinsics = field(init=False)
    render_size: tuple[int, int] = field(init=False)
    map_x: np.ndarray = field(init=False, repr=False)
    map_y: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        w, h = self.size
        cols, rows = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        xn = self.camera.pixels_to_normalised(np.stack([cols.ravel(), rows.ravel()], axis=1))
        r2 = (xn**2).sum(1)
        # the frame's pixels are at least as dense as the view's: no blur where the lens stretches (k1 > 0)
        slope = float(max(1.0, self.camera.distortion_slope(r2).max()))
        f = self.camera.fx * slope
        half_w = float(np.abs(xn[:, 0]).max()) * f + 2.0
        half_h = float(np.abs(xn[:, 1]).max()) * self.camera.fy / self.camera.fx * f + 2.0
        rw, rh = int(math.ceil(half_w)) * 2, int(math.ceil(half_h)) * 2
        self.render = Intrinsics(f, f * self.camera.fy / self.camera.fx, rw / 2.0, rh / 2.0)
        self.render_size = (rw, rh)
        uv = self.render.normalised_to_pixels(xn) - 0.5
        self.map_x = uv[:, 0].reshape(h, w).astype(np.float32)
        self.map_y = uv[:, 1].reshape(h, w).astype(np.float32)

    def warp(self, image: np.ndarray, nearest: bool = False) -> np.ndarray:
        """A render-sized image (colour or depth) → the frame."""
        import cv2

        mode = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        return cv2.remap(image, self.map_x, self.map_y, mode, borderMode=cv2.BORDER_REPLICATE)


def camera_pose(x: float, y: float, z: float, heading: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """Camera-to-world 4×4 for a camera at (x, y, z) looking along `heading` (radians from north, clockwise).

    `pitch` > 0 looks up, `roll` > 0 rotates the image clockwise (the camera's right side dips).
    """
    ch, sh = math.cos(heading), math.sin(heading)
    cp, sp = math.cos(pitch), math.sin(pitch)
    f = np.array([sh * cp, ch * cp, sp])
    r0 = np.array([ch, -sh, 0.0])
    d0 = np.cross(f, r0)  # "down" before roll
    cr, sr = math.cos(roll), math.sin(roll)
    r = cr * r0 - sr * d0
    d = sr * r0 + cr * d0
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = r, d, f, (x, y, z)
    return pose


def world_to_camera(pose: np.ndarray) -> np.ndarray:
    """Inverse of a camera-to-world pose: world → OpenCV camera coordinates."""
    r = pose[:3, :3]
    out = np.eye(4)
    out[:3, :3] = r.T
    out[:3, 3] = -r.T @ pose[:3, 3]
    return out


def project(points: np.ndarray, pose: np.ndarray, k: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) → pixels (N, 2) and depth z (N,) along the optical axis (metres; ≤ 0 behind)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    w2c = world_to_camera(pose)
    pc = pts @ w2c[:3, :3].T + w2c[:3, 3]
    z = pc[:, 2]
    safe = np.where(np.abs(z) > 1e-9, z, 1e-9)
    return k.normalised_to_pixels(pc[:, :2] / safe[:, None]), z


def gl_projection(k: Intrinsics, width: int, height: int, near: float = NEAR_M, far: float = FAR_M) -> np.ndarray:
    """4×4 clip matrix acting on OpenCV camera coordinates (not OpenGL's), matching `project` exactly for a
    pinhole `k` (a distorted camera is drawn through its `Lens`).

    x_ndc = 2u/W − 1 and y_ndc = 1 − 2v/H (image top at +1); depth maps [near, far] to [−1, 1].
    """
    p = np.zeros((4, 4))
    p[0, 0] = 2 * k.fx / width
    p[0, 2] = 2 * k.cx / width - 1
    p[1, 1] = -2 * k.fy / height
    p[1, 2] = 1 - 2 * k.cy / height
    p[2, 2] = (far + near) / (far - near)
    p[2, 3] = -2 * far * near / (far - near)
    p[3, 2] = 1.0
    return p


def depth_from_buffer(d: np.ndarray, near: float = NEAR_M, far: float = FAR_M) -> np.ndarray:
    """Window depth values in [0, 1] (the GL depth buffer) → metric depth z along the optical axis."""
    ndc = 2.0 * np.asarray(d, dtype=np.float64) - 1.0
    return 2.0 * far * near / ((far + near) - ndc * (far - near))
