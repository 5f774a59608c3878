"""ROS message contents in citywalker's conventions, for the ROS node (`citywalker.deploy.ros1`) and the bag importer
(`citywalker.dataset.bag`): image decoding, a NavSatFix's accuracy, quaternion yaw, REP-103 axes ↔ the agent frame.

Works on any object with the message's field names — rospy's messages and rosbags' alike; imports no ROS.
REP-103: x forward, y left, z up, yaw counter-clockwise. Agent frame: x right, y forward, heading clockwise.
"""

from __future__ import annotations

import math

import numpy as np

from citywalker.geometry import wrap_angle

ACCURACY_PER_SIGMA = 1.515  # 68 % radius of a 2-D Gaussian in σ (what the estimators read as accuracy)


def yaw_of(q) -> float:
    """Yaw (radians, counter-clockwise about +z) of a quaternion with fields x, y, z, w."""
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def odometry_from_rep103(x: float, y: float, yaw: float) -> tuple[float, float, float]:
    """REP-103 odometry (x forward, y left, yaw counter-clockwise) → citywalker's (x right, y forward, heading
    clockwise)."""
    return -y, x, wrap_angle(-yaw)


def compass_from_enu_yaw(yaw: float) -> float:
    """ENU yaw (from east, counter-clockwise) → compass (from north, clockwise), radians in (−π, π]."""
    return wrap_angle(math.pi / 2 - yaw)


def waypoints_to_rep103(waypoints: np.ndarray) -> np.ndarray:
    """(K, 2) agent-frame metres (x right, y forward) → (K, 2) REP-103 (x forward, y left)."""
    wp = np.asarray(waypoints, dtype=np.float64)
    return np.stack([wp[:, 1], -wp[:, 0]], axis=1)


def fix_accuracy(covariance, covariance_type: int) -> float | None:
    """The 68 % radius (m) of a NavSatFix from its position covariance (row-major ENU 3×3), None when unknown."""
    if covariance_type == 0:  # COVARIANCE_TYPE_UNKNOWN
        return None
    var = 0.5 * (float(covariance[0]) + float(covariance[4]))
    return ACCURACY_PER_SIGMA * math.sqrt(var) if var > 0 and math.isfinite(var) else None


def decode_image(msg, compressed: bool) -> np.ndarray:
    """A `sensor_msgs/Image` or `CompressedImage` → (H, W, 3) uint8 RGB."""
    import cv2

    if compressed:
        bgr = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"CompressedImage ({msg.format!r}) could not be decoded")
        return bgr[..., ::-1].copy()
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
    if msg.encoding not in channels:
        raise ValueError(f"image encoding {msg.encoding!r}; use one of {sorted(channels)}")
    c = channels[msg.encoding]
    rows = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.step)
    img = rows[:, : msg.width * c].reshape(msg.height, msg.width, c)
    if c == 1:
        return np.repeat(img, 3, axis=2)
    img = img[..., :3]
    return (img[..., ::-1] if msg.encoding.startswith("bgr") else img).copy()
