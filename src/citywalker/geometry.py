"""Geometry shared by every stage: rotations, SE(3) poses, gravity alignment, the 2-D agent frame, GPS ⇄ metres.

Conventions (see docs/conventions.md):
- camera poses are camera-to-world 4×4 matrices with OpenCV camera axes (x right, y down, z forward);
- quaternions are (qx, qy, qz, qw), as in TUM files;
- the 2-D agent frame has x = right, y = forward, origin at the agent; angles are measured from +y, positive
  towards +x (clockwise seen from above), matching the reference implementation;
- GPS is WGS-84 degrees; local metres are east/north from a reference point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# --------------------------------------------------------------------------------------------- rotations


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """(…, 4) quaternions (qx, qy, qz, qw) → (…, 3, 3) rotation matrices. Normalises the input."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - z * w)
    r[..., 0, 2] = 2 * (x * z + y * w)
    r[..., 1, 0] = 2 * (x * y + z * w)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - x * w)
    r[..., 2, 0] = 2 * (x * z - y * w)
    r[..., 2, 1] = 2 * (y * z + x * w)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def rot_to_quat(r: np.ndarray) -> np.ndarray:
    """(…, 3, 3) rotation matrices → (…, 4) unit quaternions (qx, qy, qz, qw) with qw ≥ 0."""
    r = np.asarray(r, dtype=np.float64)
    flat = r.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, m in enumerate(flat):
        tr = m[0, 0] + m[1, 1] + m[2, 2]
        if tr > 0:
            s = math.sqrt(tr + 1.0) * 2
            w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
        elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
            s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
            w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
        elif m[1, 1] > m[2, 2]:
            s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
            w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
        else:
            s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
            w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
        q = np.array([x, y, z, w])
        q /= np.linalg.norm(q)
        out[i] = -q if q[3] < 0 else q
    return out.reshape(r.shape[:-2] + (4,))


def rotvec_to_rot(v: np.ndarray) -> np.ndarray:
    """(…, 3) rotation vectors (axis × angle, radians) → (…, 3, 3) rotation matrices (Rodrigues)."""
    v = np.asarray(v, dtype=np.float64)
    theta = np.linalg.norm(v, axis=-1, keepdims=True)
    safe = np.where(theta > 1e-12, theta, 1.0)
    k = v / safe
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    kmat = np.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero], axis=-1).reshape(v.shape[:-1] + (3, 3))
    th = theta[..., None]
    eye = np.broadcast_to(np.eye(3), kmat.shape)
    return eye + np.sin(th) * kmat + (1 - np.cos(th)) * (kmat @ kmat)


def rot_angle_deg(r: np.ndarray) -> np.ndarray:
    """Rotation angle in degrees of (…, 3, 3) rotation matrices."""
    tr = np.trace(np.asarray(r), axis1=-2, axis2=-1)
    return np.degrees(np.arccos(np.clip((tr - 1) / 2, -1.0, 1.0)))


# --------------------------------------------------------------------------------------------- SE(3)


def make_pose(r: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(…, 3, 3) rotations and (…, 3) translations → (…, 4, 4) homogeneous poses."""
    r = np.asarray(r, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros(r.shape[:-2] + (4, 4))
    out[..., :3, :3] = r
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def invert_pose(p: np.ndarray) -> np.ndarray:
    """Inverse of (…, 4, 4) rigid poses, without a general matrix inverse."""
    r = p[..., :3, :3]
    t = p[..., :3, 3]
    rt = np.swapaxes(r, -1, -2)
    return make_pose(rt, -(rt @ t[..., None])[..., 0])


def tum_rows_to_poses(rows: np.ndarray) -> np.ndarray:
    """(N, 7) rows `tx ty tz qx qy qz qw` → (N, 4, 4) poses."""
    rows = np.asarray(rows, dtype=np.float64)
    return make_pose(quat_to_rot(rows[:, 3:7]), rows[:, 0:3])


def poses_to_tum_rows(poses: np.ndarray) -> np.ndarray:
    """(N, 4, 4) poses → (N, 7) rows `tx ty tz qx qy qz qw`."""
    poses = np.asarray(poses, dtype=np.float64)
    return np.concatenate([poses[:, :3, 3], rot_to_quat(poses[:, :3, :3])], axis=1)


# --------------------------------------------------------------------------------------------- gravity


def estimate_up(poses: np.ndarray) -> np.ndarray:
    """World-frame up direction of a camera trajectory: the mean of the cameras' −y axes (OpenCV: y is down).

    Why: web videos are filmed roughly upright, so the average camera "up" is a robust gravity estimate that
    needs no IMU; pitch and roll of single frames average out. Returns a unit 3-vector.
    """
    ups = -np.asarray(poses)[:, :3, 1]
    up = ups.mean(axis=0)
    n = np.linalg.norm(up)
    if n < 1e-9:
        raise ValueError("cannot estimate the up direction: camera y axes cancel out")
    return up / n


def estimate_up_from_path(poses: np.ndarray, planar_ratio: float = 0.1, flat_ratio: float = 0.3) -> np.ndarray:
    """World-frame up direction from the plane the camera centres move in, checked by the cameras' mean up.

    Why: a camera held at a constant pitch (chest mounts, phones tilted down) biases the mean camera up by that
    pitch, but walking happens on the ground, so the centres span the ground plane. With centred positions'
    singular values s1 ≥ s2 ≥ s3: a spread path (s2 > `planar_ratio`·s1 and s3 < `flat_ratio`·s2) gives the
    plane normal; a nearly straight path gives the mean camera up with its component along the path removed
    (the path is horizontal); anything else (too few poses, climbing) the mean camera up. Unit 3-vector whose
    sign agrees with the cameras' up.
    """
    poses = np.asarray(poses, dtype=np.float64)
    cam_up = estimate_up(poses)
    centres = poses[:, :3, 3] - poses[:, :3, 3].mean(axis=0)
    if len(centres) < 3:
        return cam_up
    _, s, vt = np.linalg.svd(centres, full_matrices=False)
    if s[0] < 1e-9:
        return cam_up
    if s[1] > planar_ratio * s[0] and s[2] < flat_ratio * s[1]:
        up = vt[2]
    elif s[1] <= planar_ratio * s[0]:
        up = cam_up - np.dot(cam_up, vt[0]) * vt[0]
    else:
        return cam_up
    n = np.linalg.norm(up)
    if n < 1e-6:
        return cam_up
    up = up / n
    return up if np.dot(up, cam_up) >= 0 else -up


def ground_basis(up: np.ndarray, forward_hint: np.ndarray) -> np.ndarray:
    """A 3×3 matrix whose rows are (east-like e1, north-like e2, up) spanning the ground plane ⟂ `up`.

    `forward_hint` (any vector not parallel to up) fixes the in-plane orientation: e2 is its projection.
    Rows form a right-handed frame with e1 = e2 × up (so that e1 is "right" of e2 seen from above).
    """
    up = np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    f = np.asarray(forward_hint, dtype=np.float64)
    f = f - np.dot(f, up) * up
    n = np.linalg.norm(f)
    if n < 1e-9:
        raise ValueError("forward hint is parallel to the up direction")
    e2 = f / n
    e1 = np.cross(e2, up)
    return np.stack([e1, e2, up])


@dataclass(frozen=True)
class GroundTrack:
    """A trajectory projected onto the ground plane: positions (N, 2) and headings (N,) in one fixed 2-D frame.

    The 2-D frame is (e1, e2) of `ground_basis`; headings are the camera forward axes projected onto the plane,
    as angles measured from +e2 towards +e1 (the agent-frame angle convention).
    """

    xy: np.ndarray
    heading: np.ndarray


def project_to_ground(poses: np.ndarray, up: np.ndarray | None = None) -> GroundTrack:
    """Gravity-align camera-to-world poses (N, 4, 4) and project them onto the ground plane.

    Why: the reference used raw camera (x, z) so camera pitch and roll leaked into positions; projecting along
    the estimated up direction removes that.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if up is None:
        up = estimate_up(poses)
    forward = poses[:, :3, 2]
    basis = ground_basis(up, forward.mean(axis=0) if np.linalg.norm(forward.mean(axis=0)) > 1e-6 else forward[0])
    xy = poses[:, :3, 3] @ basis[:2].T
    f2 = forward @ basis[:2].T
    heading = np.arctan2(f2[:, 0], f2[:, 1])
    return GroundTrack(xy=xy, heading=heading)


# --------------------------------------------------------------------------------------------- agent frame


def to_agent_frame(points: np.ndarray, origin: np.ndarray, heading: float) -> np.ndarray:
    """Express 2-D points (…, 2) of a fixed ground frame in the agent frame at `origin` facing `heading`.

    Agent frame: x = right, y = forward. `heading` is measured from the ground frame's +y towards +x.
    """
    d = np.asarray(points, dtype=np.float64) - np.asarray(origin, dtype=np.float64)
    c, s = math.cos(heading), math.sin(heading)
    # forward unit f = (sin h, cos h); right unit r = (cos h, -sin h)
    x = d[..., 0] * c - d[..., 1] * s
    y = d[..., 0] * s + d[..., 1] * c
    return np.stack([x, y], axis=-1)


def from_agent_frame(points: np.ndarray, origin: np.ndarray, heading: float) -> np.ndarray:
    """Inverse of `to_agent_frame`: agent-frame points (…, 2) → the fixed ground frame."""
    p = np.asarray(points, dtype=np.float64)
    c, s = math.cos(heading), math.sin(heading)
    x = p[..., 0] * c + p[..., 1] * s
    y = -p[..., 0] * s + p[..., 1] * c
    return np.stack([x, y], axis=-1) + np.asarray(origin, dtype=np.float64)


def polyline_nearest(
    line: np.ndarray, p: np.ndarray, near: float | None = None, window: float = math.inf
) -> tuple[np.ndarray, float, float, np.ndarray]:
    """The point of the polyline `line` (N ≥ 2, 2) nearest to the 2-D point `p`, among the points whose arc
    length lies within `window` of `near` (all when `near` is None): (that point (2,), its distance, its arc
    length from the first vertex, the unit direction (2,) of its segment)."""
    pts = np.asarray(line, dtype=np.float64).reshape(-1, 2)
    q = np.asarray(p, dtype=np.float64)
    a, seg = pts[:-1], np.diff(pts, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    s0 = np.concatenate([[0.0], np.cumsum(length)[:-1]])
    u = np.clip(((q - a) * seg).sum(axis=1) / np.maximum(length**2, 1e-18), 0.0, 1.0)
    if near is not None:  # keep each segment's foot inside the arc-length window
        lo = np.clip((near - window - s0) / np.maximum(length, 1e-18), 0.0, 1.0)
        hi = np.clip((near + window - s0) / np.maximum(length, 1e-18), 0.0, 1.0)
        u = np.clip(u, lo, hi)
    feet = a + u[:, None] * seg
    dist = np.hypot(*(q - feet).T)
    if near is not None:
        dist = np.where((s0 + length >= near - window) & (s0 <= near + window), dist, np.inf)
    i = int(np.argmin(dist))
    return feet[i], float(dist[i]), float(s0[i] + u[i] * length[i]), seg[i] / max(float(length[i]), 1e-18)


def robot_to_agent(xy):
    """Points (…, 2) in the ROS robot frame (x forward, y left; GNM / ViNT / NoMaD) → the agent frame (x right,
    y forward): (x, y) ↦ (−y, x). Numpy arrays or torch tensors; the one place the two frames meet."""
    out = xy[..., [1, 0]]
    out[..., 0] = -out[..., 0]
    return out


def agent_to_robot(xy):
    """Inverse of `robot_to_agent`: agent frame (x right, y forward) → robot frame (x forward, y left):
    (x, y) ↦ (y, −x)."""
    out = xy[..., [1, 0]]
    out[..., 1] = -out[..., 1]
    return out


def agent_angle(v: np.ndarray) -> np.ndarray:
    """Angle (radians) of agent-frame vectors (…, 2) measured from +y (forward), positive towards +x (right)."""
    v = np.asarray(v, dtype=np.float64)
    return np.arctan2(v[..., 0], v[..., 1])


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles (radians) to [−π, π)."""
    out = (np.asarray(a, dtype=np.float64) + np.pi) % (2 * np.pi) - np.pi
    return float(out) if out.ndim == 0 else out


# --------------------------------------------------------------------------------------------- GPS

WGS84_A = 6378137.0
WGS84_F = 1 / 298.257223563
WGS84_E2 = WGS84_F * (2 - WGS84_F)


@dataclass(frozen=True)
class GeoReference:
    """A local tangent frame (metres east, north) around a WGS-84 reference point.

    Uses the ellipsoid's meridional and prime-vertical radii at the reference latitude, which is accurate to
    centimetres over the few kilometres a walking route spans (the reference project used a sphere of the
    equatorial radius, off by up to 0.7 % north–south).
    """

    lat: float
    lon: float

    def __post_init__(self) -> None:
        if not (-90.0 < self.lat < 90.0) or not (-180.0 <= self.lon <= 180.0):
            raise ValueError(f"reference point out of range: lat={self.lat}, lon={self.lon}")

    @property
    def _radii(self) -> tuple[float, float]:
        phi = math.radians(self.lat)
        s2 = math.sin(phi) ** 2
        denom = math.sqrt(1 - WGS84_E2 * s2)
        r_north = WGS84_A * (1 - WGS84_E2) / denom**3
        r_east = WGS84_A / denom * math.cos(phi)
        return r_east, r_north

    def to_local(self, lat: np.ndarray | float, lon: np.ndarray | float) -> np.ndarray:
        """WGS-84 degrees → (…, 2) metres (east, north)."""
        r_east, r_north = self._radii
        dlon = (np.asarray(lon, dtype=np.float64) - self.lon + 180.0) % 360.0 - 180.0
        east = np.radians(dlon) * r_east
        north = np.radians(np.asarray(lat, dtype=np.float64) - self.lat) * r_north
        return np.stack([east, north], axis=-1)

    def to_latlon(self, en: np.ndarray) -> np.ndarray:
        """(…, 2) metres (east, north) → (…, 2) WGS-84 degrees (lat, lon)."""
        r_east, r_north = self._radii
        en = np.asarray(en, dtype=np.float64)
        lat = self.lat + np.degrees(en[..., 1] / r_north)
        lon = self.lon + np.degrees(en[..., 0] / r_east)
        lon = (lon + 180.0) % 360.0 - 180.0
        return np.stack([lat, lon], axis=-1)


def heading_from_east_north(d_east: float, d_north: float) -> float:
    """Heading (radians from north, clockwise) of a displacement in local east/north metres."""
    return math.atan2(d_east, d_north)
